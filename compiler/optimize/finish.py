"""The end of a search: the exact colour step for the final heights, side segments fitted on a
dense jittered set, filament bands (FDM), palette dithering, and a repeating unit tiled over
the plate."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..fdm.bands import BandRules
from ..fdm.project import band_segments, nearest_index
from ..model.design import Segment
from .bandopt import choose_filaments, fit_bands_pixel, fit_plate_pixel
from .colors import blur_mse, dither_palette
from .context import Context, Tally
from .fit import fit_colors, look
from .schedule import segment_length, segment_phase
from .terms import Term


def final_colours(ctx: Context, tally: Tally, rng: np.random.Generator, h: np.ndarray, c: np.ndarray,
                  scoring: list[Term], filaments: tuple[int, ...] | None = None):
    """The exact colour step for the final heights, then side segments fitted on a dense
    jittered set (and dithering of a palette): returns (top colours, segments, palette
    indices or None).  ``filaments`` fixes the filaments an FDM design's bands may use
    (default: ``palette_max`` of them chosen here)."""
    opts, problem = ctx.opts, ctx.problem
    grid, pal = problem.grid, problem.palette
    full_colour = c
    dense = ctx.terms(grid, opts.segment_supersample, rng)
    segments: tuple[Segment, ...] = ()
    seg_mm = segment_length(problem, opts.segment_mm) if opts.segments else None
    phase = segment_phase(problem, seg_mm) if seg_mm else 0.0
    rules = ctx.cfg.bands
    if rules is not None and pal is not None:
        return final_bands(ctx, tally, h, full_colour, dense, rules, filaments)
    c, segments, pal_idx = fit_colors(h, c, grid, dense, seg_mm, pal, ctx.periodic, seg_phase=phase)
    if pal is not None and opts.dither:
        ideal = fit_colors(h, full_colour, grid, dense, seg_mm, None, ctx.periodic, seg_phase=phase)[0]
        c, pal_idx = dither(ctx, h, c, pal_idx, ideal, scoring, segments)
    return c, segments, pal_idx


def final_bands(ctx: Context, tally: Tally, h: np.ndarray, c: np.ndarray, dense: list[Term], rules: BandRules,
                filaments: tuple[int, ...] | None = None):
    """Filament bands for the final heights (bandopt.py: the filaments of ``palette_max`` chosen
    first, the base's among them), as top colours, the bands' side segments and top indices."""
    pal = np.asarray(ctx.problem.palette, np.float64)
    seen = look(h, ctx.problem.grid, dense, ctx.periodic)
    allowed = None
    if filaments is not None:
        allowed = np.zeros(len(pal), bool)
        allowed[list(filaments)] = True
    elif rules.palette_max and rules.palette_max < len(pal):
        base = ctx.cfg.base_color
        keep = () if base is None else (int(nearest_index(pal, np.asarray(base, np.float64))),)
        chosen = choose_filaments(h, ctx.problem.grid, dense, pal, int(rules.palette_max), rules, keep,
                                  ctx.periodic, seen)
        allowed = np.zeros(len(pal), bool)
        allowed[chosen] = True
    if rules.per_layer:  # one filament per layer over the plate (printer.changes: layer)
        bands, info = fit_plate_pixel(h, ctx.problem.grid, dense, pal, rules, ctx.periodic, allowed, seen=seen)
    else:
        bands, info = fit_bands_pixel(h, ctx.problem.grid, dense, pal, rules, c, ctx.periodic, allowed, seen=seen)
    top = bands.top_index()
    colors = pal[top.reshape(-1)].reshape(*h.shape, 3)
    ctx.report(tally, "bands", 0, float("nan"), info["loss"][-1])
    return colors, band_segments(bands, pal, colors), top.reshape(h.shape)


def dither(ctx: Context, h, c, idx, ideal, scoring: list[Term], segments=()):
    """Error-diffused palette choice of the tops, kept only if it lowers the perceived (blurred)
    error of the unlit terms."""
    unlit = [t for t in scoring if not t.lit] or scoring
    rays, targets = [t.rays for t in unlit], [t.target for t in unlit]
    w = np.array([t.weight for t in unlit])
    w = w / w.sum()
    cd, idd = dither_palette(h, ideal, ctx.problem.palette)
    if blur_mse(h, cd, rays, targets, w, segments=segments) < blur_mse(h, c, rays, targets, w, segments=segments):
        return cd, idd
    return c, idx


def tile_unit(grid, h: np.ndarray, c: np.ndarray, pal_idx: np.ndarray | None, segments: tuple):
    """A repeating unit's design tiled over the whole grid."""
    uy, ux = h.shape
    tx, ty = grid.nx // ux, grid.ny // uy
    h, c = np.tile(h, (ty, tx)), np.tile(c, (ty, tx, 1))
    pal_idx = np.tile(pal_idx, (ty, tx)) if pal_idx is not None else None
    segments = tuple(replace(sg, r=sg.r + a * uy, c=sg.c + b * ux)
                     for a in range(ty) for b in range(tx) for sg in segments)
    return h, c, pal_idx, segments
