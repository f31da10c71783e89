"""Tiled optimisation of large grids: tile plan, halo, colouring, tile solves, stitching.

Occlusion is local: a ray of view v rises ``tan(el)`` mm per mm towards the viewer, so it
can only be blocked by bars within ``reach = h_max / tan(el)`` mm of its anchor
(``render/rays.py``).  The grid is cut into *cores* (disjoint rectangles of bars, aligned
to every view's pixel grid); a tile is a core plus a *halo* of ``halo >= ceil(reach / w) + 1``
bars on every side (clipped at the plate edge).

A tile's sub-problem is the plate cut to the tile's box with the targets cropped to it.  Its
loss keeps exactly the pixels whose rays (all s x s of them, at the final supersampling)
cross a core bar; every such ray stays inside the box (it is anchored in the box, reaches a
core bar, and then goes less than ``reach`` further), so the tile's loss is the full loss
restricted to the terms that depend on the core, up to a constant factor (views are
re-weighted by their share of the plate's alpha).  Optimising a core with its halo pinned
is therefore exact block-coordinate descent on the whole design.

Schedule (:func:`optimize_tiled`):

1. ``free`` pass: every tile at once, ``compiler.optimize.optimize`` on its sub-problem from
   scratch (halo bars free); only the core is kept.
2. ``refine`` sweeps: the tiles in rounds of a colouring (``m x m`` classes, ``m = 2`` when a
   core is at least a halo wide), so no two tiles of a round touch the same bar or pixel.
   Each tile re-runs the last sharpness phases (``k_schedule``) of L-BFGS-B with its halo
   pinned (equal lower and upper bounds), then the exact colour step with the halo colours
   pinned; the result is kept only if the tile's exact loss went down, so a sweep never
   makes the design worse.
3. ``segments`` pass (when the ``segments`` option is on): side segments and top colours of
   every core (``optimize.segments.fit_segments`` on the tile; each colour key of a core bar
   is fitted from rays that all lie in the tile, so this equals the whole-plate fit).
4. ``measure`` pass: exact per-view MSE with ``final_supersample`` rays, each pixel counted
   in the one tile whose core holds its anchor, so no full-grid ray array is ever built.

Tiles run through ``compiler.cluster.TileRunner`` (Dask or in-process), which checkpoints
finished tiles and resumes from them.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from .geometry import Grid, tan_elevation
from .objective import Objective
from .problem import OptimizeConfig, Problem, ViewTarget
from .render.exact import render_exact, trace_hits
from .render.rays import ViewRays

#: tiling options read from ``OptimizeConfig.options`` (defaults)
TILE_DEFAULTS = {
    "tile_sweeps": 1,  # refine sweeps over the colouring after the free pass
    "tile_refine_phases": 2,  # last sharpness phases re-run in a refine step
    "tile_anneal_sweeps": 2,  # pinned annealing sweeps of a refine step (seams are discrete)
}


# ----------------------------------------------------------------------------- plan


@dataclass(frozen=True)
class Tile:
    """One tile of a plan.

    Attributes
    ----------
    index : (ti, tj), tile row and column.
    core : (r0, r1, c0, c1), bars of the core, rows r0..r1-1 and columns c0..c1-1.
    box : (R0, R1, C0, C1), the core dilated by the halo and clipped to the grid.
    color : int, colouring class in [0, m * m).
    """

    index: tuple[int, int]
    core: tuple[int, int, int, int]
    box: tuple[int, int, int, int]
    color: int

    @property
    def key(self) -> str:
        """Stable name, ``t<ti>_<tj>``."""
        return f"t{self.index[0]}_{self.index[1]}"

    def local_core(self) -> tuple[int, int, int, int]:
        """The core in the box's own bar coordinates."""
        r0, r1, c0, c1 = self.core
        return (r0 - self.box[0], r1 - self.box[0], c0 - self.box[2], c1 - self.box[2])


@dataclass(frozen=True)
class TilePlan:
    """Tiles of a grid with their halo and colouring (see the module docstring).

    Attributes
    ----------
    shape : (ny, nx) of the grid.
    tile : (ty, tx), requested core size in bars (cores are balanced near it).
    halo : int, halo width in bars.
    period : int, m of the m x m colouring.
    tiles : tuple of Tile, row-major.
    """

    shape: tuple[int, int]
    tile: tuple[int, int]
    halo: int
    period: int
    tiles: tuple[Tile, ...]

    def rounds(self) -> list[list[Tile]]:
        """Tiles grouped by colour (rounds of a sweep), empty classes dropped."""
        groups: dict[int, list[Tile]] = {}
        for t in self.tiles:
            groups.setdefault(t.color, []).append(t)
        return [groups[k] for k in sorted(groups)]


def halo_bars(problem: Problem) -> int:
    """Halo width in bars: max over views of ``ceil((h_max / tan(el) + max(p, w)) / w)``.

    With pixels no larger than bars (p <= w) this is ``ceil(reach / w) + 1``.  A pixel is
    kept by a tile when one of its rays crosses the core; its other rays start up to a pixel
    from that one and travel up to ``reach`` towards the viewer, so they stay inside
    ``reach + p`` of the core, and so inside the box.
    """
    g = problem.grid
    best = 1
    for v in problem.views:
        t = tan_elevation(v.elevation)
        reach = 0.0 if math.isinf(t) else problem.h_max / t
        h, wd = v.alpha.shape
        p = max(g.size_y / h, g.size_x / wd, g.w)
        best = max(best, math.ceil((reach + p) / g.w - 1e-9))
    return best


def pixel_unit(problem: Problem) -> tuple[int, int]:
    """(rows, cols): tile edges on multiples of these fall on every view's pixel edges."""
    ny, nx = problem.grid.shape
    ur = uc = 1
    for v in problem.views:
        h, w = v.alpha.shape
        ur = math.lcm(ur, ny // math.gcd(ny, h))
        uc = math.lcm(uc, nx // math.gcd(nx, w))
    return ur, uc


def _split(n: int, size: int, unit: int) -> list[int]:
    """Edges 0 = e0 < e1 < ... = n of about ``size`` bars each, on multiples of ``unit``."""
    k = max(1, math.ceil(n / size))
    edges = sorted({round(i * n / k / unit) * unit for i in range(k)} | {n})
    return [e for e in edges if e <= n]


def plan_tiles(problem: Problem, tile: tuple[int, int] | int, halo: int | None = None) -> TilePlan:
    """Cut the grid into cores of about ``tile`` bars with a halo and a colouring.

    Parameters
    ----------
    problem : Problem (``repeat`` must be None).
    tile : (ty, tx) or int, core size in bars (rows, columns).
    halo : int or None, halo width in bars (default :func:`halo_bars`); rounded up to the
        pixel unit so that every box is pixel-aligned too.
    """
    ty, tx = (tile, tile) if isinstance(tile, int) else tuple(tile)
    if ty < 1 or tx < 1:
        raise ValueError(f"tile must be at least 1 x 1 bars, got {ty} x {tx}")
    ny, nx = problem.grid.shape
    ur, uc = pixel_unit(problem)
    need = halo_bars(problem) if halo is None else int(halo)
    u = math.lcm(ur, uc)
    halo = math.ceil(need / u) * u
    re, ce = _split(ny, ty, ur), _split(nx, tx, uc)
    # cores along an axis with several tiles; an axis with one tile never repeats a colour
    inner = [b - a for e in (re, ce) if len(e) > 2 for a, b in itertools.pairwise(e)]
    smin = min(inner) if inner else max(ny, nx)
    m = 1 + math.ceil(halo / smin)
    tiles = []
    for i, (r0, r1) in enumerate(itertools.pairwise(re)):
        for j, (c0, c1) in enumerate(itertools.pairwise(ce)):
            box = (max(0, r0 - halo), min(ny, r1 + halo), max(0, c0 - halo), min(nx, c1 + halo))
            tiles.append(Tile((i, j), (r0, r1, c0, c1), box, (i % m) * m + (j % m)))
    return TilePlan((ny, nx), (ty, tx), halo, m, tuple(tiles))


# ----------------------------------------------------------------------------- sub-problems


def _pixel_rows(n_bars: int, n_px: int, a: int, b: int) -> slice:
    return slice(a * n_px // n_bars, b * n_px // n_bars)


def tile_problem(problem: Problem, tile: Tile) -> Problem:
    """The sub-problem of a tile's box: sub-grid and cropped targets (alpha not yet masked)."""
    g = problem.grid
    r0, r1, c0, c1 = tile.box
    sub = Grid((c1 - c0) * g.w, (r1 - r0) * g.w, c1 - c0, r1 - r0, g.base)
    views = []
    for v in problem.views:
        h, w = v.alpha.shape
        rs, cs = _pixel_rows(g.ny, h, r0, r1), _pixel_rows(g.nx, w, c0, c1)
        views.append(replace(v, rgb=np.ascontiguousarray(v.rgb[rs, cs]), alpha=np.ascontiguousarray(v.alpha[rs, cs])))
    return replace(problem, grid=sub, views=tuple(views), repeat=None)


def trace_tile(problem: Problem, s: int) -> list[ViewRays]:
    """Rays of every view on a (sub-)problem's grid at its targets' sample grids."""
    from .optimize.run import trace_all

    return trace_all(problem, problem.grid, s, False)


def core_mask(problem: Problem, core: tuple[int, int, int, int], rays: list[ViewRays]) -> list[np.ndarray]:
    """Per view, (H, W) bool: pixels one of whose rays crosses a core bar."""
    nx = problem.grid.nx
    r0, r1, c0, c1 = core
    out = []
    for v, ry in zip(problem.views, rays, strict=True):
        valid = ry.cell != ry.n_cells
        rr, cc = np.divmod(np.where(valid, ry.cell, 0), nx)
        hit = valid & (rr >= r0) & (rr < r1) & (cc >= c0) & (cc < c1)
        out.append(hit.any(axis=1).reshape(v.alpha.shape[0], v.alpha.shape[1], -1).any(axis=2))
    return out


def anchor_mask(problem: Problem, core: tuple[int, int, int, int]) -> list[np.ndarray]:
    """Per view, (H, W) bool: pixels anchored in the core (each plate pixel is in one core)."""
    g = problem.grid
    r0, r1, c0, c1 = core
    out = []
    for v in problem.views:
        h, w = v.alpha.shape
        m = np.zeros((h, w), bool)
        m[_pixel_rows(g.ny, h, r0, r1), _pixel_rows(g.nx, w, c0, c1)] = True
        out.append(m)
    return out


def masked(problem: Problem, masks: list[np.ndarray], alpha_totals: list[float]) -> Problem:
    """Alpha zeroed outside ``masks``; view weights scaled by the kept alpha's share of the
    plate's (``alpha_totals``), so the tile loss is proportional to the plate loss."""
    views = []
    for v, m, tot in zip(problem.views, masks, alpha_totals, strict=True):
        a = np.where(m, v.alpha, 0.0)
        share = float(a.sum()) / tot if tot > 0 else 0.0
        views.append(replace(v, alpha=a, weight=v.weight * share))
    return replace(problem, views=tuple(views))


def _weights(problem: Problem) -> np.ndarray | None:
    w = np.array([v.weight for v in problem.views], np.float64)
    return w / w.sum() if w.sum() > 0 else None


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
    from .optimize.colors import best_colors, box_lsq, pixel_system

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
    from .optimize.anneal import COOLING, T_MAX, T_MIN, _ViewState

    h, c = heights.copy(), refit(heights, colors)
    mse0 = _exact(h, c, rays_list, targets, weights)
    best = (mse0, h.copy(), c.copy())
    n = int(free.size)
    if sweeps <= 0 or mse0 <= 0 or n == 0:
        return h, c, {"proposals": 0, "accepted": 0, "mse": mse0}
    scale = 10.0 * n / mse0
    n_temps = math.ceil(math.log(T_MIN / T_MAX) / math.log(COOLING))
    per_temp = max(1, (sweeps * n) // n_temps)
    span = h_max - h_min
    proposals = accepted = 0
    temp = T_MAX
    while temp >= T_MIN:
        h_ext = np.append(h.ravel(), -np.inf)
        c_flat = c.reshape(-1, 3)
        states = [_ViewState(h_ext, c_flat, r, t, w) for r, t, w in zip(rays_list, targets, weights, strict=True)]
        for _ in range(n // per_temp + 1):
            bars = free[rng.integers(0, n, per_temp)]
            kinds = rng.integers(0, 3, per_temp)
            u = rng.random(per_temp)
            g = rng.normal(0.0, 0.15 * span, per_temp)
            acc = rng.random(per_temp)
            for i in range(per_temp):
                b = int(bars[i])
                old = h_ext[b]
                if kinds[i] == 0:
                    h_ext[b] = h_min + u[i] * span
                elif kinds[i] == 1:
                    h_ext[b] = h_min if u[i] < 0.5 else h_max
                else:
                    h_ext[b] = min(max(old + g[i], h_min), h_max)
                changes = [st.delta(h_ext, c_flat, b) for st in states]
                de = sum(ch[0] for ch in changes) * scale
                proposals += 1
                if de <= 0 or acc[i] < math.exp(-de / temp):
                    accepted += 1
                    for st, ch in zip(states, changes, strict=True):
                        st.accept(c_flat, ch[1])
                else:
                    h_ext[b] = old
            temp *= COOLING
            if temp < T_MIN or time.monotonic() > deadline:
                break
        h = h_ext[:-1].reshape(h.shape).copy()
        c = refit(h, c)
        mse = _exact(h, c, rays_list, targets, weights)
        if mse < best[0]:
            best = (mse, h.copy(), c.copy())
        if time.monotonic() > deadline:
            break
    return best[1], best[2], {"proposals": proposals, "accepted": accepted, "mse": best[0]}


def _exact(h, c, rays, targets, weights) -> float:
    from .optimize.colors import exact_mse

    return exact_mse(h, c, rays, targets, weights)[0]


def _tile_opts(cfg: OptimizeConfig) -> dict:
    from .optimize.run import resolve_options

    base = OptimizeConfig(cfg.seed, cfg.effort, cfg.time_limit_s,
                          {k: v for k, v in cfg.options.items() if k not in TILE_DEFAULTS})
    opts = resolve_options(base)
    opts.update({k: cfg.options.get(k, d) for k, d in TILE_DEFAULTS.items()})
    return opts


def solve_free(task: dict) -> dict:
    """Optimise a tile's box from scratch (``compiler.optimize.optimize``); keep the core."""
    from .optimize import optimize
    from .optimize.colors import best_colors

    t0 = time.monotonic()
    sub, core, cfg = task["problem"], task["core"], task["cfg"]
    opts = _tile_opts(cfg)
    fine = trace_tile(sub, int(opts["final_supersample"]))
    prob = masked(sub, core_mask(sub, core, fine), task["alpha_totals"])
    r0, r1, c0, c1 = core
    wts = _weights(prob)
    if wts is None:  # nothing of this tile is seen
        h, c = task["h"], task["c"]
        pidx = None
        mse = 0.0
        nfev = 0
    else:
        tcfg = OptimizeConfig(task["seed"], cfg.effort, cfg.time_limit_s,
                              {**{k: v for k, v in cfg.options.items() if k not in TILE_DEFAULTS},
                               "segments": False})
        out = optimize(prob, tcfg)
        h, c, pidx = out.heights, out.colors, out.palette_index
        if prob.palette is not None and pidx is None:
            c, pidx = best_colors(h, c, fine, list(prob.views), wts, prob.palette)
        mse = _exact(h, c, fine, list(prob.views), wts)
        nfev = int(out.stats.get("nfev", 0))
    return {"key": task["key"], "h": h[r0:r1, c0:c1].copy(), "c": c[r0:r1, c0:c1].copy(),
            "pidx": None if pidx is None else pidx[r0:r1, c0:c1].copy(),
            "stats": {"mse": float(mse), "mse_before": float("nan"), "accepted": True, "nfev": nfev,
                      "seconds": time.monotonic() - t0}}


def solve_refine(task: dict) -> dict:
    """Re-optimise a tile's core with its halo pinned; keep the result only if it is better."""
    from .optimize.colors import best_colors
    from .optimize.run import k_schedule, quantize
    from .optimize.solvers import solve

    t0 = time.monotonic()
    sub, core, cfg = task["problem"], task["core"], task["cfg"]
    opts = _tile_opts(cfg)
    fine = trace_tile(sub, int(opts["final_supersample"]))
    prob = masked(sub, core_mask(sub, core, fine), task["alpha_totals"])
    targets = list(prob.views)
    wts = _weights(prob)
    r0, r1, c0, c1 = core
    h0, col0, p0 = task["h"], task["c"], task.get("pidx")
    keep = {"key": task["key"], "h": h0[r0:r1, c0:c1].copy(), "c": col0[r0:r1, c0:c1].copy(),
            "pidx": None if p0 is None else p0[r0:r1, c0:c1].copy()}
    if wts is None:
        keep["stats"] = {"mse": 0.0, "mse_before": 0.0, "accepted": False, "nfev": 0,
                         "seconds": time.monotonic() - t0}
        return keep
    before = _exact(h0, col0, fine, targets, wts)
    pinned = np.ones(h0.shape, bool)
    pinned[r0:r1, c0:c1] = False
    rays = trace_tile(prob, int(opts["supersample"]))
    rng = np.random.default_rng(task["seed"])
    deadline = time.monotonic() + float(cfg.time_limit_s)
    h, c = h0.copy(), col0.copy()
    palette = prob.palette
    nfev = 0
    ks = k_schedule(opts, prob, prob.grid.w)[-max(1, int(opts["tile_refine_phases"])):]
    for k in ks:
        obj = PinnedObjective(prob.grid, rays, targets, wts, prob.h_min, prob.h_max, k, opts["heaviside"],
                              lam_barrier=opts["lam_barrier"], lam_neighbour=opts["lam_neighbour"], rng=rng,
                              pinned=pinned, pin_h=h0, pin_c=col0)
        obj.free = "heights" if palette is not None else "both"
        obj.fixed_h, obj.fixed_c = h, c
        res = solve(obj, obj.pack(h, c), obj.bounds(), int(opts["iters"]), opts["solver"], deadline, lr=opts["lr"])
        h, c = (a.copy() for a in obj.unpack(res.x))
        h[pinned], c[pinned] = h0[pinned], col0[pinned]
        nfev += obj.nfev
        if palette is None and opts["color_step"]:
            c = pinned_ls_colors(h, c, rays, targets, wts, pinned)
    def refit(hh: np.ndarray, cc: np.ndarray) -> np.ndarray:
        if palette is None:
            return pinned_ls_colors(hh, cc, fine, targets, wts, pinned)
        c_new, _ = best_colors(hh, cc, fine, targets, wts, palette)
        return np.where(pinned[..., None], cc, c_new)

    if int(opts["tile_anneal_sweeps"]) > 0:
        h, c, ann = anneal_core(h, c, fine, targets, wts, prob.h_min, prob.h_max, rng,
                                np.flatnonzero(~pinned.ravel()), refit, int(opts["tile_anneal_sweeps"]), deadline)
        nfev += ann["proposals"]
    if prob.layer_mm:
        h = np.where(pinned, h, quantize(h, prob.layer_mm, prob.h_min, prob.h_max))
    c = refit(h, c)
    pidx = None
    if palette is not None:
        _, pidx = best_colors(h, c, fine, targets, wts, palette)
    after = _exact(h, c, fine, targets, wts)
    stats = {"mse_before": float(before), "nfev": nfev}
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
    from .optimize.run import segment_length
    from .optimize.segments import fit_segments

    t0 = time.monotonic()
    sub, core, cfg = task["problem"], task["core"], task["cfg"]
    opts = _tile_opts(cfg)
    dense = trace_tile(sub, int(opts["segment_supersample"]))
    prob = masked(sub, core_mask(sub, task.get("fit_core", core), dense), task["alpha_totals"])
    r0, r1, c0, c1 = core
    h, c = task["h"], task["c"]
    wts = _weights(prob)
    res = {"key": task["key"], "h": h[r0:r1, c0:c1].copy(), "c": c[r0:r1, c0:c1].copy(),
           "pidx": None if task.get("pidx") is None else task["pidx"][r0:r1, c0:c1].copy(), "segments": []}
    if wts is not None:
        # fit_segments' pixel least squares fails on a face that only zero-weight rays see
        # (a key with no equation): give those pixels a negligible weight instead
        views = [replace(v, alpha=np.where(v.alpha > 0, v.alpha, _EPS_ALPHA)) for v in prob.views]
        c_new, segs, pidx = fit_segments(h, c, dense, views, wts, segment_length(prob), prob.palette)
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
    return {"key": task["key"], "sq": sq, "wsum": wsum, "stats": {}}


#: worker entry points by pass name (module-level functions: picklable by reference)
SOLVERS: dict[str, Callable[[dict], dict]] = {"free": solve_free, "refine": solve_refine,
                                               "segments": solve_segments, "measure": solve_measure}


def run_task(task: dict) -> dict:
    """Worker entry point: dispatch on ``task["mode"]``."""
    return SOLVERS[task["mode"]](task)


# ----------------------------------------------------------------------------- driver


@dataclass
class _State:
    """The design being stitched, in full-grid arrays."""

    h: np.ndarray
    c: np.ndarray
    pidx: np.ndarray | None
    history: list[dict] = field(default_factory=list)

    def put(self, tile: Tile, res: dict) -> None:
        r0, r1, c0, c1 = tile.core
        self.h[r0:r1, c0:c1] = res["h"]
        self.c[r0:r1, c0:c1] = res["c"]
        if res.get("pidx") is not None:
            if self.pidx is None:
                self.pidx = np.zeros(self.h.shape, np.int64)
            self.pidx[r0:r1, c0:c1] = res["pidx"]


def _task(problem, plan_tile: Tile, state: _State, mode: str, key: str, cfg, seed, totals) -> dict:
    R0, R1, C0, C1 = plan_tile.box
    return {
        "key": key, "mode": mode, "problem": tile_problem(problem, plan_tile), "core": plan_tile.local_core(),
        "h": state.h[R0:R1, C0:C1].copy(), "c": state.c[R0:R1, C0:C1].copy(),
        "pidx": None if state.pidx is None else state.pidx[R0:R1, C0:C1].copy(),
        "cfg": cfg, "seed": seed, "alpha_totals": totals, "origin": (R0, C0),
    }


def _segment_task(problem: Problem, plan: TilePlan, tile: Tile, state: _State, cfg, totals) -> dict:
    """A segments task on a box two halos wide, fitting every pixel whose rays cross the core
    or its halo: the halo's faces, which share pixels with the core's, then see all their
    pixels too, so the coupling of the pixel least squares is cut one ring further out."""
    ny, nx = plan.shape
    r0, r1, c0, c1 = tile.core
    hh = plan.halo

    def grow(d: int) -> tuple[int, int, int, int]:
        return (max(0, r0 - d), min(ny, r1 + d), max(0, c0 - d), min(nx, c1 + d))

    wide = replace(tile, box=grow(2 * hh))
    task = _task(problem, wide, state, "segments", f"g-{tile.key}", cfg, 0, totals)
    R0, _, C0, _ = wide.box
    m0, m1, n0, n1 = grow(hh)
    task["fit_core"] = (m0 - R0, m1 - R0, n0 - C0, n1 - C0)
    return task


def _seed(cfg: OptimizeConfig, *parts: int) -> int:
    return int(np.random.SeedSequence([int(cfg.seed), *parts]).generate_state(1)[0])


def optimize_tiled(
    problem: Problem,
    cfg: OptimizeConfig,
    tile: tuple[int, int] | int = (64, 64),
    workers: int | None = None,
    scheduler: str | None = None,
    checkpoint_dir=None,
    progress: Callable[[dict], None] | None = None,
    *,
    retries: int = 2,
    scratch_dir=None,
    halo: int | None = None,
    task_fn: Callable[[dict], dict] | None = None,
):
    """Optimise a problem tile by tile (module docstring) and stitch the tiles.

    Parameters
    ----------
    problem : Problem; with ``repeat`` set, tiling is pointless and this is
        ``compiler.optimize.optimize``.
    cfg : OptimizeConfig; ``options`` may hold ``tile_sweeps`` (refine sweeps, default 1)
        and ``tile_refine_phases`` (default 2) besides the optimiser's own options.
    tile : (ty, tx) or int, core size in bars.
    workers : int or None, local Dask worker processes (None: one per core; 0: run every
        tile in this process without Dask).
    scheduler : str or None, address of an existing Dask scheduler (``tcp://host:port``);
        overrides ``workers``.
    checkpoint_dir : path or None, folder for finished tiles (``.npz``); a rerun with the
        same problem, configuration and plan resumes from them.
    progress : callable(dict) or None, called once per finished tile with ``{"stage": "tile",
        "pass", "sweep", "round", "tile", "done", "total", "cached", "seconds", "exact_mse",
        "level", "step", "loss"}``.
    retries : int, times a failed tile (or one whose worker died) is resubmitted.
    scratch_dir : path or None, Dask's temporary directory (default: beside the checkpoints).
    halo : int or None, halo width in bars (default :func:`halo_bars`).
    task_fn : callable or None, module-level replacement for :func:`run_task` (fault drills,
        e.g. ``compiler.cluster.FailFirst(run_task, ...)``).

    Returns
    -------
    compiler.optimize.Outcome with full-grid heights (ny, nx) mm and colours (ny, nx, 3);
    ``stats`` holds the plan, per-pass times and the tiled exact MSE (``exact_mse``,
    ``exact_mse_views``), ``history`` one record per tile solve.
    """
    from .cluster import Checkpoints, TileRunner, fingerprint
    from .optimize import Outcome, optimize

    fn = run_task if task_fn is None else task_fn
    if problem.repeat is not None:
        return optimize(problem, cfg, progress)
    t_start = time.monotonic()
    plan = plan_tiles(problem, tile, halo)
    opts = _tile_opts(cfg)
    ny, nx = problem.grid.shape
    state = _State(np.full((ny, nx), 0.5 * (problem.h_min + problem.h_max)), np.full((ny, nx, 3), 0.5), None)
    totals = [float(v.alpha.sum()) for v in problem.views]
    store = None
    if checkpoint_dir is not None:
        store = Checkpoints(checkpoint_dir, fingerprint(problem, cfg, plan))
    sweeps = int(opts["tile_sweeps"])
    rounds = plan.rounds()
    total = len(plan.tiles) * (1 + sweeps)
    done = [0]
    by_key = {t.key: t for t in plan.tiles}
    times: dict[str, float] = {}

    def report(pass_name: str, sweep: int, rnd: int):
        def cb(res: dict, cached: bool) -> None:
            done[0] += 1
            st = res.get("stats", {})
            rec = {"stage": "tile", "pass": pass_name, "sweep": sweep, "round": rnd,
                   "tile": res["key"].split("-")[-1], "done": done[0], "total": total, "cached": cached,
                   "seconds": float(st.get("seconds", 0.0)), "exact_mse": float(st.get("mse", float("nan"))),
                   "accepted": bool(st.get("accepted", True)), "nfev": int(st.get("nfev", 0)),
                   "level": 0, "step": done[0], "loss": float(st.get("mse", float("nan")))}
            state.history.append(rec)
            if progress is not None:
                progress(rec)
        return cb

    with TileRunner(workers=workers, scheduler=scheduler, retries=retries,
                    scratch_dir=scratch_dir if scratch_dir is not None else
                    (None if checkpoint_dir is None else checkpoint_dir)) as runner:
        t0 = time.monotonic()
        tasks = (_task(problem, t, state, "free", f"s0-r0-{t.key}", cfg, _seed(cfg, 0, *t.index), totals)
                 for t in plan.tiles)
        for res in runner.run(fn, tasks, store, report("free", 0, 0)):
            state.put(by_key[res["key"].split("-")[-1]], res)
        times["free_s"] = time.monotonic() - t0
        t0 = time.monotonic()
        for sw in range(1, sweeps + 1):
            for ri, group in enumerate(rounds):
                tasks = (_task(problem, t, state, "refine", f"s{sw}-r{ri}-{t.key}", cfg,
                               _seed(cfg, sw, *t.index), totals) for t in group)
                for res in runner.run(fn, tasks, store, report("refine", sw, ri)):
                    state.put(by_key[res["key"].split("-")[-1]], res)
        times["refine_s"] = time.monotonic() - t0
        t0 = time.monotonic()
        seg_of: dict[str, list] = {}
        if opts["segments"]:
            tasks = (_segment_task(problem, plan, t, state, cfg, totals) for t in plan.tiles)
            for res in runner.run(run_task, tasks, None, None):
                key = res["key"].split("-")[-1]
                state.put(by_key[key], res)
                seg_of[key] = res["segments"]
        segments = sorted((sg for t in plan.tiles for sg in seg_of.get(t.key, ())),
                          key=lambda sg: (sg.r, sg.c, sg.face, sg.z0))
        times["segments_s"] = time.monotonic() - t0
        t0 = time.monotonic()

        def inside(t: Tile) -> list:
            R0, R1, C0, C1 = t.box
            near = [u for u in plan.tiles if u.core[0] < R1 and u.core[1] > R0 and u.core[2] < C1 and u.core[3] > C0]
            return [sg for u in near for sg in seg_of.get(u.key, ()) if R0 <= sg.r < R1 and C0 <= sg.c < C1]

        tasks = ({**_task(problem, t, state, "measure", f"m-{t.key}", cfg, 0, totals),
                  "s": int(opts["final_supersample"]), "segments": inside(t)} for t in plan.tiles)
        sq = np.zeros(len(problem.views))
        ws = np.zeros(len(problem.views))
        for res in runner.run(run_task, tasks, None, None):
            sq += res["sq"]
            ws += res["wsum"]
        times["measure_s"] = time.monotonic() - t0
        n_workers = runner.n_workers
    per = [float(a / (3.0 * b)) if b > 0 else 0.0 for a, b in zip(sq, ws, strict=True)]
    vw = np.array([v.weight for v in problem.views], np.float64)
    vw = vw / vw.sum()
    stats = {
        "tiled": True, "tile": list(plan.tile), "halo": plan.halo, "colouring": plan.period,
        "tiles": len(plan.tiles), "rounds": len(rounds), "sweeps": sweeps, "workers": n_workers,
        "exact_mse": float(np.dot(vw, per)), "exact_mse_views": per,
        "nfev": int(sum(r.get("nfev", 0) for r in state.history)),
        "accepted": int(sum(1 for r in state.history if r["pass"] == "refine" and r["accepted"])),
        "cached": int(sum(1 for r in state.history if r["cached"])),
        "tile_seconds": float(sum(r["seconds"] for r in state.history)),
        "wall_s": time.monotonic() - t_start, **times,
    }
    c = state.c
    if problem.palette is not None and state.pidx is not None:
        c = np.asarray(problem.palette, np.float64)[state.pidx]
    stats["segments"] = len(segments)
    return Outcome(state.h, c, tuple(segments), state.pidx, state.history, stats, False)
