"""Finite-difference checks of the hand-written adjoint of compiler/render/smooth.py.

For every deterministic Heaviside (tanh, erfc, circle), at three levels (STYLE.md
practice 3):
(a) each primitive (heaviside, backtrace, cummax, weights, blend): central differences on
    every coordinate of tiny float64 inputs against the VJP of a random cotangent;
(b) the whole image: directional derivative of <image, D> (D a random adjoint image) along
    a seeded random direction in (heights, colours);
(c) the dot-product test <J v, w> = <v, J^T w> with J v a central-difference image;
plus negative controls proving the checker fails on a wrong gradient (a cummax VJP that
ignores the arg-max, a sign-flipped weight VJP) and with a too-large epsilon.
Inputs avoid ties in the running max (random heights, k not tiny), where the model is not
differentiable.  Tolerances, epsilons and points live in CONFIGS, one entry per primitive.
Also: the stochastic kinds (circle-distance, log) are reproducible with a seeded rng, their
mean over draws approaches the deterministic smooth image, and their straight-through height
gradient is the deterministic one.  No reference files.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from compiler.model.geometry import Grid
from compiler.render import smooth
from compiler.render.rays import trace_view
from compiler.render.smooth import DETERMINISTIC, render_smooth, render_smooth_vjp


@dataclass(frozen=True)
class Config:
    """Where and how one primitive is checked."""

    eps: float  # central-difference step
    rtol: float
    atol: float
    seed: int = 0
    k: float = 0.3  # mm, Heaviside width (bar width is 1 mm)


CONFIGS = {
    "heaviside": Config(eps=1e-6, rtol=1e-6, atol=1e-8),
    "backtrace": Config(eps=1e-6, rtol=1e-7, atol=1e-8),
    "cummax": Config(eps=1e-6, rtol=1e-7, atol=1e-8),
    "weights": Config(eps=1e-6, rtol=1e-6, atol=1e-8),
    "blend": Config(eps=1e-6, rtol=1e-7, atol=1e-9),
    "image": Config(eps=1e-6, rtol=1e-5, atol=1e-8),
    "dot": Config(eps=1e-6, rtol=1e-5, atol=1e-8),
}
VIEWS = [(250.0, 30.0), (20.0, 55.0), (137.0, 40.0)]


def fd_gradient(f: Callable[[np.ndarray], float], x: np.ndarray, eps: float) -> np.ndarray:
    """Central differences of scalar f along every coordinate of x."""
    g = np.zeros_like(x)
    flat, gflat = x.reshape(-1), g.reshape(-1)
    for i in range(flat.size):
        old = flat[i]
        flat[i] = old + eps
        fp = f(x)
        flat[i] = old - eps
        fm = f(x)
        flat[i] = old
        gflat[i] = (fp - fm) / (2 * eps)
    return g


def grad_ok(f, grad: np.ndarray, x: np.ndarray, cfg: Config) -> tuple[bool, float]:
    """The checker: (does grad match central differences?, max abs difference)."""
    fd = fd_gradient(f, x.copy(), cfg.eps)
    return bool(np.allclose(grad, fd, rtol=cfg.rtol, atol=cfg.atol)), float(np.abs(grad - fd).max())


def tiny_view(az: float = 250.0, el: float = 30.0, n: int = 3, s: int = 1, seed: int = 0):
    grid = Grid(float(n), float(n), n, n)
    rng = np.random.default_rng(seed)
    heights = rng.uniform(0.3, 4.0, (n, n))
    colors = rng.uniform(0.0, 1.0, (n, n, 3))
    return heights, colors, trace_view(grid, az, el, 4.0, s=s), rng


# --- (a) per primitive ----------------------------------------------------------------------


@pytest.mark.parametrize("kind", DETERMINISTIC)
def test_heaviside_derivative(kind):
    cfg = CONFIGS["heaviside"]
    rng = np.random.default_rng(cfg.seed)
    x = rng.normal(0.0, 2 * cfg.k, 12)
    wt = rng.normal(size=12)
    _, da = smooth.heaviside(x, cfg.k, kind)
    ok, err = grad_ok(lambda z: float(smooth.heaviside(z, cfg.k, kind)[0] @ wt), da * wt, x, cfg)
    assert ok, err


def test_backtrace_vjp():
    cfg = CONFIGS["backtrace"]
    heights, _, rays, rng = tiny_view(seed=cfg.seed)
    d_y = rng.normal(size=rays.cell.shape)
    d_y[rays.cell == rays.n_cells] = 0.0  # invalid slots hold -1e30: no cotangent there
    grad = smooth.backtrace_vjp(smooth.backtrace_fwd(heights.ravel(), rays)[1], d_y)

    def f(h):
        y = smooth.backtrace_fwd(h, rays)[0]
        return float(np.sum(np.where(d_y != 0, y, 0.0) * d_y))

    ok, err = grad_ok(f, grad, heights.ravel().copy(), cfg)
    assert ok, err


def _untied(rng, shape, gap):
    """Random values whose running maxima are never within gap of a competitor."""
    while True:
        y = rng.normal(size=shape)
        srt = np.sort(y, axis=1)
        if np.diff(srt, axis=1).min() > gap:
            return y


def test_cummax_vjp():
    cfg = CONFIGS["cummax"]
    rng = np.random.default_rng(cfg.seed)
    y = _untied(rng, (4, 6), 100 * cfg.eps)
    d_m = rng.normal(size=y.shape)
    grad = smooth.cummax_vjp(smooth.cummax_fwd(y)[1], d_m)
    ok, err = grad_ok(lambda z: float(np.sum(smooth.cummax_fwd(z)[0] * d_m)), grad, y, cfg)
    assert ok, err


@pytest.mark.parametrize("kind", DETERMINISTIC)
def test_weights_vjp(kind):
    cfg = CONFIGS["weights"]
    rng = np.random.default_rng(cfg.seed)
    m = np.sort(rng.normal(0.0, cfg.k, (4, 6)), axis=1)  # running maxima are non-decreasing
    d_w = rng.normal(size=m.shape)
    grad = smooth.weights_vjp(smooth.weights_fwd(m, cfg.k, kind)[1], d_w)
    ok, err = grad_ok(lambda z: float(np.sum(smooth.weights_fwd(z, cfg.k, kind)[0] * d_w)),
                      grad, m, cfg)
    assert ok, err


@pytest.mark.parametrize("zero_fraction", [0.0, 0.8])
def test_blend_vjp_weights_and_colors(zero_fraction):
    """Dense weights, and mostly-zero ones (blend_fwd's sparse path, taken when a narrow
    Heaviside saturates)."""
    cfg = CONFIGS["blend"]
    _, colors, rays, rng = tiny_view(s=2, seed=cfg.seed)
    wgt = rng.uniform(0, 1, rays.cell.shape)
    wgt[rng.uniform(size=wgt.shape) < zero_fraction] = 0.0
    c_flat = colors.reshape(-1, 3)
    d_img = rng.normal(size=(rays.height, rays.width, 3))
    d_w, d_c = smooth.blend_vjp(smooth.blend_fwd(wgt, c_flat, rays)[1], d_img)
    ok_w, err_w = grad_ok(lambda z: float(np.sum(smooth.blend_fwd(z, c_flat, rays)[0] * d_img)),
                          d_w, wgt, cfg)
    ok_c, err_c = grad_ok(lambda z: float(np.sum(smooth.blend_fwd(wgt, z, rays)[0] * d_img)),
                          d_c, c_flat.copy(), cfg)
    assert ok_w, err_w
    assert ok_c, err_c


# --- (b) whole image, directional derivative ------------------------------------------------


def _objective(heights, colors, rays, k, kind, d_img):
    def f(hv, cv):
        return float(np.sum(render_smooth(hv, cv, rays, k, kind)[0] * d_img))
    return f


@pytest.mark.parametrize("kind", DETERMINISTIC)
@pytest.mark.parametrize(("az", "el"), VIEWS)
def test_image_directional_derivative(kind, az, el):
    cfg = CONFIGS["image"]
    heights, colors, rays, rng = tiny_view(az, el, n=5, s=2, seed=cfg.seed)
    d_img = rng.normal(size=(rays.height, rays.width, 3))
    v_h, v_c = rng.normal(size=heights.shape), rng.normal(size=colors.shape)
    _, cache = render_smooth(heights, colors, rays, cfg.k, kind)
    g_h, g_c = render_smooth_vjp(cache, d_img)
    f = _objective(heights, colors, rays, cfg.k, kind, d_img)
    e = cfg.eps
    fd = (f(heights + e * v_h, colors + e * v_c) - f(heights - e * v_h, colors - e * v_c)) / (2 * e)
    an = float(np.sum(g_h * v_h) + np.sum(g_c * v_c))
    assert np.isclose(an, fd, rtol=cfg.rtol, atol=cfg.atol), (an, fd)
    assert np.abs(g_h).max() > 1e-3  # the heights really matter in this configuration


@pytest.mark.parametrize("kind", DETERMINISTIC)
@pytest.mark.parametrize("k", [CONFIGS["image"].k, 0.03])
def test_image_gradient_all_heights_and_colors(kind, k):
    """Every height and colour coordinate on a 4 x 4 field (level (a) applied to the whole
    image); k = 0.03 mm saturates tanh so that blend takes its sparse path."""
    cfg = CONFIGS["image"]
    heights, colors, rays, rng = tiny_view(300.0, 35.0, n=4, s=2, seed=cfg.seed + 1)
    d_img = rng.normal(size=(rays.height, rays.width, 3))
    g_h, g_c = render_smooth_vjp(render_smooth(heights, colors, rays, k, kind)[1], d_img)
    f = _objective(heights, colors, rays, k, kind, d_img)
    ok, err = grad_ok(lambda h: f(h, colors), g_h, heights.copy(), cfg)
    assert ok, err
    ok, err = grad_ok(lambda c: f(heights, c), g_c, colors.copy(), cfg)
    assert ok, err


# --- (c) dot-product test ---------------------------------------------------------------------


@pytest.mark.parametrize("kind", DETERMINISTIC)
@pytest.mark.parametrize(("az", "el"), VIEWS)
def test_dot_product(kind, az, el):
    cfg = CONFIGS["dot"]
    heights, colors, rays, rng = tiny_view(az, el, n=5, s=2, seed=cfg.seed + 2)
    v_h, v_c = rng.normal(size=heights.shape), rng.normal(size=colors.shape)
    e = cfg.eps
    img_p = render_smooth(heights + e * v_h, colors + e * v_c, rays, cfg.k, kind)[0]
    img_m = render_smooth(heights - e * v_h, colors - e * v_c, rays, cfg.k, kind)[0]
    jv = (img_p - img_m) / (2 * e)
    cache = render_smooth(heights, colors, rays, cfg.k, kind)[1]
    for _ in range(3):
        w = rng.normal(size=jv.shape)
        jt_h, jt_c = render_smooth_vjp(cache, w)
        lhs, rhs = float(np.sum(jv * w)), float(np.sum(v_h * jt_h) + np.sum(v_c * jt_c))
        assert np.isclose(lhs, rhs, rtol=cfg.rtol, atol=cfg.atol), (lhs, rhs)


# --- negative controls --------------------------------------------------------------------------


def test_checker_rejects_wrong_cummax_vjp():
    """Passing d_M straight to y (ignoring the arg-max) must fail the same check."""
    cfg = CONFIGS["cummax"]
    rng = np.random.default_rng(cfg.seed)
    y = _untied(rng, (4, 6), 100 * cfg.eps)
    d_m = rng.normal(size=y.shape)
    ok, _ = grad_ok(lambda z: float(np.sum(smooth.cummax_fwd(z)[0] * d_m)), d_m, y, cfg)
    assert not ok


def test_checker_rejects_perturbed_image_gradient():
    cfg = CONFIGS["image"]
    heights, colors, rays, rng = tiny_view(300.0, 35.0, n=4, s=2, seed=cfg.seed + 1)
    d_img = rng.normal(size=(rays.height, rays.width, 3))
    g_h, _ = render_smooth_vjp(render_smooth(heights, colors, rays, cfg.k, "tanh")[1], d_img)
    f = _objective(heights, colors, rays, cfg.k, "tanh", d_img)
    bad = g_h.copy()
    bad.flat[5] *= 1.01  # a 1% error in one coordinate
    assert grad_ok(lambda h: f(h, colors), g_h, heights.copy(), cfg)[0]
    assert not grad_ok(lambda h: f(h, colors), bad, heights.copy(), cfg)[0]


def test_checker_rejects_sign_flipped_weights_vjp():
    cfg = CONFIGS["weights"]
    rng = np.random.default_rng(cfg.seed)
    m = np.sort(rng.normal(0.0, cfg.k, (4, 6)), axis=1)
    d_w = rng.normal(size=m.shape)
    wrong = -smooth.weights_vjp(smooth.weights_fwd(m, cfg.k, "tanh")[1], d_w)
    ok, _ = grad_ok(lambda z: float(np.sum(smooth.weights_fwd(z, cfg.k, "tanh")[0] * d_w)),
                    wrong, m, cfg)
    assert not ok


def test_checker_rejects_too_large_epsilon():
    """As scipy's test_check_grad: the right gradient fails with epsilon = 1e-1."""
    cfg = CONFIGS["weights"]
    rng = np.random.default_rng(cfg.seed)
    m = np.sort(rng.normal(0.0, cfg.k, (4, 6)), axis=1)
    d_w = rng.normal(size=m.shape)
    grad = smooth.weights_vjp(smooth.weights_fwd(m, cfg.k, "tanh")[1], d_w)

    def f(z):
        return float(np.sum(smooth.weights_fwd(z, cfg.k, "tanh")[0] * d_w))

    assert grad_ok(f, grad, m, cfg)[0]
    assert not grad_ok(f, grad, m, Config(eps=1e-1, rtol=cfg.rtol, atol=cfg.atol))[0]


# --- stochastic kinds ---------------------------------------------------------------------------

STOCHASTIC = [("circle-distance", "circle"), ("log", "tanh")]


@pytest.mark.parametrize(("kind", "mean_kind"), STOCHASTIC)
def test_stochastic_reproducible_with_seed(kind, mean_kind):
    heights, colors, rays, _ = tiny_view(250.0, 30.0, n=5, s=2)
    a = render_smooth(heights, colors, rays, 0.3, kind, rng=np.random.default_rng(7))[0]
    b = render_smooth(heights, colors, rays, 0.3, kind, rng=np.random.default_rng(7))[0]
    c = render_smooth(heights, colors, rays, 0.3, kind, rng=np.random.default_rng(8))[0]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    with pytest.raises(ValueError, match="needs rng"):
        render_smooth(heights, colors, rays, 0.3, kind)


@pytest.mark.parametrize(("kind", "mean_kind"), STOCHASTIC)
def test_stochastic_mean_approaches_smooth(kind, mean_kind):
    heights, colors, rays, _ = tiny_view(250.0, 30.0, n=5, s=2)
    k = 0.5
    want = render_smooth(heights, colors, rays, k, mean_kind)[0]
    rng = np.random.default_rng(11)
    draws = np.stack([render_smooth(heights, colors, rays, k, kind, rng=rng)[0]
                      for _ in range(800)])
    err_few = np.abs(draws[:25].mean(axis=0) - want).mean()
    err_many = np.abs(draws.mean(axis=0) - want).mean()
    assert err_many < 0.5 * err_few
    # per pixel colour std <= 0.5 / sqrt(4 rays x 800 draws) ~ 0.009
    assert np.abs(draws.mean(axis=0) - want).max() < 0.05


@pytest.mark.parametrize(("kind", "mean_kind"), STOCHASTIC)
def test_stochastic_height_gradient_is_straight_through(kind, mean_kind):
    heights, colors, rays, rng = tiny_view(20.0, 55.0, n=5, s=2)
    d_img = rng.normal(size=(rays.height, rays.width, 3))
    st_cache = render_smooth(heights, colors, rays, 0.3, kind, rng=np.random.default_rng(3))[1]
    det_cache = render_smooth(heights, colors, rays, 0.3, mean_kind)[1]
    np.testing.assert_allclose(render_smooth_vjp(st_cache, d_img)[0],
                               render_smooth_vjp(det_cache, d_img)[0], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("kind", DETERMINISTIC)
def test_weights_are_a_partition_of_unity(kind):
    heights, colors, rays, _ = tiny_view(137.0, 40.0, n=5, s=2)
    y, _ = smooth.backtrace_fwd(heights.ravel(), rays)
    m, _ = smooth.cummax_fwd(y)
    wgt, _ = smooth.weights_fwd(m, 0.3, kind)
    np.testing.assert_allclose(wgt.sum(axis=1), 1.0, atol=1e-12)
    grey = np.full_like(colors, 0.25)
    np.testing.assert_allclose(render_smooth(heights, grey, rays, 0.3, kind)[0], 0.25, atol=1e-12)


@pytest.mark.parametrize("kind", DETERMINISTIC)
def test_heaviside_leaves_input_and_takes_scalars(kind):
    """The in-place arithmetic inside heaviside must not touch its argument."""
    x = np.array([-0.4, 0.0, 0.7])
    keep = x.copy()
    a, da = smooth.heaviside(x, 0.3, kind)
    np.testing.assert_array_equal(x, keep)
    a0, da0 = smooth.heaviside(0.7, 0.3, kind)
    assert float(a0) == pytest.approx(float(a[2])) and float(da0) == pytest.approx(float(da[2]))


# --- per-slot gains (the overcast sky's brightness, held fixed) --------------------------------


@pytest.mark.parametrize("kind", DETERMINISTIC)
def test_gained_image_gradient_all_heights_and_colors(kind):
    """With a fixed gain on every slot's colour, every height and colour coordinate."""
    cfg = CONFIGS["image"]
    heights, colors, rays, rng = tiny_view(300.0, 35.0, n=4, s=2, seed=cfg.seed + 5)
    gain = rng.uniform(0.3, 1.0, rays.cell.shape)
    d_img = rng.normal(size=(rays.height, rays.width, 3))

    def f(h, c):
        return float(np.sum(render_smooth(h, c, rays, cfg.k, kind, gain=gain)[0] * d_img))

    g_h, g_c = render_smooth_vjp(render_smooth(heights, colors, rays, cfg.k, kind, gain=gain)[1], d_img)
    ok, err = grad_ok(lambda h: f(h, colors), g_h, heights.copy(), cfg)
    assert ok, err
    ok, err = grad_ok(lambda c: f(heights, c), g_c, colors.copy(), cfg)
    assert ok, err
    # the gain really acts: without it the gradient is another one (negative control)
    g_h0, _ = render_smooth_vjp(render_smooth(heights, colors, rays, cfg.k, kind)[1], d_img)
    assert not grad_ok(lambda h: f(h, colors), g_h0, heights.copy(), cfg)[0]


def test_unit_gain_is_no_gain():
    heights, colors, rays, _ = tiny_view(20.0, 55.0, n=4, s=2)
    a = render_smooth(heights, colors, rays, 0.3, "tanh")[0]
    b = render_smooth(heights, colors, rays, 0.3, "tanh", gain=np.ones(rays.cell.shape))[0]
    np.testing.assert_array_equal(a, b)
