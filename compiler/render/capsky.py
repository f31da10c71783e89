"""Overcast-sky irradiance (viewing.md section 4) of capped surfaces' faces, for any normal.

``face_normals`` gives every face id of every bar its outward unit normal (walls and flat tops
geometry.FACE_*, cap faces from their planes).  ``unoccluded_irradiance`` is the sky's
irradiance of a face with nothing around it, with the quadrature of render/sky.py (the
independent checker's 48 directions): (1 + cos t) / 2 for a face tilted by t, up to the
quadrature; the lit figure computed with it is an upper bound of the true one.

``irradiance_capped`` is viewing.md's E(x) with self-occlusion: per hit point and per sky
direction w with n . w > 0, the shadow ray x + t w (t > 0) is blocked when it passes through
another bar's column (render/capped.py's Cyrus-Beck clipping of the columns that
rays.trace_rays lists for a ray rising from the point's plate position: a superset of those
the shadow ray, which starts higher, can meet).  A column is convex and the ray leaves its own
column through the face it starts on, so no point needs nudging; an interval shorter than
``SHADOW_EPS`` mm along the ray (an edge graze, or the own column's rounding) does not block.
The sky's directions and weights are render/sky.py's, so with cap height 0 this is
sky.irradiance of the same points.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..model.surface import FACE_NORMALS
from .capped import clip_intervals
from .rays import trace_rays
from .sampling import RaySet
from .sky import SKY_N, sky_directions

#: a shadow ray's interval inside a column shorter than this (mm) does not block it
SHADOW_EPS = 1e-9
#: shadow rays per block
SHADOW_BLOCK = 1 << 14


def face_normals(surface: Any) -> np.ndarray:
    """(ny * nx, n_kinds, 3) outward unit normal of every face id of every bar."""
    n_kinds = surface.face_table().shape[1]
    n = surface.grid.nx * surface.grid.ny
    out = np.zeros((n, n_kinds, 3))
    for k, v in FACE_NORMALS.items():
        out[:, k] = v
    planes = surface.planes()
    kinds = surface.plane_kinds().astype(np.int64)
    for p in range(planes.shape[1]):
        v = np.stack([-planes[:, p, 0], -planes[:, p, 1], np.ones(n)], axis=1)
        out[np.arange(n), kinds[:, p]] = v / np.linalg.norm(v, axis=1, keepdims=True)
    return out


def unoccluded_irradiance(normals: np.ndarray, n_dirs: int = SKY_N) -> np.ndarray:
    """Normalised irradiance (...,) of faces with outward normals (..., 3), nothing occluding."""
    dirs, wts = sky_directions(n_dirs)
    return np.maximum(normals @ dirs.T, 0.0) @ wts


def lit_unoccluded(surface: Any, hits: Any) -> np.ndarray:
    """Irradiance (N,) of every hit (render.capped.render_capped's ``lit``), no self-occlusion."""
    e = unoccluded_irradiance(face_normals(surface))
    return e[hits.cell, hits.face.astype(np.int64)]


def irradiance_capped(surface: Any, cell: np.ndarray, face: np.ndarray, x: np.ndarray,
                      y: np.ndarray, z: np.ndarray, n_dirs: int = SKY_N) -> np.ndarray:
    """Normalised irradiance E (N,) of points on a capped surface, with self-occlusion.

    Parameters
    ----------
    surface : a capped surface (model/caps.py: planes, plane_kinds, face_table, heights, cap).
    cell : (N,) int, flat bar index r * nx + c of the face each point lies on.
    face : (N,) int, its face id (geometry.FACE_* or caps.CAP_FACE0 + k).
    x, y : (N,) float64, plate coordinates of the points, mm.
    z : (N,) float64, mm above the anchor plane.
    """
    g = surface.grid
    x, y, z = (np.asarray(a, np.float64) for a in (x, y, z))
    normal = face_normals(surface)[np.asarray(cell, np.int64), np.asarray(face, np.int64)]
    dirs, wts = sky_directions(n_dirs)
    cos = normal @ dirs.T  # (N, n_dirs)
    pt, dk = np.nonzero(cos > 0)
    run = np.hypot(dirs[:, 0], dirs[:, 1])  # > 0: the spiral never reaches the zenith
    h_top = float(np.max(surface.heights + surface.cap))
    lit = np.zeros(pt.size, bool)
    for b0 in range(0, pt.size, SHADOW_BLOCK):
        i, k = pt[b0:b0 + SHADOW_BLOCK], dk[b0:b0 + SHADOW_BLOCK]
        ux, uy, tan = dirs[k, 0] / run[k], dirs[k, 1] / run[k], dirs[k, 2] / run[k]
        listed = trace_rays(g, RaySet(1, i.size, 1, x[i], y[i], ux, uy, tan), h_top).cell
        t0 = z[i] / dirs[k, 2]  # the point, along the ray from its foot on the anchor plane
        foot = RaySet(1, i.size, 1, x[i] - t0 * dirs[k, 0], y[i] - t0 * dirs[k, 1], ux, uy, tan)
        t_near, t_far, _ = clip_intervals(surface, foot, listed)
        blocked = t_far - np.maximum(t_near, t0[:, None]) > SHADOW_EPS
        lit[b0:b0 + SHADOW_BLOCK] = ~blocked.any(axis=1)
    contrib = np.where(lit, wts[dk] * cos[pt, dk], 0.0)
    return np.bincount(pt, weights=contrib, minlength=len(x))


def lit_occluded(surface: Any, hits: Any) -> np.ndarray:
    """Irradiance (N,) of every hit with self-occlusion (render.capped.render_capped's ``lit``)."""
    return irradiance_capped(surface, hits.cell, hits.face, hits.x, hits.y, hits.z)
