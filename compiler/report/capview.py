"""The report's 3D viewer for capped designs (``Design.caps``, issue 22): what viewer.js draws.

The build passes the capped mesh (mesh.capped, the mesh every output draws; the report may
not import the mesher).  viewer.js reads runs of triangles, each with one colour, vertices on a lattice of ``unit`` mm
in x and y (uint16) with z as float32, and the sky's irradiance per vertex (report/viewer.py's
``pack`` layout).  For a capped design the triangles are the capped mesh's (mesh.capped, the
mesh every output draws), one run per face of one cell (a cap face, a wall, the base's bottom
or outer walls: the same cell, face id, colour and plane) so that each face has its own
vertices (colour and sky belong to a face); runs above RUN_TRIANGLES triangles are cut.  The
lattice is w / 2^m, the finest that keeps the plate's far corner below 2^16 units, so the
bars' edges and the ridge lines are on it exactly and a profile crossing moves by at most
half a unit (under a micron at 1.5 mm bars).  The sky is render/capsky.irradiance_capped
(viewing.md's E with self-occlusion, for the face's own normal), at every vertex moved INSET
bar widths towards its run's centroid; points below the anchor plane (the base) get 0.5, as
the bars' viewer gives the base walls.
"""

from __future__ import annotations

import base64
import math
from typing import Any

import numpy as np

from ..model.color import rgb8
from ..model.design import Design
from ..model.surface import surface_of

#: triangles of one run at most (its vertices stay below 2^16)
RUN_TRIANGLES = 20000
#: sky points are moved this fraction of a bar width towards their run's centroid
INSET = 1e-4


def _runs(cell: np.ndarray, face: np.ndarray, rgb: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Run number (T,) of every triangle: (cell, face id, colour, plane normal) groups, cut
    into pieces of RUN_TRIANGLES, numbered in order of their first triangle."""
    key = np.concatenate([cell[:, None], face[:, None], rgb.astype(np.int64),
                          np.rint(normal * 1e6).astype(np.int64)], axis=1)
    _, first, group = np.unique(key, axis=0, return_index=True, return_inverse=True)
    group = np.argsort(np.argsort(first))[group.ravel()]  # renumbered by first triangle
    order = np.argsort(group, kind="stable")
    rank = np.empty(group.size, np.int64)
    starts = np.searchsorted(group[order], np.arange(group.max() + 1))
    rank[order] = np.arange(group.size) - starts[group[order]]
    piece = np.stack([group, rank // RUN_TRIANGLES], axis=1)
    _, run = np.unique(piece, axis=0, return_inverse=True)
    return run.ravel()


def _cells_and_faces(design: Design, v: np.ndarray, f: np.ndarray, n: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(cell, face id) (T,) of every triangle: the column just inside it (its centroid moved a
    hair against its normal; -1 below the anchor plane: the base) and that column's face with
    the triangle's normal (render/capsky.face_normals)."""
    from ..render.capsky import face_normals

    g = design.grid
    inner = v[f].mean(axis=1) - 1e-6 * g.w * n
    c = np.clip(np.floor(inner[:, 0] / g.w), 0, g.nx - 1).astype(np.int64)
    r = np.clip(np.floor((g.size_y - inner[:, 1]) / g.w), 0, g.ny - 1).astype(np.int64)
    cell = r * g.nx + c
    table = face_normals(surface_of(design))[cell]  # (T, kinds, 3)
    face = np.argmax(np.einsum("tkj,tj->tk", table, n), axis=1)
    return np.where(inner[:, 2] > g.base, cell, -1), np.where(inner[:, 2] > g.base, face, -1)


def capped_geometry(design: Design, mesh: Any) -> dict[str, Any]:
    """Runs of ``mesh`` (the build's capped mesh: vertices, outward faces, face_colors):
    ``run_of_vertex`` (V,), ``xyz`` (V, 3) mm, ``cell``/``face`` (V,) of each vertex's face,
    ``triangles`` (T, 3) viewer vertex ids (outward), ``color`` (R, 3) uint8, ``unit`` (mm)."""
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64)
    rgb = rgb8(mesh.face_colors)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    cell, face = _cells_and_faces(design, v, f, n)
    run = _runs(cell, face, rgb, n)
    order = np.argsort(run, kind="stable")
    run, f, cell, face, rgb = run[order], f[order], cell[order], face[order], rgb[order]
    # a vertex per (run, mesh vertex): sorted by run, so the vertices come run by run
    keys = np.stack([np.repeat(run, 3), f.ravel()], axis=1)
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    g = design.grid
    m = math.floor(math.log2(65535 / max(g.nx, g.ny)))
    firsts = np.searchsorted(run, np.arange(run.max() + 1))
    return {"run_of_vertex": uniq[:, 0], "xyz": v[uniq[:, 1]], "triangles": inv.reshape(-1, 3),
            "cell": cell[firsts][uniq[:, 0]], "face": face[firsts][uniq[:, 0]],
            "color": rgb[firsts], "unit": g.w / 2.0 ** m}


def capped_sky(design: Design, geo: dict[str, Any]) -> np.ndarray:
    """Irradiance E (V,) in [0, 1] at every vertex of ``geo`` (module docstring)."""
    from ..render.capsky import irradiance_capped

    g = design.grid
    xyz, run = geo["xyz"], geo["run_of_vertex"]
    count = np.bincount(run)
    centre = np.stack([np.bincount(run, weights=xyz[:, k]) / count for k in range(3)], axis=1)
    step = centre[run] - xyz
    dist = np.linalg.norm(step, axis=1, keepdims=True)
    p = xyz + np.where(dist > 0, step / np.maximum(dist, 1e-300), 0.0) * np.minimum(dist, INSET * g.w)
    cell, face = geo["cell"], geo["face"]
    inside = (cell >= 0) & (p[:, 2] > g.base)
    e = np.full(len(p), 0.5)
    if inside.any():
        e[inside] = irradiance_capped(surface_of(design), cell[inside], face[inside], p[inside, 0],
                                      p[inside, 1], p[inside, 2] - g.base)
    return np.clip(e, 0.0, 1.0)


def _b64(a: np.ndarray, dtype: str) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype).tobytes()).decode("ascii")


def pack_capped(geo: dict[str, Any]) -> dict[str, Any]:
    """``geo`` in viewer.pack's layout (base64 fields ``runs``, ``color``, ``xy``, ``z``, ``tri``)
    and its counts (``quads``: runs, ``vertices``, ``triangles``, ``unit``)."""
    run, tri = geo["run_of_vertex"], geo["triangles"]
    starts = np.searchsorted(run, np.arange(run.max() + 1))
    n_v = np.bincount(run)
    n_t = np.bincount(run[tri[:, 0]], minlength=n_v.size)
    local = tri - starts[run[tri[:, 0]]][:, None]
    xy = np.rint(geo["xyz"][:, :2] / geo["unit"])
    assert n_v.max() < 1 << 16 and n_t.max() < 1 << 16 and xy.max() < 1 << 16 and xy.min() >= 0
    return {"quads": int(n_v.size), "runs": _b64(np.stack([n_v, n_t], axis=1), "<u2"),
            "color": _b64(geo["color"], "u1"), "xy": _b64(xy, "<u2"), "z": _b64(geo["xyz"][:, 2], "<f4"),
            "tri": _b64(local, "<u2"), "vertices": int(run.size), "triangles": int(tri.shape[0]),
            "unit": float(geo["unit"])}
