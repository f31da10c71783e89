"""The optimisation schedule: levels (coarse to fine) x sharpness phases x solver steps.

Per level: trace the rays of every view on the level's grid (the targets keep their sample
grid), then for each Heaviside width k of a geometric schedule run the solver (jointly on
heights and colours, or alternating heights-only and colours-only blocks), each phase ending
with the exact colour step; optionally anneal heights under the exact loss; then split every
bar into 2 x 2 and go on.  Everything is a deterministic function of the problem, the options
and ``rng``; the only wall-clock input is the safety cap.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from threadpoolctl import threadpool_limits

from ..design import Segment
from ..problem import OptimizeConfig, Problem
from ..render.rays import ViewRays
from .anneal import anneal_heights
from .colors import best_colors, blur_mse, color_step, dither_palette, exact_mse
from .init import initial_heights, level_shapes, upsample
from .objective import Objective
from .options import Options, resolve_options
from .schedule import coarse_targets, k_schedule, quantize, reduce_repeat, segment_length, trace_all
from .segments import fit_faces, fit_segments
from .solvers import solve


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


@dataclass
class _Run:
    """Mutable state of one descent, shared with its progress reports."""

    problem: Problem
    opts: Options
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
        if not opts.coarse_images or any(v.alpha.shape[0] % f or v.alpha.shape[1] % f for v in problem.views):
            f = 1
        targets = coarse_targets(list(problem.views), f)
        lvl = replace(problem, views=tuple(targets))
        s_rays = opts.supersample if li == len(shapes) - 1 else opts.coarse_supersample
        rays = trace_all(lvl, grid, s_rays, run.periodic)
        if opts.color_step:
            c, _ = color_step(h, c, rays, targets, run.weights, None)
        for k in k_schedule(opts, problem, grid.w):
            obj = Objective(grid, rays, targets, run.weights, problem.h_min, problem.h_max, k,
                            opts.heaviside, lam_barrier=opts.lam_barrier,
                            lam_neighbour=opts.lam_neighbour,
                            sample_seed=int(run.rng.integers(2**62)))
            blocks = ["heights", "colors"] if opts.block_coordinate else ["both"]
            iters = max(1, opts.iters // len(blocks))
            for block in blocks:
                obj.free = block
                obj.fixed_h, obj.fixed_c = h, c
                res = solve(obj, obj.pack(h, c), obj.bounds(), iters, opts.solver, run.deadline, lr=opts.lr)
                h, c = (a.copy() for a in obj.unpack(res.x))
                run.step += iters
                run.stopped = run.stopped or res.timed_out
            run.nfev += obj.nfev
            if opts.color_step:
                c, _ = color_step(h, c, rays, targets, run.weights, None)
            run.report(f"{tag}:phase", li, obj.last.get("loss", float("nan")),
                       exact_mse(h, c, rays, targets, run.weights)[0])
            if run.stopped:
                return _to_shape(h, c, g_final.shape)
    return h, c


def _segment_aware(run: _Run, h: np.ndarray, c: np.ndarray, scoring: list[ViewRays]):
    """Height phases that know every face gets its own colour (render/faces.py), each ended by
    the exact per-face colour step; keeps the result only if the exact loss with segments improves."""
    opts, problem = run.opts, run.problem
    targets, grid = list(problem.views), problem.grid
    seg_mm = segment_length(problem)

    def seg_mse(heights, colors):
        top, segs, _ = fit_segments(heights, colors, scoring, targets, run.weights, seg_mm)
        return exact_mse(heights, top, scoring, targets, run.weights, segs)[0]

    rays = trace_all(problem, grid, opts.supersample, run.periodic)
    start = seg_mse(h, c)
    faces = fit_faces(h, c, rays, targets, run.weights)
    h_new = h
    for k in k_schedule(opts, problem, grid.w)[-opts.segment_phases:]:
        obj = Objective(grid, rays, targets, run.weights, problem.h_min, problem.h_max, k, opts.heaviside
                        if opts.heaviside in ("tanh", "erfc", "circle") else "tanh", faces=True)
        res = solve(obj, obj.pack(h_new, faces), obj.bounds(), opts.iters, "lbfgs", run.deadline)
        h_new, faces = (a.copy() for a in obj.unpack(res.x))
        if problem.layer_mm:
            h_new = quantize(h_new, problem.layer_mm, problem.h_min, problem.h_max)
        faces = fit_faces(h_new, faces[:, :, 0, :], rays, targets, run.weights)
        run.nfev += obj.nfev
        run.step += opts.iters
        run.stopped = run.stopped or res.timed_out
        run.report("segment-aware", 0, obj.last.get("loss", float("nan")), seg_mse(h_new, faces[:, :, 0, :]))
        if run.stopped:
            break
    c1 = faces[:, :, 0, :]
    if seg_mse(h_new, c1) < start:
        return h_new, c1
    return h, c


def _palette_phases(run: _Run, h: np.ndarray, c: np.ndarray, scoring: list[ViewRays], pal: np.ndarray):
    """Heights optimised with a palette in the loop: each phase fixes every bar to its best
    palette colour (exact) and moves heights only; kept only if the exact loss improves."""
    opts, problem = run.opts, run.problem
    targets, grid = list(problem.views), problem.grid
    rays = trace_all(problem, grid, opts.supersample, run.periodic)

    def pal_mse(heights):
        colors, _ = best_colors(heights, c, scoring, targets, run.weights, pal)
        return exact_mse(heights, colors, scoring, targets, run.weights)[0], colors

    best_mse, best_c = pal_mse(h)
    best = (best_mse, h, best_c)
    h_new = h
    for k in k_schedule(opts, problem, grid.w)[-opts.palette_phases:]:
        c1, _ = best_colors(h_new, c, rays, targets, run.weights, pal)
        obj = Objective(grid, rays, targets, run.weights, problem.h_min, problem.h_max, k, "tanh",
                        free="heights", fixed_c=c1)
        res = solve(obj, obj.pack(h_new, c1), obj.bounds(), opts.iters, "lbfgs", run.deadline)
        h_new = obj.unpack(res.x)[0].copy()
        if problem.layer_mm:
            h_new = quantize(h_new, problem.layer_mm, problem.h_min, problem.h_max)
        run.nfev += obj.nfev
        run.step += opts.iters
        mse, colors = pal_mse(h_new)
        run.report("palette", 0, obj.last.get("loss", float("nan")), mse)
        if mse < best[0]:
            best = (mse, h_new, colors)
        if res.timed_out:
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
    full = problem
    problem, periodic = reduce_repeat(problem)
    weights = np.array([v.weight for v in problem.views], np.float64)
    run = _Run(problem, opts, weights / weights.sum(), periodic, np.random.default_rng(cfg.seed),
               time.monotonic() + float(cfg.time_limit_s), progress)
    # the exact losses that choose between candidates are scored with these rays
    scoring = trace_all(problem, problem.grid, opts.final_supersample, periodic)
    h, c, chosen, levels = _portfolio(run, scoring)
    if opts.anneal and not run.stopped:
        h, c, ann = anneal_heights(h, c, scoring, list(problem.views), run.weights, problem.h_min,
                                   problem.h_max, run.rng, sweeps=opts.anneal_sweeps,
                                   deadline=run.deadline, palette=problem.palette)
        run.nfev += ann["proposals"]
        run.stopped = run.stopped or ann["stopped"]
        run.report("anneal", len(levels) - 1, float("nan"), ann["mse"])
    if problem.layer_mm:
        h = quantize(h, problem.layer_mm, problem.h_min, problem.h_max)
    if problem.palette is not None and not run.stopped:
        h, c = _palette_phases(run, h, c, scoring, problem.palette)
    if opts.segments and opts.segment_aware and problem.palette is None and not run.stopped:
        h, c = _segment_aware(run, h, c, scoring)
    c, segments, pal_idx = _final_colours(run, h, c, scoring)
    if periodic:
        h, c, pal_idx, segments = _tile_unit(full.grid, h, c, pal_idx, segments)
    stats = {"nfev": run.nfev, "levels": [list(s) for s in levels], "options": _jsonable(opts.as_dict()),
             "stopped_by_time": run.stopped, "chosen": chosen, "segments": len(segments)}
    return Outcome(h, c, segments, pal_idx, run.history, stats, run.stopped)


def _portfolio(run: _Run, scoring: list[ViewRays]):
    """The descents of the portfolio (coarse-to-fine from ``init``, and a direct one on the
    final grid from a flat start); returns (heights, colours, the winner's tag, the
    coarse-to-fine levels) of the best under the exact loss."""
    opts, problem = run.opts, run.problem
    g = problem.grid
    final_shape = (g.nx, g.ny)
    levels = level_shapes(g.nx, g.ny, opts.coarse) if opts.coarse_to_fine else [final_shape]
    plans = [("c2f" if len(levels) > 1 else "direct", levels, opts.init)]
    if opts.portfolio and len(levels) > 1:
        plans.append(("direct", [final_shape], "flat"))
    run.total = sum(len(sh) for _, sh, _ in plans) * opts.phases * opts.iters
    targets = list(problem.views)
    best = None
    for tag, shapes, init in plans:
        nx0, ny0 = shapes[0]
        h0 = initial_heights(init, (ny0, nx0), problem.h_min, problem.h_max, run.rng)
        h, c = _descend(run, shapes, h0, np.full((ny0, nx0, 3), 0.5), tag)
        c, _ = color_step(h, c, scoring, targets, run.weights, None)
        mse = exact_mse(h, c, scoring, targets, run.weights)[0]
        if best is None or mse < best[0]:
            best = (mse, h, c, tag)
        if run.stopped:
            break
    assert best is not None
    return best[1], best[2], best[3], levels


def _final_colours(run: _Run, h: np.ndarray, c: np.ndarray, scoring: list[ViewRays]):
    """The exact colour step for the final heights, then side segments (and dithering of a
    palette): returns (top colours, segments, palette indices or None)."""
    opts, problem = run.opts, run.problem
    targets, weights = list(problem.views), run.weights
    full_colour = c
    c, pal_idx = color_step(h, c, scoring, targets, weights, problem.palette)
    segments: tuple[Segment, ...] = ()
    if opts.segments:
        segment_rays = trace_all(problem, problem.grid, opts.segment_supersample, run.periodic)
        c, segments, pal_idx = fit_segments(h, c, segment_rays, targets, weights, segment_length(problem),
                                            problem.palette)
    if problem.palette is not None and opts.dither:
        # the ideal full-colour tops for these heights (and these segments)
        ideal = (fit_segments(h, full_colour, scoring, targets, weights, segment_length(problem))[0]
                 if opts.segments else color_step(h, full_colour, scoring, targets, weights, None)[0])
        c, pal_idx = _dither(h, c, pal_idx, ideal, scoring, targets, weights, problem.palette, segments)
    return c, segments, pal_idx


def _tile_unit(grid, h: np.ndarray, c: np.ndarray, pal_idx: np.ndarray | None, segments: tuple):
    """A repeating unit's design tiled over the whole grid."""
    uy, ux = h.shape
    tx, ty = grid.nx // ux, grid.ny // uy
    h, c = np.tile(h, (ty, tx)), np.tile(c, (ty, tx, 1))
    pal_idx = np.tile(pal_idx, (ty, tx)) if pal_idx is not None else None
    segments = tuple(replace(sg, r=sg.r + a * uy, c=sg.c + b * ux)
                     for a in range(ty) for b in range(tx) for sg in segments)
    return h, c, pal_idx, segments


def _jsonable(opts: dict) -> dict:
    return {k: (v if isinstance(v, (int, float, str, bool)) or v is None else str(v)) for k, v in opts.items()}
