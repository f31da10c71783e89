"""Hard-visibility renderer: what each ray really sees.  Every quality figure uses it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..model.geometry import FACE_TOP, Grid
from .rays import ViewRays


@dataclass(frozen=True)
class Hits:
    """What each ray of a view hits.

    Attributes
    ----------
    cell : ndarray of shape (N,), int64, flat bar index r * nx + c.
    face : ndarray of shape (N,), int8, geometry.FACE_* (FACE_TOP for a top).
    z : ndarray of shape (N,), float64, mm above the anchor plane of the hit point.
    x, y : ndarray of shape (N,), float64, plate coordinates of the hit point (mm), when the
        rays' anchors and directions are known (render.figures), else None.
    """

    cell: np.ndarray
    face: np.ndarray
    z: np.ndarray
    x: np.ndarray | None = None
    y: np.ndarray | None = None


def trace_hits(heights: np.ndarray, rays: ViewRays) -> Hits:
    """First surface every ray meets coming from the viewer.

    Parameters
    ----------
    heights : ndarray of shape (ny, nx) of rays.grid, mm above the base.
    rays : ViewRays of the view.
    """
    h_ext = np.append(np.asarray(heights, np.float64).ravel(), -np.inf)
    hv = h_ext[rays.cell]
    blocks = hv >= rays.off
    first = np.argmax(blocks, axis=1)
    assert blocks[np.arange(blocks.shape[0]), first].all(), "a ray met no bar"
    rows = np.arange(rays.n_rays)
    cell = rays.cell[rows, first].astype(np.int64)
    h = hv[rows, first]
    side = h >= rays.off_out[rows, first]
    face = np.where(side, rays.face[rows, first], FACE_TOP).astype(np.int8)
    z = np.where(side, rays.off_out[rows, first], h)
    return Hits(cell=cell, face=face, z=z)


def shade(hits: Hits, colors: np.ndarray, segments: tuple = (), bands: Any = None,
          band_rgb: np.ndarray | None = None) -> np.ndarray:
    """Colour of every hit, shape (N, 3): the bar colour, or the colour of the side segment
    (design.Segment) that contains the hit point.

    With ``bands`` (compiler.fdm.bands.Bands) and ``band_rgb`` ((P, 3) sRGB, the palette), a
    hit on a side takes the colour of the band at its height (a band's filament is its
    colour on all four sides; the top keeps ``colors``), found with one searchsorted, and
    ``segments`` are not needed (design.band_segments gives the same colours as segments)."""
    flat = np.asarray(colors, np.float64).reshape(-1, 3)
    out = flat[hits.cell]
    if bands is not None:
        side = hits.face != FACE_TOP
        b = bands.side_band(hits.cell[side], hits.z[side])
        out[side] = np.asarray(band_rgb, np.float64)[bands.index[b]]
        return out
    if segments:
        nx = colors.shape[1]
        keys = np.array([(s.r * nx + s.c) * 5 + s.face for s in segments], np.int64)
        z0 = np.array([s.z0 for s in segments])
        z1 = np.array([s.z1 for s in segments])
        rgb = np.array([s.color for s in segments], np.float64)
        order = np.lexsort((z0, keys))
        keys, z0, z1, rgb = keys[order], z0[order], z1[order], rgb[order]
        side = hits.face != FACE_TOP
        hk = hits.cell[side] * 5 + hits.face[side]
        hz = hits.z[side]
        # one sorted axis: key * span + z, so a single searchsorted finds each hit's segment
        span = float(max(z1.max(), hz.max(initial=0.0))) + 1.0
        j = np.searchsorted(keys * span + z0, hk * span + hz, side="right") - 1
        jc = np.clip(j, 0, None)
        ok = (j >= 0) & (keys[jc] == hk) & (hz <= z1[jc] + 1e-9)
        seg = np.where(ok, jc, -1)
        sub = out[side]
        found = seg >= 0
        sub[found] = rgb[seg[found]]
        out[side] = sub
    return out


def render_exact(
    heights: np.ndarray, colors: np.ndarray, rays: ViewRays, segments: tuple = ()
) -> np.ndarray:
    """Image of a view, shape (height, width, 3), sRGB: the area average of the s x s rays."""
    hits = trace_hits(heights, rays)
    rgb = shade(hits, colors, segments)
    return rgb.reshape(rays.height, rays.width, rays.s * rays.s, 3).mean(axis=2)


#: rays per block of ``render_view``.  A 512 x 512 view at 4 x 4 rays and 45 degrees took
#: 4.1 s with blocks of 2^18 rays (133 MB above the design) and 4.2 s with 2^20 (689 MB)
VIEW_BLOCK_RAYS = 1 << 18


def render_view(heights: np.ndarray, colors: np.ndarray, grid: Grid, azimuth: float,
                elevation: float, h_max: float, height: int, width: int, s: int,
                segments: tuple = (), block_rays: int = VIEW_BLOCK_RAYS) -> np.ndarray:
    """``render_exact`` of a whole view, traced and shaded in blocks of image rows.

    The same image as ``render_exact(heights, colors, trace_view(grid, azimuth, elevation,
    h_max, height, width, s), segments)``, bit for bit, with memory bounded by
    ``block_rays`` rays instead of the whole view's height * width * s^2.
    """
    from .rays import trace_view

    step = max(1, int(block_rays) // max(1, width * s * s))
    out = np.empty((height, width, 3))
    for i0 in range(0, height, step):
        i1 = min(height, i0 + step)
        rays = trace_view(grid, azimuth, elevation, h_max, height, width, s, rows=(i0, i1))
        out[i0:i1] = render_exact(heights, colors, rays, segments)
    return out
