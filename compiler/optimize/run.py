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

from ..design import Segment
from ..objective import Objective
from ..problem import OptimizeConfig, Problem, ViewTarget
from ..render.rays import ViewRays, trace_view
from .anneal import anneal_heights
from .colors import best_colors, exact_mse
from .init import initial_heights, level_shapes, upsample
from .segments import fit_segments
from .solvers import solve

#: deterministic work budgets: solver iterations per sharpness phase, phases, annealing sweeps
EFFORT = {
    "draft": {"iters": 25, "phases": 3, "anneal_sweeps": 2},
    "normal": {"iters": 60, "phases": 4, "anneal_sweeps": 6},
    "best": {"iters": 150, "phases": 5, "anneal_sweeps": 20},
}

DEFAULTS = {
    "solver": "lbfgs",
    "heaviside": "tanh",
    "coarse_to_fine": True,
    "coarse": 8,
    "block_coordinate": False,
    "anneal": True,
    "init": "flat",
    "supersample": 2,
    "k_start": 0.5,  # bar widths * tan(el_max): the smooth step's width, first phase
    "k_end": 0.02,  # ... and last phase
    "lam_barrier": 0.0,
    "lam_neighbour": 0.0,
    "color_step": True,
    "lr": 0.02,
    "segments": False,
    "segment_supersample": 4,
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


def trace_all(problem: Problem, grid, s: int, periodic: bool) -> list[ViewRays]:
    """Rays of every view on a grid, at each target's sample grid."""
    return [
        trace_view(grid, v.azimuth, v.elevation, problem.h_max, v.rgb.shape[0], v.rgb.shape[1], s, periodic)
        for v in problem.views
    ]


def k_schedule(opts: dict, problem: Problem, w: float) -> list[float]:
    """Geometric Heaviside widths in mm, scaled by the bar's offset span w * tan(el)."""
    tan_max = max(math.tan(math.radians(min(v.elevation, 89.0))) for v in problem.views)
    scale = w * max(tan_max, 0.05)
    n = max(int(opts["phases"]), 1)
    if n == 1:
        return [opts["k_end"] * scale]
    r = (opts["k_end"] / opts["k_start"]) ** (1.0 / (n - 1))
    return [opts["k_start"] * scale * r**i for i in range(n)]


def optimize(
    problem: Problem, cfg: OptimizeConfig, progress: Callable[[dict], None] | None = None
) -> Outcome:
    """Heights and colours whose exact renders match the targets (see the module docstring)."""
    opts = resolve_options(cfg)
    rng = np.random.default_rng(cfg.seed)
    deadline = time.monotonic() + float(cfg.time_limit_s)
    full = problem
    problem, periodic = reduce_repeat(problem)
    g_final = problem.grid
    weights = np.array([v.weight for v in problem.views], np.float64)
    weights = weights / weights.sum()
    targets = list(problem.views)
    shapes = level_shapes(g_final.nx, g_final.ny, opts["coarse"]) if opts["coarse_to_fine"] else [
        (g_final.nx, g_final.ny)]
    nx0, ny0 = shapes[0]
    h = initial_heights(opts["init"], (ny0, nx0), problem.h_min, problem.h_max, rng)
    c = np.full((ny0, nx0, 3), 0.5)
    history: list[dict] = []
    nfev = 0
    stopped = False
    step = 0
    total_steps = len(shapes) * int(opts["phases"]) * int(opts["iters"])
    pal_idx = None

    def report(stage: str, level: int, loss: float, exact: float | None) -> None:
        rec = {"stage": stage, "level": level, "step": step, "total": total_steps,
               "loss": loss, "exact_mse": exact, "nfev": nfev}
        history.append(rec)
        if progress is not None:
            progress(rec)

    for li, (nx, ny) in enumerate(shapes):
        if li > 0:
            fy, fx = ny // shapes[li - 1][1], nx // shapes[li - 1][0]
            h, c = upsample(h, fy, fx), upsample(c, fy, fx)
        grid = g_final.with_bars(nx, ny)
        rays = trace_all(problem, grid, int(opts["supersample"]), periodic)
        if opts["color_step"]:
            c, _ = best_colors(h, c, rays, targets, weights)
        for k in k_schedule(opts, problem, grid.w):
            obj = Objective(grid, rays, targets, weights, problem.h_min, problem.h_max, k,
                            opts["heaviside"], lam_barrier=opts["lam_barrier"],
                            lam_neighbour=opts["lam_neighbour"], rng=rng)
            blocks = ["heights", "colors"] if opts["block_coordinate"] else ["both"]
            iters = int(opts["iters"]) // len(blocks)
            for block in blocks:
                obj.free = block
                obj.fixed_h, obj.fixed_c = h, c
                res = solve(obj, obj.pack(h, c), obj.bounds(), iters, opts["solver"], deadline,
                            lr=opts["lr"])
                h, c = obj.unpack(res.x)
                h, c = h.copy(), c.copy()
                step += iters
                if res.status == 2:
                    stopped = True
            nfev += obj.nfev
            if opts["color_step"]:
                c, _ = best_colors(h, c, rays, targets, weights)
            report("phase", li, obj.last.get("loss", float("nan")),
                   exact_mse(h, c, rays, targets, weights)[0])
            if stopped:
                break
        if opts["anneal"] and not stopped and li == len(shapes) - 1:
            h, c, ann = anneal_heights(h, c, rays, targets, weights, problem.h_min, problem.h_max,
                                       rng, sweeps=int(opts["anneal_sweeps"]), deadline=deadline,
                                       palette=problem.palette)
            nfev += ann["proposals"]
            stopped = stopped or ann["stopped"]
            report("anneal", li, float("nan"), ann["mse"])
        if stopped:
            break
    if h.shape != g_final.shape:  # the time cap stopped a coarse level
        fy, fx = g_final.ny // h.shape[0], g_final.nx // h.shape[1]
        h, c = upsample(h, fy, fx), upsample(c, fy, fx)
    rays = trace_all(problem, g_final, int(opts["supersample"]), periodic)
    c, pal_idx = best_colors(h, c, rays, targets, weights, problem.palette)
    segments: tuple[Segment, ...] = ()
    if opts["segments"]:
        seg_mm = max(problem.min_feature_mm, problem.layer_mm or 0.0)
        dense = trace_all(problem, g_final, int(opts["segment_supersample"]), periodic)
        c, segments, pal_idx = fit_segments(h, c, dense, targets, weights, seg_mm, problem.palette)
    if periodic:
        uy, ux = h.shape
        tx, ty = full.grid.nx // ux, full.grid.ny // uy
        h, c = np.tile(h, (ty, tx)), np.tile(c, (ty, tx, 1))
        pal_idx = np.tile(pal_idx, (ty, tx)) if pal_idx is not None else None
        segments = tuple(
            replace(sg, r=sg.r + a * uy, c=sg.c + b * ux)
            for a in range(ty) for b in range(tx) for sg in segments
        )
    stats = {"nfev": nfev, "levels": [list(s) for s in shapes], "options": _jsonable(opts),
             "stopped_by_time": stopped}
    stats["segments"] = len(segments)
    return Outcome(h, c, segments, pal_idx, history, stats, stopped)


def _jsonable(opts: dict) -> dict:
    return {k: (v if isinstance(v, (int, float, str, bool)) or v is None else str(v)) for k, v in opts.items()}
