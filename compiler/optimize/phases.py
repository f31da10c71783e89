"""The phases of one search: the descent (coarse to fine), annealing, palette and segment-aware
height phases.  Each takes the run's :class:`~.context.Context`, its :class:`~.context.Tally`
and the search's Generator, and returns its result with the new tally."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .anneal import anneal_heights
from .context import Context, Tally
from .fit import exact_loss, fit_colors, look
from .init import upsample
from .schedule import coarse_targets, k_schedule, quantize, segment_length, segment_phase
from .solvers import solve
from .terms import Term


def score(ctx: Context, scoring: list[Term], h: np.ndarray, c: np.ndarray, segments: tuple = (),
          seen=None) -> float:
    """The exact loss of a design on the scoring set."""
    return exact_loss(h, c, ctx.problem.grid, scoring, segments, ctx.periodic, seen)[0]


def to_shape(h: np.ndarray, c: np.ndarray, shape: tuple[int, int]):
    """(h, c) upsampled to ``shape`` (a descent stopped on a coarse level)."""
    fy, fx = shape[0] // h.shape[0], shape[1] // h.shape[1]
    return upsample(h, fy, fx), upsample(c, fy, fx)


def descend(ctx: Context, tally: Tally, rng: np.random.Generator, shapes: list[tuple[int, int]],
            h: np.ndarray, c: np.ndarray, tag: str):
    """Coarse-to-fine over ``shapes`` from (h, c) on shapes[0]; returns (h, c) on shapes[-1], tally."""
    opts, problem = ctx.opts, ctx.problem
    g_final = problem.grid
    for li, (nx, ny) in enumerate(shapes):
        if li > 0:
            fy, fx = ny // shapes[li - 1][1], nx // shapes[li - 1][0]
            h, c = upsample(h, fy, fx), upsample(c, fy, fx)
        grid = g_final.with_bars(nx, ny)
        f = g_final.nx // nx
        if not opts.coarse_images or any(v.alpha.shape[0] % f or v.alpha.shape[1] % f for v in problem.views):
            f = 1
        lvl = replace(problem, views=tuple(coarse_targets(list(problem.views), f)))
        s_rays = opts.supersample if li == len(shapes) - 1 else opts.coarse_supersample
        for pi, k in enumerate(k_schedule(opts, problem, grid.w)):
            terms = ctx.terms(grid, s_rays, rng, lvl)
            if opts.color_step and pi == 0:
                c = fit_colors(h, c, grid, terms, periodic=ctx.periodic, quick=True)[0]
            blocks = ["heights", "colors"] if opts.block_coordinate else ["both"]
            iters = max(1, opts.iters // len(blocks))
            # the sky's brightness is held fixed for light_refresh iterations at a time
            chunk = iters if not opts.light_refresh else max(1, min(iters, opts.light_refresh))
            seed = int(rng.integers(2**62))
            for block in blocks:
                done = 0
                while done < iters and not tally.stopped:
                    obj = ctx.objective(grid, terms, h, k, opts.heaviside, sample_seed=seed, free=block,
                                        fixed_h=h, fixed_c=c)
                    n = min(chunk, iters - done)
                    res = solve(obj, obj.pack(h, c), obj.bounds(), n, opts.solver, ctx.deadline, lr=opts.lr)
                    h, c = (a.copy() for a in obj.unpack(res.x))
                    done += n
                    tally = tally.add(obj.nfev, n, res.timed_out)
            seen = look(h, grid, terms, ctx.periodic)
            if opts.color_step:
                c = fit_colors(h, c, grid, terms, periodic=ctx.periodic, seen=seen, quick=True)[0]
            ctx.report(tally, f"{tag}:phase", li, obj.last.get("loss", float("nan")),
                       exact_loss(h, c, grid, terms, (), ctx.periodic, seen)[0])
            if tally.stopped:
                return (*to_shape(h, c, g_final.shape), tally)
    return h, c, tally


def faces_array(top: np.ndarray, segments: tuple) -> np.ndarray:
    """Per-face colours (ny, nx, 5, 3) from bar colours and one segment per face."""
    faces = np.repeat(top[:, :, None, :], 5, axis=2)
    for sg in segments:
        faces[sg.r, sg.c, sg.face] = sg.color
    return faces


def segment_aware(ctx: Context, tally: Tally, rng: np.random.Generator, h: np.ndarray, c: np.ndarray,
                  scoring: list[Term]):
    """Height phases that know every face gets its own colour (render/faces.py), each ended by
    the exact per-face colour step; keeps the result only if the exact loss with segments improves."""
    opts, problem = ctx.opts, ctx.problem
    grid = problem.grid
    seg_mm = segment_length(problem, opts.segment_mm)
    phase = segment_phase(problem, seg_mm)
    one_per_face = float(problem.h_max) + 1.0

    def seg_loss(heights, colors):
        seen = look(heights, grid, scoring, ctx.periodic)
        top, segs, _ = fit_colors(heights, colors, grid, scoring, seg_mm, periodic=ctx.periodic, seen=seen,
                                  seg_phase=phase)
        return score(ctx, scoring, heights, top, segs, seen)

    start = seg_loss(h, c)
    h_new = h
    top, segs, _ = fit_colors(h, c, grid, ctx.terms(grid, opts.supersample, rng), one_per_face,
                              periodic=ctx.periodic)
    faces = faces_array(top, segs)
    kind = opts.heaviside if opts.heaviside in ("tanh", "erfc", "circle") else "tanh"
    for k in k_schedule(opts, problem, grid.w)[-opts.segment_phases:]:
        terms = ctx.terms(grid, opts.supersample, rng)
        obj = ctx.objective(grid, terms, h_new, k, kind, faces=True)
        res = solve(obj, obj.pack(h_new, faces), obj.bounds(), opts.iters, "lbfgs", ctx.deadline)
        h_new, faces = (a.copy() for a in obj.unpack(res.x))
        if problem.layer_mm:
            h_new = quantize(h_new, problem.layer_mm, problem.h_min, problem.h_max)
        top, segs, _ = fit_colors(h_new, faces[:, :, 0, :], grid, terms, one_per_face, periodic=ctx.periodic)
        faces = faces_array(top, segs)
        tally = tally.add(obj.nfev, opts.iters, res.timed_out)
        ctx.report(tally, "segment-aware", 0, obj.last.get("loss", float("nan")), float("nan"))
        if tally.stopped:
            break
    top = faces[:, :, 0, :]
    if seg_loss(h_new, top) < start:
        return h_new, top, tally
    return h, c, tally


def palette_phases(ctx: Context, tally: Tally, rng: np.random.Generator, h: np.ndarray, c: np.ndarray,
                   scoring: list[Term], pal: np.ndarray):
    """Heights optimised with a palette in the loop: each phase fixes every bar to its best
    palette colour (exact) and moves heights only; kept only if the exact loss improves."""
    opts, problem = ctx.opts, ctx.problem
    grid = problem.grid

    def pal_loss(heights):
        seen = look(heights, grid, scoring, ctx.periodic)
        colors = fit_colors(heights, c, grid, scoring, palette=pal, periodic=ctx.periodic, seen=seen)[0]
        return score(ctx, scoring, heights, colors, (), seen), colors

    best_loss, best_c = pal_loss(h)
    best = (best_loss, h, best_c)
    h_new = h
    for k in k_schedule(opts, problem, grid.w)[-opts.palette_phases:]:
        terms = ctx.terms(grid, opts.supersample, rng)
        c1 = fit_colors(h_new, c, grid, terms, palette=pal, periodic=ctx.periodic)[0]
        obj = ctx.objective(grid, terms, h_new, k, "tanh", free="heights", fixed_c=c1)
        res = solve(obj, obj.pack(h_new, c1), obj.bounds(), opts.iters, "lbfgs", ctx.deadline)
        h_new = obj.unpack(res.x)[0].copy()
        if problem.layer_mm:
            h_new = quantize(h_new, problem.layer_mm, problem.h_min, problem.h_max)
        tally = tally.add(obj.nfev, opts.iters)
        loss, colors = pal_loss(h_new)
        ctx.report(tally, "palette", 0, obj.last.get("loss", float("nan")), loss)
        if loss < best[0]:
            best = (loss, h_new, colors)
        if res.timed_out:
            tally = tally.add(stopped=True)
            break
    return best[1], best[2], tally


def anneal(ctx: Context, tally: Tally, rng: np.random.Generator, scoring: list[Term], h: np.ndarray,
           c: np.ndarray, level: int, free: np.ndarray | None = None, sweeps: int | None = None):
    """The paper's annealing of heights under the exact loss of the unlit terms (of the bars
    ``free``, flat indices, or all); kept only if the exact loss of every term (lit ones
    included) improves."""
    problem, grid = ctx.problem, ctx.problem.grid
    unlit = [t for t in scoring if not t.lit] or scoring
    w = np.array([t.weight for t in unlit])
    h_a, c_a, ann = anneal_heights(h, c, [t.rays for t in unlit], [t.target for t in unlit],
                                   w / w.sum(), problem.h_min, problem.h_max, rng,
                                   sweeps=ctx.opts.anneal_sweeps if sweeps is None else sweeps,
                                   deadline=ctx.deadline, palette=problem.palette, free=free)
    tally = tally.add(ann["proposals"], stopped=ann["stopped"])
    c_a = fit_colors(h_a, c_a, grid, scoring, periodic=ctx.periodic)[0]
    before, after = score(ctx, scoring, h, c), score(ctx, scoring, h_a, c_a)
    ctx.report(tally, "anneal", level, float("nan"), min(before, after))
    return ((h_a, c_a) if after < before else (h, c)), tally
