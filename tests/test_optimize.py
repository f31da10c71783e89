"""Optimiser: objective gradients (FD), exact colour steps, convergence, determinism, budgets.

Everything here is fast (tiny grids); no references to regenerate.
"""

from __future__ import annotations

import numpy as np
import pytest

from compiler.model.geometry import Grid
from compiler.model.problem import OptimizeConfig, Problem, ViewTarget
from compiler.optimize import optimize
from compiler.optimize.anneal import anneal_heights
from compiler.optimize.colors import best_colors, exact_mse
from compiler.optimize.init import INITS, initial_heights, level_shapes
from compiler.optimize.objective import Objective, barrier, neighbour
from compiler.optimize.schedule import trace_all
from compiler.optimize.segments import fit_segments
from compiler.render.exact import render_exact

# one place for the finite-difference settings of this file
FD_EPS = 1e-6
FD_RTOL = 1e-5


def _problem(n=8, views=((0, 45), (180, 45)), seed=3, palette=None, repeat=None):
    rng = np.random.default_rng(seed)
    vts = tuple(
        ViewTarget.of(f"v{i}", az, el, rng.random((n, n, 3)), np.ones((n, n)))
        for i, (az, el) in enumerate(views)
    )
    return Problem(Grid(n, n, n, n, 1.0), 0.1, 4.0, vts, palette=palette, repeat=repeat)


def _directional_fd(fun, x, v, eps=FD_EPS):
    return (fun(x + eps * v)[0] - fun(x - eps * v)[0]) / (2 * eps)


@pytest.mark.parametrize("free", ["both", "heights", "colors"])
def test_objective_gradient_matches_fd(free):
    p = _problem()
    rng = np.random.default_rng(0)
    rays = trace_all(p, p.grid, 2, False)
    h = rng.uniform(0.5, 3.5, p.grid.shape)
    c = rng.random((*p.grid.shape, 3))
    obj = Objective(p.grid, rays, list(p.views), np.array([0.5, 0.5]), p.h_min, p.h_max, k=0.3,
                    free=free, fixed_h=h, fixed_c=c, lam_barrier=0.01, lam_neighbour=0.02)
    x = obj.pack(h, c)
    v = rng.standard_normal(x.size)
    _, g = obj(x)
    assert np.isclose(g @ v, _directional_fd(obj, x, v), rtol=FD_RTOL, atol=1e-9)


def test_gradient_checker_catches_a_wrong_gradient():
    """Negative control: the same check fails when the gradient is perturbed."""
    p = _problem()
    rng = np.random.default_rng(1)
    rays = trace_all(p, p.grid, 2, False)
    h = rng.uniform(0.5, 3.5, p.grid.shape)
    c = rng.random((*p.grid.shape, 3))
    obj = Objective(p.grid, rays, list(p.views), np.array([0.5, 0.5]), p.h_min, p.h_max, k=0.3)
    x = obj.pack(h, c)
    v = rng.standard_normal(x.size)
    _, g = obj(x)
    g_bad = g * (1 + 1e-3)
    assert not np.isclose(g_bad @ v, _directional_fd(obj, x, v), rtol=FD_RTOL, atol=1e-9)


@pytest.mark.parametrize("fn", ["barrier", "neighbour"])
def test_regulariser_gradients_all_coordinates(fn):
    rng = np.random.default_rng(2)
    h = rng.uniform(0.5, 3.5, (4, 5))
    f = (lambda a: barrier(a, 0.1, 4.0)) if fn == "barrier" else (lambda a: neighbour(a, 0.05))
    _, g = f(h)
    num = np.zeros_like(h)
    for idx in np.ndindex(h.shape):
        e = np.zeros_like(h)
        e[idx] = FD_EPS
        num[idx] = (f(h + e)[0] - f(h - e)[0]) / (2 * FD_EPS)
    np.testing.assert_allclose(g, num, rtol=1e-5, atol=1e-8)


def test_barrier_grows_towards_the_bounds():
    mid = barrier(np.full((2, 2), 2.05), 0.1, 4.0)[0]
    near = barrier(np.full((2, 2), 0.1001), 0.1, 4.0)[0]
    assert near > mid


def test_exact_colour_step_is_optimal_for_fixed_heights():
    """Perturbing any bar colour away from the exact step's answer cannot lower the per-ray loss."""
    p = _problem()
    rng = np.random.default_rng(4)
    rays = trace_all(p, p.grid, 1, False)  # one ray per pixel: per-ray loss == exact MSE
    h = rng.uniform(0.1, 4.0, p.grid.shape)
    w = np.array([0.5, 0.5])
    c, _ = best_colors(h, rng.random((*p.grid.shape, 3)), rays, list(p.views), w)
    base = exact_mse(h, c, rays, list(p.views), w)[0]
    for _ in range(20):
        c2 = np.clip(c + rng.normal(0, 0.05, c.shape), 0, 1)
        assert exact_mse(h, c2, rays, list(p.views), w)[0] >= base - 1e-12


def test_palette_colour_step_uses_only_palette_colours():
    pal = np.array([[0, 0, 0], [1, 1, 1], [1, 0, 0.0]])
    p = _problem(palette=pal)
    rays = trace_all(p, p.grid, 2, False)
    h = np.random.default_rng(5).uniform(0.1, 4, p.grid.shape)
    c, idx = best_colors(h, np.zeros((*p.grid.shape, 3)), rays, list(p.views), np.array([0.5, 0.5]), pal)
    assert idx is not None and idx.shape == p.grid.shape
    np.testing.assert_array_equal(c, pal[idx])


def test_top_view_reaches_zero_error():
    """From straight above every bar shows its own top: the optimum is exact."""
    p = _problem(views=((0, 90),))
    out = optimize(p, OptimizeConfig(seed=0, effort="draft"))
    rays = trace_all(p, p.grid, 4, False)
    assert exact_mse(out.heights, out.colors, rays, list(p.views), np.array([1.0]))[0] < 1e-12


@pytest.mark.parametrize("kind", ["tanh", "log", "circle-distance"])
def test_optimiser_beats_a_flat_plate(kind):
    """Two opposite views with different targets: better than any flat design can be, with a
    deterministic and with the stochastic Heavisides (common random numbers per solve)."""
    n = 8
    vts = (
        ViewTarget.of("a", 0, 45, np.zeros((n, n, 3)), np.ones((n, n))),
        ViewTarget.of("b", 180, 45, np.ones((n, n, 3)), np.ones((n, n))),
    )
    p = Problem(Grid(n, n, n, n, 1.0), 0.1, 4.0, vts)
    out = optimize(p, OptimizeConfig(seed=0, effort="draft", options={"heaviside": kind, "segments": False}))
    rays = trace_all(p, p.grid, 4, False)
    mse = exact_mse(out.heights, out.colors, rays, list(vts), np.array([0.5, 0.5]))[0]
    assert mse < 0.25 * 0.6  # a flat plate of any one colour cannot do better than 0.25


def test_same_seed_same_result_bit_for_bit():
    p = _problem(n=8)
    runs = [optimize(p, OptimizeConfig(seed=7, effort="draft")) for _ in range(3)]
    for r in runs[1:]:
        np.testing.assert_array_equal(r.heights, runs[0].heights)
        np.testing.assert_array_equal(r.colors, runs[0].colors)


def test_time_cap_stops_and_says_so():
    p = _problem(n=16)
    out = optimize(p, OptimizeConfig(seed=0, effort="best", time_limit_s=0.0))
    assert out.stopped_by_time
    assert out.heights.shape == p.grid.shape


def test_repeat_unit_tiles_the_grid():
    p = _problem(n=16, repeat=(4, 4))
    out = optimize(p, OptimizeConfig(seed=0, effort="draft"))
    assert out.heights.shape == (16, 16)
    np.testing.assert_array_equal(out.heights[:4, :4], out.heights[4:8, 8:12])


def test_segments_never_hurt_and_stay_in_the_bars():
    p = _problem(n=8)
    rng = np.random.default_rng(6)
    h = rng.uniform(0.1, 4.0, p.grid.shape)
    w = np.array([0.5, 0.5])
    rays = trace_all(p, p.grid, 4, False)
    c, _ = best_colors(h, np.zeros((*p.grid.shape, 3)), rays, list(p.views), w)
    before = exact_mse(h, c, rays, list(p.views), w)[0]
    top, segs, _ = fit_segments(h, c, rays, list(p.views), w, seg_mm=0.1)
    after = exact_mse(h, top, rays, list(p.views), w, segs)[0]
    assert after < before
    for s in segs:
        assert 0 <= s.z0 < s.z1 <= h[s.r, s.c] + 1e-12


def test_annealing_never_returns_worse_than_it_started():
    p = _problem(n=8)
    rng = np.random.default_rng(8)
    rays = trace_all(p, p.grid, 2, False)
    w = np.array([0.5, 0.5])
    h = rng.uniform(0.1, 4, p.grid.shape)
    c, _ = best_colors(h, np.zeros((*p.grid.shape, 3)), rays, list(p.views), w)
    start = exact_mse(h, c, rays, list(p.views), w)[0]
    h2, c2, st = anneal_heights(h, c, rays, list(p.views), w, 0.1, 4.0, np.random.default_rng(0), sweeps=2)
    assert st["mse"] <= start
    assert np.isclose(exact_mse(h2, c2, rays, list(p.views), w)[0], st["mse"])


def test_incremental_annealing_energy_matches_a_full_render():
    """The annealer's incremental hit update must equal re-rendering from scratch."""
    from compiler.optimize.anneal import _ViewState

    p = _problem(n=8)
    rng = np.random.default_rng(9)
    rays = trace_all(p, p.grid, 2, False)[0]
    h = rng.uniform(0.1, 4, p.grid.shape)
    c = rng.random((*p.grid.shape, 3))
    h_ext = np.append(h.ravel(), -np.inf)
    st = _ViewState(h_ext, c.reshape(-1, 3), rays, p.views[0], 1.0)
    for _ in range(30):
        b = int(rng.integers(0, h.size))
        h_ext[b] = rng.uniform(0.1, 4)
        _de, ch = st.delta(h_ext, c.reshape(-1, 3), b)
        st.accept(c.reshape(-1, 3), ch)
        img = render_exact(h_ext[:-1].reshape(h.shape), c, rays)
        np.testing.assert_allclose(st.pix.reshape(img.shape), img, atol=1e-12)


@pytest.mark.parametrize("kind", INITS)
def test_initial_configurations_in_bounds(kind):
    h = initial_heights(kind, (6, 6), 0.2, 3.0, np.random.default_rng(0))
    assert h.shape == (6, 6) and h.min() >= 0.2 and h.max() <= 3.0


def test_levels_double_up_to_the_grid():
    assert level_shapes(32, 32, 8) == [(8, 8), (16, 16), (32, 32)]
    assert level_shapes(24, 12, 8) == [(24, 12)]


def test_layer_height_quantises_every_bar():
    p = _problem(n=8)
    p = Problem(p.grid, 0.1, 4.0, p.views, layer_mm=0.2)
    out = optimize(p, OptimizeConfig(seed=0, effort="draft"))
    q = out.heights / 0.2
    np.testing.assert_allclose(q, np.round(q), atol=1e-9)
    assert out.heights.min() >= 0.2 - 1e-12 and out.heights.max() <= 4.0 + 1e-12
    for s in out.segments:  # segments stay on the layer grid (or end at the bar top)
        assert abs(s.z0 / 0.2 - round(s.z0 / 0.2)) < 1e-9


def test_palette_design_uses_only_palette_colours_everywhere():
    pal = np.array([[0, 0, 0], [1, 1, 1], [0, 0.68, 0.94], [0.93, 0, 0.55]])
    p = _problem(n=8, palette=pal)
    out = optimize(p, OptimizeConfig(seed=0, effort="draft"))
    assert out.palette_index is not None
    np.testing.assert_allclose(out.colors, pal[out.palette_index])
    for s in out.segments:
        np.testing.assert_allclose(s.color, pal[s.palette_index])


def test_transparent_target_pixels_with_segments():
    """Alpha-0 pixels carry no weight; their rays must not break the least-squares steps."""
    p = _problem(n=8)
    v0 = p.views[0]
    alpha = v0.alpha.copy()
    alpha[:2, :2] = 0.0
    views = (ViewTarget.of(v0.name, v0.azimuth, v0.elevation, v0.rgb, alpha), *p.views[1:])
    p = Problem(p.grid, p.h_min, p.h_max, views)
    out = optimize(p, OptimizeConfig(seed=0, effort="draft", options={"segments": True}))
    assert np.all(np.isfinite(out.heights)) and out.segments


def test_dithering_only_kept_when_it_lowers_the_blurred_error():
    from compiler.optimize.colors import blur_mse, dither_palette

    pal = np.array([[0.0, 0, 0], [1.0, 1, 1]])
    n = 8
    grey = np.full((n, n, 3), 0.5)
    vts = (ViewTarget.of("top", 0, 90, grey, np.ones((n, n))),)
    p = Problem(Grid(n, n, n, n, 1.0), 0.1, 4.0, vts, palette=pal)
    h = np.full((n, n), 1.0)
    rays = trace_all(p, p.grid, 2, False)
    c, idx = dither_palette(h, grey, pal)
    assert set(np.unique(idx)) == {0, 1}  # a 50% grey dithers to both inks
    w = np.array([1.0])
    flat = np.broadcast_to(pal[0], (n, n, 3)).copy()
    assert blur_mse(h, c, rays, list(vts), w) < blur_mse(h, flat, rays, list(vts), w)
    out = optimize(p, OptimizeConfig(seed=0, effort="draft", options={"dither": True}))
    np.testing.assert_allclose(out.colors, pal[out.palette_index])
    assert len(np.unique(out.palette_index)) == 2


@pytest.mark.parametrize("key", ["iter", "fdm", "base_color", "tile_sweeps", "border_pass"])
def test_unknown_options_are_refused_not_dropped(key):
    """resolve_options refuses a key that is no Options field (a misspelt knob, or an input
    that has its own typed OptimizeConfig field) instead of filing it away unread."""
    from compiler.optimize.options import resolve_options

    with pytest.raises(ValueError, match=f"unknown optimiser option '{key}'"):
        resolve_options(OptimizeConfig(0, "draft", 600.0, {key: 1}))
    assert resolve_options(OptimizeConfig(0, "draft", 600.0, {"iters": 3})).iters == 3  # a known knob passes


def test_outcome_status_comes_from_the_table():
    """Outcome's success and message follow its status (scipy style); an unknown status is refused."""
    from compiler.optimize.outcome import MESSAGES, SUCCESS, TIME_LIMIT, Outcome

    h, c = np.zeros((2, 2)), np.zeros((2, 2, 3))
    ok, cut = Outcome(h, c), Outcome(h, c, status=TIME_LIMIT)
    assert ok.success and ok.status == SUCCESS and not ok.stopped_by_time
    assert not cut.success and cut.stopped_by_time and cut.message == MESSAGES[TIME_LIMIT]
    with pytest.raises(AssertionError, match="unknown status"):
        Outcome(h, c, status=7)


@pytest.mark.parametrize("effort", ["draft", "normal"])
def test_nfev_counts_each_objective_evaluation_once(effort, monkeypatch):
    """stats["nfev"] equals the objective calls counted by a wrapper, with one search (draft)
    and with two (normal), where the run's count used to be added back onto each search's."""
    calls = []
    original = Objective.__call__

    def counting(self, x):
        calls.append(1)
        return original(self, x)

    monkeypatch.setattr(Objective, "__call__", counting)
    p = _problem(n=8)
    opts = {"anneal": False, "segments": False, "iters": 4, "phases": 2, "floor_guard": False}
    out = optimize(p, OptimizeConfig(seed=0, effort=effort, options=opts))
    assert len(out.stats["searches"]) == (1 if effort == "draft" else 2)
    assert out.stats["nfev"] == len(calls) > 0
