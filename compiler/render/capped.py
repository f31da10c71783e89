"""Exact (hard-visibility) renderer for capped bars (model/caps.py; issue 22).

Each bar's column is convex: geometry.md's box cut by its cap planes z <= a x + b y + c.  A ray
p + t d (p on the anchor plane, d towards the viewer, |d| = 1) meets a column on one interval
[t_near, t_far] (Cyrus-Beck clipping against the four walls, the anchor plane and the cap
planes), and coming from the viewer it first meets the column with the largest t_far; the
constraint that bounds t_far is the face it hits (a wall, the flat top or a cap face).  The
candidate columns of a ray are the cells rays.trace_rays lists for it (the paper's slice, with
the reach of the tallest cap), so the rays and anchors are those of the exact bar renderer
(sampling.sample_rays); with every cap of height 0 the hits are today's (render/exact.py).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..model.color import srgb_decode, srgb_encode
from ..model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY
from .exact import Hits
from .rays import trace_rays
from .sampling import RaySet, sample_rays

#: an intersection interval shorter than this (mm along the ray) is a graze, not a hit
GRAZE = 1e-12
#: rays per block
BLOCK_RAYS = 1 << 15


def ray_dirs(rays: RaySet) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit directions (dx, dy, dz) (N,) towards the viewer of a RaySet."""
    tan = np.asarray(rays.tan_el, np.float64)
    vertical = np.isinf(tan)
    ce = np.where(vertical, 0.0, 1.0 / np.sqrt(1.0 + np.where(vertical, 0.0, tan) ** 2))
    se = np.where(vertical, 1.0, np.where(vertical, 0.0, tan) * ce)
    return rays.ux * ce, rays.uy * ce, se


def _slab(p: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit t of the ray against lo <= p + t d <= hi, per (ray, slot)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (lo - p[:, None]) / d[:, None]
        t1 = (hi - p[:, None]) / d[:, None]
    flat = d[:, None] == 0.0
    inside = (lo <= p[:, None]) & (p[:, None] <= hi)
    near = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(t0, t1))
    far = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(t0, t1))
    return near, far


def clip_columns(surface: Any, rays: RaySet, cell: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(t_far (N, K), face id (N, K)) of each ray against each listed column; t_far is -inf
    where the ray misses the column (or the slot is the sentinel)."""
    t_near, t_far, face_id = clip_intervals(surface, rays, cell)
    hit = t_far - t_near > GRAZE
    return np.where(hit, t_far, -np.inf), face_id


def clip_intervals(surface: Any, rays: RaySet, cell: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_near, t_far, face id of t_far) (N, K) of each ray p + t d (t >= 0 from the anchor
    plane) against each listed column (Cyrus-Beck); the ray is inside the column for t in
    [t_near, t_far] when t_near < t_far.  Sentinel slots have t_near = inf, t_far = -inf."""
    g = surface.grid
    n = g.nx * g.ny
    dx, dy, dz = ray_dirs(rays)
    valid = cell < n
    cs = np.where(valid, cell, 0)
    r, c = cs // g.nx, cs % g.nx
    w = g.w
    nx_, fx = _slab(rays.px, dx, c * w, (c + 1) * w)
    ny_, fy = _slab(rays.py, dy, g.size_y - (r + 1) * w, g.size_y - r * w)
    t_near = np.maximum(np.maximum(nx_, ny_), 0.0)
    far = [fx, fy]
    face = [np.where(dx > 0, FACE_PX, FACE_NX)[:, None] + 0 * cs,
            np.where(dy > 0, FACE_PY, FACE_NY)[:, None] + 0 * cs]
    planes = surface.planes()[cs]  # (N, K, P, 3)
    kinds = surface.plane_kinds()[cs]  # (N, K, P)
    for k in range(planes.shape[2]):
        a, b, c0 = planes[..., k, 0], planes[..., k, 1], planes[..., k, 2]
        m = a * rays.px[:, None] + b * rays.py[:, None] + c0 - g.base  # >= 0: anchor below
        slope = a * dx[:, None] + b * dy[:, None] - dz[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -m / slope
        down = slope < 0  # the ray rises above the plane: an exit bound (a face it enters by)
        far.append(np.where(down, t, np.where((slope == 0) & (m < 0), -np.inf, np.inf)))
        t_near = np.maximum(t_near, np.where(slope > 0, t, np.where((slope == 0) & (m < 0),
                                                                     np.inf, -np.inf)))
        face.append(kinds[..., k])
    far_all = np.stack(far)
    which = np.argmin(far_all, axis=0)
    t_far = np.take_along_axis(far_all, which[None], 0)[0]
    face_id = np.take_along_axis(np.stack(face).astype(np.int8), which[None], 0)[0]
    return np.where(valid, t_near, np.inf), np.where(valid, t_far, -np.inf), face_id


def trace_capped(surface: Any, rays: RaySet) -> Hits:
    """What every ray meets first coming from the viewer: cell, face id (geometry.FACE_* or
    caps.CAP_FACE0 + k), z above the anchor plane and plate x, y of the hit point."""
    h_top = float(np.max(surface.heights + surface.cap))
    vr = trace_rays(surface.grid, rays, h_top)
    t_far, face = clip_columns(surface, rays, vr.cell)
    best = np.argmax(t_far, axis=1)
    rows = np.arange(t_far.shape[0])
    t = t_far[rows, best]
    assert np.all(np.isfinite(t)), "a ray met no bar"
    dx, dy, dz = ray_dirs(rays)
    return Hits(cell=vr.cell[rows, best].astype(np.int64), face=face[rows, best], z=t * dz,
                x=rays.px + t * dx, y=rays.py + t * dy)


def shade_capped(surface: Any, hits: Hits) -> np.ndarray:
    """sRGB (N, 3) of every hit: the colour of the face it lies on."""
    return surface.face_table()[hits.cell, hits.face.astype(np.int64)]


def render_capped(surface: Any, azimuth: float, elevation: float, height: int, width: int,
                  s: int, distance_mm: float = math.inf, rng: np.random.Generator | None = None,
                  shift: tuple[float, float] | None = None, lit: Any = None) -> np.ndarray:
    """Image (height, width, 3) sRGB of a capped surface: each pixel the mean of its s x s
    rays (sampling.sample_rays: jittered by ``rng``, else the lattice moved by ``shift``).
    ``lit``, if given, is a function (surface, hits) -> irradiance (N,) applied in linear
    light (the lit figure)."""
    step = max(1, BLOCK_RAYS // max(1, width * s * s))
    out = np.empty((height, width, 3))
    for i0 in range(0, height, step):
        i1 = min(height, i0 + step)
        rays = sample_rays(surface.grid, azimuth, elevation, height, width, s, distance_mm, rng,
                           rows=(i0, i1), shift=shift)
        hits = trace_capped(surface, rays)
        rgb = shade_capped(surface, hits)
        if lit is not None:
            rgb = srgb_encode(srgb_decode(rgb) * lit(surface, hits)[:, None])
        out[i0:i1] = rgb.reshape(i1 - i0, width, s * s, 3).mean(axis=2)
    return out


def face_coverage(surface: Any, azimuth: float, elevation: float, height: int, width: int,
                  s: int, distance_mm: float = math.inf, rng: np.random.Generator | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(pixel (M,), hit (cell * n_kinds + face) (M,)) of every sample ray, M = H W s^2: the
    geometry of a linear colour fit (each sample weighs 1 / s^2 in its pixel)."""
    rays = sample_rays(surface.grid, azimuth, elevation, height, width, s, distance_mm, rng)
    hits = trace_capped(surface, rays)
    n_kinds = surface.face_table().shape[1]
    pixel = np.repeat(np.arange(height * width), s * s)
    return pixel, hits.cell * n_kinds + hits.face.astype(np.int64)
