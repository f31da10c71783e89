"""Slow, obviously-correct reference: the first triangle of a mesh each ray meets.

One Python loop over rays; for each ray, the Moller-Trumbore test against every triangle of
the mesh at once.  The ray p + t d (p on the anchor plane, d towards the viewer) meets the
surface first, coming from the viewer, at its intersection with the largest t.  Nothing here
knows bars, caps or cells: it reads vertices and triangles only (a mesh written by
compiler/mesh/capped.py or any other), so tests compare two independent readings of the same
surface.
"""

from __future__ import annotations

import numpy as np

#: determinants below this are rays parallel to a triangle
PARALLEL = 1e-14


def first_triangles(vertices: np.ndarray, faces: np.ndarray, origins: np.ndarray,
                    dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per ray, the triangle met at the largest t > 0 and that t.

    Parameters
    ----------
    vertices : (V, 3) float64 mm.  faces : (F, 3) int.
    origins : (N, 3) ray starts.  dirs : (N, 3) ray directions.

    Returns
    -------
    tri : (N,) int64 triangle index (-1: no hit).  t : (N,) float64.
    """
    v0 = vertices[faces[:, 0]]
    e1 = vertices[faces[:, 1]] - v0
    e2 = vertices[faces[:, 2]] - v0
    tri = np.full(len(origins), -1, np.int64)
    tt = np.full(len(origins), -np.inf)
    for n in range(len(origins)):
        o, d = origins[n], dirs[n]
        pv = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, pv)
        ok = np.abs(det) > PARALLEL
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tv = o - v0
        u = np.einsum("ij,ij->i", tv, pv) * inv
        qv = np.cross(tv, e1)
        v = (qv @ d) * inv
        t = np.einsum("ij,ij->i", e2, qv) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        if hit.any():
            k = int(np.argmax(np.where(hit, t, -np.inf)))
            tri[n], tt[n] = k, t[k]
    return tri, tt
