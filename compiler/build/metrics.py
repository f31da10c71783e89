"""The figures of metrics.json (../shared/viewing.md): each view's four figures and its floor's
from exact renders on samples the optimiser never used (``figures_of``, ``figure_rng``), the
gate's figure, and whether each view's ideal and lit renders look like its own target
(``distinct_of``, viewing.md section 5); the image loss, PSNR and agreement themselves are compiler/model/quality.py's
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


# ----------------------------------------------------------------------------- distinct (viewing.md section 5)

#: the figures whose renders must look like their own view's target (viewing.md section 5)
DISTINCT_FIGURES = ("ideal", "lit")
#: a score within this of the best counts as a tie (two views of one target both win)
DISTINCT_TIE = 1e-9


def _on_grid(a: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``a`` (H, W, ...) on an (h, w) grid by nearest pixel centre (identity when it is already)."""
    if a.shape[:2] == tuple(shape):
        return a
    rows = np.minimum(((np.arange(shape[0]) + 0.5) * a.shape[0] / shape[0]).astype(int), a.shape[0] - 1)
    cols = np.minimum(((np.arange(shape[1]) + 0.5) * a.shape[1] / shape[1]).astype(int), a.shape[1] - 1)
    return a[rows][:, cols]


def _ncc(a: np.ndarray, b: np.ndarray) -> float:
    """Zero-mean normalised correlation of two arrays over all their values (0 when one is flat)."""
    a, b = a - a.mean(), b - b.mean()
    d = float(np.linalg.norm(a) * np.linalg.norm(b))
    return float((a * b).sum() / d) if d > 0 else 0.0


def distinct_by(targets: Any) -> str:
    """How renders are compared with the targets: ``"correlation"`` (zero-mean normalised, over
    RGB), or ``"mse"`` (least alpha-weighted MSE over each target's own opaque part) when a
    target is one flat colour or partly transparent (correlation means nothing there) — as
    ../shared/tools/viewcheck/distinct.py decides."""
    for t in targets:
        a = np.asarray(t.alpha, dtype=np.float64)
        if a.min() < 0.999 or float(np.asarray(t.rgb, dtype=np.float64).std()) < 1e-6:
            return "mse"
    return "correlation"


def looks_like(image: np.ndarray, targets: Any, own: str, by: str | None = None) -> dict[str, Any]:
    """viewing.md section 5 for one render of view ``own``: {"looks_like": the view whose target
    it resembles most, "distinct": whether that is ``own`` (a tie counts), "by": the comparison,
    "scores": {view: correlation, or MSE when by is "mse"}}."""
    by = by or distinct_by(targets)
    g = np.asarray(image, dtype=np.float64)[..., :3]
    scores: dict[str, float] = {}
    for t in targets:
        rgb = _on_grid(np.asarray(t.rgb, dtype=np.float64)[..., :3], g.shape[:2])
        if by == "mse":
            w = _on_grid(np.asarray(t.alpha, dtype=np.float64), g.shape[:2])
            scores[t.name] = float((w[..., None] * (g - rgb) ** 2).sum() / max(3 * float(w.sum()), 1e-12))
        else:
            scores[t.name] = _ncc(g, rgb)
    sign = -1.0 if by == "mse" else 1.0
    best = max(scores, key=lambda k: sign * scores[k])
    ok = own in scores and sign * scores[own] >= sign * scores[best] - DISTINCT_TIE
    return {"looks_like": own if ok else best, "distinct": bool(ok or len(scores) == 1), "by": by,
            "scores": {k: json_number(v) for k, v in scores.items()}}


def distinct_of(images: Any, targets: Any) -> dict[str, dict[str, dict[str, Any]]]:
    """view -> figure (ideal, lit) -> looks_like(): every view's exact renders (``images[view]
    [figure]``, the ones its figures were measured on) against every view's target.  A one-view
    design is trivially distinct."""
    by = distinct_by(targets)
    return {t.name: {f: looks_like(images[t.name][f], targets, t.name, by)
                     for f in DISTINCT_FIGURES if f in images.get(t.name, {})}
            for t in targets}


def not_distinct(distinct: Any) -> list[list[str]]:
    """[[view, figure, looks_like], ...] of every render that does not look like its own target."""
    return [[view, f, d["looks_like"]] for view, figs in distinct.items() for f, d in figs.items()
            if not d["distinct"]]
