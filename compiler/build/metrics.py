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


# ----------------------------------------------------------------------------- viewing.md figures

#: rays per pixel side of each figure's estimate (area-faithful: tests/test_viewing.py checks
#: that 8, 12 and 16 agree within 0.3 dB; lit at 8 costs as much as the others at 16)
FIGURE_SAMPLES = {"ideal": 16, "cone": 8, "persp": 16, "lit": 8}
#: salt of the figures' sampling seed: the optimiser draws from other streams of the spec's seed
FIGURE_SALT = 0x5EED_F16


def figure_rng(seed: int, view: int, figure: str) -> np.random.Generator:
    """The Generator that jitters one figure of one view (never one the optimiser used)."""
    return np.random.default_rng([FIGURE_SALT, int(seed), view, list(FIGURE_SAMPLES).index(figure)])


def floor_colors(targets: tuple, grid: Any) -> np.ndarray:
    """The floor's paint (viewing.md): each bar the alpha-weighted mean of every view's target
    over its cell, shape (ny, nx, 3) (targets are box-resampled onto the bar grid)."""
    from ..spec.images import overlap_matrix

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


def figures_of(surface: Any, target: Any, viewing: Any, seed: int, view: int,
               samples: dict[str, int] | None = None, render: Any = None
               ) -> tuple[dict[str, float], dict[str, np.ndarray]]:
    """viewing.md's four figures of one view: (MSE / PSNR of each, with the cone's worst
    direction, and the renders: ideal, persp, lit, and the cone's worst).  ``render`` is the
    exact renderer of the surface's shape (render.figures.figure_images when None: bars;
    render.capfigures.capped_figure_images for capped bars)."""
    from ..render.figures import figure_images

    figure_images = render or figure_images
    samples = {**FIGURE_SAMPLES, **(samples or {})}
    out: dict[str, float] = {}
    images: dict[str, np.ndarray] = {}
    h, w = target.alpha.shape
    for figure, s in samples.items():
        ims = figure_images(surface, target.azimuth, target.elevation, h, w, s, figure, viewing,
                            figure_rng(seed, view, figure))
        mses = [weighted_mse(im, target.rgb, target.alpha) for im in ims]
        out[f"mse_{figure}"] = float(np.mean(mses))
        out[f"psnr_{figure}"] = psnr(out[f"mse_{figure}"])
        if figure == "cone":
            worst = int(np.argmax(mses))
            out["mse_cone_worst"], out["psnr_cone_worst"] = mses[worst], psnr(mses[worst])
            images["cone"] = ims[worst]
        else:
            images[figure] = ims[0]
    return out, images


def gated_psnr(view_metrics: dict[str, Any], figure: str) -> float:
    """The PSNR a quality gate compares: the figure's, the cone's worst direction for cone."""
    return float(view_metrics["psnr_cone_worst" if figure == "cone" else f"psnr_{figure}"])
