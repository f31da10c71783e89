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


def srgb_decode(c: np.ndarray) -> np.ndarray:
    """sRGB values in [0, 1] -> linear light (IEC 61966-2-1)."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def srgb_encode(c: np.ndarray) -> np.ndarray:
    """Linear light >= 0 -> sRGB values (IEC 61966-2-1); values above 1 stay above 1."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, None)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)
