"""Per-face smooth renderer (render/faces.py): adjoint by finite differences (per primitive,
directional, dot-product, negative control) and the k -> 0 limit against the exact renderer
shading each face with its own colour.  No references to regenerate."""

from __future__ import annotations

import numpy as np
import pytest

from compiler.model.design import Segment
from compiler.model.geometry import Grid
from compiler.render.exact import render_exact
from compiler.render.faces import face_blend_fwd, face_blend_vjp, render_faces, render_faces_vjp, side_fwd, side_vjp
from compiler.render.rays import trace_view

EPS = 1e-6  # central-difference step
RTOL = 1e-5
K = 0.3  # mm: wide enough that no running-max tie or kink sits within EPS


def _setup(seed=0, az=37.0, el=40.0, n=5):
    rng = np.random.default_rng(seed)
    g = Grid(n, n, n, n, 1.0)
    rays = trace_view(g, az, el, 4.0, s=2)
    h = rng.uniform(0.3, 3.7, (n, n))
    f = rng.random((n, n, 5, 3))
    return rays, h, f, rng


@pytest.mark.parametrize("kind", ["tanh", "erfc", "circle"])
def test_whole_image_directional_derivative(kind):
    rays, h, f, rng = _setup()
    img, cache = render_faces(h, f, rays, K, kind)
    w = rng.standard_normal(img.shape)
    dh, df = render_faces_vjp(cache, w)
    vh, vf = rng.standard_normal(h.shape), rng.standard_normal(f.shape)
    plus = render_faces(h + EPS * vh, f + EPS * vf, rays, K, kind)[0]
    minus = render_faces(h - EPS * vh, f - EPS * vf, rays, K, kind)[0]
    jv = (plus - minus) / (2 * EPS)
    # dot-product test <J v, w> == <v, J^T w>
    assert np.isclose((jv * w).sum(), (dh * vh).sum() + (df * vf).sum(), rtol=RTOL, atol=1e-10)


def test_checker_fails_on_a_wrong_gradient():
    rays, h, f, rng = _setup(1)
    img, cache = render_faces(h, f, rays, K)
    w = rng.standard_normal(img.shape)
    dh, _ = render_faces_vjp(cache, w)
    vh = rng.standard_normal(h.shape)
    jv = (render_faces(h + EPS * vh, f, rays, K)[0] - render_faces(h - EPS * vh, f, rays, K)[0]) / (2 * EPS)
    assert not np.isclose((jv * w).sum(), 1.001 * (dh * vh).sum(), rtol=RTOL, atol=1e-10)


def test_side_primitive_all_coordinates():
    rays, h, _, rng = _setup(2, n=3)
    d_s = rng.standard_normal(rays.cell.shape)
    _s, ds = side_fwd(h.ravel(), rays, K, "tanh")
    g = side_vjp(ds, rays, d_s)
    for i in range(h.size):
        e = np.zeros(h.size)
        e[i] = EPS
        num = ((side_fwd(h.ravel() + e, rays, K, "tanh")[0] - side_fwd(h.ravel() - e, rays, K, "tanh")[0]) * d_s).sum()
        assert np.isclose(g[i], num / (2 * EPS), rtol=RTOL, atol=1e-10)


def test_face_blend_primitive_directional():
    rays, _h, f, rng = _setup(3, n=3)
    wgt = rng.random(rays.cell.shape)
    s = rng.random(rays.cell.shape)
    fl = f.reshape(-1, 5, 3)
    img, cache = face_blend_fwd(wgt, s, fl, rays)
    d_img = rng.standard_normal(img.shape)
    d_w, d_s, d_f = face_blend_vjp(cache, rays, d_img)
    vw, vs, vf = (rng.standard_normal(a.shape) for a in (wgt, s, fl))
    p = face_blend_fwd(wgt + EPS * vw, s + EPS * vs, fl + EPS * vf, rays)[0]
    m = face_blend_fwd(wgt - EPS * vw, s - EPS * vs, fl - EPS * vf, rays)[0]
    lhs = ((p - m) / (2 * EPS) * d_img).sum()
    assert np.isclose(lhs, (d_w * vw).sum() + (d_s * vs).sum() + (d_f * vf).sum(), rtol=RTOL, atol=1e-10)


@pytest.mark.parametrize("az,el", [(0, 45), (123.0, 30), (250.0, 60), (0, 90)])
def test_tiny_k_matches_exact_with_face_segments(az, el):
    """Each side face fully covered by one segment of its face colour == per-face shading."""
    rays, h, f, _ = _setup(4, az=az, el=el)
    ny, nx = h.shape
    segs = tuple(
        Segment(r, c, face, 0.0, float(h[r, c]), tuple(f[r, c, face]))
        for r in range(ny) for c in range(nx) for face in (1, 2, 3, 4)
    )
    exact = render_exact(h, f[:, :, 0, :], rays, segs)
    smooth = render_faces(h, f, rays, 1e-7)[0]
    assert np.mean(np.abs(exact - smooth) > 1e-3) < 0.02


@pytest.mark.parametrize("kind", ["tanh", "erfc", "circle"])
def test_gained_whole_image_directional_derivative(kind):
    """Fixed gains on each slot's top and side colour (the sky's brightness): dot-product test,
    and the gradient without the gains does not pass it (negative control)."""
    rays, h, f, rng = _setup(4)
    g_top, g_side = rng.uniform(0.4, 1.0, rays.cell.shape), rng.uniform(0.2, 0.6, rays.cell.shape)
    img, cache = render_faces(h, f, rays, K, kind, g_top, g_side)
    w = rng.standard_normal(img.shape)
    dh, df = render_faces_vjp(cache, w)
    vh, vf = rng.standard_normal(h.shape), rng.standard_normal(f.shape)
    plus = render_faces(h + EPS * vh, f + EPS * vf, rays, K, kind, g_top, g_side)[0]
    minus = render_faces(h - EPS * vh, f - EPS * vf, rays, K, kind, g_top, g_side)[0]
    lhs = ((plus - minus) / (2 * EPS) * w).sum()
    assert np.isclose(lhs, (dh * vh).sum() + (df * vf).sum(), rtol=RTOL, atol=1e-10)
    dh0, df0 = render_faces_vjp(render_faces(h, f, rays, K, kind)[1], w)
    assert not np.isclose(lhs, (dh0 * vh).sum() + (df0 * vf).sum(), rtol=RTOL, atol=1e-10)
