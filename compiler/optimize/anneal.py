"""Simulated annealing of heights under the exact (hard-visibility) loss: paper Algorithm 1.

State: heights with colours held fixed during a sweep and re-fitted exactly (colors.py)
after it.  RANDOM_NEIGHBOUR changes one bar's height: to a uniform draw in [h_min, h_max],
to one of the bounds, or by a Gaussian step of 15% of the span (each with probability 1/3).
Its effect is evaluated incrementally: only the rays whose slice contains that bar are
re-traced (an inverted index per view), so a proposal costs O(rays through one bar).

Energy scale: E = 10 * n_bars * MSE / MSE_start, so a move that worsens the total by one
average bar's share of the starting error costs 10 units; the paper's schedule (T from
T_max = 3 down to T_min = 0.5, T *= 0.99, 179 temperatures spread over the sweeps) then
accepts such a move with probability e^(-10/3) = 3.6% at first and 2e-9 at the end.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from ..model.problem import ViewTarget
from ..render.rays import ViewRays
from .colors import color_step, exact_mse

T_MAX, T_MIN, COOLING = 3.0, 0.5, 0.99


class _ViewState:
    """Hit state of one view, updatable one bar at a time."""

    def __init__(self, h_ext: np.ndarray, c_flat: np.ndarray, rays: ViewRays, target: ViewTarget, wv: float):
        self.rays = rays
        self.ss = rays.s * rays.s
        n_rays, _ = rays.cell.shape
        hv = h_ext[rays.cell]
        self.hit = rays.cell[np.arange(n_rays), np.argmax(hv >= rays.off, axis=1)].astype(np.int64)
        self.ray_rgb = c_flat[self.hit]
        npx = n_rays // self.ss
        self.pix = self.ray_rgb.reshape(npx, self.ss, 3).mean(axis=1)
        self.t_rgb = target.rgb.reshape(-1, 3)
        wsum = float(target.alpha.sum())
        self.pw = target.alpha.ravel() * (wv / (3.0 * wsum) if wsum > 0 else 0.0)
        # inverted index: bar -> rays whose slice contains it
        valid = rays.cell != rays.n_cells
        ray_id = np.broadcast_to(np.arange(n_rays)[:, None], rays.cell.shape)[valid]
        key = np.unique(rays.cell[valid].astype(np.int64) * n_rays + ray_id)
        bars = key // n_rays
        self.rays_of = key % n_rays
        self.start = np.searchsorted(bars, np.arange(rays.n_cells + 1))

    def delta(self, h_ext: np.ndarray, c_flat: np.ndarray, bar: int) -> tuple[float, tuple]:
        """Energy change (weighted MSE) if h_ext (already modified at bar) were accepted."""
        r = self.rays_of[self.start[bar] : self.start[bar + 1]]
        if r.size == 0:
            return 0.0, (r, None, None, None)
        cells = self.rays.cell[r]
        hit = cells[np.arange(r.size), np.argmax(h_ext[cells] >= self.rays.off[r], axis=1)].astype(np.int64)
        changed = hit != self.hit[r]
        if not changed.any():
            return 0.0, (r[:0], None, None, None)
        r, hit = r[changed], hit[changed]
        d_rgb = c_flat[hit] - self.ray_rgb[r]
        px = r // self.ss
        upx, inv = np.unique(px, return_inverse=True)
        dp = np.zeros((upx.size, 3))
        np.add.at(dp, inv, d_rgb / self.ss)
        old = self.pix[upx]
        new = old + dp
        t = self.t_rgb[upx]
        de = float((self.pw[upx] * (((new - t) ** 2).sum(axis=1) - ((old - t) ** 2).sum(axis=1))).sum())
        return de, (r, hit, upx, new)

    def accept(self, c_flat: np.ndarray, change: tuple) -> None:
        """Apply a change returned by delta()."""
        r, hit, upx, new = change
        if hit is None or r.size == 0:
            return
        self.hit[r] = hit
        self.ray_rgb[r] = c_flat[hit]
        self.pix[upx] = new


def _proposal(kind: int, old: float, u: float, step: float, h_min: float, h_max: float) -> float:
    """RANDOM_NEIGHBOUR's new height: uniform (kind 0), a bound (1) or a Gaussian step (2)."""
    if kind == 0:
        return h_min + u * (h_max - h_min)
    if kind == 1:
        return h_min if u < 0.5 else h_max
    return min(max(old + step, h_min), h_max)


def anneal_heights(
    heights: np.ndarray,
    colors: np.ndarray,
    rays_list: list[ViewRays],
    targets: list[ViewTarget],
    weights: np.ndarray,
    h_min: float,
    h_max: float,
    rng: np.random.Generator,
    sweeps: int = 4,
    deadline: float = math.inf,
    palette: np.ndarray | None = None,
    free: np.ndarray | None = None,
    recolor: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Anneal heights; returns (heights, colours, stats) of the best state seen.

    ``free`` (flat bar indices) restricts the proposals to those bars (tiles anneal their core
    with the halo pinned); ``recolor(h, c) -> c`` replaces the exact colour step run after every
    sweep (tiles keep their halo's colours).
    """
    def recolor_step(hh: np.ndarray, cc: np.ndarray) -> np.ndarray:
        if recolor is not None:
            return recolor(hh, cc)
        return color_step(hh, cc, rays_list, targets, weights, palette)[0]

    h = heights.copy()
    c = recolor_step(h, colors)
    free = np.arange(h.size) if free is None else np.asarray(free, np.int64)
    n = int(free.size)
    mse0 = exact_mse(h, c, rays_list, targets, weights)[0]
    best = (mse0, h.copy(), c.copy())
    if sweeps <= 0 or mse0 <= 0 or n == 0:
        return h, c, {"proposals": 0, "accepted": 0, "mse": mse0, "stopped": False}
    scale = 10.0 * n / mse0
    n_temps = math.ceil(math.log(T_MIN / T_MAX) / math.log(COOLING))
    per_temp = max(1, (sweeps * n) // n_temps)
    span = h_max - h_min
    proposals = accepted = 0
    stopped = False
    temp = T_MAX
    sweep_len = n
    while temp >= T_MIN and not stopped:
        h_ext = np.append(h.ravel(), -np.inf)
        c_flat = c.reshape(-1, 3)
        states = [_ViewState(h_ext, c_flat, r, t, w) for r, t, w in zip(rays_list, targets, weights, strict=True)]
        for _ in range(sweep_len // per_temp + 1):
            bars = free[rng.integers(0, n, per_temp)]
            kinds = rng.integers(0, 3, per_temp)
            u = rng.random(per_temp)
            g = rng.normal(0.0, 0.15 * span, per_temp)
            acc = rng.random(per_temp)
            for i in range(per_temp):
                b = int(bars[i])
                old = h_ext[b]
                h_ext[b] = _proposal(int(kinds[i]), float(old), float(u[i]), float(g[i]), h_min, h_max)
                changes = [s.delta(h_ext, c_flat, b) for s in states]
                de = sum(ch[0] for ch in changes) * scale
                proposals += 1
                if de <= 0 or acc[i] < math.exp(-de / temp):
                    accepted += 1
                    for s, ch in zip(states, changes, strict=True):
                        s.accept(c_flat, ch[1])
                else:
                    h_ext[b] = old
            temp *= COOLING
            if temp < T_MIN or time.monotonic() > deadline:
                stopped = time.monotonic() > deadline
                break
        h = h_ext[:-1].reshape(h.shape).copy()
        c = recolor_step(h, c)
        mse = exact_mse(h, c, rays_list, targets, weights)[0]
        if mse < best[0]:
            best = (mse, h.copy(), c.copy())
    return best[1], best[2], {"proposals": proposals, "accepted": accepted, "mse": best[0], "stopped": stopped}
