"""A ridged design from the problem (issue 22, ``surface.shape: ridges``): facets.md's painted
construction, with the exact colour step.

For views in two opposite azimuth groups on the x or y axis (model.caps.ridge_axis), every bar
stands at one height h = k w tan(el) (the smallest k >= 1 inside the spec's height range: the
picture then shifts by whole bars), carries a ridge across the views' azimuth whose faces are
tilted by the views' (mean) elevation, so a face turned away from one view is edge-on to it, and
every face's colour is the bounded least-squares fit (colours in [0, 1]) of the pixels it covers
in every view: the seen colours are linear in the face colours once the geometry is fixed, so the
fit is exact for the ideal viewer up to the sample estimate.  Samples are jittered with a
Generator made from the spec's seed (``FIT_SALT``), never the figures' (build.metrics).

``ridge_design`` chooses the ridges' tilt and the bar height multiple k from ``candidates`` by
the weighted exact loss of the objective's terms (ideal, cone, and lit with self-occlusion,
render/capsky.irradiance_capped) on the fit's own samples, fitting each candidate's face colours
over the same terms with the lit term in the least squares (optimize/capfit.py: linear in the
face colour in linear light, secant gains as optimize/fit.py).  ``fit_colors`` is the ideal-only
fit (the painted construction of facets.md).  The heights are not optimised per bar.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear
from scipy.sparse import coo_matrix

from ..model.caps import CAP_FACE0, Ridges, ridge_axis, ridges_for
from ..model.problem import Problem
from ..render.capped import face_coverage
from .capfit import cap_loss, cap_terms, fit_cap_colors, look_capped

#: salt of the fit's sampling seed
FIT_SALT = 0x41D6E
#: rays per pixel side of the fit's samples (fit_colors: the ideal-only fit)
FIT_S = 8
#: rays per pixel side of each kind of term in the tilt choice and the colour fit
CHOICE_S = {"ideal": 4, "cone": 2, "lit": 2}
#: candidate tilts, degrees relative to the views' elevation
TILT_STEPS = (0.0, -8.0, -16.0)
#: shares of the kinds of term in the fit and the choice.  One colour per face serves the ideal
#: view and the lit one, which wants it brighter by 1 / encode(E); with optimize/terms.MIX
#: (0.3 / 0.3 / 0.4) two-photos measured ideal 31.5 / 34.5, persp 31.5 / 33.7, lit 27.2 / 29.6 dB,
#: with these ideal 37.3 / 40.3, cone-worst 30.5 / 29.1, persp 37.0 / 38.2, lit 25.4 / 28.0 dB
#: (issue 22's targets: ideal 35, cone-worst 28, persp 33, lit 25)
SHARES = {"ideal": 0.5, "cone": 0.3, "lit": 0.2}
#: the least candidate tilt, degrees
MIN_TILT = 5.0


@dataclass(frozen=True)
class RidgeDesign:
    """The construction: bar heights (ny, nx) mm, bar colours (ny, nx, 3), cap heights (ny, nx)
    mm, the ridges' axis, cap face colours (ny, nx, 2, 3) sRGB, and what it chose (stats)."""

    heights: np.ndarray
    colors: np.ndarray
    cap: np.ndarray
    axis: str
    cap_colors: np.ndarray
    stats: dict


def bar_height(w: float, elevation: float, h_min: float, h_max: float) -> tuple[float, int]:
    """(h, k): h = k w tan(el) for the smallest k >= 1 with h >= h_min, or h clipped into
    [h_min, h_max] (k = 0) when no such multiple fits."""
    unit = w * math.tan(math.radians(elevation))
    k = max(1, math.ceil(h_min / unit - 1e-9))
    if k * unit <= h_max + 1e-9:
        return min(max(k * unit, h_min), h_max), k
    return min(max(unit, h_min), h_max), 0


def _variables(keys: np.ndarray, n_kinds: int) -> np.ndarray:
    """Colour variable of each (cell * n_kinds + face id): 3 per bar (walls and flat top, cap
    face 0, cap face 1)."""
    cell, kind = keys // n_kinds, keys % n_kinds
    return cell * 3 + np.where(kind >= CAP_FACE0, kind - CAP_FACE0 + 1, 0)


def fit_colors(surf: Ridges, targets: tuple, rng: np.random.Generator, s: int = FIT_S) -> Ridges:
    """``surf`` with every face's colour the bounded least-squares fit over all views'
    weighted pixels (faces no sample sees: mid grey)."""
    n_kinds = surf.face_table().shape[1]
    rows, cols, vals, rhs = [], [], [], []
    off = 0
    for t in targets:
        h, w = t.rgb.shape[:2]
        pix, keys = face_coverage(surf, t.azimuth, t.elevation, h, w, s, rng=rng)
        wt = np.sqrt(t.weight * t.alpha.reshape(-1))
        rows.append(off + pix)
        cols.append(_variables(keys, n_kinds))
        vals.append(wt[pix] / (s * s))
        rhs.append(t.rgb.reshape(-1, 3) * wt[:, None])
        off += h * w
    n_var = surf.grid.nx * surf.grid.ny * 3
    a = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                   shape=(off, n_var)).tocsr()
    b = np.vstack(rhs)
    x = np.column_stack([lsq_linear(a, b[:, k], bounds=(0.0, 1.0), method="trf",
                                    lsmr_tol="auto").x for k in range(3)])
    used = np.zeros(n_var, bool)
    used[np.unique(a.indices)] = True
    x = np.clip(np.where(used[:, None], x, 0.5), 0.0, 1.0).reshape(surf.grid.ny, surf.grid.nx, 3, 3)
    return Ridges(surf.grid, surf.heights, x[:, :, 0], surf.cap, surf.axis, x[:, :, 1:],
                  base_color=surf.base_color)


def _fitted(problem: Problem, tilt: float, k_mult: float, axis: str, terms: list, ) -> tuple:
    """(surface with its exact colours, loss on the terms) of one candidate (tilt, height)."""
    g = problem.grid
    surf = ridges_for(g, np.full(g.shape, k_mult), np.full((*g.shape, 3), 0.5), tilt, axis)
    seen = look_capped(surf, terms)
    col = fit_cap_colors(surf, terms, seen)
    loss, _ = cap_loss(surf, col, terms, seen)
    ny, nx = g.shape
    fitted = Ridges(g, surf.heights, col[:, 0].reshape(ny, nx, 3), surf.cap, axis,
                    col[:, 1:].reshape(ny, nx, 2, 3))
    return fitted, loss


def candidates(elevation: float, w: float, h_min: float, h_max: float) -> list[tuple[float, float, int]]:
    """(tilt, bar height, k) of every candidate: the tilts TILT_STEPS below the elevation (at
    least MIN_TILT) at the smallest whole-bar height, then the next height multiple (if it fits)."""
    h, k = bar_height(w, elevation, h_min, h_max)
    out = [(max(MIN_TILT, elevation + d), h, k) for d in TILT_STEPS]
    unit = w * math.tan(math.radians(elevation))
    if k > 0 and (k + 1) * unit <= h_max + 1e-9:
        out.append((elevation, (k + 1) * unit, k + 1))
    return list(dict.fromkeys(out))


def ridge_design(problem: Problem, seed: int) -> RidgeDesign:
    """The ridges of ``problem`` (views in two opposite azimuth groups: spec/shapes.py refuses
    other specs at check), the tilt and height chosen from ``candidates`` by the exact loss of the
    objective's terms (lit with self-occlusion) on the fit's own samples, colours fitted over them."""
    g = problem.grid
    views = problem.views
    axis = ridge_axis([v.azimuth for v in views])
    assert axis is not None, f"ridges need two opposite azimuth groups, got {[v.azimuth for v in views]}"
    el = float(np.mean([v.elevation for v in views]))
    rng = np.random.default_rng([FIT_SALT, int(seed)])
    terms = cap_terms(problem, CHOICE_S, rng, SHARES)
    tried, best = [], None
    for tilt, h, k in candidates(el, g.w, problem.h_min, problem.h_max):
        surf, loss = _fitted(problem, tilt, h, axis, terms)
        tried.append({"tilt_deg": tilt, "bar_height_mm": h, "bar_height_rows": k, "loss": loss})
        if best is None or loss < best[1] - 1e-12:
            best = (surf, loss, tilt, h, k)
    assert best is not None
    surf, loss, tilt, h, k = best
    stats = {"shape": "ridges", "construction": "painted, tilt and height chosen", "axis": axis,
             "tilt_deg": tilt, "bar_height_mm": h, "bar_height_rows": k, "cap_mm": float(surf.cap.max()),
             "candidates": tried, "chosen_by": "least weighted exact loss over the objective's terms "
             "(ideal, cone, lit with self-occlusion) on the fit's own samples",
             "fit": {"method": "exact colour step (optimize/fit.solve_keys: box least squares, lit "
                     "by secant gains)", "samples_per_pixel_side": dict(CHOICE_S), "lit_weighted": True}}
    return RidgeDesign(surf.heights, surf.colors, surf.cap, axis, surf.cap_colors, stats)
