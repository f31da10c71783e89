"""Quality figures: the one copy of every metric Parallax reports (../shared/viewing.md).

MSE is geometry.md's image loss: the alpha-weighted mean over pixels and the three channels
of the squared sRGB difference, in [0, 1] units.  PSNR = 10 log10(1 / MSE) dB, with MSE
floored at ``MSE_FLOOR`` (a perfect match would be infinite, and JSON has no inf).

Also the JSON-cleaning helpers that turn figures and optimiser statistics into the
deterministic numbers ``metrics.json`` holds.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: MSE floor of ``psnr``: 100 dB is the largest PSNR ever reported
MSE_FLOOR = 1e-10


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


def agreement(a: np.ndarray, b: np.ndarray, tol: float = 2.0 / 255.0) -> dict[str, float]:
    """How closely two renders of one view agree.

    Returns
    -------
    dict: ``agree_mad`` (mean |a - b| over pixels and channels), ``agree_frac_2_255``
        (share of pixels whose largest channel difference is <= tol), ``agree_max``.
    """
    diff = np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64))
    worst = diff.max(axis=2)
    return {
        "agree_mad": float(diff.mean()),
        "agree_frac_2_255": float(np.mean(worst <= tol + 1e-12)),
        "agree_max": float(worst.max()),
    }


# ----------------------------------------------------------------------------- JSON numbers


def json_number(v: Any) -> Any:
    """A float rounded to 12 decimals (None if not finite), an int as int, anything else as is."""
    if isinstance(v, bool) or v is None:
        return v
    if isinstance(v, int | np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        f = float(v)
        return round(f, 12) if math.isfinite(f) else None
    return v


def is_timing(key: str) -> bool:
    """A statistic measured by the clock (kept out of the deterministic metrics)."""
    return any(w in str(key).lower() for w in ("time", "wall", "second", "elapsed"))


def deterministic(d: Any) -> Any:
    """JSON-able copy of optimiser statistics without wall-clock entries (those go to timings)."""
    if isinstance(d, dict):
        return {str(k): deterministic(v) for k, v in sorted(d.items(), key=lambda kv: str(kv[0]))
                if not is_timing(k)}
    if isinstance(d, list | tuple):
        return [deterministic(v) for v in d]
    if isinstance(d, np.ndarray):
        return deterministic(d.tolist())
    if isinstance(d, int | float | bool | np.generic) or d is None:
        return json_number(d)
    return str(d)

