"""The viewing model (compiler/model/viewing.py, render/figures.py, render/sky.py, render/trace_nb.py).

- rays with a direction each (rays.trace_rays) are trace_view's rays when the direction is
  one, bit for bit;
- the compiled traversal (trace_nb) finds the same hits as the NumPy reference over slot arrays
  (rays.trace_rays + exact.trace_hits), bit for bit, for orthographic, cone, near-eye and
  periodic rays; its irradiance is sky.irradiance_reference's, bit for bit;
- both agree with the slow per-ray reference (render/reference.py: slab clipping against every
  box, explicit shadow rays) on random small designs, for persp and lit;
- known answers of viewing.md: an unoccluded top receives exactly 1, an unoccluded vertical
  face 1/2 (up to the 48-direction quadrature), a flat plate's lit render is its colours, a
  well between tall bars is darker than its rim;
- the figures are area-faithful: estimates at 8, 12 and 16 jittered rays per pixel side agree
  within 0.3 dB; a design fitted to the fixed 4 x 4 lattice does not pass that check against
  the lattice's own figure (negative control).
No reference files; designs come from seeded Generators.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from compiler.build.metrics import psnr, weighted_mse
from compiler.model.color import srgb_decode, srgb_encode
from compiler.model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, FACE_TOP, Grid, view_dir
from compiler.model.viewing import Viewing, cone_directions
from compiler.render import reference
from compiler.render.exact import trace_hits
from compiler.render.figures import BarField, figure_images, hits_of, render_rays
from compiler.render.rays import trace_view
from compiler.render.sampling import sample_rays
from compiler.render.sky import irradiance, irradiance_reference, nudged, sky_directions

#: (azimuth, elevation): axis-aligned, arbitrary, straight up
VIEWS = [(0.0, 45.0), (270.0, 40.0), (33.0, 35.0), (137.5, 25.0), (200.0, 62.0), (0.0, 90.0)]


def design(seed: int, nx: int = 6, ny: int = 5, w: float = 1.5):
    rng = np.random.default_rng(seed)
    g = Grid(w * nx, w * ny, nx, ny, 1.0)
    return g, rng.uniform(0.3, 5.0, (ny, nx)), rng.uniform(0, 1, (ny, nx, 3)), rng


def _reference_hits(g: Grid, h: np.ndarray, rs, idx: np.ndarray, periodic: bool):
    """(cell, face, z) of rays ``idx`` of a RaySet by reference.trace_ray, the slow per-ray slab
    loop written from geometry.md alone (periodic: the centre unit of a 5 x 5 tiling)."""
    k = 2 if periodic else 0
    n = 2 * k + 1
    big = Grid(n * g.size_x, n * g.size_y, n * g.nx, n * g.ny, g.base)
    hh = np.tile(h, (n, n))
    out = []
    for i in idx:
        t = rs.tan_el[i]
        d = (0.0, 0.0, 1.0) if np.isinf(t) else tuple(np.array([rs.ux[i], rs.uy[i], t]) / math.hypot(1.0, t))
        p = (rs.px[i] + k * g.size_x, rs.py[i] + k * g.size_y, g.base)
        r, c, f, z = reference.trace_ray(p, d, hh, big)
        out.append(((r % g.ny) * g.nx + c % g.nx, f, z))
    cell, face, z = map(np.array, zip(*out, strict=True))
    return cell, face, z


@pytest.mark.parametrize(("az", "el"), VIEWS)
@pytest.mark.parametrize("periodic", [False, True])
def test_one_direction_rays_are_trace_view(az, el, periodic):
    """trace_view's slot arrays (sampling.sample_rays' lattice traced by trace_rays) meet, ray
    by ray, the bar, face and height the reference renderer finds with its own anchors
    (render_reference / _tile: the sub-cell centres of geometry.md)."""
    g, h, _, _ = design(1)
    a = trace_view(g, az, el, 5.0, 7, 9, 3, periodic)
    got = trace_hits(h, a)
    ref = (reference.render_reference_tile if periodic else reference.render_reference)(
        h, np.zeros((*h.shape, 3)), g, az, el, 7, 9, 3)
    np.testing.assert_array_equal(got.cell, (ref.row * g.nx + ref.col).ravel())
    np.testing.assert_array_equal(got.face, ref.face.ravel())
    np.testing.assert_allclose(got.z, ref.z.ravel(), atol=1e-9)
    # negative control: the same rays over other heights do not meet the reference's surface
    assert not np.allclose(trace_hits(h[::-1].copy(), a).z, ref.z.ravel(), atol=1e-9)


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
@pytest.mark.parametrize(("az", "el"), VIEWS)
@pytest.mark.parametrize("dist", [math.inf, 60.0])
@pytest.mark.parametrize("periodic", [False, True])
def test_compiled_hits_are_the_reference_hits(monkeypatch, kernel, az, el, dist, periodic):
    """Both kernels' hits of jittered (and near-eye) rays against reference.trace_ray per ray
    (40 rays), and the compiled kernel bit for bit the NumPy route; negative control: the
    reference of rays with the azimuth turned 180 degrees disagrees."""
    monkeypatch.setenv("PARALLAX_KERNEL", kernel)
    g, h, c, rng = design(2)
    rs = sample_rays(g, az, el, 10, 12, 2, dist, rng)
    got = hits_of(BarField(g, h, c, (), periodic), rs, 5.0)
    idx = np.random.default_rng(0).choice(rs.n_rays, 40, replace=False)
    cell, face, z = _reference_hits(g, h, rs, idx, periodic)
    np.testing.assert_array_equal(got.cell[idx], cell)
    np.testing.assert_array_equal(got.face[idx], face)
    np.testing.assert_allclose(got.z[idx], z, atol=1e-9)
    if kernel == "numba":
        monkeypatch.setenv("PARALLAX_KERNEL", "numpy")
        want = hits_of(BarField(g, h, c, (), periodic), rs, 5.0)
        for f in ("cell", "face", "z", "x", "y"):
            np.testing.assert_array_equal(getattr(got, f), getattr(want, f))
    if el < 90:
        from dataclasses import replace

        turned = replace(rs, ux=-rs.ux, uy=-rs.uy)
        assert not np.array_equal(_reference_hits(g, h, turned, idx, periodic)[0], cell)


def _points(g: Grid, h: np.ndarray, rng: np.random.Generator, n: int):
    """Random points on bar tops and on the exposed parts of side faces."""
    ny, nx = h.shape
    r, c = rng.integers(0, ny, n), rng.integers(0, nx, n)
    face = rng.integers(0, 5, n).astype(np.int8)
    u = rng.uniform(0.05, 0.95, n)
    x0, y1 = c * g.w, g.size_y - r * g.w
    x = np.where(face == FACE_PX, x0 + g.w, np.where(face == FACE_NX, x0, x0 + u * g.w))
    y = np.where(face == FACE_PY, y1, np.where(face == FACE_NY, y1 - g.w, y1 - rng.uniform(0.05, 0.95, n) * g.w))
    z = np.where(face == FACE_TOP, h[r, c], rng.uniform(0.02, 0.98, n) * h[r, c])
    return x, y, z, face


@pytest.mark.parametrize("periodic", [False, True])
def test_compiled_irradiance_is_the_reference(periodic):
    g, h, _, rng = design(3)
    x, y, z, f = _points(g, h, rng, 300)
    a = irradiance(h, g, x, y, z, f, periodic)
    xs, ys = nudged(g, x, y, f)
    b = irradiance_reference(h, g, xs, ys, z, f, periodic)
    np.testing.assert_array_equal(a, b)


def test_irradiance_agrees_with_explicit_shadow_rays():
    g, h, _, rng = design(4, 4, 4)
    x, y, z, f = _points(g, h, rng, 60)
    dirs, wts = sky_directions()
    got = irradiance(h, g, x, y, z, f)
    for i in range(len(x)):
        n = {FACE_TOP: (0, 0, 1), FACE_PX: (1, 0, 0), FACE_NX: (-1, 0, 0), FACE_PY: (0, 1, 0),
             FACE_NY: (0, -1, 0)}[int(f[i])]
        want = reference.sky_seen((x[i], y[i], g.base + z[i]), np.array(n, float), h, g, dirs, wts)
        assert abs(got[i] - want) < 1e-12, (i, got[i], want)


def test_known_answers_of_the_sky():
    dirs, wts = sky_directions()
    assert np.isclose(np.sum(wts * dirs[:, 2]), 1.0, rtol=0, atol=1e-15)
    g = Grid(10.0, 10.0, 10, 10, 1.0)
    flat = np.full((10, 10), 1.0)
    # an unoccluded top receives exactly 1; a vertical face on the plate's edge about 1/2
    e = irradiance(flat, g, np.array([5.0, 10.0, 0.0]), np.array([5.0, 5.0, 3.0]),
                   np.array([1.0, 0.5, 0.5]), np.array([FACE_TOP, FACE_PX, FACE_NX], np.int8))
    assert e[0] == pytest.approx(1.0, abs=1e-12)
    half = float(np.sum(wts * np.maximum(0.0, dirs[:, 0])))
    assert e[1] == pytest.approx(half, abs=1e-12) and abs(half - 0.5) < 0.01
    # the floor of a well between tall bars sees less sky than the rim
    well = np.full((10, 10), 4.0)
    well[5, 5] = 0.5
    e = irradiance(well, g, np.array([5.5, 5.5]), np.array([4.5, 4.5]), np.array([0.5, 4.0]),
                   np.array([FACE_TOP, FACE_TOP], np.int8))
    assert e[0] < 0.3 and e[1] == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize(("az", "el"), [(270.0, 40.0), (33.0, 55.0)])
def test_lit_persp_render_agrees_with_the_slow_reference(az, el):
    g, h, c, rng = design(5, 4, 4)
    surf = BarField(g, h, c)
    rs = sample_rays(g, az, el, 4, 4, 2, 80.0, rng)
    from compiler.render.figures import shade_rays

    dirs, wts = sky_directions()
    d = view_dir(az, el)
    eye = (g.size_x / 2 + 80.0 * d[0], g.size_y / 2 + 80.0 * d[1], g.base + 80.0 * d[2])
    anchors = np.column_stack([rs.px, rs.py])
    for lit in (False, True):
        got = shade_rays(surf, rs, lit, float(h.max()))
        want = reference.render_reference_person(h, c, g, eye, anchors, dirs, wts, lit)
        assert np.abs(got - want).max() < 1e-9, lit


def test_flat_plate_lit_is_its_colours():
    """viewing.md: an unoccluded top shows exactly its colour, so a flat plate's lit render is
    its ideal one (and the target it was painted with, up to the pixels' area average)."""
    g = Grid(8.0, 8.0, 8, 8, 1.0)
    rng = np.random.default_rng(6)
    c = rng.uniform(0, 1, (8, 8, 3))
    surf = BarField(g, np.full((8, 8), 1e-6), c)
    for az, el in VIEWS:
        ideal = render_rays(surf, az, el, 8, 8, 4, rng=np.random.default_rng(1))
        lit = render_rays(surf, az, el, 8, 8, 4, 350.0, True, np.random.default_rng(1))
        np.testing.assert_allclose(lit, ideal, atol=1e-9)
        np.testing.assert_allclose(ideal, c, atol=1e-5)


def test_srgb_round_trip():
    x = np.linspace(0, 1, 1001)
    np.testing.assert_allclose(srgb_encode(srgb_decode(x)), x, atol=1e-12)


def test_cone_directions_are_clamped():
    assert cone_directions(350.0, 88.0, 5.0) == [(355.0, 88.0), (345.0, 88.0), (350.0, 90.0),
                                                  (350.0, 83.0)]
    assert cone_directions(10.0, 3.0, 5.0)[3] == (10.0, 1.0)


# ----------------------------------------------------------------------------- area-faithful


def _figure_psnr(surf, t_rgb, az, el, s, figure, seed):
    ims = figure_images(surf, az, el, *t_rgb.shape[:2], s, figure, Viewing(), np.random.default_rng(seed))
    a = np.ones(t_rgb.shape[:2])
    return psnr(float(np.mean([weighted_mse(im, t_rgb, a) for im in ims])))


def _overfitted(seed: int = 7):
    """A design whose side segments are fitted to the fixed 4 x 4 lattice of one view (the
    ideal viewer's old fit, optimize.segments.fit_segments at 0.05 mm)."""
    from compiler.model.problem import ViewTarget
    from compiler.optimize.segments import fit_segments

    g, h, c, rng = design(seed, 8, 8, 1.25)
    h = rng.uniform(2.0, 5.0, h.shape)
    target = rng.uniform(0, 1, (8, 8, 3))
    rays = trace_view(g, 270.0, 40.0, 5.0, 8, 8, 4)
    t = ViewTarget.of("v", 270.0, 40.0, target, np.ones((8, 8)))
    top, segs, _ = fit_segments(h, c, [rays], [t], np.ones(1), 0.05)
    return BarField(g, h, top, segs), target


@pytest.mark.parametrize("figure", ["ideal", "cone", "persp", "lit"])
def test_figures_are_area_faithful(figure):
    g, h, c, rng = design(8, 8, 8, 1.25)
    target = rng.uniform(0, 1, (8, 8, 3))
    surf = BarField(g, h, c)
    vals = [_figure_psnr(surf, target, 270.0, 40.0, s, figure, 100 + s) for s in (8, 12, 16)]
    assert max(vals) - min(vals) <= 0.3, vals


def test_a_lattice_overfit_is_caught():
    """Negative control: the overfitted design's figure at its own lattice is far from the
    dense jittered estimate (> 0.3 dB), while the dense estimates agree among themselves."""
    surf, target = _overfitted()
    from compiler.render.exact import render_view

    lattice = render_view(surf.heights, surf.colors, surf.grid, 270.0, 40.0, 5.0, 8, 8, 4, surf.segments)
    at_lattice = psnr(weighted_mse(lattice, target, np.ones((8, 8))))
    dense = [_figure_psnr(surf, target, 270.0, 40.0, s, "ideal", 200 + s) for s in (8, 12, 16)]
    assert max(dense) - min(dense) <= 0.3, dense
    assert at_lattice - max(dense) > 0.3, (at_lattice, dense)


@pytest.mark.parametrize("elevation", [40.0, 27.5, 63.0])
def test_segment_boundaries_clear_of_every_lattice_row(elevation):
    """Side segments of the default length w tan(el) / 2 on the grid z = 0, s, 2s, ... put every
    other boundary exactly where the rays through pixel-row centres meet the sides (POV-Ray's
    3 x 3 x 3 x 3 supersampler then read two-photos 1.3 dB below the area figure); with
    segment_phase no sample of any unshifted N x N lattice (N <= 16) comes within 0.1 % of a
    segment of a boundary, and the grid starting at 0 (negative control) has them on it."""
    from types import SimpleNamespace

    from compiler.optimize.schedule import segment_phase
    from compiler.render.figures import BarField, hits_of

    rng = np.random.default_rng(4)
    g = Grid(10.0, 10.0, 8, 8, 1.0)
    h = rng.uniform(2.0, 5.0, g.shape)
    seg = g.w * math.tan(math.radians(elevation)) / 2
    phase = segment_phase(SimpleNamespace(layer_mm=None), seg)
    surf = BarField(g, h, np.zeros((8, 8, 3)))

    def closest(phase_mm: float) -> float:
        worst = math.inf
        for n in range(1, 17):
            rays = sample_rays(g, 270.0, elevation, 8, 8, n, shift=(0.0, 0.0))
            hits = hits_of(surf, rays, float(h.max()))
            z = hits.z[hits.face != FACE_TOP]
            t = (z - phase_mm) / seg
            worst = min(worst, float(np.min(np.abs(t - np.round(t)))))
        return worst

    assert closest(phase) > 1e-3
    assert closest(0.0) < 1e-9


def test_model_surface_renders_as_its_bars_and_caps_by_their_renderer():
    """One render entry point: figure_images of a design's model Surface (surface_of) is the
    BarField render of its arrays bit for bit, and a capped Surface (model/caps.py) is rendered
    by capfigures (issue 22's exact renderer), not as flat bars; model/viewing.py holds no rays
    (they are render/sampling.py's)."""
    from compiler.model import viewing as viewing_module
    from compiler.model.caps import Ridges
    from compiler.model.design import Design
    from compiler.model.surface import surface_of
    from compiler.render.capfigures import capped_figure_images

    g, h, c, _ = design(6, 6, 5)
    v = Viewing()
    d = Design("s", g, h, c)
    for fig in ("ideal", "cone", "lit"):
        got = figure_images(surface_of(d), 30.0, 50.0, 5, 6, 2, fig, v, np.random.default_rng(3))
        want = figure_images(BarField(g, h, c), 30.0, 50.0, 5, 6, 2, fig, v, np.random.default_rng(3))
        for a, b in zip(got, want, strict=True):
            np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(9)
    ridges = Ridges(g, h, c, np.full(g.shape, 0.8), "x", rng.random((*g.shape, 2, 3)))
    got = figure_images(ridges, 30.0, 50.0, 5, 6, 2, "persp", v, np.random.default_rng(4))
    want = capped_figure_images(ridges, 30.0, 50.0, 5, 6, 2, "persp", v, np.random.default_rng(4))
    flat = figure_images(BarField(g, h, c), 30.0, 50.0, 5, 6, 2, "persp", v, np.random.default_rng(4))
    np.testing.assert_array_equal(got[0], want[0])
    assert np.abs(got[0] - flat[0]).max() > 0.05  # the caps are seen
    assert not any(hasattr(viewing_module, n) for n in ("RaySet", "sample_rays", "jittered_anchors"))
