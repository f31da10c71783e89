"""The overcast sky inside the optimiser: brightness held fixed within a phase.

The lit figure (../shared/viewing.md) shades each seen point with its sky irradiance E in
linear light: seen = encode(E * decode(colour)).  E depends on the heights (self-occlusion), so
the optimiser holds it fixed within a phase, computed from the heights at the phase's start,
and refreshes it between phases (tests/test_lighting.py measures that this converges):

- ``LightTable``: E at the centre of every bar top, and along the centre line of every side
  face at the centres of height bins of ``bin_mm``, from ``render.sky.irradiance``;
- ``slot_gains``: per ray slot (rays.py) the factor that turns a colour into its seen value,
  ``gain = encode(E)`` (the seen brightness of white; for other colours
  encode(E decode(c)) ~ gain * c, exact for white and black, within 0.011 elsewhere), for the
  slot's top and for its side at the slot's exit height;
- ``exact_gain``: the per-channel secant gain encode(E decode(c)) / c that makes the model
  exact for a given colour (the colour steps iterate on it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.color import srgb_decode, srgb_encode
from ..model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, FACE_TOP, Grid
from ..render.rays import ViewRays
from ..render.sky import irradiance

#: height bins of the side faces' irradiance, mm
BIN_MM = 0.25
_SIDES = (FACE_PX, FACE_NX, FACE_PY, FACE_NY)


@dataclass(frozen=True)
class LightTable:
    """Sky irradiance of a design's faces: ``top`` (n_cells,) at the bar tops' centres and
    ``side`` (n_cells, 5, n_bins) along each side face's centre line (index by geometry.FACE_*;
    entry FACE_TOP unused) at heights (b + 1/2) * bin_mm above the anchor plane."""

    top: np.ndarray
    side: np.ndarray
    bin_mm: float

    @staticmethod
    def build(heights: np.ndarray, grid: Grid, periodic: bool = False, bin_mm: float = BIN_MM
              ) -> LightTable:
        """The table for these heights (ny, nx), mm above the base."""
        ny, nx = heights.shape
        w = grid.w
        h = np.asarray(heights, np.float64).ravel()
        r, c = np.divmod(np.arange(nx * ny), nx)
        xc, yc = (c + 0.5) * w, grid.size_y - (r + 0.5) * w
        n_bins = max(1, math.ceil(float(h.max()) / bin_mm))
        zb = (np.arange(n_bins) + 0.5) * bin_mm
        offsets = {FACE_PX: (0.5 * w, 0.0), FACE_NX: (-0.5 * w, 0.0), FACE_PY: (0.0, 0.5 * w),
                   FACE_NY: (0.0, -0.5 * w)}
        # side points only where the face exists (below the bar's top); others stay 0
        cell_i, bin_i = np.nonzero(zb[None, :] < h[:, None])
        xs, ys, zs, fs, keys = [xc], [yc], [h], [np.full(h.size, FACE_TOP, np.int8)], []
        for f in _SIDES:
            dx, dy = offsets[f]
            xs.append(xc[cell_i] + dx)
            ys.append(yc[cell_i] + dy)
            zs.append(zb[bin_i])
            fs.append(np.full(cell_i.size, f, np.int8))
            keys.append((f, cell_i, bin_i))
        e = irradiance(heights, grid, np.concatenate(xs), np.concatenate(ys), np.concatenate(zs),
                       np.concatenate(fs), periodic)
        top = e[: h.size].copy()
        side = np.zeros((h.size, 5, n_bins))
        at = h.size
        for f, ci, bi in keys:
            side[ci, f, bi] = e[at: at + ci.size]
            at += ci.size
        return LightTable(top, side, float(bin_mm))

    def side_at(self, cell: np.ndarray, face: np.ndarray, z: np.ndarray) -> np.ndarray:
        """E of side points (cell, face, z mm above the anchor plane), by height bin."""
        b = np.clip((np.asarray(z) / self.bin_mm).astype(np.int64), 0, self.side.shape[2] - 1)
        return self.side[cell, face, b]


def slot_gains(table: LightTable, heights: np.ndarray, rays: ViewRays
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(gain of the top, gain of the side, gain of the part a hard render would see) of every
    slot (N, K); sentinel slots get 0."""
    n = rays.n_cells
    valid = rays.cell != n
    cell = np.where(valid, rays.cell, 0).astype(np.int64)
    top = srgb_encode(table.top[cell])
    z = np.where(np.isfinite(rays.off_out), rays.off_out, 0.0)
    face = np.where(rays.face == FACE_TOP, FACE_PX, rays.face).astype(np.int64)
    side = srgb_encode(table.side_at(cell, face, z))
    h = np.asarray(heights, np.float64).ravel()[cell]
    seen = np.where(h >= rays.off_out, side, top)
    return (np.where(valid, top, 0.0), np.where(valid, side, 0.0), np.where(valid, seen, 0.0))


def exact_gain(colors: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Per-channel secant gain encode(E decode(c)) / c of colours (N, 3) under irradiance
    E (N,): seen = gain * c exactly (the limit E at c = 0)."""
    c = np.asarray(colors, np.float64)
    e = np.asarray(e, np.float64)[:, None]
    seen = srgb_encode(srgb_decode(c) * e)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.where(c > 1e-6, seen / np.maximum(c, 1e-300), np.broadcast_to(e, c.shape))
    return g
