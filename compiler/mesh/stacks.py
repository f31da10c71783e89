"""Band solids: columns of filled z-intervals on a grid -> one closed, outward-oriented
2-manifold triangle mesh (possibly of several pieces), in O(faces), without booleans.

The solid of one filament of a banded design (compiler/fdm/bands.py) is, per bar, the union
of that filament's bands (and the base plate for the base's filament): a ``Stacks`` of
intervals per grid cell.  Its surface is made of axis-aligned rectangles:

* horizontal faces at every interval end (tops facing +z, bottoms -z), greedy-merged per
  height and orientation;
* walls on every grid line where exactly one of the two columns beside it is filled
  (their intervals' symmetric difference), merged along the line;

each triangulated with *every* mesh vertex on its boundary, so there are no T-junctions.

Where solids touch only along an edge or at a point (a band over the neighbour's band, a
checkerboard corner), one position carries several vertices: a vertex is identified by its
corner line, its height and its *copy*, the cycle of the surface's link around it to which
a face belongs.  The link of a vertex is the octahedron of the 8 octants around it (4
columns x below / above); the surface crosses it in arcs (the 12 quarter-planes that
separate a filled from an empty octant); at each of the 6 axis directions the arcs present
are paired so that solids touching only there are kept apart; the cycles of arcs are the
copies (``LINK_TABLE``, computed once for the 256 configurations).

A cycle can pass an axis direction twice (a "figure 8": the solid around the vertex is one
piece but the empty space two, touching along that edge), and two such vertices can end one
edge that four faces share.  So every edge where two solids touch along a line gets a
midpoint with one copy per solid: on a horizontal edge (two cells across a grid line with
opposite steps at one height) the faces of each solid pass through their own copy of the
cell's midpoint; on a vertical one (a checkerboard of four columns) the corner line gets an
extra height halfway.  Every edge is then shared by exactly two triangles; a vertex may
still be shared by two sheets that touch only there (manifold3d splits such vertices).
"""

from __future__ import annotations

import bisect
import itertools
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from .heightfield import MeshChunk, greedy_rects, snap_levels, triangulate_rect

# octants: q * 2 + u, q = 0 NW, 1 NE, 2 SE, 3 SW (clockwise seen from above), u = 1 above
# arcs: 0..3 the horizontal quarter over quadrant q; 4 + 2 d + u the vertical quarter-plane
# along ray d (0 N between NW|NE, 1 E between NE|SE, 2 S between SE|SW, 3 W between SW|NW)
# in half u


def _axis_cycles() -> list[list[tuple[str, int]]]:
    """Around each of the 6 axis rays: the cyclic sequence of (octant / arc) it meets."""
    up = []
    down = []
    for q in range(4):
        up += [("o", q * 2 + 1), ("a", 4 + 2 * q + 1)]
        down += [("o", q * 2), ("a", 4 + 2 * q)]
    out = [up, down]
    for d in range(4):
        a, b = d, (d + 1) % 4
        out.append([("o", a * 2), ("a", a), ("o", a * 2 + 1), ("a", 4 + 2 * d + 1),
                    ("o", b * 2 + 1), ("a", b), ("o", b * 2), ("a", 4 + 2 * d)])
    return out


def _arc_sides(arc: int) -> tuple[int, int]:
    if arc < 4:
        return arc * 2, arc * 2 + 1
    d, u = divmod(arc - 4, 2)
    return d * 2 + u, ((d + 1) % 4) * 2 + u


def _find(parent: list[int], x: int) -> int:
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


def _link_table() -> np.ndarray:
    """(256, 12) int8: the copy index of every arc present in each configuration, else -1."""
    cycles = _axis_cycles()
    table = np.full((256, 12), -1, np.int8)
    for cfg in range(256):
        filled = [(cfg >> o) & 1 for o in range(8)]
        present = [filled[_arc_sides(a)[0]] != filled[_arc_sides(a)[1]] for a in range(12)]
        parent = list(range(12))
        for cyc in cycles:
            n = len(cyc)
            arcs_at = [i for i in range(n) if cyc[i][0] == "a" and present[cyc[i][1]]]
            # pair the two present arcs bounding each run of filled octants
            for k, i in enumerate(arcs_at):
                nxt = arcs_at[(k + 1) % len(arcs_at)]
                if nxt == i:
                    continue
                between = [cyc[(i + t) % n] for t in range(1, (nxt - i) % n)]
                if all(filled[o] for kind, o in between if kind == "o"):
                    parent[_find(parent, cyc[i][1])] = _find(parent, cyc[nxt][1])
        roots: dict[int, int] = {}
        for a in range(12):
            if present[a]:
                table[cfg, a] = roots.setdefault(_find(parent, a), len(roots))
    return table


LINK_TABLE = _link_table()

# octant o = q * 2 + u as a direction from the vertex (x east, y north, z up)
_OCTANT_DIR = np.array([[(-1, 1, 1, -1)[q] * 1.0, (1, 1, -1, -1)[q] * 1.0, 2.0 * u - 1.0]
                        for q in range(4) for u in (0, 1)])


def _copy_dirs() -> np.ndarray:
    """(256, 8, 3): per configuration and copy, the unit direction into that copy's solid
    (the sum over its arcs of the step from the empty octant to the filled one: minus the
    arcs' outward normals), zero where the configuration has a single copy.  Over all 256
    configurations two copies' directions are at least 1.63 apart (tests/test_mesh.py)."""
    out = np.zeros((256, 8, 3))
    for cfg in range(256):
        n = int(LINK_TABLE[cfg].max()) + 1
        if n < 2:
            continue
        for a in range(12):
            k = int(LINK_TABLE[cfg, a])
            if k >= 0:
                o1, o2 = _arc_sides(a)
                f, e = (o1, o2) if (cfg >> o1) & 1 else (o2, o1)
                out[cfg, k] += _OCTANT_DIR[f] - _OCTANT_DIR[e]
        norm = np.linalg.norm(out[cfg], axis=1, keepdims=True)
        out[cfg] /= np.where(norm > 0, norm, 1.0)
    return out


COPY_DIRS = _copy_dirs()
#: how far ``separate`` meshes move each vertex copy into its own solid, mm: more than
#: CuraEngine's vertex_meld_distance (0.03 mm, mesh.cpp), far below a nozzle width
SEPARATION_MM = 0.05


@dataclass(frozen=True)
class Stacks:
    """Filled z-intervals of every cell of a grid (the solid to mesh).

    Cell (r, c) is x in [c w, (c + 1) w], y in [size_y - (r + 1) w, size_y - r w]; its
    intervals are ``z0[start[i]:start[i + 1]]`` .. ``z1[...]`` with i = r * nx + c: sorted,
    disjoint and not touching (touching ones are one interval), absolute z in mm.
    """

    w: float
    size_y: float
    shape: tuple[int, int]
    start: np.ndarray
    z0: np.ndarray
    z1: np.ndarray

    def cells(self) -> list[list[tuple[float, float]]]:
        """Intervals of every cell (row-major)."""
        z0, z1, st = self.z0.tolist(), self.z1.tolist(), self.start.tolist()
        return [list(zip(z0[st[i]:st[i + 1]], z1[st[i]:st[i + 1]], strict=True))
                for i in range(len(st) - 1)]


def stacks_of(w: float, size_y: float, shape: tuple[int, int], bar: np.ndarray,
              z0: np.ndarray, z1: np.ndarray) -> Stacks:
    """Stacks from intervals in any order ((B,) flat cell index, bottoms, tops): sorted per
    cell, touching or overlapping ones joined, empty ones dropped; z values one float32
    number apart are taken as one (heightfield.snap_levels)."""
    bar = np.asarray(bar, np.int64)
    z0, z1 = np.asarray(z0, np.float64), np.asarray(z1, np.float64)
    if len(z0):
        u, rep = snap_levels(np.concatenate([z0, z1]))
        z0, z1 = rep[np.searchsorted(u, z0)], rep[np.searchsorted(u, z1)]
    keep = z1 > z0
    bar, z0, z1 = bar[keep], z0[keep], z1[keep]
    order = np.lexsort((z0, bar))
    bar, z0, z1 = bar[order], z0[order], z1[order]
    out_bar: list[int] = []
    out0: list[float] = []
    out1: list[float] = []
    for b, a, c in zip(bar.tolist(), z0.tolist(), z1.tolist(), strict=True):
        if out_bar and out_bar[-1] == b and a <= out1[-1]:
            out1[-1] = max(out1[-1], c)
        else:
            out_bar.append(b)
            out0.append(a)
            out1.append(c)
    n = shape[0] * shape[1]
    start = np.concatenate([[0], np.cumsum(np.bincount(np.array(out_bar, np.int64),
                                                       minlength=n))]).astype(np.int64)
    return Stacks(float(w), float(size_y), (int(shape[0]), int(shape[1])), start,
                  np.array(out0, np.float64), np.array(out1, np.float64))


def _filled(iv: list[tuple[float, float]], z: float, above: bool) -> bool:
    """Whether intervals ``iv`` fill the point just above (or below) z."""
    k = bisect.bisect_right(iv, (z, np.inf)) - 1
    if above:
        return k >= 0 and iv[k][0] <= z < iv[k][1]
    k2 = bisect.bisect_left(iv, (z, -np.inf)) - 1
    return k2 >= 0 and iv[k2][0] < z <= iv[k2][1]


def _xor(a: list[tuple[float, float]], b: list[tuple[float, float]]
         ) -> list[tuple[float, float, int]]:
    """Where exactly one of two interval lists is filled: (z0, z1, side), side 0 = ``a``."""
    zs = sorted({z for iv in (a, b) for p in iv for z in p})
    out: list[tuple[float, float, int]] = []
    for lo, hi in itertools.pairwise(zs):
        mid = 0.5 * (lo + hi)
        fa = any(x0 < mid < x1 for x0, x1 in a)
        fb = any(x0 < mid < x1 for x0, x1 in b)
        if fa != fb:
            side = 0 if fa else 1
            if out and out[-1][2] == side and out[-1][1] == lo:
                out[-1] = (out[-1][0], hi, side)
            else:
                out.append((lo, hi, side))
    return out


# a horizontal face (r0, r1, c0, c1, z, sign) and a wall (axis, line, k0, k1, z0, z1, side):
# axis 0 is the plane x = line * w between columns line - 1 and line, over rows k0..k1 - 1;
# axis 1 the plane y = size_y - line * w between rows line - 1 and line, over columns;
# side 0: the solid is before the line (the west column, the north row)
HFace = tuple[int, int, int, int, float, int]
Wall = tuple[int, int, int, int, float, float, int]


class _Solid:
    """The faces of a Stacks, by bands of rows, and the vertex copies of its corners."""

    def __init__(self, s: Stacks, separate: float = 0.0):
        self.s = s
        self.separate = float(separate)
        self.ny, self.nx = s.shape
        self.iv = s.cells()
        self.cfg_cache: dict[tuple[int, int, float], int] = {}
        self.pinch_cache: dict[tuple[int, int, int, float], bool] = {}

    def cell(self, r: int, c: int) -> list[tuple[float, float]]:
        if 0 <= r < self.ny and 0 <= c < self.nx:
            return self.iv[r * self.nx + c]
        return []

    def hfaces(self, r0: int, r1: int) -> list[HFace]:
        levels: dict[tuple[float, int], list[tuple[int, int]]] = {}
        for r in range(r0, r1):
            for c in range(self.nx):
                for z0, z1 in self.cell(r, c):
                    levels.setdefault((z0, -1), []).append((r, c))
                    levels.setdefault((z1, 1), []).append((r, c))
        out: list[HFace] = []
        for (z, sign) in sorted(levels):
            cells = levels[(z, sign)]
            rows = [r for r, _ in cells]
            cols = [c for _, c in cells]
            a, b, c0, c1 = min(rows), max(rows) + 1, min(cols), max(cols) + 1
            valid = np.zeros((b - a, c1 - c0), bool)
            valid[np.array(rows) - a, np.array(cols) - c0] = True
            key = np.zeros(valid.shape, np.int64)
            out += [(p + a, q + a, u + c0, v + c0, z, sign)
                    for p, q, u, v in greedy_rects(key, valid)]
        return out

    def walls(self, r0: int, r1: int, last: bool) -> list[Wall]:
        out: list[Wall] = []
        for axis in (0, 1):
            if axis == 0:
                lines, ks = range(self.nx + 1), range(r0, r1)
            else:
                lines, ks = [*range(r0, r1), *([self.ny] if last else [])], range(self.nx)
            for line in lines:
                open_runs: dict[tuple[float, float, int], int] = {}
                for k in [*ks, None]:
                    pieces: set[tuple[float, float, int]] = set()
                    if k is not None:
                        a, b = ((self.cell(k, line - 1), self.cell(k, line)) if axis == 0
                                else (self.cell(line - 1, k), self.cell(line, k)))
                        pieces = set(_xor(a, b))
                    end = (k if k is not None else (r1 if axis == 0 else self.nx))
                    for pk in sorted(p for p in open_runs if p not in pieces):
                        out.append((axis, line, open_runs.pop(pk), end, *pk))
                    for pk in sorted(pieces):
                        open_runs.setdefault(pk, end)
        return out

    def pinched(self, axis: int, line: int, k: int, z: float) -> bool:
        """Whether the two cells across grid line ``line`` (``axis`` as for walls) at
        position ``k`` along it have opposite steps at height z (their solids touch along
        the edge there)."""
        key = (axis, line, k, z)
        hit = self.pinch_cache.get(key)
        if hit is None:
            a, b = ((self.cell(k, line - 1), self.cell(k, line)) if axis == 0
                    else (self.cell(line - 1, k), self.cell(line, k)))
            ab, aa = _filled(a, z, False), _filled(a, z, True)
            bb, ba = _filled(b, z, False), _filled(b, z, True)
            hit = self.pinch_cache[key] = (ab != aa) and ab == ba and aa == bb
        return hit

    def config(self, i: int, j: int, z: float) -> int:
        key = (i, j, z)
        cfg = self.cfg_cache.get(key)
        if cfg is None:
            cfg = 0
            for q, (r, c) in enumerate(((i - 1, j - 1), (i - 1, j), (i, j), (i, j - 1))):
                iv = self.cell(r, c)
                cfg |= _filled(iv, z, False) << (2 * q)
                cfg |= _filled(iv, z, True) << (2 * q + 1)
            self.cfg_cache[key] = cfg
        return cfg

    def copy(self, i: int, j: int, z: float, arc: int) -> int:
        k = int(LINK_TABLE[self.config(i, j, z), arc])
        assert k >= 0, f"no surface arc {arc} at corner {(i, j)} z {z}"
        return k


def _quad(i: int, j: int, r: int, c: int) -> int:
    """Quadrant of cell (r, c) around corner (i, j): 0 NW, 1 NE, 2 SE, 3 SW."""
    north, west = r == i - 1, c == j - 1
    return (0 if west else 1) if north else (3 if west else 2)


class _Band:
    """Vertices (with copies) and triangles of one band of rows."""

    def __init__(self, solid: _Solid, carried: dict[tuple, int], r0: int):
        self.solid = solid
        self.zs: dict[tuple[int, int], set[float]] = {}
        self.zsorted: dict[tuple[int, int], list[float]] = {}
        self.vid: dict[tuple, int] = {}
        self.pos: list[tuple[float, float, float]] = []
        self.glob: list[int] = []
        for key, gid in carried.items():
            self.vid[key] = len(self.pos)
            self.pos.append(self._key_xyz(key))
            self.glob.append(gid)
        self.n_carried = len(self.pos)

    def _xyz(self, i: int, j: int, z: float) -> tuple[float, float, float]:
        s = self.solid.s
        return (j * s.w, s.size_y - i * s.w, z)

    def add_faces(self, hf: list[HFace], walls: list[Wall], row: int | None = None) -> None:
        def add(i: int, j: int, z: float) -> None:
            if row is None or i == row:
                self.zs.setdefault((i, j), set()).add(z)

        for r0, r1, c0, c1, z, _ in hf:
            for i, j in ((r0, c0), (r0, c1), (r1, c0), (r1, c1)):
                add(i, j, z)
        for axis, line, k0, k1, z0, z1, _ in walls:
            for k in (k0, k1):
                i, j = (k, line) if axis == 0 else (line, k)
                add(i, j, z0)
                add(i, j, z1)

    def split_checkerboards(self) -> None:
        """Add a midpoint height on every corner line segment where four columns meet in a
        checkerboard (two solids touching along the vertical edge)."""
        for (i, j), zset in self.zs.items():
            zl = sorted(zset)
            for za, zb in itertools.pairwise(zl):
                cfg = self.solid.config(i, j, za)
                ups = [(cfg >> (2 * q + 1)) & 1 for q in range(4)]
                if ups in ([1, 0, 1, 0], [0, 1, 0, 1]):
                    zset.add(0.5 * (za + zb))

    def has(self, i: int, j: int, z: float) -> bool:
        return z in self.zs.get((i, j), ())

    def _key_xyz(self, key: tuple) -> tuple[float, float, float]:
        if key[0] != "m":
            x, y, z = self._xyz(key[0], key[1], key[2])
        else:
            _, axis, line, k, z, _ = key
            s = self.solid.s
            x, y = ((line * s.w, s.size_y - (k + 0.5) * s.w) if axis == 0
                    else ((k + 0.5) * s.w, s.size_y - line * s.w))
        return (x, y, z)

    def shifts(self, n: int) -> np.ndarray | None:
        """(n, 3) mm: how far ``separate`` moves each of the band's first n vertices (the
        copies into their solids), or None when nothing moves."""
        if not self.solid.separate:
            return None
        out = np.zeros((n, 3))
        for key, v in self.vid.items():
            out[v] = self._into(key) * self.solid.separate
        return out

    def _into(self, key: tuple) -> np.ndarray:
        """Unit direction from a vertex copy's position into its own solid (zero for the
        only copy of a position): corners by COPY_DIRS, a midpoint towards its cell across
        the line and that cell's filled half."""
        if key[0] != "m":
            return COPY_DIRS[self.solid.config(key[0], key[1], key[2]), key[3]]
        _, axis, line, k, z, side = key
        if axis == 0:
            cell, across = (k, line - 1 + side), np.array([2.0 * side - 1.0, 0.0, 0.0])
        else:
            cell, across = (line - 1 + side, k), np.array([0.0, 1.0 - 2.0 * side, 0.0])
        up = _filled(self.solid.cell(*cell), z, True)
        return (across + np.array([0.0, 0.0, 1.0 if up else -1.0])) / np.sqrt(2.0)

    def midpoint(self, axis: int, line: int, k: int, z: float, side: int) -> int:
        key = ("m", axis, line, k, z, side)
        v = self.vid.get(key)
        if v is None:
            v = self.vid[key] = len(self.pos)
            self.pos.append(self._key_xyz(key))
        return v

    def between(self, i: int, j: int, z0: float, z1: float) -> list[float]:
        zl = self.zsorted.get((i, j))
        if zl is None:
            zl = self.zsorted[(i, j)] = sorted(self.zs.get((i, j), ()))
        return zl[bisect.bisect_right(zl, z0):bisect.bisect_left(zl, z1)]

    def vertex(self, i: int, j: int, z: float, arc: int) -> int:
        key = (i, j, z, self.solid.copy(i, j, z, arc))
        v = self.vid.get(key)
        if v is None:
            v = self.vid[key] = len(self.pos)
            self.pos.append(self._key_xyz(key))
        return v

    def side(self, axis: int, line: int, ks: list[int], z: float, solid_side: int,
             corner: Callable[[int], int]) -> list[int]:
        """Vertices of a rectangle side along grid line ``line`` (``axis`` as for walls) at
        height z, over corner positions ``ks`` (the last one excluded: it starts the next
        side): the start corner; then per cell the midpoint where two solids touch along
        it (the copy of the solid on ``solid_side`` of the line), and each inner corner
        that is a vertex.  ``corner(k)`` is the vertex at position k."""
        out = [corner(ks[0])]
        for a, b in itertools.pairwise(ks):
            k = min(a, b)
            if self.solid.pinched(axis, line, k, z):
                out.append(self.midpoint(axis, line, k, z, solid_side))
            if b != ks[-1]:
                i, j = (b, line) if axis == 0 else (line, b)
                if self.has(i, j, z):
                    out.append(corner(b))
        return out

    def hrect(self, f: HFace) -> list[list[int]]:
        r0, r1, c0, c1, z, _ = f

        def pt(i: int, j: int) -> int:
            r, c = (i if i < r1 else i - 1), (j if j < c1 else j - 1)
            return self.vertex(i, j, z, _quad(i, j, r, c))

        south = self.side(1, r1, list(range(c0, c1 + 1)), z, 0, lambda j: pt(r1, j))
        east = self.side(0, c1, list(range(r1, r0 - 1, -1)), z, 0, lambda i: pt(i, c1))
        north = self.side(1, r0, list(range(c1, c0 - 1, -1)), z, 1, lambda j: pt(r0, j))
        west = self.side(0, c0, list(range(r0, r1 + 1)), z, 1, lambda i: pt(i, c0))
        return [south, east, north, west]

    def vrect(self, wall: Wall) -> list[list[int]]:
        axis, line, k0, k1, z0, z1, solid_side = wall

        def ij(k: int) -> tuple[int, int]:
            return (k, line) if axis == 0 else (line, k)

        def pt(k: int, z: float) -> int:
            i, j = ij(k)
            kk = k if k < k1 else k - 1
            u = 1 if z < z1 else 0
            if axis == 0:
                d = 0 if kk == i - 1 else 2  # the wall runs north (N ray) or south (S ray)
            else:
                d = 3 if kk == j - 1 else 1  # west (W ray) or east (E ray)
            return self.vertex(i, j, z, 4 + 2 * d + u)

        bottom = self.side(axis, line, list(range(k0, k1 + 1)), z0, solid_side,
                           lambda k: pt(k, z0))
        up = [pt(k1, z0)] + [pt(k1, z) for z in self.between(*ij(k1), z0, z1)]
        top = self.side(axis, line, list(range(k1, k0 - 1, -1)), z1, solid_side,
                        lambda k: pt(k, z1))
        down = [pt(k0, z1)] + [pt(k0, z) for z in reversed(self.between(*ij(k0), z0, z1))]
        return [bottom, up, top, down]


def _on_row(key: tuple, row: int) -> bool:
    """Whether a vertex key lies on corner row ``row`` (a corner there, or the midpoint of
    a cell side along that row's grid line), so the next band shares it."""
    return key[0] == row or (key[0] == "m" and key[1] == 1 and key[2] == row)


def iter_stacks(s: Stacks, band_rows: int | None = None, separate: float = 0.0
                ) -> Iterator[MeshChunk]:
    """Mesh a Stacks band by band (rows r0..r1-1 at a time): MeshChunks whose concatenation
    is a closed, outward-oriented 2-manifold (``key`` 0 on every face).  Memory is bounded by
    a band; merging of faces stops at band boundaries.

    ``separate`` > 0 (mm; SEPARATION_MM for files without vertex identity, STL and what
    Cura hands CuraEngine) moves every vertex copy that shares its position with another
    that far into its own solid, so that merging vertices by position (below ``separate``)
    keeps the mesh 2-manifold.  The same triangles, slightly dented: not the exact volume."""
    ny = s.shape[0]
    rows = int(band_rows) if band_rows else max(ny, 1)
    bands = [(r0, min(r0 + rows, ny)) for r0 in range(0, ny, rows)]
    solid = _Solid(s, separate)
    cache: dict[int, tuple[list[HFace], list[Wall]]] = {}

    def faces_of(b: int) -> tuple[list[HFace], list[Wall]] | None:
        if b < 0 or b >= len(bands):
            return None
        if b not in cache:
            a, z = bands[b]
            cache[b] = (solid.hfaces(a, z), solid.walls(a, z, b == len(bands) - 1))
        return cache[b]

    carried: dict[tuple, int] = {}
    next_id = 0
    for b, (r0, r1) in enumerate(bands):
        for old in [k for k in cache if k < b - 1]:
            del cache[old]
        cur = faces_of(b)
        assert cur is not None
        band = _Band(solid, carried, r0)
        band.add_faces(*cur)
        prev, nxt = faces_of(b - 1), faces_of(b + 1)
        if prev is not None:
            band.add_faces(*prev, row=r0)
        if nxt is not None:
            band.add_faces(*nxt, row=r1)
        band.split_checkerboards()
        chunk, glob = _mesh_band(band, cur, next_id, r1)
        next_id = chunk.first + len(chunk.vertices)
        carried = {k: int(glob[v]) for k, v in band.vid.items() if _on_row(k, r1)}
        yield chunk


def _mesh_band(band: _Band, faces: tuple[list[HFace], list[Wall]], next_id: int,
               last_row: int) -> tuple[MeshChunk, np.ndarray]:
    hf, walls = faces
    polys: list[tuple[list[list[int]], int, int]] = []  # (sides, axis of the normal, sign)
    for f in hf:
        polys.append((band.hrect(f), 2, f[5]))
    for wall in walls:
        axis, side = wall[0], wall[6]
        # axis 0: a solid west of the line faces +x; axis 1: a solid north of it faces -y
        sign = (1 if side == 0 else -1) if axis == 0 else (-1 if side == 0 else 1)
        polys.append((band.vrect(wall), axis, sign))
    verts = np.array(band.pos, np.float64).reshape(-1, 3)
    tris: list[tuple[int, int, int]] = []
    tri_poly: list[int] = []
    extra: list[tuple[float, float, float]] = []
    for p, (sides, _, _) in enumerate(polys):
        n0 = len(tris)
        triangulate_rect(sides, verts, tris, extra, len(verts))
        tri_poly.extend([p] * (len(tris) - n0))
    if extra:
        verts = np.vstack([verts, np.array(extra, np.float64)])
    local = np.array(tris, np.int64).reshape(-1, 3)
    tp = np.array(tri_poly, np.int64)
    axis = np.array([p[1] for p in polys], np.int64)[tp] if len(tp) else np.zeros(0, np.int64)
    sign = np.array([p[2] for p in polys], np.float64)[tp] if len(tp) else np.zeros(0)
    if len(local):
        v = verts[local]
        nrm = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        flip = nrm[np.arange(len(local)), axis] * sign < 0
        local[flip] = local[flip][:, ::-1]
    shift = band.shifts(len(verts))  # after triangulating: the same triangles either way
    if shift is not None:
        verts = verts + shift
    nc = band.n_carried
    glob = np.concatenate([np.asarray(band.glob, np.int64),
                           next_id + np.arange(len(verts) - nc, dtype=np.int64)])
    carry = glob[sorted(v for k, v in band.vid.items() if _on_row(k, last_row))]
    chunk = MeshChunk(first=next_id, vertices=verts[nc:], faces=glob[local],
                      key=np.zeros(len(local), np.int64), corners=verts[local],
                      carry=np.asarray(carry, np.int64))
    return chunk, glob


def mesh_stacks(s: Stacks, band_rows: int | None = None, separate: float = 0.0
                ) -> tuple[np.ndarray, np.ndarray]:
    """Mesh a Stacks whole: (vertices (V, 3) mm, faces (F, 3) outward); ``separate`` as for
    ``iter_stacks``."""
    chunks = list(iter_stacks(s, band_rows, separate))
    if not chunks:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    return np.vstack([c.vertices for c in chunks]), np.vstack([c.faces for c in chunks])
