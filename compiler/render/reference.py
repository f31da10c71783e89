"""Slow, obviously-correct reference renderer, written from ../shared/geometry.md alone.

One Python loop per ray, and inside it a loop over every bar: the ray p + t*d is clipped
against each bar box with the slab method, and the first surface met coming from the
viewer is the box whose intersection interval has the largest far end t.  Nothing here
uses compiler/render/rays.py; only geometry.Grid (a plain record) and the FACE_* ids are
shared, so that the tests compare two independent readings of the same contract.

A ray that touches a box in a single point or along an edge (a zero-length interval) does
not hit it; the vectorised renderer treats corner grazes the same way, and tests choose
sample positions so that such ties do not occur.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from compiler.model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, FACE_TOP, SUB_SHIFT, Grid

#: an intersection interval shorter than this (in t, mm) is a graze, not a hit
GRAZE = 1e-12


@dataclass(frozen=True)
class RefHits:
    """Per ray, shape (H, W, s, s) each: what the reference renderer sees.

    Attributes
    ----------
    color : (H, W, s, s, 3) sRGB of the hit surface.
    row, col : int bar indices of the hit bar.
    face : int8 geometry.FACE_* of the hit face.
    z : float, mm above the anchor plane of the hit point.
    """

    color: np.ndarray
    row: np.ndarray
    col: np.ndarray
    face: np.ndarray
    z: np.ndarray

    def image(self) -> np.ndarray:
        """Area-averaged image (H, W, 3)."""
        h, w = self.color.shape[:2]
        return self.color.reshape(h, w, -1, 3).mean(axis=2)


def direction(azimuth: float, elevation: float) -> tuple[float, float, float]:
    """geometry.md's d, with exact zeros at axis-aligned azimuths and at elevation 90."""
    az, el = math.radians(azimuth), math.radians(elevation)
    ca, sa = math.cos(az), math.sin(az)
    a = azimuth % 360.0
    if a in (90.0, 270.0):
        ca = 0.0
    if a in (0.0, 180.0):
        sa = 0.0
    ce = 0.0 if elevation == 90.0 else math.cos(el)
    return (ce * ca, ce * sa, math.sin(el))


def slab(p, d, lo, hi):
    """Intersection of the ray p + t d (t >= 0) with the box [lo, hi].

    Returns (t_near, t_far, axis_far, sign_far) or None, where axis_far/sign_far say which
    box face the ray crosses at t_far (the face it enters through coming from the viewer).
    """
    t_near, t_far = 0.0, math.inf
    axis_far, sign_far = -1, 0
    for a in range(3):
        if d[a] == 0.0:
            if not (lo[a] <= p[a] <= hi[a]):
                return None
            continue
        t0 = (lo[a] - p[a]) / d[a]
        t1 = (hi[a] - p[a]) / d[a]
        near, far = min(t0, t1), max(t0, t1)
        t_near = max(t_near, near)
        if far < t_far:
            t_far, axis_far, sign_far = far, a, (1 if d[a] > 0 else -1)
    if t_far - t_near <= GRAZE:
        return None
    return t_near, t_far, axis_far, sign_far


_FACE = {(0, 1): FACE_PX, (0, -1): FACE_NX, (1, 1): FACE_PY, (1, -1): FACE_NY, (2, 1): FACE_TOP}


def trace_ray(p, d, heights: np.ndarray, grid: Grid):
    """(row, col, face, z) of the first bar surface met by one ray coming from the viewer."""
    ny, nx = heights.shape
    w = grid.w
    best = None
    for r in range(ny):
        for c in range(nx):
            lo = (c * w, grid.size_y - (r + 1) * w, grid.base)
            hi = ((c + 1) * w, grid.size_y - r * w, grid.base + heights[r, c])
            hit = slab(p, d, lo, hi)
            if hit is not None and (best is None or hit[1] > best[0]):
                best = (hit[1], r, c, _FACE[(hit[2], hit[3])])
    assert best is not None, f"ray from {p} met no bar"
    t, r, c, face = best
    return r, c, face, p[2] + t * d[2] - grid.base


def render_reference(
    heights: np.ndarray,
    colors: np.ndarray,
    grid: Grid,
    azimuth: float,
    elevation: float,
    height: int | None = None,
    width: int | None = None,
    s: int = 2,
    offset: tuple[float, float] = (0.0, 0.0),
) -> RefHits:
    """Trace every ray of one view, one at a time.

    Parameters
    ----------
    heights : (ny, nx) mm above the base; colors : (ny, nx, 3) sRGB.
    grid : Grid of the field that heights describe.
    height, width : image rows and columns covering the footprint ``[offset, offset +
        image_size]``; default one pixel per bar of the whole field.
    s : s x s rays per pixel, at the centres of the s x s sub-cells.
    offset : (x, y) mm of the image footprint's lower-left corner; with ``image_size``
        implied by width * w_pixel.  Used to image the centre tile of a tiled field.
    """
    height = grid.ny if height is None else height
    width = grid.nx if width is None else width
    return _render(heights, colors, grid, azimuth, elevation, height, width, s,
                   (grid.size_x, grid.size_y), offset)


def render_reference_tile(heights, colors, unit: Grid, azimuth, elevation, height=None,
                          width=None, s=2) -> RefHits:
    """Image of the centre unit of a 3 x 3 tiling of ``heights`` (periodic mode's meaning).

    Bars are reported in unit indices (row % ny, col % nx).
    """
    height = unit.ny if height is None else height
    width = unit.nx if width is None else width
    big = Grid(3 * unit.size_x, 3 * unit.size_y, 3 * unit.nx, 3 * unit.ny, unit.base)
    hits = _render(np.tile(heights, (3, 3)), np.tile(colors, (3, 3, 1)), big, azimuth,
                   elevation, height, width, s, (unit.size_x, unit.size_y),
                   (unit.size_x, unit.size_y))
    return RefHits(hits.color, hits.row % unit.ny, hits.col % unit.nx, hits.face, hits.z)


def _render(heights, colors, grid, azimuth, elevation, height, width, s, size, offset):
    heights = np.asarray(heights, np.float64)
    d = direction(azimuth, elevation)
    shape = (height, width, s, s)
    row = np.zeros(shape, np.int64)
    col = np.zeros(shape, np.int64)
    face = np.zeros(shape, np.int8)
    z = np.zeros(shape)
    color = np.zeros((*shape, 3))
    # image footprint: [offset_x, offset_x + size_x] x [offset_y, offset_y + size_y];
    # pixel (i, j) is the cell whose top-left corner is (offset_x + j*px, top - i*py)
    top = offset[1] + size[1]
    # geometry.pixel_anchors' stratification: sub-cell centres, shifted off grid lines for s > 1
    sx, sy = SUB_SHIFT if s > 1 else (0.0, 0.0)
    for i in range(height):
        for j in range(width):
            for a in range(s):
                for b in range(s):
                    x = offset[0] + (j + (b + 0.5 + sx) / s) * size[0] / width
                    y = top - (i + (a + 0.5 + sy) / s) * size[1] / height
                    r, c, f, zz = trace_ray((x, y, grid.base), d, heights, grid)
                    row[i, j, a, b], col[i, j, a, b] = r, c
                    face[i, j, a, b], z[i, j, a, b] = f, zz
                    color[i, j, a, b] = colors[r, c]
    return RefHits(color, row, col, face, z)


# ----------------------------------------------------------------------------- the person's view


def sky_seen(point, normal, heights: np.ndarray, grid: Grid, dirs: np.ndarray,
             weights: np.ndarray) -> float:
    """Irradiance of one surface point: explicit shadow rays along each sky direction, each
    clipped against every bar box (a box met over a positive length blocks it; the point's own
    box only touches it at the start, a zero-length graze)."""
    ny, nx = heights.shape
    w = grid.w
    total = 0.0
    for d, wt in zip(dirs, weights, strict=True):
        cos = float(np.dot(normal, d))
        if cos <= 0:
            continue
        blocked = False
        for r in range(ny):
            for c in range(nx):
                lo = (c * w, grid.size_y - (r + 1) * w, grid.base)
                hi = ((c + 1) * w, grid.size_y - r * w, grid.base + heights[r, c])
                hit = slab(point, tuple(d), lo, hi)
                if hit is not None and hit[1] > 1e-9:
                    blocked = True
                    break
            if blocked:
                break
        if not blocked:
            total += wt * cos
    return total


_NORMAL = {FACE_TOP: (0.0, 0.0, 1.0), FACE_PX: (1.0, 0.0, 0.0), FACE_NX: (-1.0, 0.0, 0.0),
           FACE_PY: (0.0, 1.0, 0.0), FACE_NY: (0.0, -1.0, 0.0)}


def render_reference_person(heights: np.ndarray, colors: np.ndarray, grid: Grid, eye,
                            anchors: np.ndarray, dirs: np.ndarray, weights: np.ndarray,
                            lit: bool) -> np.ndarray:
    """Seen colour (N, 3) of rays from anchor points (N, 2) on the anchor plane towards the eye
    (x, y, z mm); with ``lit``, the hit point's colour is shaded by ``sky_seen`` in linear
    light (IEC 61966-2-1), the bar's flat colour otherwise."""
    out = np.zeros((len(anchors), 3))
    for n, (x, y) in enumerate(anchors):
        p = (float(x), float(y), grid.base)
        v = np.asarray(eye, np.float64) - np.asarray(p)
        d = tuple(v / np.linalg.norm(v))
        r, c, f, z = trace_ray(p, d, heights, grid)
        rgb = np.asarray(colors[r, c], np.float64)
        if lit:
            t = z / d[2]
            point = (p[0] + t * d[0], p[1] + t * d[1], grid.base + z)
            e = sky_seen(point, _NORMAL[f], heights, grid, dirs, weights)
            lin = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4) * e
            rgb = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * np.power(lin, 1 / 2.4) - 0.055)
        out[n] = rgb
    return out
