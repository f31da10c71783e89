"""Building blocks of the optimisation schedule, shared by the whole-grid optimiser (``run``)
and the tile solves (``tiled``): rays of every view, the sharpness schedule, repeating units,
coarse targets, layer quantisation and the side segment length."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..model.problem import Problem, ViewTarget
from ..render.rays import ViewRays, trace_view
from .options import Options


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
        views.append(v.with_pixels(mean, asum / (tx * ty)))
    return replace(problem, grid=unit, views=tuple(views), repeat=None), True


def trace_all(problem: Problem, grid, s: int, periodic: bool, shift=None) -> list[ViewRays]:
    """Rays of every view on a grid, at each target's sample grid."""
    return [
        trace_view(grid, v.azimuth, v.elevation, problem.h_max, v.rgb.shape[0], v.rgb.shape[1], s, periodic,
                   shift=shift)
        for v in problem.views
    ]


def k_schedule(opts: Options, problem: Problem, w: float) -> list[float]:
    """Geometric Heaviside widths in mm, from ``k_start`` to ``k_end`` (both in units of the
    bar's offset span w * tan(el)), or ending at ``k_mm`` millimetres when that is given."""
    tan_max = max(math.tan(math.radians(min(v.elevation, 89.0))) for v in problem.views)
    scale = w * max(tan_max, 0.05)
    n = max(opts.phases, 1)
    k0 = opts.k_start * scale
    k1 = float(opts.k_mm) if opts.k_mm else opts.k_end * scale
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
        out.append(v.with_pixels(rgb, asum / (f * f)))
    return out


def segment_length(problem: Problem, segment_mm: float | None = None) -> float:
    """Side segment length, mm: ``segment_mm`` if given, else half the height a pixel's
    footprint spans on a side face at the lowest view (w tan(el) / 2: finer pieces cannot be
    told apart within a pixel, and coarser ones hold up better across the cone), never below
    the printer's resolution and rounded up to whole layers if there are layers."""
    printable = problem.min_feature_mm
    if segment_mm is None:
        tans = [math.tan(math.radians(v.elevation)) for v in problem.views if v.elevation < 90]
        segment_mm = problem.grid.w * min(tans) / 2 if tans else printable
    length = max(printable, float(segment_mm))
    if problem.layer_mm:
        return problem.layer_mm * math.ceil(length / problem.layer_mm - 1e-9)
    return length


#: where the side segment grid starts, as a fraction of its length (segment_phase)
SEGMENT_PHASE = 0.381966


def segment_phase(problem: Problem, length: float) -> float:
    """Where the side segment grid starts above the anchor plane, mm.

    With the default length w tan(el) / 2, a grid starting at z = 0 puts every other boundary
    exactly where the rays through pixel-row centres meet the sides at that elevation
    (z = (n + 1/2) w tan(el)): a measure-zero line for the area figure, but a whole row of
    samples of any regular lattice with an odd count per pixel (a 3 x 3 or 9 x 9
    supersampler) lands on it and takes whichever colour its rounding picks.  Starting the
    grid at 0.382 of a length (1 - 1/golden ratio, far from every small fraction) keeps the
    boundaries clear of all lattice rows; on a layer grid the start is a whole layer."""
    phase = SEGMENT_PHASE * length
    if problem.layer_mm:
        return problem.layer_mm * round(phase / problem.layer_mm)
    return phase


def quantize(h: np.ndarray, layer: float, h_min: float, h_max: float) -> np.ndarray:
    """Heights rounded to multiples of the layer height, kept inside [h_min, h_max]."""
    lo = math.ceil(h_min / layer - 1e-9) * layer
    hi = math.floor(h_max / layer + 1e-9) * layer
    return np.clip(np.round(h / layer) * layer, lo, hi)
