"""The figures of metrics.json (../shared/viewing.md): each view's four figures and its floor's
from exact renders on samples the optimiser never used (``figures_of``, ``figure_rng``), the
gate's figure; the image loss, PSNR and agreement themselves are compiler/model/quality.py's
(re-exported here), the floor's paint compiler/optimize/floor.py's.

Also the JSON-cleaning helpers that turn figures and optimiser statistics into the
deterministic numbers ``metrics.json`` holds.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..model.quality import FLOOR_MARGIN_DB, MSE_FLOOR, agreement, psnr, weighted_mse
from ..optimize.floor import floor_colors

__all__ = ["FLOOR_MARGIN_DB", "MSE_FLOOR", "agreement", "floor_colors", "psnr", "weighted_mse"]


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
