"""The frame of ../shared/geometry.md as pure functions (no I/O).

Millimetres; x right, y away from the front viewer, z up.  Bar (r, c) is the box
x in [c*w, (c+1)*w], y in [size_y - (r+1)*w, size_y - r*w], z in [base, base + h[r, c]].
Arrays are image-like: row 0 is the far edge (largest y), column 0 the left edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: face ids used by every renderer and emitter
FACE_TOP, FACE_PX, FACE_NX, FACE_PY, FACE_NY = 0, 1, 2, 3, 4
FACE_NAMES = ("top", "+x", "-x", "+y", "-y")
#: offset of the stratified sub-ray grid (s > 1), in sub-cells, x then image rows (see pixel_anchors)
SUB_SHIFT = (0.0137, -0.0291)


@dataclass(frozen=True)
class Grid:
    """Plate geometry.

    Attributes
    ----------
    size_x, size_y : float, mm, footprint.
    nx, ny : int, bars along x (columns) and y (rows).
    base : float, mm, base plate thickness (the anchor plane is z = base).
    """

    size_x: float
    size_y: float
    nx: int
    ny: int
    base: float = 1.0

    @property
    def w(self) -> float:
        """Bar width in mm."""
        return self.size_x / self.nx

    @property
    def shape(self) -> tuple[int, int]:
        """Array shape (ny, nx) of heights."""
        return (self.ny, self.nx)

    def with_bars(self, nx: int, ny: int) -> Grid:
        """Same plate, another bar grid."""
        return Grid(self.size_x, self.size_y, nx, ny, self.base)


def view_dir(azimuth: float, elevation: float) -> np.ndarray:
    """Unit vector from the plate towards the viewer, shape (3,)."""
    az, el = math.radians(azimuth), math.radians(elevation)
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def horizontal_dir(azimuth: float) -> tuple[float, float]:
    """Unit (ux, uy) towards the viewer in the xy plane, with exact zeros at multiples of 90."""
    a = float(azimuth) % 360.0
    exact = {0.0: (1.0, 0.0), 90.0: (0.0, 1.0), 180.0: (-1.0, 0.0), 270.0: (0.0, -1.0)}
    if a in exact:
        return exact[a]
    r = math.radians(a)
    return (math.cos(r), math.sin(r))


def tan_elevation(elevation: float) -> float:
    """tan(el); +inf at 90 degrees."""
    if elevation >= 90.0:
        return math.inf
    return math.tan(math.radians(elevation))


def pixel_anchors(
    grid: Grid, height: int, width: int, s: int = 1, shift: tuple[float, float] | None = None,
    rows: tuple[int, int] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Ray anchors on the anchor plane, s x s stratified per pixel cell.

    ``rows = (i0, i1)`` gives only the image rows i0..i1-1 (the same numbers as those rows
    of the whole image), for renderers that work in blocks of rows.

    Returns
    -------
    x, y : ndarray of shape (height, width, s, s) (height = i1 - i0 with ``rows``), float64, mm.
        Pixel (i, j) sub-ray (a, b) is at x = (j + (b + 0.5 + SUB_SHIFT[0])/s) * size_x / width,
        y = size_y - (i + (a + 0.5 + SUB_SHIFT[1])/s) * size_y / height.  With s = 1 there is
        no shift: these are geometry.md's pixel anchors.  With s > 1 the stratified grid is
        shifted by a small odd fraction of a sub-cell so that no sub-ray runs exactly through
        bar corners or along bar edges (at 45 degrees a regular grid does so systematically,
        and a measure-zero graze would then decide whole sub-rays).  ``shift`` overrides the
        offset (in sub-cells; the optimiser varies it between phases).
    """
    dx, dy = (SUB_SHIFT if s > 1 else (0.0, 0.0)) if shift is None else shift
    subx = (np.arange(s) + 0.5 + dx) / s
    suby = (np.arange(s) + 0.5 + dy) / s
    i0, i1 = (0, height) if rows is None else rows
    jj = np.arange(width)[None, :, None, None] + subx[None, None, None, :]
    ii = np.arange(i0, i1)[:, None, None, None] + suby[None, None, :, None]
    x = np.broadcast_to(jj * (grid.size_x / width), (i1 - i0, width, s, s))
    y = np.broadcast_to(grid.size_y - ii * (grid.size_y / height), (i1 - i0, width, s, s))
    return np.ascontiguousarray(x), np.ascontiguousarray(y)


def bar_rect(grid: Grid, r: int, c: int) -> tuple[float, float, float, float]:
    """Footprint of bar (r, c) as (x0, y0, x1, y1), mm."""
    w = grid.w
    return c * w, grid.size_y - (r + 1) * w, (c + 1) * w, grid.size_y - r * w


def bar_box(grid: Grid, r: int, c: int, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Box of bar (r, c) with height h as (lo, hi) corners, each shape (3,), mm."""
    x0, y0, x1, y1 = bar_rect(grid, r, c)
    return np.array([x0, y0, grid.base]), np.array([x1, y1, grid.base + h])


def cell_of(grid: Grid, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(row, col) integer cell indices of plate points (may lie outside the grid)."""
    w = grid.w
    col = np.floor(x / w).astype(np.int64)
    row = np.floor((grid.size_y - y) / w).astype(np.int64)
    return row, col
