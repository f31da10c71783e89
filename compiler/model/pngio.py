"""PNG files of images (deterministic bytes: no dates, no optimiser passes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .color import rgb8


def save_png(path: Path, image: np.ndarray) -> None:
    """8-bit sRGB PNG of an (H, W, 3) image in [0, 1]."""
    from PIL import Image

    Image.fromarray(rgb8(image), "RGB").save(path, "PNG", optimize=False)


def save_rgba_png(path: Path, rgb: np.ndarray, alpha: np.ndarray) -> None:
    """8-bit RGBA PNG of an (H, W, 3) sRGB image and its (H, W) alpha, both in [0, 1]."""
    from PIL import Image

    a = np.concatenate([np.asarray(rgb, np.float64), np.asarray(alpha, np.float64)[..., None]], 2)
    a = np.clip(np.rint(a * 255.0), 0, 255).astype(np.uint8)
    Image.fromarray(a, "RGBA").save(path, "PNG", optimize=False)
