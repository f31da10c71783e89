"""Initial configurations (paper section 5.3): flat, walls, criss-cross, random."""

from __future__ import annotations

import numpy as np

INITS = ("flat", "wall-x", "wall-y", "criss-cross", "random")


def initial_heights(
    kind: str, shape: tuple[int, int], h_min: float, h_max: float, rng: np.random.Generator
) -> np.ndarray:
    """Heights (ny, nx) in mm for an initial configuration.

    flat: every bar at mid height; wall-x: walls running along x (every other row at h_max,
    a "horizontal wall" seen from the front); wall-y: walls along y ("vertical wall");
    criss-cross: both (a grid of walls around low wells); random: uniform in [h_min, h_max].
    """
    ny, nx = shape
    lo, hi, mid = h_min, h_max, 0.5 * (h_min + h_max)
    r = np.arange(ny)[:, None]
    c = np.arange(nx)[None, :]
    if kind == "flat":
        return np.full(shape, mid)
    if kind == "wall-x":
        return np.broadcast_to(np.where(r % 2 == 0, hi, lo), shape).astype(np.float64)
    if kind == "wall-y":
        return np.broadcast_to(np.where(c % 2 == 0, hi, lo), shape).astype(np.float64)
    if kind == "criss-cross":
        return np.where((r % 2 == 0) | (c % 2 == 0), hi, lo).astype(np.float64)
    if kind == "random":
        return rng.uniform(lo, hi, shape)
    raise ValueError(f"unknown init {kind!r}; expected one of {INITS}")


def upsample(a: np.ndarray, fy: int, fx: int) -> np.ndarray:
    """Split every bar into fy x fx bars with the same value (heights or colours)."""
    return np.repeat(np.repeat(a, fy, axis=0), fx, axis=1)


def level_shapes(nx: int, ny: int, coarse: int) -> list[tuple[int, int]]:
    """Coarse-to-fine grids (nx, ny), halving while both stay even and >= coarse."""
    levels = [(nx, ny)]
    while levels[-1][0] % 2 == 0 and levels[-1][1] % 2 == 0 and min(levels[-1]) // 2 >= coarse:
        levels.append((levels[-1][0] // 2, levels[-1][1] // 2))
    return levels[::-1]
