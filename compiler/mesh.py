"""Design -> one closed, outward-oriented, watertight 2-manifold triangle mesh.

The mesh is built directly from the heightfield in O(bars), without booleans
(../shared/geometry.md frame: millimetres, base bottom at z = 0, bar tops at base + h):

* faces are axis-aligned rectangles: bar tops (greedy-merged into rectangles of equal
  height and colour), walls between neighbouring columns only where their tops differ
  (coloured by the taller bar's side face and its design.Segment pieces, merged along a
  grid line where neighbouring wall pieces are identical), the plate's outer walls (bar
  sides down to the base top, the base's sides in ``base_color``) and the bottom;
* every mesh vertex lies on the vertical line of a grid corner, at a z where some face has
  a corner there; each face is triangulated together with *every* vertex on its boundary,
  so there are no T-junctions and every edge is shared by exactly two triangles;
* at a "checkerboard" corner (two diagonal columns touching only along a vertical edge)
  the vertices of that edge are duplicated, one copy per column, which makes the surface a
  2-manifold (manifold3d accepts it; the copies have equal positions, so it stays
  watertight).

``split_by_palette`` builds one closed solid per filament the same way (see its docstring
for the approximation made for side segments).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from .design import Design
from .geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY

#: segment boundaries closer than this (mm) to another boundary are dropped (no slivers)
Z_EPS = 1e-6


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh in the geometry.md frame.

    Attributes
    ----------
    vertices : ndarray of shape (V, 3), float64, mm.
    faces : ndarray of shape (F, 3), int64, counter-clockwise seen from outside.
    face_colors : ndarray of shape (F, 3), float64, sRGB in [0, 1].
    face_palette : ndarray of shape (F,), int64, palette index of each triangle or -1.
    design : the Design it was built from (used by split_by_palette), or None.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_colors: np.ndarray
    face_palette: np.ndarray
    design: Design | None = field(default=None, repr=False)
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def n_triangles(self) -> int:
        """Number of triangles F."""
        return int(self.faces.shape[0])

    def volume(self) -> float:
        """Signed enclosed volume in mm^3 (divergence theorem)."""
        v = self.vertices[self.faces]
        return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


def design_volume(design: Design) -> float:
    """Exact volume of base and bars, mm^3: size_x * size_y * base + w^2 * sum(heights)."""
    g = design.grid
    return g.size_x * g.size_y * g.base + g.w * g.w * float(np.sum(design.heights))


def hex_to_rgb(text: str) -> tuple[float, float, float]:
    """'#rrggbb' -> sRGB floats in [0, 1]."""
    t = text.lstrip("#")
    return (int(t[0:2], 16) / 255.0, int(t[2:4], 16) / 255.0, int(t[4:6], 16) / 255.0)


def base_palette_index(design: Design) -> int:
    """Palette index printed for the base plate: the palette colour nearest ``base_color``.

    Returns -1 for a full-colour design.
    """
    if not design.palette:
        return -1
    pal = np.array([hex_to_rgb(p) for p in design.palette])
    return int(np.argmin(((pal - np.asarray(design.base_color)) ** 2).sum(axis=1)))


# ---------------------------------------------------------------------------------------
# the heightfield mesher


@dataclass(frozen=True)
class _Field:
    """What the mesher needs: a heightfield of columns standing on z = 0 (mm).

    tops : (ny, nx) absolute z of each column's top (0 = empty cell, only when base == 0).
    top_key : (ny, nx) int, colour id of each top and of its uncovered sides.
    bottom_key : (ny, nx) int, colour id of each column's bottom.
    base : slab thickness; side walls below it take base_key.
    segs : (r, c, face) -> list of (z0, z1 absolute, colour id) side segments.
    colors, palette : (K, 3) sRGB and (K,) palette index of each colour id.
    """

    w: float
    size_y: float
    base: float
    tops: np.ndarray
    top_key: np.ndarray
    bottom_key: np.ndarray
    base_key: int
    segs: dict  # (r, c, face) -> sorted list of (z0_abs, z1_abs, colour id)
    colors: np.ndarray  # (K, 3) colour table
    palette: np.ndarray  # (K,) palette index per colour id


def _side_pieces(f: _Field, r: int, c: int, face: int, lo: float, hi: float,
                 side_key: int) -> list[tuple[float, float, int]]:
    """Colour intervals of the side face of column (r, c) between absolute z lo and hi."""
    out: list[tuple[float, float, int]] = []
    if lo < f.base:
        out.append((lo, f.base, f.base_key))
        lo = f.base
    if lo >= hi:
        return out
    segs = f.segs.get((r, c, face))
    if not segs:
        out.append((lo, hi, side_key))
        return out
    cuts = [lo, hi]
    for z0, z1, _ in segs:
        cuts += [z0, z1]
    cuts = sorted(z for z in set(cuts) if lo <= z <= hi)
    pts = [cuts[0]]
    for z in cuts[1:]:
        if z - pts[-1] > Z_EPS:
            pts.append(z)
    if len(pts) == 1:
        pts.append(hi)
    pts[-1] = hi
    for a, b in itertools.pairwise(pts):
        mid = 0.5 * (a + b)
        key = side_key
        # same rule as render.exact.shade: the segment with the largest z0 <= z, if z <= z1
        best = None
        for z0, z1, k in segs:
            if z0 <= mid and (best is None or z0 >= best[0]):
                best = (z0, z1, k)
        if best is not None and mid <= best[1]:
            key = best[2]
        if out and out[-1][2] == key and out[-1][1] == a:
            out[-1] = (out[-1][0], b, key)
        else:
            out.append((a, b, key))
    return out


def _greedy_rects(key: np.ndarray, valid: np.ndarray) -> Iterator[tuple[int, int, int, int]]:
    """Greedy rectangles of equal key over valid cells: (r0, r1, c0, c1), ends exclusive."""
    ny, nx = key.shape
    used = ~valid.copy()
    for r in range(ny):
        c = 0
        row_used = used[r]
        while c < nx:
            if row_used[c]:
                c += 1
                continue
            k = key[r, c]
            c1 = c + 1
            while c1 < nx and not row_used[c1] and key[r, c1] == k:
                c1 += 1
            r1 = r + 1
            while r1 < ny and not used[r1, c:c1].any() and np.all(key[r1, c:c1] == k):
                r1 += 1
            used[r:r1, c:c1] = True
            yield r, r1, c, c1
            c = c1


class _Builder:
    """Collects faces as rectangles with their boundary vertices, then triangulates."""

    def __init__(self, f: _Field):
        self.f = f
        ny, nx = f.tops.shape
        self.tp = np.zeros((ny + 2, nx + 2))
        self.tp[1:-1, 1:-1] = f.tops
        self.zs: dict[tuple[int, int], set[float]] = {}
        self.zsorted: dict[tuple[int, int], list[float]] = {}
        self.vid: dict[tuple[int, int, float, int], int] = {}
        self.pos: list[tuple[float, float, float]] = []

    # -- vertices ------------------------------------------------------------------------
    def add_z(self, i: int, j: int, z: float) -> None:
        self.zs.setdefault((i, j), set()).add(z)

    def comp(self, i: int, j: int, z: float, r: int, c: int) -> int:
        """Copy of vertex (i, j, z) used by a face whose solid is column (r, c)."""
        t = self.tp
        nw, ne, sw, se = t[i, j], t[i, j + 1], t[i + 1, j], t[i + 1, j + 1]
        if z > 0:
            a, b, cc, d = nw >= z, ne >= z, sw >= z, se >= z
        else:
            a, b, cc, d = nw > 0, ne > 0, sw > 0, se > 0
        if (a and d and not b and not cc) or (b and cc and not a and not d):
            return 1 if r == i else 0  # r == i: the column is south of the corner
        return 0

    def vertex(self, i: int, j: int, z: float, r: int, c: int) -> int:
        key = (i, j, z, self.comp(i, j, z, r, c))
        v = self.vid.get(key)
        if v is None:
            v = len(self.pos)
            self.vid[key] = v
            self.pos.append((j * self.f.w, self.f.size_y - i * self.f.w, z))
        return v

    def zline(self, i: int, j: int) -> list[float]:
        zl = self.zsorted.get((i, j))
        if zl is None:
            zl = sorted(self.zs.get((i, j), ()))
            self.zsorted[(i, j)] = zl
        return zl

    def between(self, i: int, j: int, z0: float, z1: float) -> list[float]:
        """z values of vertices on line (i, j) strictly between z0 and z1, ascending."""
        zl = self.zline(i, j)
        a = int(np.searchsorted(zl, z0, side="right"))
        b = int(np.searchsorted(zl, z1, side="left"))
        return zl[a:b]

    def has(self, i: int, j: int, z: float) -> bool:
        return z in self.zs.get((i, j), ())


def _build(f: _Field) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mesh a field: (vertices (V,3), faces (F,3) outward, colour id per face (F,))."""
    ny, nx = f.tops.shape
    bld = _Builder(f)
    tp = bld.tp
    occ = f.tops > 0

    tops = list(_greedy_rects(_key_grid(f.tops, f.top_key), occ))
    bottoms = list(_greedy_rects(f.bottom_key, occ))

    # walls: (axis, line, k0, k1, z0, z1, key, solid side) after merging along the line.
    # axis 0: plane x = line*w between columns line-1 and line, running over rows k.
    # axis 1: plane y = size_y - line*w between rows line-1 and line, over columns k.
    walls: list[tuple[int, int, int, int, float, float, int, int]] = []
    for axis in (0, 1):
        nline, nk = (nx + 1, ny) if axis == 0 else (ny + 1, nx)
        for line in range(nline):
            open_runs: dict[tuple[int, float, float, int], int] = {}
            for k in range(nk + 1):
                pieces: set[tuple[int, float, float, int]] = set()
                if k < nk:
                    if axis == 0:
                        ta, tb = tp[k + 1, line], tp[k + 1, line + 1]
                    else:
                        ta, tb = tp[line, k + 1], tp[line + 1, k + 1]
                    if ta != tb:
                        side = 0 if ta > tb else 1  # 0: the column before the line is taller
                        if axis == 0:
                            r, c = k, line - 1 + side
                            face = FACE_PX if side == 0 else FACE_NX
                        else:
                            r, c = line - 1 + side, k
                            face = FACE_NY if side == 0 else FACE_PY
                        lo, hi = (tb, ta) if side == 0 else (ta, tb)
                        for z0, z1, key in _side_pieces(f, r, c, face, lo, hi,
                                                        int(f.top_key[r, c])):
                            pieces.add((side, z0, z1, key))
                for pk in [p for p in open_runs if p not in pieces]:
                    k0 = open_runs.pop(pk)
                    walls.append((axis, line, k0, k, pk[1], pk[2], pk[3], pk[0]))
                for pk in sorted(pieces):
                    if pk not in open_runs:
                        open_runs[pk] = k

    # vertex z sets: z values where some face has a corner on a grid-corner line
    for r0, r1, c0, c1 in tops:
        z = float(f.tops[r0, c0])
        for i, j in ((r0, c0), (r0, c1), (r1, c0), (r1, c1)):
            bld.add_z(i, j, z)
    for r0, r1, c0, c1 in bottoms:
        for i, j in ((r0, c0), (r0, c1), (r1, c0), (r1, c1)):
            bld.add_z(i, j, 0.0)
    for axis, line, k0, k1, z0, z1, _, _ in walls:
        for k in (k0, k1):
            i, j = (k, line) if axis == 0 else (line, k)
            bld.add_z(i, j, z0)
            bld.add_z(i, j, z1)

    polys: list[tuple[list[list[int]], int, int, int]] = []  # (sides, axis, sign, key)
    for r0, r1, c0, c1 in tops:
        polys.append((_hrect(bld, r0, r1, c0, c1, float(f.tops[r0, c0])), 2, 1,
                      int(f.top_key[r0, c0])))
    for r0, r1, c0, c1 in bottoms:
        polys.append((_hrect(bld, r0, r1, c0, c1, 0.0), 2, -1, int(f.bottom_key[r0, c0])))
    for wall in walls:
        axis, side = wall[0], wall[7]
        # axis 0: the taller column before the line (side 0) faces +x; axis 1: side 0 is
        # the northern row, facing -y
        sign = (1 if side == 0 else -1) if axis == 0 else (-1 if side == 0 else 1)
        polys.append((_vrect(bld, wall), axis, sign, wall[6]))

    verts = np.array(bld.pos, dtype=np.float64).reshape(-1, 3)
    tris: list[tuple[int, int, int]] = []
    tri_poly: list[int] = []
    extra: list[tuple[float, float, float]] = []
    for p, (sides, _, _, _) in enumerate(polys):
        n0 = len(tris)
        _triangulate(sides, verts, tris, extra, len(verts))
        tri_poly.extend([p] * (len(tris) - n0))
    if extra:
        verts = np.vstack([verts, np.array(extra, dtype=np.float64)])
    faces = np.array(tris, dtype=np.int64).reshape(-1, 3)
    tp_idx = np.array(tri_poly, dtype=np.int64)
    axis = np.array([p[1] for p in polys], dtype=np.int64)[tp_idx]
    sign = np.array([p[2] for p in polys], dtype=np.float64)[tp_idx]
    key = np.array([p[3] for p in polys], dtype=np.int64)[tp_idx]
    # orient every triangle along its face's outward normal
    v = verts[faces]
    nrm = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    flip = nrm[np.arange(len(faces)), axis] * sign < 0
    faces[flip] = faces[flip][:, ::-1]
    return verts, faces, key


def _key_grid(tops: np.ndarray, key: np.ndarray) -> np.ndarray:
    """Combine top height and colour id into one integer key per cell."""
    _, hid = np.unique(tops, return_inverse=True)
    return hid.reshape(tops.shape).astype(np.int64) * (int(key.max()) + 1) + key


def _hrect(bld: _Builder, r0: int, r1: int, c0: int, c1: int, z: float) -> list[list[int]]:
    """Sides of a horizontal rectangle over cells r0..r1-1, c0..c1-1 at height z.

    Each side lists its start corner and the vertices strictly inside it, going around
    the rectangle; only vertices that exist on the grid-corner lines at z are included.
    """
    def cell(i: int, j: int) -> tuple[int, int]:
        return (i if i < r1 else i - 1, j if j < c1 else j - 1)

    def pt(i: int, j: int) -> int:
        return bld.vertex(i, j, z, *cell(i, j))

    south = [pt(r1, j) for j in range(c0, c1) if j == c0 or bld.has(r1, j, z)]
    east = [pt(i, c1) for i in range(r1, r0, -1) if i == r1 or bld.has(i, c1, z)]
    north = [pt(r0, j) for j in range(c1, c0, -1) if j == c1 or bld.has(r0, j, z)]
    west = [pt(i, c0) for i in range(r0, r1) if i == r0 or bld.has(i, c0, z)]
    return [south, east, north, west]


def _vrect(bld: _Builder, wall: tuple) -> list[list[int]]:
    """Sides of a vertical wall rectangle (see _build for the tuple layout)."""
    axis, line, k0, k1, z0, z1, _, side = wall

    def ij(k: int) -> tuple[int, int]:
        return (k, line) if axis == 0 else (line, k)

    def pt(k: int, z: float) -> int:
        i, j = ij(k)
        kk = k if k < k1 else k - 1  # the wall's own unit next to this corner
        r, c = (kk, line - 1 + side) if axis == 0 else (line - 1 + side, kk)
        return bld.vertex(i, j, z, r, c)

    bottom = [pt(k, z0) for k in range(k0, k1) if k == k0 or bld.has(*ij(k), z0)]
    up = [pt(k1, z0)] + [pt(k1, z) for z in bld.between(*ij(k1), z0, z1)]
    top = [pt(k, z1) for k in range(k1, k0, -1) if k == k1 or bld.has(*ij(k), z1)]
    down = [pt(k0, z1)] + [pt(k0, z) for z in reversed(bld.between(*ij(k0), z0, z1))]
    return [bottom, up, top, down]


def _triangulate(sides: list[list[int]], verts: np.ndarray, tris: list, extra: list,
                 nv: int) -> None:
    """Triangulate a convex rectangle with extra vertices on its sides, no degenerate
    triangles: 2 triangles; a fan from a corner with both sides bare; a ladder between two
    opposite sides; or a fan from an added centre vertex.  Orientation is fixed later."""
    ring = [v for s in sides for v in s]
    n = len(ring)
    if n == 4:
        tris.append((ring[0], ring[1], ring[2]))
        tris.append((ring[0], ring[2], ring[3]))
        return
    bare = [len(s) == 1 for s in sides]
    for s in range(4):
        if bare[s] and bare[s - 1]:
            start = sum(len(x) for x in sides[:s])
            rot = ring[start:] + ring[:start]
            for k in range(1, n - 1):
                tris.append((rot[0], rot[k], rot[k + 1]))
            return
    for s in (0, 1):
        if bare[s] and bare[s + 2]:
            # chains: side s+1 (from corner s+1 to corner s+2) and side s+3 reversed
            a = sides[s + 1] + [sides[(s + 2) % 4][0]]
            b = [sides[s][0], *sides[(s + 3) % 4][1:][::-1], sides[(s + 3) % 4][0]]
            _ladder(a, b, verts, tris)
            return
    c = nv + len(extra)
    corners = [s[0] for s in sides]
    extra.append(tuple(verts[corners].mean(axis=0)))
    for k in range(n):
        tris.append((c, ring[k], ring[(k + 1) % n]))


def _ladder(a: list[int], b: list[int], verts: np.ndarray, tris: list) -> None:
    """Zig-zag strip between two parallel chains a and b that start on one bare side and
    end on the other."""
    d = verts[a[-1]] - verts[a[0]]
    ta = (verts[a] - verts[a[0]]) @ d
    tb = (verts[b] - verts[b[0]]) @ d
    i = j = 0
    while i < len(a) - 1 or j < len(b) - 1:
        if j == len(b) - 1 or (i < len(a) - 1 and ta[i + 1] <= tb[j + 1]):
            tris.append((a[i], b[j], a[i + 1]))
            i += 1
        else:
            tris.append((a[i], b[j], b[j + 1]))
            j += 1


# ---------------------------------------------------------------------------------------
# public API


def _colour_table(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unique (r, g, b, palette) rows -> (colors (K,3), palette (K,), id per input row)."""
    table, inv = np.unique(rows, axis=0, return_inverse=True)
    return table[:, :3].copy(), table[:, 3].astype(np.int64), inv.reshape(-1).astype(np.int64)


def build_mesh(design: Design) -> Mesh:
    """Mesh base plate and bars as one closed, outward-oriented 2-manifold.

    Parameters
    ----------
    design : Design, heights (ny, nx) mm above the base, colours (ny, nx, 3) sRGB,
        optional side segments and palette indices.

    Returns
    -------
    Mesh
        vertices (V, 3) float64 mm in the geometry.md frame (base bottom z = 0), faces
        (F, 3) int64 outward, face_colors (F, 3) sRGB, face_palette (F,) int64 (-1 for
        full colour).  Bar tops carry the bar's colour and palette index, walls the taller
        bar's side colour or its covering Segment, the base ``base_color``.
    """
    g = design.grid
    ny, nx = g.shape
    heights = np.asarray(design.heights, dtype=np.float64)
    pidx = (np.asarray(design.palette_index, dtype=np.int64) if design.palette_index is not None
            else np.full((ny, nx), -1, np.int64))
    base_pal = base_palette_index(design)
    rows = [np.column_stack([np.asarray(design.colors, np.float64).reshape(-1, 3),
                             pidx.reshape(-1)])]
    rows.append(np.array([[*design.base_color, base_pal]], dtype=np.float64))
    if design.segments:
        rows.append(np.array([[*s.color, s.palette_index] for s in design.segments],
                             dtype=np.float64))
    colors, palette, ids = _colour_table(np.vstack(rows))
    top_key = ids[: ny * nx].reshape(ny, nx)
    base_key = int(ids[ny * nx])
    segs: dict[tuple[int, int, int], list[tuple[float, float, int]]] = {}
    for s, k in zip(design.segments, ids[ny * nx + 1:], strict=True):
        segs.setdefault((s.r, s.c, s.face), []).append((g.base + s.z0, g.base + s.z1, int(k)))
    f = _Field(w=g.w, size_y=g.size_y, base=g.base, tops=g.base + heights, top_key=top_key,
               bottom_key=np.full((ny, nx), base_key, np.int64), base_key=base_key,
               segs=segs, colors=colors, palette=palette)
    verts, faces, key = _build(f)
    return Mesh(verts, faces, colors[key], palette[key], design)


def split_by_palette(source: Mesh | Design) -> list[tuple[int, Mesh]]:
    """One closed solid per filament of a palette design, sorted by palette index.

    Filament k's solid is the union of the columns (z from base to base + h) of the bars
    whose ``palette_index`` is k, plus the whole base plate for the base's filament
    (``base_palette_index``).  Each is meshed as its own heightfield, so every part is
    closed and 2-manifold and the parts tile the design's volume exactly.

    Approximation: a side Segment with another palette index is a surface colour of zero
    thickness; it is printed in its bar's top filament (the segment colour is kept in the
    full-colour mesh and 3MF colour group only).

    Parameters
    ----------
    source : Mesh from build_mesh (with its design), or the Design itself.

    Returns
    -------
    list of (palette index, Mesh); empty for a full-colour design.
    """
    if isinstance(source, Mesh):
        if "split" not in source._cache:
            source._cache["split"] = split_by_palette(source.design) if source.design else []
        return list(source._cache["split"])
    design = source
    if not design.palette or design.palette_index is None:
        return []
    g = design.grid
    ny, nx = g.shape
    pidx = np.asarray(design.palette_index, dtype=np.int64)
    heights = np.asarray(design.heights, dtype=np.float64)
    base_pal = base_palette_index(design)
    out: list[tuple[int, Mesh]] = []
    for k in sorted(set(pidx.reshape(-1).tolist()) | {base_pal}):
        rgb = np.array([hex_to_rgb(design.palette[k])])
        mine = pidx == k
        zero = np.zeros((ny, nx), np.int64)
        if k == base_pal:
            tops, base, dz = g.base + np.where(mine, heights, 0.0), g.base, 0.0
        else:
            tops, base, dz = np.where(mine, heights, 0.0), 0.0, g.base
        f = _Field(w=g.w, size_y=g.size_y, base=base, tops=tops, top_key=zero,
                   bottom_key=zero, base_key=0, segs={}, colors=rgb,
                   palette=np.array([k], np.int64))
        verts, faces, key = _build(f)
        if not len(faces):  # a zero-thickness base's filament with no bars
            continue
        verts[:, 2] += dz
        out.append((k, Mesh(verts, faces, rgb[key], np.full(len(faces), k, np.int64), design)))
    return out


def edge_report(mesh: Mesh) -> dict[str, int]:
    """Independent edge-manifold test on vertex indices.

    Returns
    -------
    dict with ``edges`` (undirected), ``bad_multiplicity`` (undirected edges not used by
    exactly two triangles), ``bad_orientation`` (directed edges used twice or without
    their reverse) and ``degenerate`` (triangles repeating a vertex).
    """
    f = np.asarray(mesh.faces, dtype=np.int64)
    nv = max(int(mesh.vertices.shape[0]), 1)
    a = f.reshape(-1)
    b = f[:, [1, 2, 0]].reshape(-1)
    directed = a * nv + b
    undirected = np.minimum(a, b) * nv + np.maximum(a, b)
    _, ucount = np.unique(undirected, return_counts=True)
    dkeys, dcount = np.unique(directed, return_counts=True)
    rev = b * nv + a
    has_rev = np.isin(rev, dkeys)
    degenerate = int(np.sum((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])))
    return {
        "edges": int(ucount.size),
        "bad_multiplicity": int(np.sum(ucount != 2)),
        "bad_orientation": int(np.sum(dcount != 1) + np.sum(~has_rev)),
        "degenerate": degenerate,
    }


def _pieces(faces: np.ndarray, nv: int) -> int:
    """Number of edge-connected pieces (manifold's decompose() is slow on thousands)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    a = faces.reshape(-1)
    b = faces[:, [1, 2, 0]].reshape(-1)
    graph = coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(nv, nv))
    _, labels = connected_components(graph, directed=False)
    used = np.zeros(nv, bool)
    used[a] = True
    return int(np.unique(labels[used]).size)


def check_mesh(mesh: Mesh, volume: float | None = None, pieces: int | None = 1,
               rtol: float = 1e-6) -> dict[str, float]:
    """Check that a mesh is a closed, oriented 2-manifold (raises AssertionError).

    Checks: finite vertices and valid indices; every edge shared by exactly two triangles
    with opposite orientation (``edge_report``); positive volume, equal to ``volume`` if
    given (mm^3, relative tolerance ``rtol``); and manifold3d's own check: status NoError,
    Euler characteristic 2 * pieces (genus 0 for one piece), the same volume.

    Parameters
    ----------
    mesh : Mesh.
    volume : expected volume in mm^3 (e.g. ``design_volume(design)``), or None.
    pieces : expected number of connected pieces, or None to accept any number of
        genus-0 pieces (filament meshes).

    Returns
    -------
    dict with ``triangles``, ``vertices``, ``volume`` (ours), ``manifold_volume``,
    ``genus`` and ``pieces``.
    """
    import manifold3d

    v, f = mesh.vertices, mesh.faces
    assert v.ndim == 2 and v.shape[1] == 3, f"vertices shape {v.shape}"
    assert f.ndim == 2 and f.shape[1] == 3, f"faces shape {f.shape}"
    assert np.all(np.isfinite(v)), "non-finite vertex"
    assert f.size and f.min() >= 0 and f.max() < len(v), "face index out of range"
    assert mesh.face_colors.shape == (len(f), 3), "face_colors shape"
    assert mesh.face_palette.shape == (len(f),), "face_palette shape"
    rep = edge_report(mesh)
    assert rep["bad_multiplicity"] == 0, f"{rep['bad_multiplicity']} edges not shared by 2 faces"
    assert rep["bad_orientation"] == 0, f"{rep['bad_orientation']} badly oriented edges"
    assert rep["degenerate"] == 0, f"{rep['degenerate']} degenerate triangles"
    vol = mesh.volume()
    assert vol > 0, f"volume {vol} <= 0 (inward faces?)"
    if volume is not None:
        assert abs(vol - volume) <= rtol * volume, f"volume {vol}, expected {volume}"
    m = manifold3d.Manifold(manifold3d.Mesh(
        vert_properties=np.ascontiguousarray(v, dtype=np.float32),
        tri_verts=np.ascontiguousarray(f, dtype=np.uint32)))
    status = m.status()
    assert status == manifold3d.Error.NoError, f"manifold3d status {status}"
    n_pieces = _pieces(f, len(v))
    genus = int(m.genus())
    # manifold's genus is 1 - chi/2 for the whole mesh; k genus-0 pieces give 1 - k
    assert genus == 1 - n_pieces, f"genus {genus} with {n_pieces} pieces"
    if pieces is not None:
        assert n_pieces == pieces, f"{n_pieces} pieces, expected {pieces}"
    mvol = float(m.volume())
    if volume is not None:
        # vertices are float32 inside manifold3d
        assert abs(mvol - volume) <= max(1e-4 * volume, 1e-3), f"manifold volume {mvol}"
    return {"triangles": len(f), "vertices": len(v), "volume": vol,
            "manifold_volume": mvol, "genus": genus, "pieces": n_pieces}
