"""The border pass of a repeating unit: the plate's border strip, where the plate ends instead of
repeating, re-optimised on the whole plate after the unit is tiled."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..model import budget
from ..model.problem import OptimizeConfig, Problem
from .context import Context, Tally
from .finish import final_colours
from .fit import exact_loss
from .options import Options
from .phases import anneal
from .schedule import quantize

#: annealing sweeps over the border strip's bars (at least; more when the effort anneals more)
BORDER_SWEEPS = 2
#: seed stream of the border pass's Generator
BORDER_STREAM = 3_000_000


def border_width(problem: Problem) -> int:
    """Bars from the plate's edge within which a repeating unit's periodic solution is wrong
    (compiler.model.budget.border_width: the cone's lowest ray of the lowest view, plus one)."""
    return budget.border_width(problem.grid, problem.h_max, [v.elevation for v in problem.views],
                               problem.viewing.cone_deg)


@dataclass(frozen=True)
class Border:
    """The border pass's result: the design (kept or the tiled unit's), what it counted, and
    its record (metrics.json ``optimizer.border``)."""

    design: tuple
    tally: Tally
    record: dict | None


def border_pass(full: Problem, cfg: OptimizeConfig, opts: Options, weights: np.ndarray, deadline: float,
                progress: Callable[[dict], None] | None, history: list[dict], design: tuple) -> Border:
    """The plate's border strip under a repeating unit, optimised as part of the whole plate.

    The unit's periodic solution assumes periodic neighbours; within ``border_width`` bars of
    the edge the plate ends instead.  On the whole plate (non-periodic rays, its own jittered
    terms) the border bars' heights are annealed and their colours and segments re-fitted with
    the interior fixed; the result is kept only if the whole plate's exact loss is lower.  A
    plate that is all border (no interior) keeps the tiled unit: the spec asked for the unit
    tiled over the grid, and the border pass only mends its edge.  ``design`` is (heights,
    colours, palette indices, segments) of the tiled unit; the pass's own counters start at 0.
    """
    h, c, pal_idx, segments = design
    g = full.grid
    ctx = Context(full, cfg, opts, weights, False, deadline, progress, 1, history)
    rng = np.random.default_rng([cfg.seed, BORDER_STREAM])
    tally = Tally()
    scoring = ctx.terms(g, opts.final_supersample, rng)
    b = border_width(full)
    rows, cols = np.indices(g.shape)
    mask = (rows < b) | (cols < b) | (rows >= g.ny - b) | (cols >= g.nx - b)
    if mask.all() or not mask.any():
        # no interior: nothing of the unit would be left (spec.md: the unit is tiled)
        return Border(design, tally, None)
    before = exact_loss(h, c, g, scoring, segments, False)[0]
    (h_b, c_b), tally = anneal(ctx, tally, rng, scoring, h, c, 0, free=np.flatnonzero(mask),
                               sweeps=max(opts.anneal_sweeps, BORDER_SWEEPS))
    if full.layer_mm:
        h_b = quantize(h_b, full.layer_mm, full.h_min, full.h_max)
    h_b = np.where(mask, h_b, h)
    # the border may use only the filaments the tiled unit uses (palette_max holds for the plate)
    used = None if pal_idx is None else tuple(sorted(
        {int(i) for i in np.unique(pal_idx)} | {sg.palette_index for sg in segments if sg.palette_index >= 0}))
    c_f, segs_f, idx_f = final_colours(ctx, tally, rng, h_b, c_b, scoring, used)
    c_b = np.where(mask[..., None], c_f, c)
    idx_b = None if pal_idx is None or idx_f is None else np.where(mask, idx_f, pal_idx)
    segs_b = tuple(sg for sg in segments if not mask[sg.r, sg.c]) + \
        tuple(sg for sg in segs_f if mask[sg.r, sg.c])
    after = exact_loss(h_b, c_b, g, scoring, segs_b, False)[0]
    record = {"width": b, "before": float(before), "after": float(after), "kept": bool(after < before)}
    if after < before:
        design = (h_b, c_b, idx_b, tuple(sorted(segs_b, key=lambda sg: (sg.r, sg.c, sg.face, sg.z0))))
    return Border(design, tally, record)
