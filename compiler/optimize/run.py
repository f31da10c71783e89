"""The optimisation schedule: levels (coarse to fine) x sharpness phases x solver steps.

Per level: trace the rays of every view on the level's grid (the targets keep their sample
grid), then for each Heaviside width k of a geometric schedule run the solver (jointly on
heights and colours, or alternating heights-only and colours-only blocks), each phase ending
with the exact colour step; optionally anneal heights under the exact loss; then split every
bar into 2 x 2 and go on.  Everything is a deterministic function of the problem, the options
and ``rng``; the only wall-clock input is the safety cap.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from threadpoolctl import threadpool_limits

from ..design import Segment
from ..objective import Objective
from ..problem import OptimizeConfig, Problem, ViewTarget
from ..render.rays import ViewRays, trace_view
from .anneal import anneal_heights
from .colors import best_colors, blur_mse, color_step, dither_palette, exact_mse
from .init import initial_heights, level_shapes, upsample
from .segments import fit_faces, fit_segments
from .solvers import solve

#: deterministic work budgets: solver iterations per sharpness phase, phases, annealing sweeps
EFFORT = {
    "draft": {"iters": 15, "phases": 3, "anneal": False, "anneal_sweeps": 0},
    "normal": {"iters": 20, "phases": 3, "anneal": False, "anneal_sweeps": 0},
    "best": {"iters": 80, "phases": 5, "anneal": True, "anneal_sweeps": 4},
}

DEFAULTS = {
    "solver": "lbfgs",
    "heaviside": "tanh",
    "coarse_to_fine": True,
    "coarse": 8,
    "block_coordinate": False,
    "init": "flat",
    "supersample": 2,
    "coarse_supersample": 2,
    "k_start": 0.5,  # bar widths * tan(el_max): the smooth step's width, first phase
    "k_end": 0.1,  # ... and last phase
    "k_mm": None,  # absolute width of the last phase, mm (overrides k_end)
    "lam_barrier": 0.0,
    "lam_neighbour": 0.0,
    "color_step": True,
    "lr": 0.02,
    "segments": True,
    "segment_supersample": 4,
    "final_supersample": 4,
    "portfolio": True,
    "segment_aware": True,
    "segment_phases": 2,
    "palette_phases": 2,
    "dither": False,
    "coarse_images": False,
}


@dataclass
class Outcome:
    """What the optimiser returns (INTERNALS.md)."""

    heights: np.ndarray
    colors: np.ndarray
    segments: tuple = ()
    palette_index: np.ndarray | None = None
    history: list[dict] = field(default_factory=list)
    stats: dict = field(default_factory=dict)
    stopped_by_time: bool = False


def resolve_options(cfg: OptimizeConfig) -> dict:
    """Defaults < effort budget < explicit options."""
    if cfg.effort not in EFFORT:
        raise ValueError(f"unknown effort {cfg.effort!r}; expected one of {sorted(EFFORT)}")
    opts = {**DEFAULTS, **EFFORT[cfg.effort]}
    opts.update({k: v for k, v in cfg.options.items() if v is not None})
    return opts


def reduce_repeat(problem: Problem) -> tuple[Problem, bool]:
    """One repeating unit with periodic rays and tile-averaged targets (exact for the MSE of
    a periodic render: the sum over tiles of |R - T_t|^2 is |tiles| |R - mean T|^2 + const)."""
    if problem.repeat is None:
        return problem, False
    ux, uy = problem.repeat
    g = problem.grid
    tx, ty = g.nx // ux, g.ny // uy
    unit = type(g)(g.size_x / tx, g.size_y / ty, ux, uy, g.base)
    views = []
    for v in problem.views:
        h, w = v.alpha.shape
        if h % ty or w % tx:
            raise ValueError(f"view {v.name}: sample grid {w}x{h} does not tile by {tx}x{ty}")
        a = v.alpha.reshape(ty, h // ty, tx, w // tx)
        rgb = v.rgb.reshape(ty, h // ty, tx, w // tx, 3)
        asum = a.sum(axis=(0, 2))
        mean = (rgb * a[..., None]).sum(axis=(0, 2)) / np.maximum(asum, 1e-300)[..., None]
        views.append(ViewTarget(v.name, v.azimuth, v.elevation, mean, asum / (tx * ty), v.weight))
    sub = Problem(unit, problem.h_min, problem.h_max, tuple(views), problem.palette, None,
                  problem.min_feature_mm, problem.layer_mm)
    return sub, True


def trace_all(problem: Problem, grid, s: int, periodic: bool, shift=None) -> list[ViewRays]:
    """Rays of every view on a grid, at each target's sample grid."""
    return [
        trace_view(grid, v.azimuth, v.elevation, problem.h_max, v.rgb.shape[0], v.rgb.shape[1], s, periodic,
                   shift=shift)
        for v in problem.views
    ]


def k_schedule(opts: dict, problem: Problem, w: float) -> list[float]:
    """Geometric Heaviside widths in mm, from ``k_start`` to ``k_end`` (both in units of the
    bar's offset span w * tan(el)), or ending at ``k_mm`` millimetres when that is given."""
    tan_max = max(math.tan(math.radians(min(v.elevation, 89.0))) for v in problem.views)
    scale = w * max(tan_max, 0.05)
    n = max(int(opts["phases"]), 1)
    k0 = opts["k_start"] * scale
    k1 = float(opts["k_mm"]) if opts.get("k_mm") else opts["k_end"] * scale
    k0 = max(k0, k1)
    if n == 1:
        return [k1]
    r = (k1 / k0) ** (1.0 / (n - 1))
    return [k0 * r**i for i in range(n)]


def coarse_targets(targets: list[ViewTarget], f: int) -> list[ViewTarget]:
    """Targets box-averaged by f x f (alpha-weighted), for cheap coarse levels."""
    if f == 1:
        return targets
    out = []
    for v in targets:
        h, w = v.alpha.shape
        a = v.alpha.reshape(h // f, f, w // f, f)
        asum = a.sum(axis=(1, 3))
        rgb = (v.rgb.reshape(h // f, f, w // f, f, 3) * a[..., None]).sum(axis=(1, 3))
        rgb = rgb / np.maximum(asum, 1e-300)[..., None]
        out.append(ViewTarget(v.name, v.azimuth, v.elevation, rgb, asum / (f * f), v.weight))
    return out


@dataclass
class _Run:
    """Mutable state of one descent, shared with its progress reports."""

    problem: Problem
    opts: dict
    weights: np.ndarray
    periodic: bool
    rng: np.random.Generator
    deadline: float
    progress: Callable[[dict], None] | None
    history: list[dict] = field(default_factory=list)
    nfev: int = 0
    step: int = 0
    total: int = 1
    stopped: bool = False

    def report(self, stage: str, level: int, loss: float, exact: float) -> None:
        rec = {"stage": stage, "level": level, "step": self.step, "total": self.total,
               "loss": float(loss), "exact_mse": float(exact), "nfev": self.nfev}
        self.history.append(rec)
        if self.progress is not None:
            self.progress(rec)


def _descend(run: _Run, shapes: list[tuple[int, int]], h: np.ndarray, c: np.ndarray, tag: str):
    """Coarse-to-fine over ``shapes`` from (h, c) on shapes[0]; returns (h, c) on shapes[-1]."""
    opts, problem = run.opts, run.problem
    g_final = problem.grid
    for li, (nx, ny) in enumerate(shapes):
        if li > 0:
            fy, fx = ny // shapes[li - 1][1], nx // shapes[li - 1][0]
            h, c = upsample(h, fy, fx), upsample(c, fy, fx)
        grid = g_final.with_bars(nx, ny)
        f = g_final.nx // nx
        if not opts["coarse_images"] or any(v.alpha.shape[0] % f or v.alpha.shape[1] % f for v in problem.views):
            f = 1
        targets = coarse_targets(list(problem.views), f)
        lvl = replace(problem, views=tuple(targets))
        s_rays = int(opts["supersample"]) if li == len(shapes) - 1 else int(opts["coarse_supersample"])
        rays = trace_all(lvl, grid, s_rays, run.periodic)
        if opts["color_step"]:
            c, _ = color_step(h, c, rays, targets, run.weights, None)
        for k in k_schedule(opts, problem, grid.w):
            obj = Objective(grid, rays, targets, run.weights, problem.h_min, problem.h_max, k,
                            opts["heaviside"], lam_barrier=opts["lam_barrier"],
                            lam_neighbour=opts["lam_neighbour"],
                            sample_seed=int(run.rng.integers(2**62)))
            blocks = ["heights", "colors"] if opts["block_coordinate"] else ["both"]
            iters = max(1, int(opts["iters"]) // len(blocks))
            for block in blocks:
                obj.free = block
                obj.fixed_h, obj.fixed_c = h, c
                res = solve(obj, obj.pack(h, c), obj.bounds(), iters, opts["solver"], run.deadline, lr=opts["lr"])
                h, c = (a.copy() for a in obj.unpack(res.x))
                run.step += iters
                run.stopped = run.stopped or res.status == 2
            run.nfev += obj.nfev
            if opts["color_step"]:
                c, _ = color_step(h, c, rays, targets, run.weights, None)
            run.report(f"{tag}:phase", li, obj.last.get("loss", float("nan")),
                       exact_mse(h, c, rays, targets, run.weights)[0])
            if run.stopped:
                return _to_shape(h, c, g_final.shape)
    return h, c


def _segment_aware(run: _Run, h: np.ndarray, c: np.ndarray, fine: list[ViewRays]):
    """Height phases that know every face gets its own colour (render/faces.py), each ended by
    the exact per-face colour step; keeps the result only if the exact loss with segments improves."""
    opts, problem = run.opts, run.problem
    targets, grid = list(problem.views), problem.grid
    seg_mm = segment_length(problem)

    def seg_mse(hh, cc):
        top, segs, _ = fit_segments(hh, cc, fine, targets, run.weights, seg_mm)
        return exact_mse(hh, top, fine, targets, run.weights, segs)[0]

    rays = trace_all(problem, grid, int(opts["supersample"]), run.periodic)
    start = seg_mse(h, c)
    faces = fit_faces(h, c, rays, targets, run.weights)
    h1 = h
    for k in k_schedule(opts, problem, grid.w)[-int(opts["segment_phases"]):]:
        obj = Objective(grid, rays, targets, run.weights, problem.h_min, problem.h_max, k, opts["heaviside"]
                        if opts["heaviside"] in ("tanh", "erfc", "circle") else "tanh", faces=True)
        res = solve(obj, obj.pack(h1, faces), obj.bounds(), int(opts["iters"]), "lbfgs", run.deadline)
        h1, faces = (a.copy() for a in obj.unpack(res.x))
        if problem.layer_mm:
            h1 = quantize(h1, problem.layer_mm, problem.h_min, problem.h_max)
        faces = fit_faces(h1, faces[:, :, 0, :], rays, targets, run.weights)
        run.nfev += obj.nfev
        run.step += int(opts["iters"])
        run.stopped = run.stopped or res.status == 2
        run.report("segment-aware", 0, obj.last.get("loss", float("nan")), seg_mse(h1, faces[:, :, 0, :]))
        if run.stopped:
            break
    c1 = faces[:, :, 0, :]
    if seg_mse(h1, c1) < start:
        return h1, c1
    return h, c


def segment_length(problem: Problem) -> float:
    """Side segment length: the printer's resolution, rounded up to whole layers if given."""
    if problem.layer_mm:
        return problem.layer_mm * math.ceil(problem.min_feature_mm / problem.layer_mm - 1e-9)
    return problem.min_feature_mm


def quantize(h: np.ndarray, layer: float, h_min: float, h_max: float) -> np.ndarray:
    """Heights rounded to multiples of the layer height, kept inside [h_min, h_max]."""
    lo = math.ceil(h_min / layer - 1e-9) * layer
    hi = math.floor(h_max / layer + 1e-9) * layer
    return np.clip(np.round(h / layer) * layer, lo, hi)


def _palette_phases(run: _Run, h: np.ndarray, c: np.ndarray, fine: list[ViewRays], pal: np.ndarray):
    """Heights optimised with a palette in the loop: each phase fixes every bar to its best
    palette colour (exact) and moves heights only; kept only if the exact loss improves."""
    opts, problem = run.opts, run.problem
    targets, grid = list(problem.views), problem.grid
    rays = trace_all(problem, grid, int(opts["supersample"]), run.periodic)

    def pal_mse(hh):
        cc, _ = best_colors(hh, c, fine, targets, run.weights, pal)
        return exact_mse(hh, cc, fine, targets, run.weights)[0], cc

    best_mse, best_c = pal_mse(h)
    best = (best_mse, h, best_c)
    h1 = h
    for k in k_schedule(opts, problem, grid.w)[-int(opts["palette_phases"]):]:
        c1, _ = best_colors(h1, c, rays, targets, run.weights, pal)
        obj = Objective(grid, rays, targets, run.weights, problem.h_min, problem.h_max, k, "tanh",
                        free="heights", fixed_c=c1)
        res = solve(obj, obj.pack(h1, c1), obj.bounds(), int(opts["iters"]), "lbfgs", run.deadline)
        h1 = obj.unpack(res.x)[0].copy()
        if problem.layer_mm:
            h1 = quantize(h1, problem.layer_mm, problem.h_min, problem.h_max)
        run.nfev += obj.nfev
        run.step += int(opts["iters"])
        mse, cc = pal_mse(h1)
        run.report("palette", 0, obj.last.get("loss", float("nan")), mse)
        if mse < best[0]:
            best = (mse, h1, cc)
        if res.status == 2:
            run.stopped = True
            break
    return best[1], best[2]


def _dither(h, c, idx, ideal, rays, targets, weights, palette, segments=()):
    """Error-diffused palette choice of the tops, kept only if it lowers the perceived (blurred) error."""
    cd, idd = dither_palette(h, ideal, palette)
    if blur_mse(h, cd, rays, targets, weights, segments=segments) < blur_mse(h, c, rays, targets, weights,
                                                                            segments=segments):
        return cd, idd
    return c, idx


def _to_shape(h: np.ndarray, c: np.ndarray, shape: tuple[int, int]):
    fy, fx = shape[0] // h.shape[0], shape[1] // h.shape[1]
    return upsample(h, fy, fx), upsample(c, fy, fx)


def optimize(
    problem: Problem, cfg: OptimizeConfig, progress: Callable[[dict], None] | None = None
) -> Outcome:
    """Heights and colours whose exact renders match the targets (see the module docstring).

    With ``portfolio`` on, two descents run: coarse-to-fine from the configured initial
    configuration, and one at the final grid from a flat start (structured targets favour
    the first, bar-level detail the second); the better under the exact loss goes on.
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return _optimize(problem, cfg, progress)


def _optimize(problem: Problem, cfg: OptimizeConfig, progress: Callable[[dict], None] | None) -> Outcome:
    # (BLAS threads are limited by the caller: L-BFGS-B's small vector ops spend most of
    # their time in thread start-up otherwise, 30x slower here on two cores)
    opts = resolve_options(cfg)
    rng = np.random.default_rng(cfg.seed)
    deadline = time.monotonic() + float(cfg.time_limit_s)
    full = problem
    problem, periodic = reduce_repeat(problem)
    g_final = problem.grid
    weights = np.array([v.weight for v in problem.views], np.float64)
    weights = weights / weights.sum()
    targets = list(problem.views)
    run = _Run(problem, opts, weights, periodic, rng, deadline, progress)
    final_shape = (g_final.nx, g_final.ny)
    plans = []
    c2f = level_shapes(g_final.nx, g_final.ny, opts["coarse"]) if opts["coarse_to_fine"] else [final_shape]
    plans.append(("c2f" if len(c2f) > 1 else "direct", c2f, opts["init"]))
    if opts["portfolio"] and len(c2f) > 1:
        plans.append(("direct", [final_shape], "flat"))
    run.total = sum(len(sh) for _, sh, _ in plans) * int(opts["phases"]) * int(opts["iters"])
    fine = trace_all(problem, g_final, int(opts["final_supersample"]), periodic)
    best = None
    for tag, shapes, init in plans:
        nx0, ny0 = shapes[0]
        h0 = initial_heights(init, (ny0, nx0), problem.h_min, problem.h_max, rng)
        h, c = _descend(run, shapes, h0, np.full((ny0, nx0, 3), 0.5), tag)
        c, _ = color_step(h, c, fine, targets, weights, None)
        mse = exact_mse(h, c, fine, targets, weights)[0]
        if best is None or mse < best[0]:
            best = (mse, h, c, tag)
        if run.stopped:
            break
    assert best is not None
    _, h, c, chosen = best
    if opts["anneal"] and not run.stopped:
        h, c, ann = anneal_heights(h, c, fine, targets, weights, problem.h_min, problem.h_max,
                                   rng, sweeps=int(opts["anneal_sweeps"]), deadline=deadline,
                                   palette=problem.palette)
        run.nfev += ann["proposals"]
        run.stopped = run.stopped or ann["stopped"]
        run.report("anneal", len(c2f) - 1, float("nan"), ann["mse"])
    if problem.layer_mm:
        h = quantize(h, problem.layer_mm, problem.h_min, problem.h_max)
    if problem.palette is not None and not run.stopped:
        h, c = _palette_phases(run, h, c, fine, problem.palette)
    if opts["segments"] and opts["segment_aware"] and problem.palette is None and not run.stopped:
        h, c = _segment_aware(run, h, c, fine)
    c_full = c
    c, pal_idx = color_step(h, c, fine, targets, weights, problem.palette)
    segments: tuple[Segment, ...] = ()
    if opts["segments"]:
        seg_mm = segment_length(problem)
        dense = trace_all(problem, g_final, int(opts["segment_supersample"]), periodic)
        c, segments, pal_idx = fit_segments(h, c, dense, targets, weights, seg_mm, problem.palette)
    if problem.palette is not None and opts["dither"]:
        # the ideal full-colour tops for these heights (and these segments)
        ideal = (fit_segments(h, c_full, fine, targets, weights, segment_length(problem))[0] if opts["segments"]
                 else color_step(h, c_full, fine, targets, weights, None)[0])
        c, pal_idx = _dither(h, c, pal_idx, ideal, fine, targets, weights, problem.palette, segments)
    if periodic:
        uy, ux = h.shape
        tx, ty = full.grid.nx // ux, full.grid.ny // uy
        h, c = np.tile(h, (ty, tx)), np.tile(c, (ty, tx, 1))
        pal_idx = np.tile(pal_idx, (ty, tx)) if pal_idx is not None else None
        segments = tuple(
            replace(sg, r=sg.r + a * uy, c=sg.c + b * ux)
            for a in range(ty) for b in range(tx) for sg in segments
        )
    stats = {"nfev": run.nfev, "levels": [list(s) for s in c2f], "options": _jsonable(opts),
             "stopped_by_time": run.stopped, "chosen": chosen, "segments": len(segments)}
    return Outcome(h, c, segments, pal_idx, run.history, stats, run.stopped)


def _jsonable(opts: dict) -> dict:
    return {k: (v if isinstance(v, (int, float, str, bool)) or v is None else str(v)) for k, v in opts.items()}
