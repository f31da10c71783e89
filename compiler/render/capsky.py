"""Overcast-sky irradiance (viewing.md section 4) of capped surfaces' faces, for any normal.

``face_normals`` gives every face id of every bar its outward unit normal (walls and flat tops
geometry.FACE_*, cap faces from their planes).  ``unoccluded_irradiance`` is the sky's
irradiance of a face with nothing around it, with the quadrature of render/sky.py (the
independent checker's 48 directions): (1 + cos t) / 2 for a face tilted by t, up to the
quadrature.  Self-occlusion (other columns hiding part of the sky) is NOT included yet: the
lit figure computed with it is an upper bound of the true one.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..model.surface import FACE_NORMALS
from .sky import SKY_N, sky_directions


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
