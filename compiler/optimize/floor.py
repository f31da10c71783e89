"""The floor's paint (../shared/viewing.md): the best flat plate, each bar the alpha-weighted mean
of every view's target over its cell.  The optimiser's floor guard and the build's metrics both
read it."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..model.resample import overlap_matrix


def floor_colors(targets: tuple, grid: Any) -> np.ndarray:
    """The floor's paint (viewing.md): each bar the alpha-weighted mean of every view's target
    over its cell, shape (ny, nx, 3) (targets are box-resampled onto the bar grid)."""
    ny, nx = grid.shape
    num = np.zeros((ny, nx, 3))
    den = np.zeros((ny, nx))
    for t in targets:
        h, w = t.alpha.shape
        rows = overlap_matrix(ny, 0.0, float(h), h) * (ny / h)
        cols = overlap_matrix(nx, 0.0, float(w), w) * (nx / w)
        wa = t.weight * t.alpha
        den += rows @ wa @ cols.T
        num += np.einsum("ih,hwc,jw->ijc", rows, wa[..., None] * t.rgb, cols)
    grey = np.full(3, 0.5)
    return np.where(den[..., None] > 0, num / np.maximum(den, 1e-300)[..., None], grey)
