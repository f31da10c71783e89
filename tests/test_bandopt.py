"""The band step under the pixel loss (compiler/optimize/bandopt.py, issue 17).

- its pair model of the pixel loss is the exact renderer's loss of the bands it returns
  (fit.exact_loss of the bands' segments, lit terms included);
- the loss never rises from the first discrete sweep on, and the bands keep every rule
  (bands.check_bands: layer grid, min_band_layers, top band = top colour);
- where a pixel sees several layers of a side, a mix of two filaments shows a colour
  neither has: mid grey from black and white beats the per-ray choice (bandfit.fit_bands)
  by far;
- choose_filaments finds the filaments a target is drawn in among decoys;
- allowed filaments are respected.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from compiler.fdm.bands import BandRules, check_bands
from compiler.fdm.project import band_segments
from compiler.model.geometry import Grid
from compiler.model.problem import Problem, ViewTarget
from compiler.model.viewing import IDEAL, Viewing
from compiler.optimize.bandfit import band_stats, fit_bands
from compiler.optimize.bandopt import choose_filaments, fit_bands_pixel
from compiler.optimize.fit import exact_loss
from compiler.optimize.terms import make_terms

RULES = BandRules(layer_mm=0.2, min_band_layers=2)
BW = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])


def _setup(rgb0, rgb1, n=8, seed=0, viewing=None, el=30.0):
    g = Grid(float(n), float(n), n, n, 1.0)
    views = (ViewTarget.of("a", 270.0, el, rgb0, np.ones((n, n))),
             ViewTarget.of("b", 90.0, el, rgb1, np.ones((n, n))))
    p = Problem(g, 0.4, 4.0, views, viewing=viewing or Viewing())
    terms = make_terms(p, g, p.viewing, np.array([0.5, 0.5]), 4, np.random.default_rng(seed), False)
    rng = np.random.default_rng(seed + 1)
    h = np.round(rng.uniform(0.4, 4.0, (n, n)) / 0.2) * 0.2
    return g, h, terms


def _banded_loss(h, g, terms, bands, pal):
    top = bands.top_index()
    colors = pal[top.reshape(-1)].reshape(*h.shape, 3)
    return exact_loss(h, colors, g, terms, band_segments(bands, pal, colors))[0]


@pytest.mark.parametrize("viewing", [Viewing(), IDEAL])
def test_pair_model_is_the_exact_loss_and_never_rises(viewing):
    rng = np.random.default_rng(3)
    g, h, terms = _setup(rng.uniform(0, 1, (8, 8, 3)), rng.uniform(0, 1, (8, 8, 3)), viewing=viewing)
    pal = np.array([[1, 1, 1], [0, 0, 0], [0.9, 0.1, 0.1], [0.1, 0.3, 0.9]], float)
    bands, info = fit_bands_pixel(h, g, terms, pal, RULES)
    check_bands(bands, h, bands.top_index(), len(pal), RULES)
    assert _banded_loss(h, g, terms, bands, pal) == pytest.approx(info["loss"][-1], rel=1e-5)
    after_first = info["continuous"]["loss"][1:]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(after_first)), info["loss"]
    assert info["continuous"]["changed"][-1] == 0 or len(info["continuous"]["changed"]) == 8
    ray = info["per-ray"]["loss"]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(ray)), ray


def test_two_filaments_mix_to_grey_where_the_per_ray_choice_cannot():
    grey = np.full((8, 8, 3), 0.5)
    g, h, terms = _setup(grey, grey, el=30.0)
    bands, _ = fit_bands_pixel(h, g, terms, BW, RULES)
    pixel = _banded_loss(h, g, terms, bands, BW)
    st = band_stats(h, [t.rays for t in terms], [t.target for t in terms],
                    np.array([t.weight for t in terms]), RULES.layer_mm)
    per_ray, _ = fit_bands(st, BW, RULES)
    ray = _banded_loss(h, g, terms, per_ray, BW)
    assert pixel < 0.5 * ray, (pixel, ray)
    assert set(np.unique(bands.index).tolist()) == {0, 1}


def test_allowed_filaments_only():
    rng = np.random.default_rng(5)
    g, h, terms = _setup(rng.uniform(0, 1, (8, 8, 3)), rng.uniform(0, 1, (8, 8, 3)))
    pal = rng.uniform(0, 1, (6, 3))
    allowed = np.array([True, False, True, False, False, True])
    bands, _ = fit_bands_pixel(h, g, terms, pal, RULES, allowed=allowed)
    assert set(np.unique(bands.index).tolist()) <= {0, 2, 5}


def test_choose_filaments_finds_the_drawing_colours_among_decoys():
    red, teal = np.array([0.8, 0.1, 0.1]), np.array([0.1, 0.6, 0.6])
    yy, xx = np.mgrid[:8, :8]
    a = np.where(((xx // 2 + yy // 2) % 2 == 0)[..., None], red, teal)
    g, h, terms = _setup(a, a[::-1])
    decoys = np.array([[1, 1, 1], [0, 0, 0], [0.9, 0.9, 0.1], [0.5, 0.5, 0.5], [0.2, 0.1, 0.6]], float)
    fil = np.vstack([decoys[:2], red, decoys[2:4], teal, decoys[4:]])
    assert choose_filaments(h, g, terms, fil, 2, RULES) == [2, 5]
    # a kept filament stays, the best partner joins it
    assert 0 in choose_filaments(h, g, terms, fil, 2, RULES, keep=(0,))


def test_too_many_pairs_falls_back_to_the_per_ray_bands(monkeypatch):
    from compiler.optimize import bandopt

    rng = np.random.default_rng(7)
    g, h, terms = _setup(rng.uniform(0, 1, (8, 8, 3)), rng.uniform(0, 1, (8, 8, 3)))
    pal = rng.uniform(0, 1, (4, 3))
    pixel, _ = fit_bands_pixel(h, g, terms, pal, RULES)
    monkeypatch.setattr(bandopt, "PAIR_BYTES", 0)
    ray, info = fit_bands_pixel(h, g, terms, pal, RULES)
    assert info.get("per_ray")
    check_bands(ray, h, ray.top_index(), len(pal), RULES)
    assert _banded_loss(h, g, terms, pixel, pal) < _banded_loss(h, g, terms, ray, pal)
