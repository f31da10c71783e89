"""View geometry: every ray of a view and the cells it crosses (the paper's slice).

A ray anchored at p on the anchor plane rises towards the viewer: at horizontal distance
``s`` from p (towards the viewer) it is ``s * tan(el)`` above the anchor plane.  The cell
it crosses between distances ``s_in`` and ``s_out`` blocks it iff that cell's bar is at least
``s_in * tan(el)`` tall, and the ray sees the *farthest* (largest ``s``) blocking cell: the
first one met coming from the viewer.  Cells farther than ``h_max / tan(el)`` can never
block and are left out, so a ray crosses about ``(h_max / (w tan el)) (|cos az| + |sin az|)``
cells.

Cells are stored viewer-first: column 0 is the farthest cell from the anchor, the last
column is the anchor cell (``s_in = 0``, which always blocks since h >= h_min > 0).
Invalid slots (outside the footprint, beyond reach, or zero-length corner grazes) have
``cell == n_cells`` so arrays can be indexed with one sentinel slot appended.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..model import budget
from ..model.geometry import (
    FACE_NX,
    FACE_NY,
    FACE_PX,
    FACE_PY,
    FACE_TOP,
    Grid,
)
from .sampling import RaySet, sample_rays

#: a slot is degenerate (a ray grazing a vertical corner edge) below this length, in bar widths
_ZERO_LEN = 1e-9


@dataclass(frozen=True)
class ViewRays:
    """All rays of one view on one grid.

    Attributes
    ----------
    grid : Grid the cells index (the unit grid in periodic mode).
    azimuth, elevation : float, degrees.
    height, width, s : int, image rows, columns, and s x s rays per pixel.
    cell : ndarray of shape (N, K), int32, flat bar index r * nx + c, or n_cells if invalid.
    off : ndarray of shape (N, K), float64, mm, ``s_in * tan(el)``: a bar blocks iff h >= off.
    off_out : ndarray of shape (N, K), float64, mm, ``s_out * tan(el)``: a blocking bar is hit
        on its side (at that height above the anchor plane) iff h >= off_out, else on its top.
    face : ndarray of shape (N, K), int8, the side face through which the ray enters the cell
        coming from the viewer (geometry.FACE_*).
    periodic : bool, cells wrap around the grid (repeating units).
    """

    grid: Grid
    azimuth: float
    elevation: float
    height: int
    width: int
    s: int
    cell: np.ndarray
    off: np.ndarray
    off_out: np.ndarray
    face: np.ndarray
    periodic: bool = False

    @property
    def n_rays(self) -> int:
        """Number of rays N = height * width * s * s."""
        return self.cell.shape[0]

    @property
    def n_cells(self) -> int:
        """Number of bars (the sentinel index)."""
        return self.grid.nx * self.grid.ny

    @property
    def crossings(self) -> int:
        """Number of valid ray-cell slots."""
        return int(np.count_nonzero(self.cell != self.n_cells))


def _axis_crossings(p: np.ndarray, u: np.ndarray, w: float, count: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distances at which rays from p (N,) moving with speeds u (N,) cross grid lines k*w.

    Returns (first cell index (N,), crossing distances (N, count), step sign (N,)); a ray
    with u = 0 crosses no line (distances inf).
    """
    pos, neg = u > 0, u < 0
    i0 = np.where(neg, np.ceil(p / w) - 1, np.floor(p / w))
    k = np.arange(count)[None, :]
    lines = np.where(neg[:, None], i0[:, None] - k, i0[:, None] + 1 + k) * w
    safe = np.where(pos | neg, u, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        dist = np.where((pos | neg)[:, None], (lines - p[:, None]) / safe[:, None], np.inf)
    return i0.astype(np.int64), dist, np.where(pos, 1, np.where(neg, -1, 0))


def _slots(grid: Grid, px: np.ndarray, py: np.ndarray, ux: np.ndarray, uy: np.ndarray,
           reach: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The cells each ray from (px, py) crosses towards the viewer, anchor first.

    ``ux``, ``uy`` and ``reach`` (horizontal mm) are per ray.  Returns (row, col, s_in, s_out,
    exit_x), each (N, K): the cell of slot m, the horizontal distances (mm) at which the ray
    enters and leaves it (slot 0, the anchor cell, is entered at 0; the last slot may be left
    at inf), and whether it leaves through an x grid line.
    """
    n, w = px.size, grid.w
    # rows grow towards -y, so in v = size_y - y the row step speed is -uy
    vx, vv = ux, -uy
    pv = grid.size_y - py
    top = float(reach.max(initial=0.0))
    mx = math.floor(top * float(np.abs(vx).max(initial=0.0)) / w) + 2 if top > 0 else 0
    mv = math.floor(top * float(np.abs(vv).max(initial=0.0)) / w) + 2 if top > 0 else 0
    mx = 0 if not np.any(vx != 0) else mx
    mv = 0 if not np.any(vv != 0) else mv
    c0, sx, stepx = _axis_crossings(px, vx, w, mx)
    r0, sv, stepv = _axis_crossings(pv, vv, w, mv)
    dist = np.concatenate([sx, sv], axis=1)
    is_x = np.concatenate([np.ones(sx.shape, bool), np.zeros(sv.shape, bool)], axis=1)
    order = np.argsort(dist, axis=1, kind="stable")
    dist = np.take_along_axis(dist, order, axis=1)
    is_x = np.take_along_axis(is_x, order, axis=1)
    # slot m >= 1 is entered at crossing m-1 and left at crossing m; slot 0 is the anchor cell
    keep = int(np.count_nonzero((dist <= reach[:, None]).any(axis=0))) if dist.size else 0
    k = keep + 1
    s_in = np.zeros((n, k))
    s_in[:, 1:] = dist[:, :keep]
    s_out = np.full((n, k), np.inf)
    s_out[:, : min(k, dist.shape[1])] = dist[:, : min(k, dist.shape[1])]
    nx_steps = np.zeros((n, k), np.int64)
    nx_steps[:, 1:] = np.cumsum(is_x[:, :keep], axis=1)
    nv_steps = np.arange(k)[None, :] - nx_steps
    col = c0[:, None] + stepx[:, None] * nx_steps
    row = r0[:, None] + stepv[:, None] * nv_steps
    exit_x = np.zeros((n, k), bool)
    exit_x[:, : min(k, is_x.shape[1])] = is_x[:, : min(k, is_x.shape[1])]
    return row, col, s_in, s_out, exit_x


def reach_of(grid: Grid, tan_el: np.ndarray, h_max: float, periodic: bool) -> np.ndarray:
    """Horizontal distance (mm) beyond which no bar of height <= h_max can block a ray rising
    with ``tan_el``; capped at the footprint (or, wrapping, a few dozen units), since at grazing
    elevations h_max / tan(el) alone would allocate without bound."""
    span = math.hypot(grid.size_x, grid.size_y) + 2 * grid.w
    reach = budget.reach_mm(h_max, np.asarray(tan_el))
    return np.minimum(reach, span * (64 if periodic else 1))


def trace_rays(grid: Grid, rays: RaySet, h_max: float, periodic: bool = False,
               dtype: type = np.float64) -> ViewRays:
    """Trace rays with a direction each (``render.sampling.RaySet``) through the grid.

    The general form of ``trace_view``: the same slots, with per-ray horizontal direction and
    rise (cone directions are constant per view, a near eye's rays are not).
    """
    ux, uy = np.asarray(rays.ux, np.float64), np.asarray(rays.uy, np.float64)
    tan_el = np.asarray(rays.tan_el, np.float64)
    reach = reach_of(grid, tan_el, h_max, periodic)
    row, col, s_in, s_out, exit_x = _slots(grid, np.asarray(rays.px), np.asarray(rays.py), ux, uy,
                                           reach)
    face = np.where(exit_x, np.where(ux > 0, FACE_PX, FACE_NX)[:, None],
                    np.where(uy > 0, FACE_PY, FACE_NY)[:, None]).astype(np.int8)
    if periodic:
        row, col = row % grid.ny, col % grid.nx
        inside = np.ones(row.shape, bool)
    else:
        inside = (row >= 0) & (row < grid.ny) & (col >= 0) & (col < grid.nx)
    valid = inside & (s_in <= reach[:, None]) & ((s_out - s_in) > _ZERO_LEN * grid.w)
    valid[:, 0] |= inside[:, 0]
    sentinel = grid.nx * grid.ny
    cell = np.where(valid, row * grid.nx + col, sentinel).astype(np.int32)
    vertical = np.isinf(tan_el)[:, None]
    t = np.where(vertical, 0.0, tan_el[:, None])
    off = np.where(vertical, 0.0, s_in * t).astype(dtype)
    with np.errstate(invalid="ignore"):
        off_out = np.where(vertical, np.inf, s_out * t).astype(dtype)
    face = np.where(vertical, FACE_TOP, face).astype(np.int8)
    # viewer-first: reverse the slot order
    return ViewRays(
        grid=grid, azimuth=float("nan"), elevation=float("nan"), height=rays.height,
        width=rays.width, s=rays.s, cell=np.ascontiguousarray(cell[:, ::-1]),
        off=np.ascontiguousarray(off[:, ::-1]), off_out=np.ascontiguousarray(off_out[:, ::-1]),
        face=np.ascontiguousarray(face[:, ::-1]), periodic=periodic,
    )


def trace_view(
    grid: Grid,
    azimuth: float,
    elevation: float,
    h_max: float,
    height: int | None = None,
    width: int | None = None,
    s: int = 2,
    periodic: bool = False,
    dtype: type = np.float64,
    shift: tuple[float, float] | None = None,
    rows: tuple[int, int] | None = None,
) -> ViewRays:
    """Trace every ray of a view through the grid.

    Parameters
    ----------
    grid : Grid; in periodic mode the repeating unit, whose rays wrap around it.
    azimuth, elevation : float, degrees; elevation in (0, 90].
    h_max : float, mm, tallest possible bar (sets the reach of each ray).
    height, width : int, image rows and columns (default: one pixel per bar).
    s : int, s x s stratified rays per pixel cell.
    dtype : float64 (default) or float32 for ``off`` / ``off_out``.
    shift : sub-ray lattice offset in sub-cells (default geometry.SUB_SHIFT for s > 1).
    rows : (i0, i1): only the rays of image rows i0..i1-1, the same as those rows of the
        whole view's rays (the result has height i1 - i0); see exact.render_view.
    """
    height = grid.ny if height is None else height
    width = grid.nx if width is None else width
    rs = sample_rays(grid, azimuth, elevation, height, width, s, rows=rows, shift=shift)
    out = trace_rays(grid, rs, h_max, periodic, dtype)
    return replace(out, azimuth=float(azimuth), elevation=float(elevation))
