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

The lit term is not weighted in the fit (its shading is not linear in sRGB colours), and the
heights and tilt are not optimised: this is the construction, the optimiser's start.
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

#: salt of the fit's sampling seed
FIT_SALT = 0x41D6E
#: rays per pixel side of the fit's samples
FIT_S = 8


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


def ridge_design(problem: Problem, seed: int) -> RidgeDesign:
    """The painted ridges of ``problem`` (views in two opposite azimuth groups: spec/shapes.py
    refuses other specs at check)."""
    g = problem.grid
    views = problem.views
    axis = ridge_axis([v.azimuth for v in views])
    assert axis is not None, f"ridges need two opposite azimuth groups, got {[v.azimuth for v in views]}"
    tilt = float(np.mean([v.elevation for v in views]))
    h, k = bar_height(g.w, tilt, problem.h_min, problem.h_max)
    surf = ridges_for(g, np.full(g.shape, h), np.full((*g.shape, 3), 0.5), tilt, axis)
    rng = np.random.default_rng([FIT_SALT, int(seed)])
    fitted = fit_colors(surf, views, rng)
    stats = {"shape": "ridges", "construction": "painted", "axis": axis, "tilt_deg": tilt,
             "bar_height_mm": h, "bar_height_rows": k, "cap_mm": float(surf.cap.max()),
             "fit": {"method": "bounded least squares (scipy lsq_linear, trf)",
                     "samples_per_pixel_side": FIT_S, "lit_weighted": False}}
    return RidgeDesign(fitted.heights, fitted.colors, fitted.cap, axis, fitted.cap_colors, stats)
