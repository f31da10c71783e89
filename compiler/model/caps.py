"""Capped bars (issue 22): every bar's top carries a cap of planar faces rising from the bar's
top edges to an apex line or point (geometry.md: never below the bar's height, never outside
its column; a cap of height 0 is the flat bar).

A cap is described the same way for every shape, so that the renderer (render/capped.py) and
the mesher (mesh/capped.py) need nothing shape-specific:

* ``planes()`` (ny * nx, K, 3): the column of bar (r, c) is the box of geometry.md cut by the
  half-spaces z <= a x + b y + c (mm, geometry.md frame, z from the base bottom) of its K cap
  planes; K is the same for every bar (a flat bar repeats its top plane).  The column is
  convex, so a ray meets it on one interval (Cyrus-Beck clipping).
* ``plane_kinds()`` (ny * nx, K) int: the face id a ray hitting that plane reports:
  geometry.FACE_TOP for a flat top (cap height 0), ``CAP_FACE0 + k`` for cap face k.
* ``edge_profile(r, c, side)``: the top's height along one of the bar's four top edges as a
  polyline [(t, z), ...] over the edge's global parameter t in [0, 1] (edges along x run
  with x, edges along y with y), the wall between two bars is the region between their
  profiles;
* ``cap_polygons(r, c)``: (kind, corners (k, 2) in the cell's unit square (u along x,
  v along y), counter-clockwise seen from above) of every top face, z given by the planes;
* ``face_table()`` (ny * nx, CAP_FACE0 + n_cap, 3): the sRGB colour of every face id of every
  bar (tops and walls the bar colour, cap faces their own).

``Ridges`` is the first shape: two faces meeting at a ridge along x or y over the bar's centre
line.  N-face pyramids are the next one: N planes through an apex point, edge profiles flat.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .faces import FACE_NORMALS, Face
from .geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, FACE_TOP, Grid

#: face id of a cap's first face (ids 0..4 are geometry.FACE_*)
CAP_FACE0 = 5
#: cap heights below this (mm) are flat tops
CAP_EPS = 1e-6
#: the four top edges of a bar: (side id, fixed axis, fixed at the high end)
SIDES = (FACE_NY, FACE_PY, FACE_NX, FACE_PX)


@dataclass(frozen=True, eq=False)
class Ridges:
    """Bars each capped by a ridge: two planar faces from the bar's two top edges along
    ``axis`` up to a ridge line over the bar's centre line, ``cap`` mm above the bar's top.

    Attributes
    ----------
    grid : Grid.
    heights : (ny, nx) float64, mm above the anchor plane of the bar's top edges (the cap's foot).
    colors : (ny, nx, 3) sRGB of the bar's walls (and of its top when flat).
    cap : (ny, nx) float64, mm, the ridge's height above ``heights`` (0: a flat bar).
    axis : "x" (ridges run along x; faces look towards -y and +y) or "y" (faces look
        towards -x and +x).
    cap_colors : (ny, nx, 2, 3) sRGB of the two cap faces: face 0 looks towards the axis'
        low side (-y for axis x, -x for axis y), face 1 towards the high side.
    """

    grid: Grid
    heights: np.ndarray
    colors: np.ndarray
    cap: np.ndarray
    axis: str = "x"
    cap_colors: np.ndarray = field(default=None)  # type: ignore[assignment]
    base_color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    palette_index: None = None
    bands: None = None
    segments: tuple = ()
    shape = "ridges"

    def __post_init__(self) -> None:
        g = self.grid
        if self.axis not in ("x", "y"):
            raise ValueError(f"ridge axis must be 'x' or 'y', got {self.axis!r}")
        h = np.asarray(self.heights, np.float64)
        cap = np.asarray(self.cap, np.float64)
        if h.shape != g.shape or cap.shape != g.shape:
            raise ValueError(f"heights {h.shape} and cap {cap.shape} must be {g.shape}")
        if np.any(cap < 0):
            raise ValueError("a cap height must be >= 0")
        object.__setattr__(self, "heights", h)
        object.__setattr__(self, "cap", np.where(cap < CAP_EPS, 0.0, cap))
        object.__setattr__(self, "colors", np.asarray(self.colors, np.float64))
        cc = self.cap_colors
        cc = (np.repeat(self.colors[:, :, None, :], 2, axis=2) if cc is None
              else np.asarray(cc, np.float64))
        object.__setattr__(self, "cap_colors", cc)

    n_cap = 2

    # --- geometry of one bar -------------------------------------------------------------

    def _box(self, r: int, c: int) -> tuple[float, float, float, float, float]:
        g = self.grid
        w = g.w
        return c * w, (c + 1) * w, g.size_y - (r + 1) * w, g.size_y - r * w, g.base + self.heights[r, c]

    def planes(self) -> np.ndarray:
        """(ny * nx, 2, 3) cap planes (a, b, c): the column lies below z = a x + b y + c."""
        g = self.grid
        ny, nx = g.shape
        w = g.w
        half = 0.5 * w
        rr, cc = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
        top = g.base + self.heights
        slope = self.cap / half
        out = np.zeros((ny, nx, 2, 3))
        if self.axis == "x":
            lo = g.size_y - (rr + 1) * w  # y0
            hi = g.size_y - rr * w
            out[..., 0, 1], out[..., 0, 2] = slope, top - slope * lo
            out[..., 1, 1], out[..., 1, 2] = -slope, top + slope * hi
        else:
            lo, hi = cc * w, (cc + 1) * w
            out[..., 0, 0], out[..., 0, 2] = slope, top - slope * lo
            out[..., 1, 0], out[..., 1, 2] = -slope, top + slope * hi
        return out.reshape(ny * nx, 2, 3)

    def plane_kinds(self) -> np.ndarray:
        """(ny * nx, 2) face id per plane: FACE_TOP for a flat bar, CAP_FACE0 + k else."""
        flat = (self.cap == 0).reshape(-1, 1)
        return np.where(flat, FACE_TOP, CAP_FACE0 + np.arange(2)[None, :]).astype(np.int8)

    def face_table(self) -> np.ndarray:
        """(ny * nx, CAP_FACE0 + 2, 3) sRGB per face id: tops and walls the bar colour."""
        n = self.grid.nx * self.grid.ny
        tab = np.repeat(self.colors.reshape(n, 1, 3), CAP_FACE0 + 2, axis=1)
        tab[:, CAP_FACE0:] = self.cap_colors.reshape(n, 2, 3)
        return tab

    def edge_profile(self, r: int, c: int, side: int) -> list[tuple[float, float]]:
        """Absolute top height (mm) along one top edge of bar (r, c): [(t, z)], t in [0, 1]
        along the edge's global direction (+x for the -y/+y edges, +y for the -x/+x ones)."""
        z = self.grid.base + self.heights[r, c]
        hcap = self.cap[r, c]
        along_x = side in (FACE_NY, FACE_PY)
        # a ridge along x rises in the middle of the edges along y, and vice versa
        if hcap > 0 and along_x == (self.axis == "y"):
            return [(0.0, z), (0.5, z + hcap), (1.0, z)]
        return [(0.0, z), (1.0, z)]

    def cap_polygons(self, r: int, c: int) -> list[tuple[int, np.ndarray]]:
        """(face id, corners (k, 2) in the unit square, counter-clockwise from above)."""
        if self.cap[r, c] == 0:
            return [(FACE_TOP, np.array([(0, 0), (1, 0), (1, 1), (0, 1)], np.float64))]
        if self.axis == "x":
            low = [(0, 0), (1, 0), (1, 0.5), (0, 0.5)]
            high = [(0, 0.5), (1, 0.5), (1, 1), (0, 1)]
        else:
            low = [(0, 0), (0.5, 0), (0.5, 1), (0, 1)]
            high = [(0.5, 0), (1, 0), (1, 1), (0.5, 1)]
        return [(CAP_FACE0, np.array(low, np.float64)), (CAP_FACE0 + 1, np.array(high, np.float64))]

    def top_z(self, r: int, c: int, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Absolute top height (mm) of bar (r, c) at plate points inside its square."""
        p = self.planes()[r * self.grid.nx + c]
        return np.min(p[:, 0][:, None] * x + p[:, 1][:, None] * y + p[:, 2][:, None], axis=0)

    # --- the Surface protocol --------------------------------------------------------------

    def side_segments(self) -> dict:
        """No side segments on capped bars yet."""
        return {}

    def side_pieces(self, r: int, c: int, face: int, lo: float, hi: float) -> list:
        """One piece of the bar colour (capped bars carry no segments yet)."""
        return [(lo, hi, self.colors[r, c])]

    def faces(self, r: int, c: int) -> tuple[Face, ...]:
        """Every planar face of bar (r, c): the cap faces (or the flat top) and four walls
        from the anchor plane to the top (the gable walls are pentagons), outward normals."""
        x0, x1, y0, y1, _ = self._box(r, c)
        z0 = self.grid.base
        out = []
        w = self.grid.w
        for kind, uv in self.cap_polygons(r, c):
            x, y = x0 + uv[:, 0] * w, y0 + uv[:, 1] * w
            pts = np.column_stack([x, y, self.top_z(r, c, x, y)])
            n = np.cross(pts[1] - pts[0], pts[2] - pts[0])
            col = self.colors[r, c] if kind == FACE_TOP else self.cap_colors[r, c, kind - CAP_FACE0]
            out.append(Face(kind, n / np.linalg.norm(n), pts, col))
        walls = {FACE_PX: ((x1, y0), (x1, y1)), FACE_NX: ((x0, y1), (x0, y0)),
                 FACE_PY: ((x1, y1), (x0, y1)), FACE_NY: ((x0, y0), (x1, y0))}
        for kind, (a, b) in walls.items():
            prof = self.edge_profile(r, c, kind)
            forward = (b[0] - a[0]) + (b[1] - a[1]) > 0  # a -> b runs along +x / +y
            g0 = a if forward else b
            g1 = b if forward else a
            tops = [(g0[0] + t * (g1[0] - g0[0]), g0[1] + t * (g1[1] - g0[1]), z) for t, z in prof]
            pts = [(a[0], a[1], z0), (b[0], b[1], z0), *(tops[::-1] if forward else tops)]
            out.append(Face(kind, np.array(FACE_NORMALS[kind]), np.array(pts, np.float64),
                            self.colors[r, c]))
        return tuple(out)


#: azimuths (degrees) this close are one group
AZ_TOL = 1e-6


def ridge_axis(azimuths: list[float]) -> str | None:
    """The ridges' axis for views at ``azimuths`` (degrees): "x" for views towards -y / +y (az 270
    and 90), "y" for views towards -x / +x (az 0 and 180); None unless the views fall into exactly
    two opposite groups on one of these axes (a ridge's two faces, one turned to each group)."""
    def same(a: float, b: float) -> bool:
        d = (a - b) % 360.0
        return min(d, 360.0 - d) <= AZ_TOL

    for axis, pair in (("x", (90.0, 270.0)), ("y", (0.0, 180.0))):
        groups = {next((k for k, p in enumerate(pair) if same(a, p)), -1) for a in azimuths}
        if groups == {0, 1}:
            return axis
    return None


def ridges_for(grid: Grid, heights: np.ndarray, colors: np.ndarray, tilt_deg: float,
               axis: str, cap_colors: np.ndarray | None = None) -> Ridges:
    """Ridges whose faces are all tilted by ``tilt_deg`` from the horizontal (cap height
    w/2 tan(tilt)), e.g. the views' elevation for two opposite views (facets.md)."""
    hcap = 0.5 * grid.w * np.tan(np.radians(tilt_deg))
    return Ridges(grid, heights, colors, np.full(grid.shape, hcap), axis, cap_colors)
