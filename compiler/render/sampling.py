"""The rays of one figure of one view (../shared/viewing.md): the one record of rays.

``sample_rays`` makes them: anchors stratified s x s per pixel cell of the view's plate-anchored
pixel grid (geometry.md), either on the fixed lattice (``rng=None``, geometry.pixel_anchors,
moved by ``shift``) or jittered inside each stratum by a Generator (``jittered_anchors``), and a
direction per ray (one for orthographic views, towards the eye for ``persp`` / ``lit``).
Every tracer takes a RaySet: rays.trace_rays (the slots), figures.hits_of (the first hits),
capped.trace_capped (capped bars), sky.irradiance and capsky (shadow rays).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.geometry import Grid, horizontal_dir, pixel_anchors, tan_elevation, view_dir


@dataclass(frozen=True)
class RaySet:
    """Sample rays of one figure of one view: s x s per pixel, pixel-major (ray n belongs to
    pixel n // s^2), each anchored on the anchor plane and rising towards the viewer.

    px, py : (N,) anchor points, mm.  ux, uy : (N,) unit horizontal direction towards the
    viewer.  tan_el : (N,) rise per horizontal mm (inf: straight up).
    """

    height: int
    width: int
    s: int
    px: np.ndarray
    py: np.ndarray
    ux: np.ndarray
    uy: np.ndarray
    tan_el: np.ndarray

    @property
    def n_rays(self) -> int:
        """Number of rays N = height * width * s * s."""
        return int(self.px.size)


def jittered_anchors(grid: Grid, height: int, width: int, s: int, rng: np.random.Generator,
                     rows: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Stratified jittered anchors, shape (height, width, s, s) each: sub-cell (a, b) of pixel
    (i, j) holds one uniform draw inside it (pixel_anchors' layout, random offsets)."""
    i0, i1 = (0, height) if rows is None else rows
    n = i1 - i0
    jx = rng.random((n, width, s, s))
    jy = rng.random((n, width, s, s))
    jj = np.arange(width)[None, :, None, None] + (np.arange(s)[None, None, None, :] + jx) / s
    ii = np.arange(i0, i1)[:, None, None, None] + (np.arange(s)[None, None, :, None] + jy) / s
    return jj * (grid.size_x / width), grid.size_y - ii * (grid.size_y / height)


def sample_rays(grid: Grid, azimuth: float, elevation: float, height: int, width: int, s: int,
                distance_mm: float = math.inf, rng: np.random.Generator | None = None,
                rows: tuple[int, int] | None = None, shift: tuple[float, float] | None = None,
                centre: tuple[float, float] | None = None) -> RaySet:
    """The rays of a view: orthographic along (azimuth, elevation) when ``distance_mm`` is inf,
    else from the anchors towards the eye E = c + D d(azimuth, elevation).

    ``rng`` jitters the anchors inside their strata (a fresh, unbiased area estimate per
    draw); without it the anchors are geometry.pixel_anchors' fixed lattice (moved by
    ``shift`` sub-cells).  ``rows`` gives only image rows i0..i1-1 (the result has height
    i1 - i0).  ``centre`` is the anchor-plane centre c of the eye in this grid's frame (mm;
    default the grid's own centre: a tile of a plate keeps the plate's eye).
    """
    if rng is None:
        ax, ay = pixel_anchors(grid, height, width, s, shift, rows)
    else:
        ax, ay = jittered_anchors(grid, height, width, s, rng, rows)
    if rows is not None:
        height = rows[1] - rows[0]
    px, py = ax.ravel(), ay.ravel()
    n = px.size
    if math.isinf(distance_mm):
        ux, uy = horizontal_dir(azimuth)
        return RaySet(height, width, s, px, py, np.full(n, ux), np.full(n, uy),
                      np.full(n, tan_elevation(elevation)))
    d = view_dir(azimuth, elevation)
    cx, cy = (0.5 * grid.size_x, 0.5 * grid.size_y) if centre is None else centre
    ex = cx + distance_mm * d[0]
    ey = cy + distance_mm * d[1]
    ez = distance_mm * d[2]  # above the anchor plane
    vx, vy = ex - px, ey - py
    run = np.hypot(vx, vy)
    vertical = run < 1e-9 * max(grid.size_x, grid.size_y)
    safe = np.where(vertical, 1.0, run)
    ux = np.where(vertical, 0.0, vx / safe)
    uy = np.where(vertical, 0.0, vy / safe)
    tan_el = np.where(vertical, np.inf, ez / safe)
    return RaySet(height, width, s, px, py, ux, uy, tan_el)
