"""Box resampling's one primitive: how much of each source pixel falls in each output cell.
Targets are resampled onto the views' sample grids (spec/images.py) and onto the bar grid (the
floor's paint, optimize/floor.py) with it."""

from __future__ import annotations

import numpy as np


def overlap_matrix(n_out: int, lo: float, hi: float, n_src: int) -> np.ndarray:
    """(n_out, n_src): length of source pixel k inside output cell i; cells tile [lo, hi]."""
    edges = lo + (hi - lo) * np.arange(n_out + 1) / n_out
    a0, a1 = edges[:-1, None], edges[1:, None]
    k = np.arange(n_src)[None, :]
    return np.clip(np.minimum(a1, k + 1.0) - np.maximum(a0, k), 0.0, None)
