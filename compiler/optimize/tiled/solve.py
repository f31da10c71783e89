"""Tile solves of a tiled optimisation (worker side): the free, refine, segments and measure
passes of ``driver.optimize_tiled``, each a module-level function of a task dict.

Every result carries its task's ``key`` and ``tile`` (the tile's name, which the driver
looks the tile up by).

A refine step optimises a core with its halo pinned (:class:`PinnedObjective`, equal lower
and upper bounds), refits the colours with the halo's pinned (:func:`pinned_ls_colors`),
anneals the core's heights (:func:`anneal_core`) and keeps the result only if the tile's
exact loss went down.  Workers import :func:`run_task` by module path (Dask pickles
functions by reference), so it and :data:`SOLVERS` stay at module level here.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from ...model.problem import OptimizeConfig, Tiling, ViewTarget
from ...render.exact import render_exact, trace_hits
from ...render.rays import ViewRays
from ..context import gains
from ..objective import Objective
from ..options import Options, resolve_options
from .plan import anchor_mask, kept_pixels, masked, trace_tile, view_weights

#: the tiling knobs' defaults (``OptimizeConfig.tiling``: ``Tiling.sweeps``, ``refine_phases``,
#: ``anneal_sweeps``, by their spec keys)
TILE_DEFAULTS = {
    "tile_sweeps": 1,  # refine sweeps over the colouring after the free pass
    "tile_refine_phases": 2,  # last sharpness phases re-run in a refine step (0: colours and annealing only)
    "tile_anneal_sweeps": 2,  # pinned annealing sweeps of a refine step (seams are discrete)
}


# ----------------------------------------------------------------------------- pinned solves


@dataclass
class PinnedObjective(Objective):
    """An Objective whose pinned bars (halo) have equal lower and upper bounds.

    Attributes
    ----------
    pinned : ndarray (ny, nx) bool, or None; True for bars held at ``pin_h`` / ``pin_c``.
    pin_h : ndarray (ny, nx), mm; pin_c : ndarray (ny, nx, 3), sRGB.
    """

    pinned: np.ndarray | None = None
    pin_h: np.ndarray | None = None
    pin_c: np.ndarray | None = None

    def bounds(self) -> list[tuple[float, float]]:
        """Objective.bounds() with every pinned entry fixed to its pinned value."""
        b = super().bounds()
        if self.pinned is None:
            return b
        assert self.pin_h is not None and self.pin_c is not None
        n = self.grid.nx * self.grid.ny
        idx = np.flatnonzero(self.pinned.ravel())
        hflat, cflat = self.pin_h.ravel(), self.pin_c.reshape(-1, 3)
        if self.free in ("both", "heights"):
            for i in idx:
                b[i] = (float(hflat[i]), float(hflat[i]))
        if self.free in ("both", "colors"):
            off = n if self.free == "both" else 0
            for i in idx:
                for ch in range(3):
                    b[off + 3 * i + ch] = (float(cflat[i, ch]),) * 2
        return b


def pinned_ls_colors(
    heights: np.ndarray, colors: np.ndarray, rays_list: list[ViewRays], targets: list[ViewTarget],
    weights: np.ndarray, pinned: np.ndarray, iters: int = 200,
) -> np.ndarray:
    """``optimize.colors.ls_colors`` with the pinned bars' colours held fixed.

    Returns colours (ny, nx, 3): pinned bars unchanged, the others the box-constrained least
    squares optimum of the pixel-level loss given the pinned ones.
    """
    from ..colors import best_colors, box_lsq, pixel_system

    c0, _ = best_colors(heights, colors, rays_list, targets, weights)
    pin = pinned.ravel()
    cur = colors.reshape(-1, 3)
    c0 = c0.reshape(-1, 3).copy()
    c0[pin] = cur[pin]
    keys = [trace_hits(heights, r).cell for r in rays_list]
    a, b = pixel_system(keys, heights.size, rays_list, targets, weights)
    a = a.tocsc()
    free, fixed = np.flatnonzero(~pin), np.flatnonzero(pin)
    rhs = b - a[:, fixed] @ cur[fixed] if fixed.size else b
    out = c0
    out[free] = box_lsq(a[:, free].tocsr(), rhs, c0[free], iters)
    return out.reshape(colors.shape)


def anneal_core(
    heights: np.ndarray, colors: np.ndarray, rays_list: list[ViewRays], targets: list[ViewTarget],
    weights: np.ndarray, h_min: float, h_max: float, rng: np.random.Generator, free: np.ndarray,
    refit: Callable[[np.ndarray, np.ndarray], np.ndarray], sweeps: int, deadline: float = math.inf,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """``optimize.anneal.anneal_heights`` (the paper's Algorithm 1, same moves, energy scale
    and cooling) with proposals drawn only from the ``free`` bars (flat indices).

    ``refit(h, c) -> c`` is the colour step run after every sweep (with the halo's colours
    pinned).  Returns (heights, colours, stats) of the best state seen under the exact loss.
    """
    from ..anneal import anneal_heights

    h, c, st = anneal_heights(heights, colors, rays_list, targets, weights, h_min, h_max, rng, sweeps=sweeps,
                              deadline=deadline, free=free, recolor=refit)
    return h, c, {"proposals": st["proposals"], "accepted": st["accepted"], "mse": st["mse"],
                  "stopped": st["stopped"]}


def _exact(h, c, rays, targets, weights) -> float:
    from ..colors import exact_mse

    return exact_mse(h, c, rays, targets, weights)[0]


def _budget(task: dict) -> float:
    """Seconds this tile may take: the driver's share of the run's time limit (or the whole
    limit for a task made without one).  Relative, since workers may run on other hosts."""
    return float(task.get("time_limit_s", task["cfg"].time_limit_s))


@dataclass(frozen=True)
class TileOptions:
    """The tiling knobs (``optimize.tile_sweeps``, ``tile_refine_phases``, ``tile_anneal_sweeps``)."""

    sweeps: int
    refine_phases: int
    anneal_sweeps: int


def tile_options(cfg: OptimizeConfig) -> tuple[Options, TileOptions]:
    """The optimiser's options of every tile solve, and the tiling knobs (TILE_DEFAULTS where
    ``cfg.tiling`` does not give them)."""
    t = cfg.tiling
    knobs = [int(d if v is None else v) for v, d in zip((t.sweeps, t.refine_phases, t.anneal_sweeps),
                                                         TILE_DEFAULTS.values(), strict=True)]
    return resolve_options(cfg), TileOptions(*knobs)


def _tile_setup(task: dict) -> tuple:
    """What every tile solve starts from: (core, cfg, options, tiling knobs, the box's rays at
    the final supersampling, the box problem masked to the pixels its core decides, view
    weights or None when none of them is seen)."""
    sub, core, cfg = task["problem"], task["core"], task["cfg"]
    opts, knobs = tile_options(cfg)
    fine = trace_tile(sub, opts.final_supersample)
    prob = masked(sub, kept_pixels(sub, core, fine, opts.final_supersample), task["alpha_totals"])
    return core, cfg, opts, knobs, fine, prob, view_weights(prob)


def solve_free(task: dict) -> dict:
    """Optimise a tile's box from scratch (``compiler.optimize.optimize``); keep the core."""
    from .. import optimize
    from ..colors import best_colors

    t0 = time.monotonic()
    core, cfg, _, _, fine, prob, wts = _tile_setup(task)
    r0, r1, c0, c1 = core
    if wts is None:  # nothing of this tile is seen
        h, c = task["h"], task["c"]
        pidx = None
        mse = 0.0
        nfev = 0
        stopped = False
    else:
        tcfg = replace(cfg, seed=task["seed"], time_limit_s=_budget(task), tiling=Tiling(),
                       options={**cfg.options, "segments": False, "floor_guard": False})
        out = optimize(prob, tcfg)
        h, c, pidx = out.heights, out.colors, out.palette_index
        if prob.palette is not None and pidx is None:
            c, pidx = best_colors(h, c, fine, list(prob.views), wts, prob.palette)
        mse = _exact(h, c, fine, list(prob.views), wts)
        nfev = int(out.stats.get("nfev", 0))
        stopped = bool(out.stopped_by_time)
    return {"key": task["key"], "tile": task["tile"], "h": h[r0:r1, c0:c1].copy(), "c": c[r0:r1, c0:c1].copy(),
            "pidx": None if pidx is None else pidx[r0:r1, c0:c1].copy(),
            "stats": {"mse": float(mse), "mse_before": float("nan"), "accepted": True, "nfev": nfev,
                      "stopped_by_time": stopped, "seconds": time.monotonic() - t0}}


@dataclass(frozen=True)
class RefineSets:
    """What a refine step optimises and scores (ideal viewer: the ideal rays, as always; with the
    viewing model on: the terms of terms.py on the box, the plate's eye kept).

    obj : (rays, targets, weights) of the pinned objective; lit : the terms whose slot gains
    the objective needs (None: none are lit).  phase_color, color : (rays, targets, weights) of
    the pinned colour step after each phase and of the final refit (unlit terms); score :
    exact loss of (h, c) that decides whether a step is kept.
    """

    obj: tuple[list, list, np.ndarray]
    lit: list | None
    phase_color: tuple[list, list, np.ndarray]
    color: tuple[list, list, np.ndarray]
    score: Callable[[np.ndarray, np.ndarray], float]


def refine_sets(prob, opts: Options, wts: np.ndarray, fine: list[ViewRays], rays: list[ViewRays], seed) -> RefineSets:
    """The sets of a refine step (see :class:`RefineSets`)."""
    targets = list(prob.views)
    if prob.viewing.ideal:
        return RefineSets((rays, targets, wts), None, (rays, targets, wts), (fine, targets, wts),
                          lambda h, c: _exact(h, c, fine, targets, wts))
    from ..fit import exact_loss
    from ..terms import make_terms

    g = prob.grid
    terms = make_terms(prob, g, prob.viewing, wts, opts.supersample, np.random.default_rng([*seed, 1]), False)
    scoring = make_terms(prob, g, prob.viewing, wts, opts.final_supersample, np.random.default_rng([*seed, 2]),
                         False)

    def unlit(ts: list) -> tuple[list, list, np.ndarray]:
        ts = [t for t in ts if not t.lit] or ts
        uw = np.array([t.weight for t in ts])
        return [t.rays for t in ts], [t.target for t in ts], uw / uw.sum()

    return RefineSets(([t.rays for t in terms], [t.target for t in terms], np.array([t.weight for t in terms])),
                      terms if any(t.lit for t in terms) else None, unlit(terms), unlit(scoring),
                      lambda h, c: exact_loss(h, c, g, scoring, (), False)[0])


def solve_refine(task: dict) -> dict:
    """Re-optimise a tile's core with its halo pinned; keep the result only if it is better."""
    from ..colors import best_colors
    from ..schedule import k_schedule, quantize
    from ..solvers import solve

    t0 = time.monotonic()
    core, _, opts, knobs, fine, prob, wts = _tile_setup(task)
    targets = list(prob.views)
    r0, r1, c0, c1 = core
    h0, col0, p0 = task["h"], task["c"], task.get("pidx")
    keep = {"key": task["key"], "tile": task["tile"], "h": h0[r0:r1, c0:c1].copy(), "c": col0[r0:r1, c0:c1].copy(),
            "pidx": None if p0 is None else p0[r0:r1, c0:c1].copy()}
    if wts is None:
        keep["stats"] = {"mse": 0.0, "mse_before": 0.0, "accepted": False, "nfev": 0,
                         "stopped_by_time": False, "seconds": time.monotonic() - t0}
        return keep
    sets = refine_sets(prob, opts, wts, fine, trace_tile(prob, opts.supersample), np.atleast_1d(task["seed"]).tolist())
    before = sets.score(h0, col0)
    pinned = np.ones(h0.shape, bool)
    pinned[r0:r1, c0:c1] = False
    rays, o_targets, o_wts = sets.obj
    rng = np.random.default_rng(task["seed"])
    deadline = t0 + _budget(task)
    h, c = h0.copy(), col0.copy()
    palette = prob.palette
    nfev = 0
    stopped = False
    ks = k_schedule(opts, prob, prob.grid.w)
    ks = ks[max(0, len(ks) - knobs.refine_phases):]  # the last ones (none for 0)
    for k in ks:
        obj = PinnedObjective(prob.grid, rays, o_targets, o_wts, prob.h_min, prob.h_max, k, opts.heaviside,
                              lam_barrier=opts.lam_barrier, lam_neighbour=opts.lam_neighbour, rng=rng,
                              gains=None if sets.lit is None else gains(sets.lit, h, prob.grid, False),
                              pinned=pinned, pin_h=h0, pin_c=col0)
        obj.free = "heights" if palette is not None else "both"
        obj.fixed_h, obj.fixed_c = h, c
        res = solve(obj, obj.pack(h, c), obj.bounds(), opts.iters, opts.solver, deadline, lr=opts.lr)
        h, c = (a.copy() for a in obj.unpack(res.x))
        h[pinned], c[pinned] = h0[pinned], col0[pinned]
        nfev += obj.nfev
        if palette is None and opts.color_step:
            c = pinned_ls_colors(h, c, *sets.phase_color, pinned)
        if res.timed_out:  # out of time: skip the remaining phases and the annealing
            stopped = True
            break

    c_rays, c_targets, c_wts = sets.color

    def refit(hh: np.ndarray, cc: np.ndarray) -> np.ndarray:
        if palette is None:
            return pinned_ls_colors(hh, cc, c_rays, c_targets, c_wts, pinned)
        c_new, _ = best_colors(hh, cc, c_rays, c_targets, c_wts, palette)
        return np.where(pinned[..., None], cc, c_new)

    if knobs.anneal_sweeps > 0 and not stopped:
        h, c, ann = anneal_core(h, c, c_rays, c_targets, c_wts, prob.h_min, prob.h_max, rng,
                                np.flatnonzero(~pinned.ravel()), refit, knobs.anneal_sweeps, deadline)
        nfev += ann["proposals"]
        stopped = bool(ann["stopped"])
    if prob.layer_mm:
        h = np.where(pinned, h, quantize(h, prob.layer_mm, prob.h_min, prob.h_max))
    c = refit(h, c)
    pidx = None
    if palette is not None:
        _, pidx = best_colors(h, c, fine, targets, wts, palette)
    after = sets.score(h, c)
    stats = {"mse_before": float(before), "nfev": nfev, "stopped_by_time": stopped}
    if after < before:
        keep.update(h=h[r0:r1, c0:c1].copy(), c=c[r0:r1, c0:c1].copy(),
                    pidx=None if pidx is None else pidx[r0:r1, c0:c1].copy())
        stats.update(mse=float(after), accepted=True)
    else:
        stats.update(mse=float(before), accepted=False)
    stats["seconds"] = time.monotonic() - t0
    keep["stats"] = stats
    return keep


#: weight of the pixels outside a tile's mask in the segment fit (see solve_segments)
_EPS_ALPHA = 1e-9


def solve_segments(task: dict) -> dict:
    """Side segments and top colours of the core's bars (``optimize.segments.fit_segments``).

    Every colour key of a core bar is fitted from the rays that hit it, and all of those
    rays are kept by the core mask, so the core's segments equal the whole plate's.
    """
    from ..schedule import segment_length, segment_phase
    from ..segments import fit_segments

    t0 = time.monotonic()
    sub, core, cfg = task["problem"], task["core"], task["cfg"]
    opts, _ = tile_options(cfg)
    dense = trace_tile(sub, opts.segment_supersample)
    fit_core = task.get("fit_core", core)
    prob = masked(sub, kept_pixels(sub, fit_core, dense, opts.segment_supersample), task["alpha_totals"])
    r0, r1, c0, c1 = core
    h, c = task["h"], task["c"]
    wts = view_weights(prob)
    res = {"key": task["key"], "tile": task["tile"], "h": h[r0:r1, c0:c1].copy(), "c": c[r0:r1, c0:c1].copy(),
           "pidx": None if task.get("pidx") is None else task["pidx"][r0:r1, c0:c1].copy(), "segments": []}
    if wts is not None:
        # fit_segments' pixel least squares fails on a face that only zero-weight rays see
        # (a key with no equation): give those pixels a negligible weight instead
        views = [replace(v, alpha=np.where(v.alpha > 0, v.alpha, _EPS_ALPHA)) for v in prob.views]
        seg_mm = segment_length(prob)
        if prob.viewing.ideal:
            c_new, segs, pidx = fit_segments(h, c, dense, views, wts, seg_mm, prob.palette,
                                             segment_phase(prob, seg_mm))
        else:  # the untiled run's final colour step (finish.final_colours) on the box's terms
            from ..fit import fit_colors
            from ..terms import make_terms

            terms = make_terms(replace(prob, views=tuple(views)), prob.grid, prob.viewing, wts,
                               opts.segment_supersample, np.random.default_rng([int(task["seed"]), 3]), False)
            c_new, segs, pidx = fit_colors(h, c, prob.grid, terms, seg_mm, prob.palette, False,
                                           seg_phase=segment_phase(prob, seg_mm))
        R0, C0 = task["origin"]
        res["c"] = c_new[r0:r1, c0:c1].copy()
        res["pidx"] = None if pidx is None else pidx[r0:r1, c0:c1].copy()
        res["segments"] = [replace(sg, r=sg.r + R0, c=sg.c + C0) for sg in segs
                           if r0 <= sg.r < r1 and c0 <= sg.c < c1]
    res["stats"] = {"seconds": time.monotonic() - t0, "segments": len(res["segments"])}
    return res


def solve_measure(task: dict) -> dict:
    """Exact per-view squared-error sums over the pixels anchored in the core."""
    sub, core = task["problem"], task["core"]
    s = int(task["s"])
    rays = trace_tile(sub, s)
    R0, C0 = task["origin"]
    segs = tuple(replace(sg, r=sg.r - R0, c=sg.c - C0) for sg in task.get("segments", ()))
    sq, wsum = [], []
    for v, ry, m in zip(sub.views, rays, anchor_mask(sub, core), strict=True):
        img = render_exact(task["h"], task["c"], ry, segs)
        a = np.where(m, v.alpha, 0.0)
        sq.append(float((a[..., None] * (img - v.rgb) ** 2).sum()))
        wsum.append(float(a.sum()))
    return {"key": task["key"], "tile": task["tile"], "sq": sq, "wsum": wsum, "stats": {}}


#: worker entry points by pass name (module-level functions: picklable by reference)
SOLVERS: dict[str, Callable[[dict], dict]] = {"free": solve_free, "refine": solve_refine,
                                               "segments": solve_segments, "measure": solve_measure}


def run_task(task: dict) -> dict:
    """Worker entry point: dispatch on ``task["mode"]``."""
    return SOLVERS[task["mode"]](task)

