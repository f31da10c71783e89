"""The exact colour step of capped designs (issue 22) over the objective's terms, lit included.

For fixed geometry every sample ray of every term sees one point of one face, and a lit term
sees it at its sky irradiance E with self-occlusion (render/capsky.irradiance_capped): seen =
encode(E decode(c)), linear in the face colour in linear light.  As the bars' exact colour step
(optimize/fit.py) does, the fit uses the per-channel secant gain g (lighting.exact_gain), so the
weighted pixel loss is a box-constrained linear least-squares problem in the face colours, and
refines the gains at the new colours (fit.solve_keys: the same row weights, the same solver).

``cap_terms`` draws the terms of optimize/terms.py's mix (ideal, cone, lit with the views'
normalised weights) for a capped surface; ``fit_cap_colors`` fits every face colour over them;
``cap_loss`` is the weighted exact loss on the same samples (the choice of a cap's tilt).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..model.caps import CAP_FACE0
from ..model.problem import Problem, ViewTarget
from ..model.viewing import cone_directions
from ..render.capped import trace_capped
from ..render.capsky import irradiance_capped
from ..render.sampling import RaySet, sample_rays
from .fit import Seen, seen_loss, solve_keys
from .terms import kinds


@dataclass(frozen=True)
class CapTerm:
    """One render of one view in the capped fit: its kind, target, share of the loss, sample
    rays (``origin``, s x s per pixel) and whether the sky lights it."""

    kind: str
    view: int
    target: ViewTarget
    weight: float
    origin: RaySet
    lit: bool


def cap_terms(problem: Problem, s: dict[str, int], rng: np.random.Generator,
              shares: dict[str, float] | None = None) -> list[CapTerm]:
    """The objective's terms of every view (terms.kinds' shares, or ``shares`` of the kinds the
    viewing has), ``s[kind]`` rays per pixel side."""
    viewing = problem.viewing
    wv = np.array([v.weight for v in problem.views], np.float64)
    wv = wv / wv.sum()
    mix = kinds(viewing)
    if shares is not None:
        mix = {k: shares[k] for k in mix}
        mix = {k: v / sum(mix.values()) for k, v in mix.items()}
    out: list[CapTerm] = []
    for i, t in enumerate(problem.views):
        hgt, wid = t.alpha.shape
        for kind, share in mix.items():
            if kind == "ideal":
                dirs = [(t.azimuth, t.elevation, math.inf)]
            elif kind == "cone":
                dirs = list((a, e, math.inf) for a, e in cone_directions(t.azimuth, t.elevation, viewing.cone_deg))
            else:
                dirs = [(t.azimuth, t.elevation, viewing.distance_mm)]
            for az, el, dist in dirs:
                rs = sample_rays(problem.grid, az, el, hgt, wid, s[kind], dist, rng)
                out.append(CapTerm(kind, i, t, float(wv[i]) * share / len(dirs), rs,
                                   kind == "lit" and viewing.light == "overcast"))
    return out


def cap_keys(surface: Any, cell: np.ndarray, face: np.ndarray) -> np.ndarray:
    """Colour variable of each hit: 1 + n_cap per bar (walls and flat top, then each cap face)."""
    per = 1 + surface.n_cap
    f = np.asarray(face, np.int64)
    return np.asarray(cell, np.int64) * per + np.where(f >= CAP_FACE0, f - CAP_FACE0 + 1, 0)


def look_capped(surface: Any, terms: list[CapTerm]) -> list[Seen]:
    """Hits of every term's rays, and their irradiance with self-occlusion for lit terms."""
    out = []
    for t in terms:
        hits = trace_capped(surface, t.origin)
        e = (irradiance_capped(surface, hits.cell, hits.face, hits.x, hits.y, hits.z)
             if t.lit else None)
        out.append(Seen(hits, e))
    return out


def fit_cap_colors(surface: Any, terms: list[CapTerm], seen: list[Seen]) -> np.ndarray:
    """(ny * nx, 1 + n_cap, 3) sRGB of every bar's walls / top and cap faces: the exact colour
    step over the terms (unseen faces mid grey)."""
    n = surface.grid.nx * surface.grid.ny * (1 + surface.n_cap)
    keys = [cap_keys(surface, s.hits.cell, s.hits.face) for s in seen]
    col, _, _ = solve_keys(seen, keys, n, terms, np.full((n, 3), 0.5))
    return col.reshape(surface.grid.nx * surface.grid.ny, 1 + surface.n_cap, 3)


def cap_loss(surface: Any, colors: np.ndarray, terms: list[CapTerm], seen: list[Seen]
             ) -> tuple[float, list[float]]:
    """Weighted exact loss over the terms and each term's MSE, faces coloured ``colors``."""
    flat = np.asarray(colors, np.float64).reshape(-1, 3)
    return seen_loss(terms, seen, lambda sn: flat[cap_keys(surface, sn.hits.cell, sn.hits.face)])
