"""The terms of the objective: which rays of which view, under which light, with what weight.

The optimiser minimises the expected loss over the viewing model (../shared/viewing.md), not
the ideal viewer's loss at a fixed lattice of sample positions.  Each view contributes
terms, each a render of the view compared with its target:

- ``ideal``: orthographic along the view;
- ``cone``: orthographic along each of the four cone directions (one term each, so that the
  loss is the mean of the four losses, as the cone figure is);
- ``lit``: from the near eye, lit by the overcast sky (the person's figure).

The anchors of every term are stratified and jittered by the run's Generator, drawn anew for
every phase (``make_terms`` is called per phase), so no design can be tuned to where a fixed
lattice of samples falls.  ``MIX`` is the share of each kind in a view's weight; the paper's
ideal viewer (``viewing.ideal``) keeps only the ideal term.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.geometry import Grid
from ..model.problem import Problem, ViewTarget
from ..model.viewing import Viewing, cone_directions
from ..render.rays import ViewRays, trace_rays
from ..render.sampling import RaySet, sample_rays

#: share of each kind of term in a view's weight
MIX = {"ideal": 0.3, "cone": 0.3, "lit": 0.4}


@dataclass(frozen=True)
class Term:
    """One render of one view in the objective.

    view : index of the view in problem.views.  target : its ViewTarget.  weight : share of
    the total loss (all terms sum to 1).  rays : the traced slots.  origin : the rays' anchors
    and directions (hit points, for the sky).  lit : shaded by the overcast sky.
    """

    kind: str
    view: int
    target: ViewTarget
    weight: float
    rays: ViewRays
    origin: RaySet
    lit: bool


def kinds(viewing: Viewing) -> dict[str, float]:
    """The kinds of term a viewing model asks for, with their shares (summing to 1)."""
    if viewing.ideal:
        return {"ideal": 1.0}
    mix = dict(MIX)
    if viewing.cone_deg <= 0:
        mix.pop("cone")
    if math.isinf(viewing.distance_mm) and viewing.light == "none":
        mix.pop("lit")
    total = sum(mix.values())
    return {k: v / total for k, v in mix.items()}


def make_terms(problem: Problem, grid: Grid, viewing: Viewing, weights: np.ndarray, s: int,
               rng: np.random.Generator | None, periodic: bool,
               only: tuple[str, ...] | None = None) -> list[Term]:
    """Every term of every view on ``grid``, with s x s rays per pixel (cone terms: one ray per
    pixel and direction, so the four cost as much as one ideal term at s = 2).

    ``weights`` are the views' normalised weights; ``rng`` jitters the anchors (None: the
    fixed lattice of geometry.pixel_anchors); ``only`` restricts the kinds.
    """
    mix = {k: v for k, v in kinds(viewing).items() if only is None or k in only}
    total = sum(mix.values())
    terms: list[Term] = []
    for i, (t, wv) in enumerate(zip(problem.views, weights, strict=True)):
        hgt, wid = t.alpha.shape
        for kind, share in mix.items():
            share = share / total
            if kind == "ideal":
                dirs = [(t.azimuth, t.elevation, math.inf, s)]
            elif kind == "cone":
                sc = max(1, s // 2)
                dirs = [(a, e, math.inf, sc) for a, e in
                        cone_directions(t.azimuth, t.elevation, viewing.cone_deg)]
            else:
                dirs = [(t.azimuth, t.elevation, viewing.distance_mm, s)]
            for az, el, dist, ss in dirs:
                rs = sample_rays(grid, az, el, hgt, wid, ss, dist, rng, centre=problem.centre)
                rays = trace_rays(grid, rs, problem.h_max, periodic)
                terms.append(Term(kind, i, t, float(wv) * share / len(dirs), rays, rs,
                                  kind == "lit" and viewing.light == "overcast"))
    return terms
