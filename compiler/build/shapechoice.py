"""``surface.shape: auto`` (issue 22): build the candidate shapes that fit the views and keep
the one best in the gated figure.

The candidates are bars (always: the optimiser's design) and ridges (optimize/ridges.py) when
spec/shapes.ridges_refusal finds nothing a ridged build cannot give; otherwise auto is bars and
the refusal is the reason recorded.  Each candidate's design (made as the design stage makes it)
is scored by the spec's gated figure (quality.figure; the cone's worst direction for cone) with
the exact renderer, on samples jittered by a Generator of its own salt (``SCORE_SALT``): neither
the optimiser's streams nor the metrics' (build/metrics.figure_rng, viewing.md section 1).  The
score of a candidate is its worst view's margin, gated PSNR minus the view's min_psnr (0 when
the view has none); the higher score is kept, bars on a tie.  The record becomes metrics.json's
``shape`` (``kept``, ``candidates``, ``why``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from ..model.quality import psnr, weighted_mse
from ..spec.shapes import ridges_refusal
from .metrics import FIGURE_SAMPLES

#: salt of the candidates' scoring samples (neither the optimiser's nor the metrics' streams)
SCORE_SALT = 0x5A9E_C0DE


def gated_figures(spec: Any, design: Any, targets: tuple) -> dict[str, float]:
    """-> view name -> PSNR of ``design`` in the spec's gated figure, exact renders on the
    scoring samples (``SCORE_SALT``)."""
    from ..model.surface import surface_of
    from ..render.figures import figure_images

    fig = spec.gate_figure
    surface = surface_of(design)
    out: dict[str, float] = {}
    for k, t in enumerate(targets):
        h, w = t.alpha.shape
        rng = np.random.default_rng([SCORE_SALT, int(spec.optimize.seed), k, list(FIGURE_SAMPLES).index(fig)])
        ims = figure_images(surface, t.azimuth, t.elevation, h, w, FIGURE_SAMPLES[fig], fig, spec.viewing, rng)
        mses = [weighted_mse(im, t.rgb, t.alpha) for im in ims]
        out[t.name] = round(float(psnr(max(mses) if fig == "cone" else float(np.mean(mses)))), 6)
    return out


def margin(spec: Any, figures: dict[str, float]) -> float:
    """The worst view's gated PSNR minus its min_psnr (0 when the view has none), dB."""
    need = {v.name: (v.min_psnr if v.min_psnr is not None else spec.min_psnr) or 0.0 for v in spec.views}
    return round(min(figures[name] - need[name] for name in figures), 6)


def choose_shape(spec: Any, targets: tuple, bars: Callable[[], Any], ridges: Callable[[], Any],
                 make_design: Callable[[Any, Any], Any]) -> Any:
    """-> the kept candidate's Optimised, its ``shape`` the record of the choice.

    ``bars()`` and ``ridges()`` build the candidates' Optimised (ridges only when the spec allows
    them); ``make_design(spec, optimised)`` is the design stage."""
    fig = spec.gate_figure
    refused = ridges_refusal(spec)
    if refused is not None:
        kept = bars()
        why = f"bars: ridges not built ({refused[0]})"
        record = {"requested": "auto", "kept": "bars", "figure": fig, "why": why,
                  "candidates": {"bars": {"built": True}, "ridges": {"built": False, "refused": refused[0]}}}
        return replace(kept, shape=record, notes=(*kept.notes, f"surface.shape auto: {why}"))
    built = {"bars": bars(), "ridges": ridges()}
    candidates: dict[str, dict[str, Any]] = {}
    for name, opt in built.items():
        figures = gated_figures(spec, make_design(spec, opt), targets)
        candidates[name] = {"built": True, f"psnr_{fig}": figures, "worst_margin_db": margin(spec, figures)}
    best = "ridges" if candidates["ridges"]["worst_margin_db"] > candidates["bars"]["worst_margin_db"] else "bars"
    other = "bars" if best == "ridges" else "ridges"
    why = (f"{best}: its worst view's {fig} PSNR less min_psnr is {candidates[best]['worst_margin_db']:.2f} dB, "
           f"against {candidates[other]['worst_margin_db']:.2f} dB for {other} (exact renders on scoring "
           f"samples the metrics never use)")
    record = {"requested": "auto", "kept": best, "figure": fig, "why": why, "candidates": candidates}
    kept = built[best]
    return replace(kept, shape=record, notes=(*kept.notes, f"surface.shape auto: {why}"))
