"""The report's 3D viewer (issue 15): what templates/viewer.js draws, made from the Design.

The surface is first a list of axis-aligned rectangles ("quads", ``quads_of``): every bar
top, the exposed part of every side face (from the neighbour's height, or the anchor plane
at the plate's edge, up to the bar's top) split where side segments change its colour, and
the base plate's four walls: the surfaces of the 3MF's mesh, without its merging of coplanar
faces.  ``mesh_of`` cuts each quad into cells of about w / k and triangulates them with
every face's own vertices (colour and sky belong to a face) and without T-junctions: side
faces meeting on a vertical line share all their vertices there, so the rasteriser leaves
no pinhole cracks.  The overcast sky's irradiance E (render/sky.py, the function the
compiler's ``lit`` figure uses) is baked at every vertex, moved a hair inside its quad so
that it belongs to that face only; the browser interpolates E over the triangles and shows
srgb_encode(srgb_decode(colour) * E), viewing.md's lit colour.

Written into ``out/<name>/viewer/``: ``three.min.js`` (copied from the machine's three.js,
Debian's libjs-three or the npm package, so the report works offline), ``viewer.js``
(templates/viewer.js) and ``data.js`` (this module's data as one JavaScript assignment:
pages opened from disk may not fetch() files, but may load scripts).

Above ``MAX_BARS`` bars the viewer gets a decimated design (blocks of f x f bars: the tallest
height, the mean colour, no side segments) and the page says so; k shrinks with the design
(``SKY_LEVELS``).
"""

from __future__ import annotations

import base64
import json
import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..model.color import rgb8
from ..model.design import Design
from ..model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, FACE_TOP, Grid
from ..model.outputs import THREE_JS, VIEWER, VIEWER_DATA_JS, VIEWER_JS, view_render
from ..model.surface import surface_of

_REPO = Path(__file__).resolve().parents[2]
_VIEWER_JS = _REPO / "templates" / "viewer.js"
#: where three.js's single-file build may be (first found wins); PARALLAX_THREE_JS overrides
THREE_JS_PATHS = (
    Path("/usr/share/javascript/three/three.min.js"),  # Debian libjs-three
    _REPO / "node_modules" / "three" / "build" / "three.min.js",  # npm install three
)
#: the viewer's folder inside out/<name>/ (outputs.VIEWER_FILES are its files)
FOLDER = VIEWER
#: designs with more bars are shown decimated
MAX_BARS = 256 * 256
#: sky cells per bar width by design size: (most bars, cells); 1 above.  Measured on random
#: heights: 64 x 64 at 4 gives 0.35 M vertices, 128 x 128 at 2 0.57 M, 256 x 256 at 1 1.2 M
#: (the sky kernel takes about 3 s a million)
SKY_LEVELS = ((64 * 64, 4), (128 * 128, 2))
#: sky points are moved this fraction of a bar width inside their quad
INSET = 1e-4


@dataclass(frozen=True)
class Quads:
    """Axis-aligned rectangles of the surface, in the plate frame (mm, base bottom at z = 0).

    face : (Q,) int, geometry.FACE_* (the outward normal).  Each quad spans a0..a1 x b0..b1
    at the fixed coordinate c: a top (a, b, c) = (x, y, z), a +-x side (y, z, x), a +-y side
    (x, z, y).  color : (Q, 3) uint8 sRGB.  The last four quads are the base plate's walls.
    """

    face: np.ndarray
    a0: np.ndarray
    a1: np.ndarray
    b0: np.ndarray
    b1: np.ndarray
    c: np.ndarray
    color: np.ndarray

    @property
    def n(self) -> int:
        """Number of quads Q."""
        return int(self.face.size)


@dataclass(frozen=True)
class Mesh:
    """The triangles viewer.js draws: each quad cut into cells with its own vertices (colour
    and sky belong to a face), and no T-junctions (every vertex on an edge is a vertex of
    every triangle along that edge), so the rasteriser leaves no cracks.

    a, b : (V,) in-plane coordinates of each vertex in its quad (mm).  quad : (V,) its quad.
    triangles : (T, 3) int64 vertex indices.
    """

    a: np.ndarray
    b: np.ndarray
    quad: np.ndarray
    triangles: np.ndarray

    @property
    def n_vertices(self) -> int:
        """V."""
        return int(self.quad.size)

    def xyz(self, q: Quads, inset: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Plate coordinates (V,) x, y, z of the vertices, each moved ``inset`` mm into its
        quad (a sky point on an edge would belong to two faces)."""
        i = self.quad
        a = np.clip(self.a, q.a0[i] + inset, q.a1[i] - inset) if inset else self.a
        b = np.clip(self.b, q.b0[i] + inset, q.b1[i] - inset) if inset else self.b
        face, c = q.face[i], q.c[i]
        top, xs = face == FACE_TOP, (face == FACE_PX) | (face == FACE_NX)
        return (np.where(top | ~xs, a, c), np.where(top, b, np.where(xs, a, c)),
                np.where(top, c, b))


def find_three() -> Path | None:
    """three.js's single-file build on this machine (``make setup`` installs it), or None."""
    env = os.environ.get("PARALLAX_THREE_JS")
    for p in ((Path(env),) if env else THREE_JS_PATHS):
        if p.is_file():
            return p.resolve()
    return None


def decimated(design: Design, max_bars: int | None = None) -> tuple[Design, int, float]:
    """(the design the viewer draws, block size f, y shift in mm).

    f = 1 returns the design itself.  Above ``max_bars`` bars, blocks of f x f bars become one
    bar with the block's tallest height and mean colour (edge blocks padded with their edge),
    without side segments; the plate grows to a multiple of f bars, and the returned shift
    moves its far edge (row 0) back onto the real plate's.  ``max_bars`` defaults to MAX_BARS.
    """
    g = design.grid
    f = max(1, math.ceil(math.sqrt(g.nx * g.ny / (max_bars or MAX_BARS))))
    if f == 1:
        return design, 1, 0.0
    ny, nx = -(-g.ny // f), -(-g.nx // f)
    pad = ((0, ny * f - g.ny), (0, nx * f - g.nx))
    h = np.pad(design.heights, pad, mode="edge").reshape(ny, f, nx, f).max(axis=(1, 3))
    col = np.stack([np.pad(design.colors[..., k], pad, mode="edge") for k in range(3)], -1)
    col = col.reshape(ny, f, nx, f, 3).mean(axis=(1, 3))
    grid = Grid(nx * f * g.w, ny * f * g.w, nx, ny, g.base)
    small = Design(design.name, grid, h, col, views=design.views, base_color=design.base_color,
                   spec=design.spec)
    return small, f, g.size_y - grid.size_y


def _neighbour(h: np.ndarray, face: int) -> np.ndarray:
    """Height (ny, nx) of each bar's neighbour across side ``face`` (0 beyond the plate)."""
    out = np.zeros_like(h)
    if face == FACE_PX:
        out[:, :-1] = h[:, 1:]
    elif face == FACE_NX:
        out[:, 1:] = h[:, :-1]
    elif face == FACE_PY:  # +y is the previous row (row 0 is the far edge)
        out[1:, :] = h[:-1, :]
    else:
        out[:-1, :] = h[1:, :]
    return out


def _side_rects(g: Grid, r: np.ndarray, c: np.ndarray, face: int) -> tuple[np.ndarray, ...]:
    """(a0, a1, c) of side ``face`` of bars (r, c): its horizontal extent and fixed coordinate."""
    w = g.w
    x0, y1 = c * w, g.size_y - r * w
    if face in (FACE_PX, FACE_NX):
        return y1 - w, y1, x0 + (w if face == FACE_PX else 0.0)
    return x0, x0 + w, y1 - (0.0 if face == FACE_PY else w)


def quads_of(design: Design) -> Quads:
    """The surface of ``design`` as quads (``mesh_of`` cuts them into triangles), read through
    its surface model (compiler.model.surface)."""
    surf = surface_of(design)
    g, h = surf.grid, surf.heights
    w, b = g.w, g.base
    cols = rgb8(surf.colors)
    rr, cc = np.mgrid[0:g.ny, 0:g.nx]
    rr, cc = rr.ravel(), cc.ravel()
    parts = [(np.full(rr.size, FACE_TOP), cc * w, (cc + 1) * w, g.size_y - (rr + 1) * w,
              g.size_y - rr * w, b + h.ravel(), cols.reshape(-1, 3))]
    by_face = surf.side_segments()
    seg_keys = np.array([(r * g.nx + c) * 5 + f for r, c, f in by_face], np.int64)
    for face in (FACE_PX, FACE_NX, FACE_PY, FACE_NY):
        lo = _neighbour(h, face)
        r, c = np.nonzero(h > lo)
        a0, a1, fixed = _side_rects(g, r, c, face)
        plain = ~np.isin((r * g.nx + c) * 5 + face, seg_keys)
        parts.append((np.full(int(plain.sum()), face), a0[plain], a1[plain], b + lo[r, c][plain],
                      b + h[r, c][plain], fixed[plain], cols[r, c][plain]))
        rows = []
        for k in np.nonzero(~plain)[0]:
            ri, ci = int(r[k]), int(c[k])
            for z0, z1, col in surf.side_pieces(ri, ci, face, float(lo[ri, ci]), float(h[ri, ci])):
                rows.append((a0[k], a1[k], b + z0, b + z1, fixed[k], *rgb8(np.asarray(col))))
        if rows:
            t = np.array(rows, np.float64)
            parts.append((np.full(len(rows), face), t[:, 0], t[:, 1], t[:, 2], t[:, 3], t[:, 4],
                          t[:, 5:8].astype(np.uint8)))
    base = rgb8(np.asarray(surf.base_color))
    sx, sy = g.size_x, g.size_y
    walls = [(FACE_PX, 0.0, sy, sx), (FACE_NX, 0.0, sy, 0.0), (FACE_PY, 0.0, sx, sy),
             (FACE_NY, 0.0, sx, 0.0)]
    parts.append((np.array([f for f, *_ in walls]), np.array([a for _, a, _, _ in walls]),
                  np.array([a for _, _, a, _ in walls]), np.zeros(4), np.full(4, b),
                  np.array([x for *_, x in walls]), np.tile(base, (4, 1))))
    cat = [np.concatenate([p[k] for p in parts]) for k in range(7)]
    return Quads(cat[0].astype(np.int64), *[np.asarray(x, np.float64) for x in cat[1:6]],
                 cat[6].astype(np.uint8))


def _grid(n: np.ndarray, lo: np.ndarray, hi: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Point n of k + 1 from lo to hi (exactly lo at 0 and hi at k)."""
    return np.where(n == k, hi, lo + (hi - lo) * n / np.maximum(k, 1))


def _top_mesh(q: Quads, tops: np.ndarray, k: int) -> tuple[np.ndarray, ...]:
    """(a, b, quad, triangles) of the top quads ``tops``, each a k x k grid of cells."""
    per = (k + 1) ** 2
    qi = np.repeat(tops, per)
    n = np.tile(np.arange(per), tops.size)
    i, j = n % (k + 1), n // (k + 1)
    a, b = _grid(i, q.a0[qi], q.a1[qi], k), _grid(j, q.b0[qi], q.b1[qi], k)
    ci, cj = np.meshgrid(np.arange(k), np.arange(k))
    v00 = (cj * (k + 1) + ci).ravel()
    cell = np.stack([v00, v00 + 1, v00 + k + 2, v00, v00 + k + 2, v00 + k + 1], 1).reshape(-1, 3)
    tri = (np.arange(tops.size)[:, None, None] * per + cell[None]).reshape(-1, 3)
    return a, b, qi, tri


def _side_points(q: Quads, sides: np.ndarray, ka: np.ndarray, step: float, w: float,
                 base: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(side number, column, z) of every vertex of the side quads, sorted.

    Column i of side s is at a0 + (a1 - a0) i / ka[s]; each column has the side's z0, z1 and
    the lattice base + m step between them; its first and last column also every z0 / z1 of
    the other sides that meet on that vertical line (a bar corner), so that faces meeting
    there share their vertices."""
    z0, z1, face = q.b0[sides], q.b1[sides], q.face[sides]
    bar = z0 >= base  # not a base wall: those stay one cell tall
    m0 = np.where(bar, np.floor((z0 - base) / step) + 1, 1).astype(np.int64)
    m1 = np.where(bar, np.ceil((z1 - base) / step) - 1, 0).astype(np.int64)
    n_lat = np.maximum(m1 - m0 + 1, 0)
    s_lat = np.repeat(np.arange(sides.size), n_lat)
    z_lat = base + step * (np.repeat(m0, n_lat) + np.arange(s_lat.size) - np.repeat(np.cumsum(n_lat) - n_lat, n_lat))
    keep = (z_lat > z0[s_lat]) & (z_lat < z1[s_lat])
    s_row = np.concatenate([np.arange(sides.size), np.arange(sides.size), s_lat[keep]])
    z_row = np.concatenate([z0, z1, z_lat[keep]])
    cols = ka[s_row] + 1
    s_pt = np.repeat(s_row, cols)
    c_pt = np.arange(s_pt.size) - np.repeat(np.cumsum(cols) - cols, cols)
    z_pt = np.repeat(z_row, cols)
    # the vertical lines at a0 and a1: bar corners, keyed by their (x, y) in bar widths
    xs = (face == FACE_PX) | (face == FACE_NX)
    fixed = np.rint(q.c[sides] / w).astype(np.int64)
    keys = []
    for a in (q.a0[sides], q.a1[sides]):
        along = np.rint(a / w).astype(np.int64)
        keys.append(np.where(xs, fixed, along) * (1 << 20) + np.where(xs, along, fixed))
    # every (line, end height) as one exact integer: line * (number of heights) + height rank
    zs = np.unique(np.concatenate([z0, z1]))
    r0, r1 = np.searchsorted(zs, z0), np.searchsorted(zs, z1)
    nz = zs.size
    ends = np.unique(np.concatenate([keys[0] * nz + r0, keys[0] * nz + r1, keys[1] * nz + r0,
                                     keys[1] * nz + r1]))
    extra_s, extra_c, extra_z = [], [], []
    for e, col in ((0, np.zeros(sides.size, np.int64)), (1, ka)):
        lo = np.searchsorted(ends, keys[e] * nz + r0, side="right")
        hi = np.searchsorted(ends, keys[e] * nz + r1, side="left")
        cnt = np.maximum(hi - lo, 0)
        s_x = np.repeat(np.arange(sides.size), cnt)
        at = np.repeat(lo, cnt) + np.arange(s_x.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        extra_s.append(s_x)
        extra_c.append(col[s_x])
        extra_z.append(zs[ends[at] % nz])
    s_all = np.concatenate([s_pt, *extra_s])
    c_all = np.concatenate([c_pt, *extra_c])
    z_all = np.concatenate([z_pt, *extra_z])
    order = np.lexsort((z_all, c_all, s_all))
    s_all, c_all, z_all = s_all[order], c_all[order], z_all[order]
    dup = np.zeros(s_all.size, bool)
    dup[1:] = (s_all[1:] == s_all[:-1]) & (c_all[1:] == c_all[:-1]) & (z_all[1:] == z_all[:-1])
    return s_all[~dup], c_all[~dup], z_all[~dup]


def _zipper(s_pt: np.ndarray, c_pt: np.ndarray, z_pt: np.ndarray, ka: np.ndarray) -> np.ndarray:
    """Triangles (T, 3) joining each column of points (sorted by side, column, z) to the next
    column of its side, bottom to top: each triangle climbs one step of one of the two
    columns (lower z first, the left column first at equal z), so columns with different
    heights in them are joined without gaps."""
    n = s_pt.size
    first = np.ones(n, bool)
    first[1:] = (s_pt[1:] != s_pt[:-1]) | (c_pt[1:] != c_pt[:-1])
    width = int(ka.max()) + 2
    col_key = s_pt[first] * width + c_pt[first]  # sorted
    col_start = np.nonzero(first)[0]
    # every point but a column's first climbs the pair on its right (as the left column) and
    # the pair on its left (as the right column)
    climb_l = np.nonzero(~first & (c_pt < ka[s_pt]))[0]
    climb_r = np.nonzero(~first & (c_pt > 0))[0]
    idx = np.concatenate([climb_l, climb_r])
    right = np.concatenate([np.zeros(climb_l.size, np.int64), np.ones(climb_r.size, np.int64)])
    ps, pc = s_pt[idx], c_pt[idx] - right
    order = np.lexsort((right, z_pt[idx], pc, ps))
    idx, right, ps, pc = idx[order], right[order], ps[order], pc[order]
    new = np.ones(idx.size, bool)
    new[1:] = (ps[1:] != ps[:-1]) | (pc[1:] != pc[:-1])
    g0 = np.maximum.accumulate(np.where(new, np.arange(idx.size), 0))
    before_r = np.cumsum(right) - right
    n_r = before_r - before_r[g0]  # right-column climbs earlier in the pair
    n_l = np.arange(idx.size) - g0 - n_r
    left0 = col_start[np.searchsorted(col_key, ps * width + pc)]
    right0 = col_start[np.searchsorted(col_key, ps * width + pc + 1)]
    li, ri = left0 + n_l, right0 + n_r
    return np.where((right == 0)[:, None], np.stack([li, ri, li + 1], 1),
                    np.stack([li, ri, ri + 1], 1))


def mesh_of(q: Quads, k: int, w: float, base: float) -> Mesh:
    """The quads cut into cells of w / k (tops k x k, sides k wide and w / k tall on a common
    lattice of heights, the base walls once a cell along the plate), without T-junctions."""
    tops = np.nonzero(q.face == FACE_TOP)[0]
    ta, tb, tq, ttri = _top_mesh(q, tops, k)
    sides = np.nonzero(q.face != FACE_TOP)[0]
    ka = np.full(sides.size, k, np.int64)
    ka[-4:] = np.rint((q.a1 - q.a0)[sides[-4:]] / w).astype(np.int64) * k  # the base walls
    s_pt, c_pt, z_pt = _side_points(q, sides, ka, w / k, w, base)
    side_tri = _zipper(s_pt, c_pt, z_pt, ka) + ta.size
    sq = sides[s_pt]
    sa = _grid(c_pt, q.a0[sq], q.a1[sq], ka[s_pt])
    return Mesh(np.concatenate([ta, sa]), np.concatenate([tb, z_pt]), np.concatenate([tq, sq]),
                np.concatenate([ttri, side_tri]))


def bake_sky(design: Design, q: Quads, mesh: Mesh) -> np.ndarray:
    """Irradiance E (V,) in [0, 1] at every vertex of ``mesh`` (render.sky.irradiance), each
    point moved INSET bar widths into its quad."""
    from ..render.sky import irradiance

    g = design.grid
    x, y, z = mesh.xyz(q, INSET * g.w)
    face = q.face[mesh.quad]
    inside = z > g.base  # the base walls lie below the anchor plane: nothing above shades them
    e = np.full(x.size, 0.5)
    if inside.any():
        e[inside] = irradiance(design.heights, g, x[inside], y[inside], z[inside] - g.base,
                               face[inside])
    return np.clip(e, 0.0, 1.0)


def _b64(a: np.ndarray, dtype: str) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype).tobytes()).decode("ascii")


def pack(q: Quads, mesh: Mesh, unit: float) -> dict[str, Any]:
    """The mesh as viewer.js reads it (base64, little-endian), quad by quad in mesh order:
    ``quads`` (R), ``runs`` (R, 2) uint16 vertices and triangles of each, ``color`` (R, 3)
    uint8; per vertex ``xy`` (V, 2) uint16 (x, y in units of ``unit``: every vertex lies on
    that lattice) and ``z`` (V,) float32 mm; ``tri`` (T, 3) uint16, vertex numbers inside
    the triangle's quad.  About 10 bytes a vertex and 6 a triangle."""
    first = np.ones(mesh.quad.size, bool)
    first[1:] = mesh.quad[1:] != mesh.quad[:-1]
    starts = np.nonzero(first)[0]
    n_v = np.diff(np.append(starts, mesh.quad.size))
    tri_quad = mesh.quad[mesh.triangles[:, 0]]
    assert np.all(np.diff(tri_quad) >= 0) and np.all(tri_quad[:, None] == mesh.quad[mesh.triangles]), \
        "triangles come quad by quad, in the vertices' order"
    run_of_vertex = np.cumsum(first) - 1
    n_t = np.bincount(run_of_vertex[mesh.triangles[:, 0]], minlength=starts.size)
    local = mesh.triangles - starts[run_of_vertex[mesh.triangles[:, 0]]][:, None]
    x, y, z = mesh.xyz(q)
    xy = np.rint(np.stack([x, y], axis=1) / unit)
    assert np.allclose(xy * unit, np.stack([x, y], axis=1), atol=1e-6), "vertices on the lattice"
    assert n_v.max() < 1 << 16 and n_t.max() < 1 << 16 and xy.max() < 1 << 16
    return {"quads": int(starts.size), "runs": _b64(np.stack([n_v, n_t], axis=1), "<u2"),
            "color": _b64(q.color[mesh.quad[starts]], "u1"), "xy": _b64(xy, "<u2"),
            "z": _b64(z, "<f4"), "tri": _b64(local, "<u2")}


def _viewing(design: Design) -> tuple[float | None, str]:
    """(eye distance D in mm or None for inf, light) of the design's viewing model."""
    v = design.viewing
    return (v.distance_mm if v.near else None), v.light


def viewer_data(design: Design, targets: tuple, mesh: Any = None) -> dict[str, Any]:
    """What viewer.js draws: plate, views, eye, and the quads with their baked sky (JSON-able);
    a capped design (issue 22) as the faces of ``mesh``, its capped mesh (report/capview.py)."""
    if design.caps is not None:
        return _capped_data(design, targets, mesh)
    shown, f, dy = decimated(design)
    w = shown.grid.w
    q = quads_of(shown)
    bars = shown.grid.nx * shown.grid.ny
    level = next((k for most, k in SKY_LEVELS if bars <= most), 1)
    mesh = mesh_of(q, level, w, shown.grid.base)
    sky = bake_sky(shown, q, mesh)
    packed = pack(q, mesh, w / level)
    g = design.grid
    dist, light = _viewing(design)
    notes = []
    if f > 1:
        notes.append(f"Large design: the viewer shows it decimated to blocks of {f} x {f} bars "
                     f"({shown.grid.nx} x {shown.grid.ny}; tallest height and mean colour of "
                     f"each block, no side segments), so its pictures only approximate the "
                     f"renders.")
    n_tri = int(mesh.triangles.shape[0])
    notes.append(f"Sky lighting baked at {level} x {level} points per bar face width "
                 f"({mesh.n_vertices:,} points, {n_tri:,} triangles).")
    return {
        "format": "parallax-viewer/1",
        "name": design.name,
        "plate": {"size_x": g.size_x, "size_y": g.size_y, "base": g.base, "nx": g.nx, "ny": g.ny,
                  "h_max": float(np.max(design.heights))},
        "views": [{"name": t.name, "azimuth": float(t.azimuth), "elevation": float(t.elevation),
                   "width": int(t.rgb.shape[1]), "height": int(t.rgb.shape[0])} for t in targets],
        "distance_mm": dist, "light": light, "decimate": f, "sky_level": level, "notes": notes,
        "vertices": mesh.n_vertices, "triangles": n_tri, "unit": w / level, "dy": dy,
        **packed, "sky": _b64(np.rint(sky * 65535.0), "<u2"),
    }


def _capped_data(design: Design, targets: tuple, mesh: Any) -> dict[str, Any]:
    """viewer_data of a capped design: the capped mesh's triangles, face by face, sky baked
    with render/capsky.irradiance_capped (no decimation: capped designs have at most MAX_BARS)."""
    from .capview import capped_geometry, capped_sky, pack_capped

    g = design.grid
    assert mesh is not None, "a capped design's viewer draws its capped mesh"
    assert g.nx * g.ny <= MAX_BARS, "capped designs are not decimated"
    geo = capped_geometry(design, mesh)
    sky = capped_sky(design, geo)
    packed = pack_capped(geo)
    dist, light = _viewing(design)
    notes = [f"Capped bars ({design.caps.shape}): the capped mesh's {packed['triangles']:,} triangles, "
             f"sky lighting (with self-occlusion) baked at their {packed['vertices']:,} vertices."]
    return {
        "format": "parallax-viewer/1", "name": design.name,
        "plate": {"size_x": g.size_x, "size_y": g.size_y, "base": g.base, "nx": g.nx, "ny": g.ny,
                  "h_max": float(np.max(design.heights + design.caps.heights))},
        "views": [{"name": t.name, "azimuth": float(t.azimuth), "elevation": float(t.elevation),
                   "width": int(t.rgb.shape[1]), "height": int(t.rgb.shape[0])} for t in targets],
        "distance_mm": dist, "light": light, "decimate": 1, "sky_level": 1, "notes": notes, "dy": 0.0,
        **packed, "sky": _b64(np.rint(sky * 65535.0), "<u2"),
    }


def write_viewer(design: Design, targets: tuple, out_dir: Path, mesh: Any = None) -> dict[str, Any] | None:
    """Write ``out_dir/viewer/`` and return what the report template needs, or None when
    three.js is not installed, there is no view, or the design is capped and ``mesh`` (its
    capped mesh, which the build passes) is None, the report then having no viewer.

    Returns
    -------
    dict with ``three``, ``script``, ``data`` (relative links), ``views`` (list of {index,
    name, label, target, ideal, persp, lit}: links to the renders beside the canvas), ``notes``
    (sentences), ``distance`` (text), ``light`` (text), ``lit`` (bool: the sky toggle exists).
    """
    three = find_three()
    if three is None or not _VIEWER_JS.is_file() or not targets or (design.caps is not None and mesh is None):
        return None
    out = Path(out_dir)
    (out / FOLDER).mkdir(parents=True, exist_ok=True)
    shutil.copyfile(three, out / THREE_JS)
    shutil.copyfile(_VIEWER_JS, out / VIEWER_JS)
    data = viewer_data(design, targets, mesh)
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
    (out / VIEWER_DATA_JS).write_text(f"window.PARALLAX_VIEWER = {text};\n", encoding="utf-8",
                                      newline="\n")
    def link(name: str, kind: str) -> str | None:
        rel = view_render(name, kind)  # the one table of output paths
        return rel if (out / rel).is_file() else None

    views = [{"index": k, "name": v["name"],
              "label": f"{v['name']} ({v['azimuth']:g}\u00b0, {v['elevation']:g}\u00b0)",
              **{kind: link(v["name"], kind) for kind in ("target", "ideal", "persp", "lit")}}
             for k, v in enumerate(data["views"])]
    dist = data["distance_mm"]
    return {"three": THREE_JS, "script": VIEWER_JS, "data": VIEWER_DATA_JS, "views": views,
            "notes": data["notes"],
            "distance": "no near eye (viewing.distance_mm: inf)" if dist is None else f"{dist:g} mm",
            "near": dist is not None, "light": data["light"], "sweep_max": 100 * len(views)}
