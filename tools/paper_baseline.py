"""The paper's own method (Perroni-Scharf & Rusinkiewicz 2023), re-implemented as the baseline.

What the issue's target numbers refer to: Adam on the smooth renderer with a fixed tanh
Heaviside of width k = 0.1 mm, optionally with the paper's three techniques, each switchable:

- coarse-to-fine: start on an 8 x 8 grid and split every bar into 2 x 2 up to the final grid
  (compiler.optimize.init.level_shapes), the step budget split evenly over the levels;
- block coordinate descent: heights and colours are two parameter groups with an Adam state
  each (as two PyTorch optimisers would be), stepped alternately in blocks of
  ``steps_per_level // 10`` steps, so each level has 5 height blocks and 5 colour blocks;
- simulated annealing (paper Algorithm 1) of the heights after the last level, using
  compiler.optimize.anneal.anneal_heights (T_max 3, T_min 0.5, cooling 0.99), one sweep
  per 200 steps of budget.

Why compose ``Objective`` + Adam here instead of calling ``compiler.optimize.optimize`` with
options: ``optimize`` always ends with our exact least-squares colour step (and restarts Adam
at every block), neither of which the paper has.  Here the colours are the ones Adam found;
the one place where our machinery is stronger than the paper's is annealing, whose library
version re-fits the colours exactly after each pass (so "all techniques" is, if anything, a
stronger baseline than the paper's).  Adam's step is ``lr * (bound span)`` per parameter
(heights span h_max - h_min mm, colours 1), with ``lr`` = 0.05: the best mean of
{0.005, 0.01, 0.02, 0.05} on black/white and random/stripes at 1000 steps, all techniques
(exact MSE 0.079/0.038, 0.061/0.037, 0.077/0.034, 0.061/0.035 respectively; measured
2026-12-14).  Rays: 2 x 2 per pixel, as our optimiser uses; quality is always measured
by the caller with the exact renderer.

Everything is a deterministic function of the arguments (``seed`` feeds one Generator).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from compiler.model.problem import Problem
from compiler.optimize.anneal import anneal_heights
from compiler.optimize.init import initial_heights, level_shapes, upsample
from compiler.optimize.objective import Objective
from compiler.optimize.schedule import trace_all

K_MM = 0.1
LR = 0.05


@dataclass
class Baseline:
    """Result of one paper-method run (the fields experiments.py reads from an Outcome too)."""

    heights: np.ndarray
    colors: np.ndarray
    stats: dict = field(default_factory=dict)
    segments: tuple = ()


def _adam_level(obj: Objective, h: np.ndarray, c: np.ndarray, steps: int, bcd: bool, lr: float):
    """``steps`` Adam steps on (h, c); with ``bcd`` alternate height and colour blocks."""
    n = h.size
    x = obj.pack(h, c)
    lo = np.array([b[0] for b in obj.bounds()])
    hi = np.array([b[1] for b in obj.bounds()])
    step = lr * (hi - lo)
    m = np.zeros_like(x)
    v = np.zeros_like(x)
    t = np.zeros(2)  # Adam step count per group (heights, colours)
    b1, b2, eps = 0.9, 0.999, 1e-12
    groups = [slice(0, n), slice(n, x.size)]
    block = max(1, steps // 10)
    best = (math.inf, x.copy())
    for it in range(steps):
        f, g = obj(x)
        if f < best[0]:
            best = (f, x.copy())
        active = [(it // block) % 2] if bcd else [0, 1]
        for gi in active:
            s = groups[gi]
            t[gi] += 1
            m[s] = b1 * m[s] + (1 - b1) * g[s]
            v[s] = b2 * v[s] + (1 - b2) * g[s] * g[s]
            mh = m[s] / (1 - b1 ** t[gi])
            vh = v[s] / (1 - b2 ** t[gi])
            x[s] = np.clip(x[s] - step[s] * mh / (np.sqrt(vh) + eps), lo[s], hi[s])
    f, _ = obj(x)
    if f < best[0]:
        best = (f, x.copy())
    h, c = obj.unpack(best[1])
    return h.copy(), c.copy()


def paper_method(
    problem: Problem,
    steps: int,
    *,
    coarse_to_fine: bool = True,
    block_coordinate: bool = True,
    anneal: bool = True,
    init: str = "flat",
    k_mm: float = K_MM,
    lr: float = LR,
    seed: int = 0,
    lam_barrier: float = 0.0,
    lam_neighbour: float = 0.0,
) -> Baseline:
    """Heights and colours by the paper's method; ``stats`` has nfev, wall time, levels."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    g = problem.grid
    weights = np.array([v.weight for v in problem.views], np.float64)
    weights = weights / weights.sum()
    targets = list(problem.views)
    shapes = level_shapes(g.nx, g.ny, 8) if coarse_to_fine else [(g.nx, g.ny)]
    per_level = max(1, steps // len(shapes))
    nx0, ny0 = shapes[0]
    h = initial_heights(init, (ny0, nx0), problem.h_min, problem.h_max, rng)
    c = np.full((ny0, nx0, 3), 0.5)
    nfev = 0
    for li, (nx, ny) in enumerate(shapes):
        if li > 0:
            fy, fx = ny // shapes[li - 1][1], nx // shapes[li - 1][0]
            h, c = upsample(h, fy, fx), upsample(c, fy, fx)
        grid = g.with_bars(nx, ny)
        rays = trace_all(replace(problem, grid=grid), grid, 2, False)
        obj = Objective(grid, rays, targets, weights, problem.h_min, problem.h_max, k_mm, "tanh",
                        lam_barrier=lam_barrier, lam_neighbour=lam_neighbour, rng=rng)
        h, c = _adam_level(obj, h, c, per_level, block_coordinate, lr)
        nfev += obj.nfev
    proposals = 0
    if anneal:
        fine = trace_all(problem, g, 4, False)
        h, c, ann = anneal_heights(h, c, fine, targets, weights, problem.h_min, problem.h_max, rng,
                                   sweeps=max(1, steps // 200))
        proposals = ann["proposals"]
    stats = {"nfev": nfev, "anneal_proposals": proposals, "levels": [list(s) for s in shapes],
             "wall_s": time.perf_counter() - t0}
    return Baseline(h, np.clip(c, 0.0, 1.0), stats)
