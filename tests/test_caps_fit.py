"""The capped colour fit with the lit term and the tilt choice (issue 22, optimize/capfit.py,
optimize/ridges.py), and the capped lit figure with self-occlusion (render/capfigures.py).

A small ridged design with random targets: fitting with the lit term (self-occluded sky)
lowers the lit loss below the ideal-only fit's, which in turn keeps the lower ideal loss
(negative control: the two fits trade one term for the other); the chosen candidate is the one
of least loss among those ridge_design records.
"""

from __future__ import annotations

import numpy as np

from compiler.model.caps import Ridges, ridges_for
from compiler.model.geometry import Grid
from compiler.model.problem import Problem, ViewTarget
from compiler.model.viewing import Viewing
from compiler.optimize import ridges
from compiler.optimize.capfit import cap_loss, cap_terms, fit_cap_colors, look_capped
from compiler.render.capfigures import capped_figure_images
from compiler.render.capped import render_capped
from compiler.render.capsky import lit_occluded, lit_unoccluded

PERSON = Viewing(cone_deg=5.0, distance_mm=350.0, light="overcast")


def _problem(n: int = 6) -> Problem:
    rng = np.random.default_rng(5)
    g = Grid(2.0 * n, 2.0 * n, n, n, 1.0)
    views = tuple(ViewTarget.of(name, az, 40.0, rng.random((n, n, 3)), np.ones((n, n)))
                  for name, az in (("a", 270.0), ("b", 90.0)))
    return Problem(g, 0.3, 4.0, views, viewing=PERSON)


def _split(surf: Ridges, col: np.ndarray) -> Ridges:
    ny, nx = surf.grid.shape
    return Ridges(surf.grid, surf.heights, col[:, 0].reshape(ny, nx, 3), surf.cap, surf.axis,
                  col[:, 1:].reshape(ny, nx, 2, 3))


def test_lit_term_in_the_fit_trades_ideal_for_lit():
    p = _problem()
    g = p.grid
    surf = ridges_for(g, np.full(g.shape, 2.0 * np.tan(np.radians(40))), np.full((*g.shape, 3), 0.5), 40.0, "x")
    terms = cap_terms(p, {"ideal": 3, "cone": 1, "lit": 2}, np.random.default_rng(1))
    seen = look_capped(surf, terms)
    lit_ix = [i for i, t in enumerate(terms) if t.lit]
    ideal_ix = [i for i, t in enumerate(terms) if t.kind == "ideal"]
    assert lit_ix and ideal_ix and all(seen[i].e is not None for i in lit_ix)
    with_lit = fit_cap_colors(surf, terms, seen)
    ideal_terms = [terms[i] for i in ideal_ix]
    ideal_only = fit_cap_colors(surf, ideal_terms, [seen[i] for i in ideal_ix])
    _, per_lit = cap_loss(surf, with_lit, terms, seen)
    _, per_ideal = cap_loss(surf, ideal_only, terms, seen)
    lit_a = sum(per_lit[i] for i in lit_ix)
    lit_b = sum(per_ideal[i] for i in lit_ix)
    assert lit_a < 0.8 * lit_b, (lit_a, lit_b)
    assert sum(per_ideal[i] for i in ideal_ix) < sum(per_lit[i] for i in ideal_ix)
    # the least-squares optimum: nudging the colours does not lower the weighted loss
    best, _ = cap_loss(surf, with_lit, terms, seen)
    rng = np.random.default_rng(2)
    for _ in range(3):
        moved = np.clip(with_lit + rng.normal(0, 0.02, with_lit.shape), 0, 1)
        assert cap_loss(surf, moved, terms, seen)[0] >= best - 1e-9


def test_ridge_design_keeps_the_candidate_of_least_loss():
    p = _problem()
    rd = ridges.ridge_design(p, seed=3)
    tried = rd.stats["candidates"]
    assert len(tried) >= 3 and len({c["tilt_deg"] for c in tried}) >= 3
    best = min(tried, key=lambda c: c["loss"])
    assert (rd.stats["tilt_deg"], rd.stats["bar_height_mm"]) == (best["tilt_deg"], best["bar_height_mm"])
    assert np.allclose(rd.heights, best["bar_height_mm"])
    assert rd.stats["fit"]["lit_weighted"] is True
    again = ridges.ridge_design(p, seed=3)
    assert np.array_equal(again.cap_colors, rd.cap_colors)  # same seed, same design


def test_capped_lit_figure_is_self_occluded():
    p = _problem(4)
    g = p.grid
    rng = np.random.default_rng(4)
    surf = ridges_for(g, np.full(g.shape, 1.5), rng.random((*g.shape, 3)), 40.0, "x", rng.random((*g.shape, 2, 3)))
    got = capped_figure_images(surf, 270.0, 40.0, 4, 4, 2, "lit", PERSON, np.random.default_rng(9))[0]
    occ = render_capped(surf, 270.0, 40.0, 4, 4, 2, 350.0, rng=np.random.default_rng(9), lit=lit_occluded)
    unocc = render_capped(surf, 270.0, 40.0, 4, 4, 2, 350.0, rng=np.random.default_rng(9), lit=lit_unoccluded)
    assert np.array_equal(got, occ)
    assert np.all(got <= unocc + 1e-12) and np.any(got < unocc - 1e-3)
