"""The heightfield mesher behind ``compiler.mesh``: columns on a grid -> one closed,
outward-oriented, watertight 2-manifold triangle mesh, in O(bars) and without booleans.

* faces are axis-aligned rectangles: column tops (greedy-merged into rectangles of equal
  height and colour), walls between neighbouring columns only where their tops differ
  (coloured by the taller column's side colour and its segment pieces, merged along a
  grid line where neighbouring wall pieces are identical), the outer walls (side colours
  down to the base top, the base's sides in the base colour) and the bottom;
* every mesh vertex lies on the vertical line of a grid corner, at a z where some face has
  a corner there; each face is triangulated together with *every* vertex on its boundary,
  so there are no T-junctions and every edge is shared by exactly two triangles;
* at a "checkerboard" corner (two diagonal columns touching only along a vertical edge)
  the vertices of that edge are duplicated, one copy per column, which makes the surface a
  2-manifold (manifold3d accepts it; the copies have equal positions, so it stays
  watertight).

``Field`` describes the columns; ``mesh_field`` meshes it.
"""

from __future__ import annotations

import bisect
import itertools
from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from ..model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY

#: segment boundaries closer than this (mm) to another boundary are dropped (no slivers)
Z_EPS = 1e-6
#: heights (tops, segment bounds, the base) that are one number in float32 are meshed as one
#: (``snap_field``): a wall of 1e-9 mm between two bars of nearly equal height is a triangle
#: of zero area once written in float32 (STL, 3MF: a slicer's "degenerate facet").  Designs
#: are quantised to 1e-4 mm before meshing (design.quantize), so builds never merge.


@dataclass(frozen=True)
class Field:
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


def _side_pieces(f: Field, r: int, c: int, face: int, lo: float, hi: float,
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
    """Collects the faces of one band of rows as rectangles with their boundary vertices.

    Vertex indices are local to the band: the ``carried`` vertices (those on the band's
    first corner row, made by the band before) come first, as 0..nc-1, then the band's
    own; ``glob`` maps the carried ones to their global ids.
    """

    def __init__(self, f: Field, tp: np.ndarray, carried: dict[tuple, int], r0: int, r1: int):
        self.f = f
        self.r0 = r0
        self.tpl = tp[r0:r1 + 2].tolist()  # padded tops of corner rows r0..r1, as lists
        self.zs: dict[tuple[int, int], set[float]] = {}
        self.zsorted: dict[tuple[int, int], list[float]] = {}
        self.vid: dict[tuple[int, int, float, int], int] = {}
        self.pos: list[tuple[float, float, float]] = []
        self.glob: list[int] = []
        for key, gid in carried.items():
            self.vid[key] = len(self.pos)
            self.pos.append(self._xyz(key[0], key[1], key[2]))
            self.glob.append(gid)
        self.n_carried = len(self.pos)

    def _xyz(self, i: int, j: int, z: float) -> tuple[float, float, float]:
        return (j * self.f.w, self.f.size_y - i * self.f.w, z)

    # -- vertices ------------------------------------------------------------------------
    def add_z(self, i: int, j: int, z: float) -> None:
        self.zs.setdefault((i, j), set()).add(z)

    def comp(self, i: int, j: int, z: float, r: int, c: int) -> int:
        """Copy of vertex (i, j, z) used by a face whose solid is column (r, c)."""
        north, south = self.tpl[i - self.r0], self.tpl[i + 1 - self.r0]
        nw, ne, sw, se = north[j], north[j + 1], south[j], south[j + 1]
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
            self.pos.append(self._xyz(i, j, z))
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
        return zl[bisect.bisect_right(zl, z0):bisect.bisect_left(zl, z1)]

    def has(self, i: int, j: int, z: float) -> bool:
        return z in self.zs.get((i, j), ())


Wall = tuple[int, int, int, int, float, float, int, int]


@dataclass(frozen=True)
class _BandFaces:
    """The rectangles of one band: tops and bottoms (r0, r1, c0, c1) and walls (see
    _band_faces for the tuple layout)."""

    tops: list[tuple[int, int, int, int]]
    bottoms: list[tuple[int, int, int, int]]
    walls: list[Wall]


def _band_faces(f: Field, tp: np.ndarray, keys: np.ndarray, occ: np.ndarray, r0: int,
                r1: int, last: bool) -> _BandFaces:
    """Faces of the rows r0..r1-1: tops and bottoms greedy-merged inside the band, the
    walls on vertical grid lines over those rows, and the walls on the horizontal grid
    lines r0..r1-1 (line i lies between rows i-1 and i) plus the plate's south edge ny
    for the last band.

    Wall tuples: (axis, line, k0, k1, z0, z1, key, solid side) after merging along the line.
    axis 0: plane x = line*w between columns line-1 and line, running over rows k.
    axis 1: plane y = size_y - line*w between rows line-1 and line, over columns k.
    """
    ny, nx = f.tops.shape
    tops = [(a + r0, b + r0, c, d) for a, b, c, d in _greedy_rects(keys[r0:r1], occ[r0:r1])]
    bottoms = [(a + r0, b + r0, c, d)
               for a, b, c, d in _greedy_rects(f.bottom_key[r0:r1], occ[r0:r1])]
    walls: list[Wall] = []
    for axis in (0, 1):
        if axis == 0:
            lines, ks, kend = range(nx + 1), range(r0, r1 + 1), r1
        else:
            lines, ks, kend = [*range(r0, r1), *([ny] if last else [])], range(nx + 1), nx
        for line in lines:
            open_runs: dict[tuple[int, float, float, int], int] = {}
            for k in ks:
                pieces: set[tuple[int, float, float, int]] = set()
                if k < kend:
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
    return _BandFaces(tops, bottoms, walls)


def _add_zs(bld: _Builder, f: Field, faces: _BandFaces, row: int | None = None) -> None:
    """Vertex z sets: z values where some face has a corner on a grid-corner line; with
    ``row``, only the corners on that corner row (a neighbouring band's faces)."""
    def add(i: int, j: int, z: float) -> None:
        if row is None or i == row:
            bld.add_z(i, j, z)

    for r0, r1, c0, c1 in faces.tops:
        z = float(f.tops[r0, c0])
        for i, j in ((r0, c0), (r0, c1), (r1, c0), (r1, c1)):
            add(i, j, z)
    for r0, r1, c0, c1 in faces.bottoms:
        for i, j in ((r0, c0), (r0, c1), (r1, c0), (r1, c1)):
            add(i, j, 0.0)
    for axis, line, k0, k1, z0, z1, _, _ in faces.walls:
        for k in (k0, k1):
            i, j = (k, line) if axis == 0 else (line, k)
            add(i, j, z0)
            add(i, j, z1)


@dataclass(frozen=True)
class MeshChunk:
    """One band's share of a streamed mesh.

    Attributes
    ----------
    first : global index of the first vertex in ``vertices``.
    vertices : (v, 3) float64 mm, the vertices first used by this band (global indices
        first .. first + v - 1).
    faces : (m, 3) int64 global vertex indices, counter-clockwise seen from outside.
    key : (m,) int64 colour id of each face (Field.colors / Field.palette).
    corners : (m, 3, 3) float64, the positions of each face's corners.
    carry : (c,) int64 global ids of the vertices on the band's last corner row, which the
        next band's faces share (only edges between them may still be open).
    colors, palette : (m, 3) sRGB and (m,) palette index of each face, when the chunk
        comes from compiler.mesh (None straight from the mesher).
    """

    first: int
    vertices: np.ndarray
    faces: np.ndarray
    key: np.ndarray
    corners: np.ndarray
    carry: np.ndarray
    colors: np.ndarray | None = None
    palette: np.ndarray | None = None


def band_rows_for(nx: int, band_bars: int = 4096) -> int:
    """Rows per band so that a band holds about ``band_bars`` bars (at least 4 rows).

    Measured on a 256 x 256 worst-case design (bench/bench_mesh.py's): bands of 64 / 16 / 8
    rows peaked at 212 / 73 / 48 MB above the design, with 573480 / 573528 / 573592
    triangles, and the 16-row bands were the fastest (11.9 s against 19.4 s for 64 rows).
    """
    return max(4, band_bars // max(nx, 1))


def iter_mesh_field(f: Field, band_rows: int | None = None) -> Iterator[MeshChunk]:
    """Mesh a field band by band (rows r0..r1-1 at a time), yielding MeshChunks whose
    concatenation is one closed, outward-oriented 2-manifold.

    Memory is bounded by the band (``band_rows`` x nx bars), not by the grid: only the
    vertices on the corner row between two bands are carried from one band to the next.
    Merging of tops and walls stops at band boundaries, so a grid of at most
    ``band_rows`` rows (default: all rows) gives exactly the whole-grid mesh.
    """
    f = snap_field(f)
    ny, nx = f.tops.shape
    rows = int(band_rows) if band_rows else max(ny, 1)
    bands = [(r0, min(r0 + rows, ny)) for r0 in range(0, ny, rows)]
    tp = np.zeros((ny + 2, nx + 2))
    tp[1:-1, 1:-1] = f.tops
    keys = _key_grid(f.tops, f.top_key)
    occ = f.tops > 0
    cache: dict[int, _BandFaces] = {}

    def faces_of(b: int) -> _BandFaces | None:
        if b < 0 or b >= len(bands):
            return None
        if b not in cache:
            a, z = bands[b]
            cache[b] = _band_faces(f, tp, keys, occ, a, z, b == len(bands) - 1)
        return cache[b]

    carried: dict[tuple, int] = {}
    next_id = 0
    for b, (r0, r1) in enumerate(bands):
        for old in [k for k in cache if k < b - 1]:
            del cache[old]
        cur = faces_of(b)
        assert cur is not None
        bld = _Builder(f, tp, carried, r0, r1)
        _add_zs(bld, f, cur)
        prev, nxt = faces_of(b - 1), faces_of(b + 1)
        if prev is not None:
            _add_zs(bld, f, prev, row=r0)
        if nxt is not None:
            _add_zs(bld, f, nxt, row=r1)
        chunk, glob = _mesh_band(bld, f, cur, next_id, r1)
        next_id = chunk.first + len(chunk.vertices)
        carried = {k: int(glob[v]) for k, v in bld.vid.items() if k[0] == r1}
        yield chunk


def snap_levels(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct levels of ``values`` (mm) and the level each is meshed at: sorted distinct
    values, those that are one float32 number mapped to the lowest of them (every other
    value is kept bit for bit)."""
    u = np.unique(np.asarray(values, np.float64))
    rep = u.copy()
    f32 = u.astype(np.float32)
    same = np.flatnonzero(f32[1:] == f32[:-1]) + 1
    for i in same.tolist():
        rep[i] = rep[i - 1]
    return u, rep


def snap_field(f: Field) -> Field:
    """``f`` with its tops and segment bounds merged where they are one float32 number
    (``snap_levels``; 0 and the base included), so that no wall or segment piece is
    thinner than float32 can tell.  Returns ``f`` itself when none are."""
    zs = [f.tops.reshape(-1), np.array([0.0, f.base])]
    zs += [np.array([z for pieces in f.segs.values() for z0, z1, _ in pieces for z in (z0, z1)])]
    u, rep = snap_levels(np.concatenate(zs))
    if np.array_equal(u, rep):
        return f

    def snap(z: np.ndarray) -> np.ndarray:
        return rep[np.searchsorted(u, z)]

    segs = {key: [(float(snap(np.array(z0))), float(snap(np.array(z1))), k)
                  for z0, z1, k in pieces] for key, pieces in f.segs.items()}
    segs = {key: [p for p in pieces if p[1] > p[0]] for key, pieces in segs.items()}
    return replace(f, tops=snap(f.tops), segs={k: v for k, v in segs.items() if v})


def _mesh_band(bld: _Builder, f: Field, faces: _BandFaces, next_id: int,
               last_row: int) -> tuple[MeshChunk, np.ndarray]:
    """Triangulate one band's faces -> (MeshChunk, global id of each local vertex)."""
    polys: list[tuple[list[list[int]], int, int, int]] = []  # (sides, axis, sign, key)
    for r0, r1, c0, c1 in faces.tops:
        polys.append((_hrect(bld, r0, r1, c0, c1, float(f.tops[r0, c0])), 2, 1,
                      int(f.top_key[r0, c0])))
    for r0, r1, c0, c1 in faces.bottoms:
        polys.append((_hrect(bld, r0, r1, c0, c1, 0.0), 2, -1, int(f.bottom_key[r0, c0])))
    for wall in faces.walls:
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
    local = np.array(tris, dtype=np.int64).reshape(-1, 3)
    tp_idx = np.array(tri_poly, dtype=np.int64)
    axis = np.array([p[1] for p in polys], dtype=np.int64)[tp_idx]
    sign = np.array([p[2] for p in polys], dtype=np.float64)[tp_idx]
    key = np.array([p[3] for p in polys], dtype=np.int64)[tp_idx]
    # orient every triangle along its face's outward normal
    v = verts[local]
    nrm = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    flip = nrm[np.arange(len(local)), axis] * sign < 0
    local[flip] = local[flip][:, ::-1]
    nc = bld.n_carried
    glob = np.concatenate([np.asarray(bld.glob, np.int64),
                           next_id + np.arange(len(verts) - nc, dtype=np.int64)])
    carry = glob[sorted(v for k, v in bld.vid.items() if k[0] == last_row)]
    chunk = MeshChunk(first=next_id, vertices=verts[nc:], faces=glob[local], key=key,
                      corners=verts[local], carry=np.asarray(carry, np.int64))
    return chunk, glob


def mesh_field(f: Field, band_rows: int | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mesh a field whole: (vertices (V,3), faces (F,3) outward, colour id per face (F,))."""
    chunks = list(iter_mesh_field(f, band_rows))
    if not chunks:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    return (np.vstack([c.vertices for c in chunks]), np.vstack([c.faces for c in chunks]),
            np.concatenate([c.key for c in chunks]))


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
    """Sides of a vertical wall rectangle (see mesh_field for the tuple layout)."""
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


def triangulate_rect(sides: list[list[int]], verts: np.ndarray, tris: list, extra: list,
                     nv: int) -> None:
    """Triangulate a convex rectangle given as its four sides (each: its start corner and
    the vertices strictly inside it, in order around the rectangle) without degenerate
    triangles, appending to ``tris``; an added centre vertex goes to ``extra`` (its index
    is ``nv + len(extra)`` before the append).  Orientation is the caller's."""
    _triangulate(sides, verts, tris, extra, nv)


def greedy_rects(key: np.ndarray, valid: np.ndarray) -> Iterator[tuple[int, int, int, int]]:
    """Greedy rectangles (r0, r1, c0, c1), ends exclusive, of equal ``key`` over ``valid``."""
    return _greedy_rects(key, valid)
