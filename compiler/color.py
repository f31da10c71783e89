"""Colour helpers: the one copy of each conversion every module uses (no I/O).

sRGB values are floats in [0, 1] unless a name says otherwise (``rgb8``: 8-bit).
"""

from __future__ import annotations

import numpy as np


def hex_to_rgb(text: str) -> tuple[float, float, float]:
    """"#rrggbb" -> sRGB floats in [0, 1] (the spec loader validated the text)."""
    t = text.lstrip("#")
    return (int(t[0:2], 16) / 255.0, int(t[2:4], 16) / 255.0, int(t[4:6], 16) / 255.0)


def rgb8(rgb: np.ndarray) -> np.ndarray:
    """sRGB floats (..., 3) in [0, 1] -> uint8 (..., 3), rounded to nearest, clipped."""
    return np.clip(np.rint(np.asarray(rgb, np.float64) * 255.0), 0, 255).astype(np.uint8)

