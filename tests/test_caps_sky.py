"""render/capsky.py: the overcast sky's unoccluded irradiance of any face normal, against the
closed form (1 + cos t) / 2 for a face tilted by t (viewing.md section 4; the 48-direction
quadrature is within 5e-3 of it towards -y), the top = 1 exactly, and the normals of cap faces
from their planes against the faces' own corners (model/caps.py)."""

from __future__ import annotations

import numpy as np
import pytest
from test_caps import GRID, random_ridges

from compiler.mesh.capped import capped_mesh
from compiler.model.caps import CAP_FACE0, Ridges, ridges_for
from compiler.model.geometry import FACE_TOP, Grid
from compiler.render import sky
from compiler.render.capped import render_capped, trace_capped
from compiler.render.capsky import (
    face_normals,
    irradiance_capped,
    lit_occluded,
    lit_unoccluded,
    unoccluded_irradiance,
)
from compiler.render.sampling import sample_rays
from compiler.render.sky import SKY_N, sky_directions
from compiler.render.triangles import first_triangles

TINY = Grid(6.0, 6.0, 3, 3, 1.0)


@pytest.mark.parametrize("tilt", [0.0, 20.0, 40.0, 65.0, 90.0])
def test_tilted_face_gets_half_of_one_plus_cos(tilt):
    t = np.radians(tilt)
    n = np.array([0.0, -np.sin(t), np.cos(t)])
    e = float(unoccluded_irradiance(n))
    assert e == pytest.approx(0.5 * (1 + np.cos(t)), abs=5e-3)
    if tilt == 0.0:
        assert e == pytest.approx(1.0, abs=1e-12)
    assert not e == pytest.approx(0.5 * (1 + np.cos(t)) + 0.02, abs=5e-3)  # negative control


def test_cap_normals_are_the_faces_normals():
    g = Grid(8.0, 8.0, 4, 4, 1.0)
    s = ridges_for(g, np.full(g.shape, 1.0), np.zeros((*g.shape, 3)), 40.0, "y")
    normals = face_normals(s)
    for r, c in [(0, 0), (2, 3)]:
        for f in s.faces(r, c):
            assert np.allclose(normals[r * g.nx + c, f.kind], f.normal, atol=1e-12)
        assert {f.kind for f in s.faces(r, c)} >= {CAP_FACE0, CAP_FACE0 + 1}
        assert FACE_TOP not in {f.kind for f in s.faces(r, c)}
    e = unoccluded_irradiance(normals[0, CAP_FACE0])
    # a face looking towards -x: the 48-direction spiral is not symmetric in azimuth (0.8715)
    assert e == pytest.approx(0.5 * (1 + np.cos(np.radians(40.0))), abs=1.5e-2)


# --- self-occlusion (irradiance_capped) ----------------------------------------------------

#: views whose hits the irradiance tests light: orthographic and near eye
SKY_VIEWS = [(270.0, 40.0, np.inf), (37.0, 25.0, np.inf), (150.0, 60.0, 80.0)]


def _hits(s, az, el, dist, seed, n=8, k=3):
    rays = sample_rays(s.grid, az, el, n, n, k, dist, np.random.default_rng(seed))
    return trace_capped(s, rays)


@pytest.mark.parametrize("seed", range(4))
def test_flat_caps_receive_the_bars_irradiance(seed):
    """Cap height 0: the same points get render/sky.py's irradiance of today's bars (NumPy
    reference and the compiled kernel agree with it to 1e-12; measured: bit for bit)."""
    rng = np.random.default_rng(seed)
    h = rng.choice([0.5, 1.0, 1.7], GRID.shape) if seed % 2 == 0 else rng.uniform(0.3, 3.0, GRID.shape)
    flat = Ridges(GRID, h, rng.random((*GRID.shape, 3)), np.zeros(GRID.shape), "xy"[seed % 2])
    for az, el, dist in SKY_VIEWS:
        hits = _hits(flat, az, el, dist, seed)
        ours = irradiance_capped(flat, hits.cell, hits.face, hits.x, hits.y, hits.z)
        bars = sky.irradiance(h, GRID, hits.x, hits.y, hits.z, hits.face)
        np.testing.assert_allclose(ours, bars, atol=1e-12)
        assert np.ptp(ours) > 0.3  # occluded and open points both occur
        # negative control: the unoccluded sky differs
        assert not np.allclose(ours, lit_unoccluded(flat, hits), atol=1e-3)


def _brute_force(s, hits, n_dirs=SKY_N):
    """E of each hit by Moller-Trumbore shadow rays against every triangle of the mesh
    (render/triangles.py), from the point moved 1e-7 mm off its face."""
    mesh, _, _ = capped_mesh(s)
    normal = face_normals(s)[hits.cell, hits.face.astype(np.int64)]
    dirs, wts = sky_directions(n_dirs)
    cos = normal @ dirs.T
    pt, dk = np.nonzero(cos > 0)
    pts = np.column_stack([hits.x, hits.y, hits.z + s.grid.base])
    tri, _ = first_triangles(mesh.vertices, mesh.faces, pts[pt] + 1e-7 * normal[pt], dirs[dk])
    return np.bincount(pt, weights=np.where(tri < 0, wts[dk] * cos[pt, dk], 0.0), minlength=len(pts))


@pytest.mark.parametrize("seed", range(3))
def test_irradiance_is_the_brute_force_reference(seed):
    s = random_ridges(seed, grid=TINY)
    for az, el, dist in SKY_VIEWS:
        hits = _hits(s, az, el, dist, 50 + seed, n=4, k=2)
        ours = irradiance_capped(s, hits.cell, hits.face, hits.x, hits.y, hits.z)
        np.testing.assert_allclose(ours, _brute_force(s, hits), atol=1e-12)
        assert np.any(hits.face >= CAP_FACE0)
        assert np.any(ours < lit_unoccluded(s, hits) - 0.05)  # some points are shadowed


def test_brute_force_sees_a_changed_cap():
    """Negative control: the reference notices taller caps than the surface lit."""
    s = random_ridges(1, grid=TINY)
    taller = Ridges(s.grid, s.heights, s.colors, s.cap * 2.0 + 0.5, s.axis, s.cap_colors)
    hits = _hits(s, 270.0, 40.0, np.inf, 7, n=4, k=2)
    ours = irradiance_capped(s, hits.cell, hits.face, hits.x, hits.y, hits.z)
    other = _brute_force(taller, hits)
    assert not np.allclose(ours, other, atol=1e-3)


def test_lit_render_darkens_the_unoccluded_bound():
    """render_capped with lit_occluded is never brighter than the unoccluded bound, and is
    darker somewhere on a capped design."""
    s = random_ridges(4)
    a = render_capped(s, 270.0, 40.0, 6, 6, 2, 350.0, rng=np.random.default_rng(2), lit=lit_occluded)
    b = render_capped(s, 270.0, 40.0, 6, 6, 2, 350.0, rng=np.random.default_rng(2), lit=lit_unoccluded)
    assert np.all(a <= b + 1e-12)
    assert np.any(a < b - 1e-3)
