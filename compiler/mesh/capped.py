"""Capped bars (model/caps.py) -> one closed, outward-oriented 2-manifold triangle mesh.

The surface is a heightfield that is planar per cap face and may jump across cell edges.  Along
every cell edge the two columns' top profiles (``edge_profile``: polylines over the edge) are
merged into one list of breakpoints (both profiles' vertices and the points where they cross),
so the wall between them is a row of vertical quads (or triangles where the profiles meet)
and both cells' top faces carry the same vertices on that edge: no T-junctions.  The plate's
outer walls run from z = 0 to each cell's profile (the base colour below the anchor plane),
the bottom is one square per cell.  Vertices are welded by position, except at checkerboard
corners (two diagonal columns above the other two): there the corner line above the lower pair
is used by four walls, so each higher column gets its own copy of its vertices (as the bar
mesher does), keeping every edge shared by exactly two triangles.  Convex faces with extra
vertices on their edges are fanned from their centroid, so no triangle has zero area.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from ..model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY
from .build import Mesh

#: welding quantum, mm
QUANTUM = 1e-9
#: profile differences below this (mm) are the same height
SAME = 1e-9


def _merge(pa: list, pb: list) -> list[tuple[float, float, float]]:
    """(t, zA, zB) breakpoints of two polylines over [0, 1], with their crossings."""
    ts = sorted({t for t, _ in pa} | {t for t, _ in pb})
    ta, za = zip(*pa, strict=True)
    tb, zb = zip(*pb, strict=True)
    pts = [(t, float(np.interp(t, ta, za)), float(np.interp(t, tb, zb))) for t in ts]
    out = [pts[0]]
    for (t0, a0, b0), (t1, a1, b1) in itertools.pairwise(pts):
        d0, d1 = a0 - b0, a1 - b1
        if abs(d0) > SAME and abs(d1) > SAME and (d0 > 0) != (d1 > 0):
            f = d0 / (d0 - d1)
            tc = t0 + f * (t1 - t0)
            zc = a0 + f * (a1 - a0)
            out.append((tc, zc, zc))
        out.append((t1, a1, b1))
    return [(t, a, b if abs(a - b) > SAME else a) for t, a, b in out]


class _Builder:
    """Collects welded vertices and oriented triangles with colour, cell and face id."""

    def __init__(self) -> None:
        self.index: dict[tuple, int] = {}
        self.verts: list[tuple[float, float, float]] = []
        self.tris: list[tuple[int, int, int]] = []
        self.info: list[tuple[int, int, int]] = []  # (colour id, cell, face id)

    def vertex(self, p: tuple[float, float, float], tag: Any = None) -> int:
        key = (round(p[0] / QUANTUM), round(p[1] / QUANTUM), round(p[2] / QUANTUM), tag)
        i = self.index.get(key)
        if i is None:
            i = self.index[key] = len(self.verts)
            self.verts.append(p)
        return i

    def polygon(self, ids: list[int], normal: tuple[float, float, float], info: tuple[int, int, int],
                convex_corners: int) -> None:
        """Triangulate a planar convex polygon (vertex ids in order, either orientation) so its
        triangles face ``normal``; ``convex_corners`` = the number of its corners (a fan from
        a corner) or 0 (extra vertices on its edges: a fan from its centroid)."""
        pts = np.array([self.verts[i] for i in ids])
        if convex_corners and convex_corners == len(ids):
            tris = [(ids[0], ids[k], ids[k + 1]) for k in range(1, len(ids) - 1)]
        else:
            centre = self.vertex(tuple(pts.mean(axis=0)), tag=("centre", len(self.verts)))
            tris = [(centre, ids[k], ids[(k + 1) % len(ids)]) for k in range(len(ids))]
        for a, b, c in tris:
            va, vb, vc = (np.array(self.verts[i]) for i in (a, b, c))
            if float(np.dot(np.cross(vb - va, vc - va), normal)) < 0:
                b, c = c, b
            self.tris.append((a, b, c))
            self.info.append(info)


def _edges(surf: Any) -> tuple[dict, dict]:
    """Merged profiles of every horizontal edge H(i, c) (y = size_y - i w, between cell
    (i - 1, c) north = A and (i, c) south = B) and vertical edge V(r, j) (x = j w, between
    (r, j - 1) west = A and (r, j) east = B); outside the plate a profile is z = 0."""
    ny, nx = surf.grid.shape
    ground = [(0.0, 0.0), (1.0, 0.0)]
    hed, ved = {}, {}
    for i in range(ny + 1):
        for c in range(nx):
            pa = surf.edge_profile(i - 1, c, FACE_NY) if i > 0 else ground
            pb = surf.edge_profile(i, c, FACE_PY) if i < ny else ground
            hed[i, c] = _merge(pa, pb)
    for r in range(ny):
        for j in range(nx + 1):
            pa = surf.edge_profile(r, j - 1, FACE_PX) if j > 0 else ground
            pb = surf.edge_profile(r, j, FACE_NX) if j < nx else ground
            ved[r, j] = _merge(pa, pb)
    return hed, ved


def _checkers(surf: Any) -> dict[tuple[int, int], tuple[set, float]]:
    """Interior grid corners (i, j) whose diagonal columns both stand above the other two:
    (the two higher cells, the lower of their heights)."""
    ny, nx = surf.grid.shape
    h = surf.heights
    out = {}
    for i in range(1, ny):
        for j in range(1, nx):
            nw, ne, se, sw = h[i - 1, j - 1], h[i - 1, j], h[i, j], h[i, j - 1]
            if min(nw, se) > max(ne, sw) + SAME:
                out[i, j] = ({(i - 1, j - 1), (i, j)}, surf.grid.base + min(nw, se))
            elif min(ne, sw) > max(nw, se) + SAME:
                out[i, j] = ({(i - 1, j), (i, j - 1)}, surf.grid.base + min(ne, sw))
    return out


def _levels(surf: Any) -> dict[tuple[int, int], list[float]]:
    """Grid corner (i, j) -> the heights (mm, absolute) of the columns around it, with 0 and
    the anchor plane on the plate's border: where walls meeting there have vertices."""
    g = surf.grid
    ny, nx = g.shape
    out = {}
    for i in range(ny + 1):
        for j in range(nx + 1):
            zs = {g.base + surf.heights[r, c] for r in (i - 1, i) for c in (j - 1, j)
                  if 0 <= r < ny and 0 <= c < nx}
            if i in (0, ny) or j in (0, nx):
                zs |= {0.0, g.base}
            out[i, j] = sorted(zs)
    return out


def capped_mesh(surf: Any) -> tuple[Mesh, np.ndarray, np.ndarray]:
    """Mesh of a capped surface (model.caps.Ridges or any shape with its interface).

    Returns
    -------
    mesh : Mesh, vertices (V, 3) mm, faces (F, 3) outward, face_colors (F, 3) sRGB,
        face_palette -1.
    cell : (F,) int64, flat bar index of each triangle (-1: the base below the anchor plane).
    face : (F,) int64, face id of each triangle (geometry.FACE_* or caps.CAP_FACE0 + k; -1
        for the base).
    """
    g = surf.grid
    ny, nx = g.shape
    w = g.w
    hed, ved = _edges(surf)
    checks = _checkers(surf)
    levels = _levels(surf)
    table = surf.face_table()
    b = _Builder()
    colours: list[np.ndarray] = []

    def colour(rgb: np.ndarray) -> int:
        colours.append(np.asarray(rgb, np.float64))
        return len(colours) - 1

    base_id = colour(np.asarray(surf.base_color))

    def tag(corner: tuple[int, int] | None, z: float, owner: tuple[int, int] | None) -> Any:
        chk = checks.get(corner) if corner is not None else None
        if chk and owner in chk[0] and z >= chk[1] - SAME:
            return owner
        return None

    ctx = (b, g, tag, levels, colour, table, base_id)

    for (i, c), lst in hed.items():
        y = g.size_y - i * w
        pts = [(c * w + t * w, y, za, zb) for t, za, zb in lst]
        cells = ((i - 1, c) if i > 0 else None, (i, c) if i < ny else None)
        _wall_row(ctx, pts, ((i, c), (i, c + 1)), cells, (FACE_NY, FACE_PY), (0.0, -1.0, 0.0))
    for (r, j), lst in ved.items():
        x = j * w
        y0 = g.size_y - (r + 1) * w
        pts = [(x, y0 + t * w, za, zb) for t, za, zb in lst]
        cells = ((r, j - 1) if j > 0 else None, (r, j) if j < nx else None)
        _wall_row(ctx, pts, ((r + 1, j), (r, j)), cells, (FACE_PX, FACE_NX), (1.0, 0.0, 0.0))
    for r in range(ny):
        for c in range(nx):
            _cell_faces(surf, b, hed, ved, r, c, tag, colour, table)
            _bottom(g, b, hed, ved, r, c, base_id)
    verts = np.array(b.verts, np.float64)
    faces = np.array(b.tris, np.int64)
    info = np.array(b.info, np.int64)
    rgb = np.array(colours)[info[:, 0]]
    mesh = Mesh(verts, faces, rgb, np.full(len(faces), -1, np.int64))
    return mesh, info[:, 1], info[:, 2]


def _wall_row(ctx: tuple, pts: list, corners: tuple, cells: tuple, kinds: tuple,
              normal_a: tuple) -> None:
    """Walls of one edge: pts = [(x, y, zA, zB)], corners at its ends, cells A/B (None
    outside), the face id each cell shows there, normal pointing from A to B."""
    b, g, tag, levels, colour, table, base_id = ctx
    nx = g.nx
    for k in range(len(pts) - 1):
        p0, p1 = pts[k], pts[k + 1]
        dm = (p0[2] - p0[3]) + (p1[2] - p1[3])
        if abs(p0[2] - p0[3]) <= SAME and abs(p1[2] - p1[3]) <= SAME:
            continue
        hi, lo = (0, 1) if dm > 0 else (1, 0)
        normal = normal_a if hi == 0 else tuple(-v for v in normal_a)
        cell = cells[hi]
        layers = [(lambda p, i=lo: p[2 + i], lambda p, i=hi: p[2 + i], cells[lo], cell, kinds[hi])]
        if cells[lo] is None:  # an outer wall: base colour up to the anchor plane
            layers = [(lambda p: 0.0, lambda p: g.base, None, None, None),
                      (lambda p: g.base, lambda p, i=hi: p[2 + i], None, cell, kinds[hi])]
        for zlo, zhi, own_lo, own_hi, kind in layers:
            ends = []
            for p, corner in ((p0, corners[0] if k == 0 else None),
                              (p1, corners[1] if k == len(pts) - 2 else None)):
                z_hi, z_lo = zhi(p), zlo(p)
                top = b.vertex((p[0], p[1], z_hi), tag(corner, z_hi, own_hi))
                bot = b.vertex((p[0], p[1], z_lo), tag(corner, z_lo, own_lo))
                # a corner line is split at every level met there (no T-junctions)
                mids = [b.vertex((p[0], p[1], z), tag(corner, z, own_hi))
                        for z in levels.get(corner, ()) if z_lo + SAME < z < z_hi - SAME]
                ends.append((top, bot, mids))
            (t0, b0, m0), (t1, b1, m1) = ends
            ids = [t0, t1, *m1[::-1]] + ([b1] if b1 != t1 else []) + ([b0] if b0 != t0 else [])
            ids += m0
            n_corners = 2 + (b1 != t1) + (b0 != t0)
            if kind is None:
                info = (base_id, -1, -1)
            else:
                info = (colour(table[cell[0] * nx + cell[1], kind]), cell[0] * nx + cell[1], kind)
            b.polygon(ids, normal, info, n_corners)


def _side_points(hed: dict, ved: dict, r: int, c: int, side: int) -> list[tuple[float, float]]:
    """(t, z) of bar (r, c)'s breakpoints along one of its top edges (its own z)."""
    if side == FACE_NY:
        return [(t, za) for t, za, _ in hed[r + 1, c]]
    if side == FACE_PY:
        return [(t, zb) for t, _, zb in hed[r, c]]
    if side == FACE_NX:
        return [(t, zb) for t, _, zb in ved[r, c]]
    return [(t, za) for t, za, _ in ved[r, c + 1]]


def _on_side(u: float, v: float) -> set[int]:
    out = set()
    if u == 0:
        out.add(FACE_NX)
    if u == 1:
        out.add(FACE_PX)
    if v == 0:
        out.add(FACE_NY)
    if v == 1:
        out.add(FACE_PY)
    return out


def _ring(uv: np.ndarray, hed: dict, ved: dict, r: int, c: int) -> list[tuple[float, float, float | None]]:
    """The polygon's boundary in (u, v, z or None) with every breakpoint of the cell's edges
    inserted where the polygon runs along them (z None: off the edges, from the planes)."""
    out = []
    k = len(uv)
    for n in range(k):
        (u0, v0), (u1, v1) = uv[n], uv[(n + 1) % k]
        s0, s1 = _on_side(u0, v0), _on_side(u1, v1)
        common = s0 & s1
        z0 = None
        for side in s0:
            t0 = u0 if side in (FACE_NY, FACE_PY) else v0
            z0 = dict(_side_points(hed, ved, r, c, side)).get(t0, z0)
        out.append((u0, v0, z0))
        if common:
            side = common.pop()
            along_u = side in (FACE_NY, FACE_PY)
            ta, tb = (u0, u1) if along_u else (v0, v1)
            mids = [(t, z) for t, z in _side_points(hed, ved, r, c, side)
                    if min(ta, tb) < t < max(ta, tb)]
            mids.sort(reverse=bool(tb < ta))
            for t, z in mids:
                out.append((t, v0, z) if along_u else (u0, t, z))
    return out


def _cell_faces(surf, b, hed, ved, r, c, tag, colour, table) -> None:
    g = surf.grid
    w = g.w
    x0, y0 = c * w, g.size_y - (r + 1) * w
    n = r * g.nx + c
    corner_of = {(0, 0): (r + 1, c), (1, 0): (r + 1, c + 1), (1, 1): (r, c + 1), (0, 1): (r, c)}
    for kind, uv in surf.cap_polygons(r, c):
        ring = _ring(uv, hed, ved, r, c)
        ids = []
        for u, v, z in ring:
            x, y = x0 + u * w, y0 + v * w
            if z is None:
                z = float(surf.top_z(r, c, np.array([x]), np.array([y]))[0])
            ids.append(b.vertex((x, y, z), tag(corner_of.get((u, v)), z, (r, c))))
        pts = np.array([b.verts[i] for i in ids])
        normal = np.cross(pts, np.roll(pts, -1, axis=0)).sum(axis=0)  # Newell's normal
        normal = normal if normal[2] > 0 else -normal
        b.polygon(ids, tuple(normal), (colour(table[n, kind]), n, kind), len(uv))


def _bottom(g, b, hed, ved, r, c, base_id) -> None:
    w = g.w
    x0, y0 = c * w, g.size_y - (r + 1) * w
    uv = np.array([(0, 0), (1, 0), (1, 1), (0, 1)], np.float64)
    ring = _ring(uv, hed, ved, r, c)
    ids = [b.vertex((x0 + u * w, y0 + v * w, 0.0)) for u, v, _ in ring]
    b.polygon(ids, (0.0, 0.0, -1.0), (base_id, -1, -1), 4)
