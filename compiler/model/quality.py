"""The image figures, one copy each (../shared/viewing.md; the README's figures and every quality
gate use them): geometry.md's image loss (alpha-weighted MSE over pixels and channels of the
squared sRGB difference, in [0, 1] units), PSNR = 10 log10(1 / MSE) dB with MSE floored at
``MSE_FLOOR`` (JSON has no inf), the floor margin, and the agreement of two renders of a view.
Pure NumPy: the optimiser, validation and the build all read them."""

from __future__ import annotations

import math

import numpy as np

#: MSE floor of ``psnr``: 100 dB is the largest PSNR ever reported
MSE_FLOOR = 1e-10
#: a view beats its floor (viewing.md: the best flat plate) in a figure when its PSNR is at
#: least this much above the floor's
FLOOR_MARGIN_DB = 1.0


def weighted_mse(image: np.ndarray, rgb: np.ndarray, alpha: np.ndarray) -> float:
    """Alpha-weighted MSE over pixels and channels.

    Parameters
    ----------
    image, rgb : ndarray of shape (H, W, 3), sRGB in [0, 1] (a render and its target).
    alpha : ndarray of shape (H, W), per-pixel weight in [0, 1]; 0 everywhere gives 0.
    """
    err = ((np.asarray(image) - rgb) ** 2).mean(axis=-1)
    return float((err * alpha).sum() / max(float(np.sum(alpha)), 1e-300))


def psnr(mse: float) -> float:
    """10 log10(1 / mse) dB, mse floored at MSE_FLOOR (at most 100 dB)."""
    return 10.0 * math.log10(1.0 / max(float(mse), MSE_FLOOR))


def agreement(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """How closely two renders of one view agree.

    Returns
    -------
    dict: ``agree_db`` (PSNR of one against the other, dB; its key does not say psnr, which
        metrics.json keeps for figures against the target), ``agree_mad`` (mean |a - b| over
        pixels and channels), ``agree_frac_2_255`` and ``agree_frac_4_255`` (shares of pixels
        whose largest channel difference is within 2/255 and 4/255), ``agree_max``.
    """
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    diff = np.abs(a - b)
    worst = diff.max(axis=2)
    return {
        "agree_db": psnr(float(np.mean(diff * diff))),
        "agree_mad": float(diff.mean()),
        "agree_frac_2_255": float(np.mean(worst <= 2.0 / 255.0 + 1e-12)),
        "agree_frac_4_255": float(np.mean(worst <= 4.0 / 255.0 + 1e-12)),
        "agree_max": float(worst.max()),
    }
