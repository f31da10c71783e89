"""Capped bars (issue 22): model/caps.py's Ridges, render/capped.py (exact renderer),
mesh/capped.py (closed mesh).

Checks, with no stored references: a cap of height 0 is today's bar (the capped renderer gives
render/figures.py's images bit for bit on the same rays); the capped renderer's hits (cell, face,
height, colour) are those of an independent per-ray Moller-Trumbore loop over every triangle of
the mesh (render/triangles.py) on seeded random designs, orthographic and near-eye; the mesh is
a closed, outward-oriented 2-manifold with no zero-area triangle and the analytic volume
(check_mesh, with manifold3d); a ridge tilted by the elevation shifts and compresses the image
as geometry predicts; negative controls for each comparison.
"""

from __future__ import annotations

import numpy as np
import pytest

from compiler.mesh.capped import capped_mesh
from compiler.mesh.check import check_mesh
from compiler.model.caps import CAP_FACE0, Ridges, ridges_for
from compiler.model.geometry import FACE_TOP, Grid
from compiler.render.capped import ray_dirs, render_capped, shade_capped, trace_capped
from compiler.render.figures import BarField, render_rays
from compiler.render.sampling import sample_rays
from compiler.render.triangles import first_triangles

GRID = Grid(10.0, 10.0, 4, 4, 1.0)
VIEWS = [(270.0, 40.0, np.inf), (37.0, 25.0, np.inf), (150.0, 60.0, 80.0), (90.0, 40.0, 350.0)]


def random_ridges(seed: int, axis: str | None = None, grid: Grid = GRID) -> Ridges:
    rng = np.random.default_rng(seed)
    shape = grid.shape
    # few distinct heights: ties and checkerboard corners occur
    h = rng.choice([0.5, 1.0, 1.7], shape) if seed % 3 == 0 else rng.uniform(0.3, 3.0, shape)
    cap = rng.choice([0.0, 0.4, 2.0], shape)
    return Ridges(grid, h, rng.random((*shape, 3)), cap, axis or "xy"[seed % 2],
                  rng.random((*shape, 2, 3)))


def analytic_volume(s: Ridges) -> float:
    g = s.grid
    return g.size_x * g.size_y * g.base + g.w ** 2 * float(np.sum(s.heights + 0.5 * s.cap))


@pytest.mark.parametrize("az,el,dist", VIEWS)
def test_flat_caps_are_todays_bars(az, el, dist):
    rng = np.random.default_rng(3)
    h = rng.uniform(0.3, 3.0, GRID.shape)
    col = rng.random((*GRID.shape, 3))
    flat = Ridges(GRID, h, col, np.zeros(GRID.shape), "x")
    ours = render_capped(flat, az, el, 8, 8, 3, dist, rng=np.random.default_rng(5))
    today = render_rays(BarField(GRID, h, col), az, el, 8, 8, 3, dist, rng=np.random.default_rng(5))
    assert np.array_equal(ours, today)
    # negative control: a real cap changes the picture
    capped = Ridges(GRID, h, col, np.full(GRID.shape, 1.0), "x", np.zeros((*GRID.shape, 2, 3)))
    assert not np.allclose(render_capped(capped, az, el, 8, 8, 3, dist,
                                         rng=np.random.default_rng(5)), today)


def _reference(s: Ridges, rays):
    mesh, cell, face = capped_mesh(s)
    dx, dy, dz = ray_dirs(rays)
    origins = np.column_stack([rays.px, rays.py, np.full(rays.n_rays, s.grid.base)])
    tri, t = first_triangles(mesh.vertices, mesh.faces, origins, np.column_stack([dx, dy, dz]))
    assert np.all(tri >= 0)
    return cell[tri], face[tri], t * dz, mesh.face_colors[tri]


@pytest.mark.parametrize("seed", range(6))
def test_hits_are_the_triangle_references(seed):
    s = random_ridges(seed)
    rng = np.random.default_rng(100 + seed)
    for az, el, dist in VIEWS:
        rays = sample_rays(s.grid, az, el, 6, 6, 2, dist, rng)
        hits = trace_capped(s, rays)
        cell, face, z, rgb = _reference(s, rays)
        assert np.array_equal(hits.cell, cell)
        assert np.array_equal(hits.face, face)
        np.testing.assert_allclose(hits.z, z, atol=1e-9)
        assert np.array_equal(shade_capped(s, hits), rgb)
        assert np.any(hits.face >= CAP_FACE0)


def test_reference_sees_a_changed_cap():
    """Negative control: the reference notices a cap the fast renderer does not have."""
    s = random_ridges(1)
    other = Ridges(s.grid, s.heights, s.colors, s.cap * 0.5, s.axis, s.cap_colors)
    rays = sample_rays(s.grid, 270.0, 40.0, 6, 6, 2, np.inf, np.random.default_rng(0))
    hits = trace_capped(other, rays)
    _, _, z, _ = _reference(s, rays)
    assert not np.allclose(hits.z, z, atol=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_mesh_is_closed_with_the_analytic_volume(seed):
    s = random_ridges(seed)
    mesh, cell, face = capped_mesh(s)
    stats = check_mesh(mesh, analytic_volume(s))
    assert stats["pieces"] == 1
    assert set(np.unique(face[cell >= 0])) >= {CAP_FACE0, CAP_FACE0 + 1}
    with pytest.raises(AssertionError):  # negative control: another volume is refused
        check_mesh(mesh, analytic_volume(s) + 0.01)


def test_mesh_open_is_refused():
    mesh, _, _ = capped_mesh(random_ridges(2))
    from compiler.mesh.build import Mesh

    broken = Mesh(mesh.vertices, mesh.faces[1:], mesh.face_colors[1:], mesh.face_palette[1:])
    with pytest.raises(AssertionError):
        check_mesh(broken)


def test_faces_cover_the_column():
    """Surface.faces: outward normals, cap faces and walls; their divergence volume is the
    column's (a closed polyhedron above the anchor plane, closed by its foot square)."""
    s = random_ridges(4)
    for r, c in [(0, 0), (1, 2), (3, 3)]:
        faces = s.faces(r, c)
        w = s.grid.w
        x0, y0 = c * w, s.grid.size_y - (r + 1) * w
        foot = np.array([(x0, y0, 0.0), (x0, y0 + w, 0.0), (x0 + w, y0 + w, 0.0), (x0 + w, y0, 0.0)])
        vol = 0.0
        for corners in [f.corners - [0, 0, s.grid.base] for f in faces] + [foot]:
            n = np.cross(corners, np.roll(corners, -1, axis=0)).sum(axis=0)  # 2 x area vector
            vol += float(np.dot(corners[0], n)) / 6.0
        for f in faces:
            n = np.cross(f.corners, np.roll(f.corners, -1, axis=0)).sum(axis=0)
            assert np.dot(n, f.normal) > 0
        assert vol == pytest.approx(w * w * (s.heights[r, c] + 0.5 * s.cap[r, c]), rel=1e-9)
        kinds = {f.kind for f in faces}
        assert (FACE_TOP in kinds) == (s.cap[r, c] == 0)


def test_tilted_ridge_shows_each_face_on_one_pixel_row():
    """geometry: a ridge along x whose faces tilt by the elevation (az 270) maps each bar's
    -y face onto exactly one bar row of the anchor plane, shifted by h / tan(el); the +y face
    is edge-on and never seen."""
    g = Grid(8.0, 8.0, 4, 4, 1.0)
    el = 40.0
    h = np.full(g.shape, g.w * np.tan(np.radians(el)))  # shift of one bar row
    cc = np.zeros((*g.shape, 2, 3))
    cc[..., 0, 0] = np.arange(16).reshape(4, 4) / 16.0
    cc[..., 1, 1] = 1.0
    s = ridges_for(g, h, np.full((*g.shape, 3), 0.5), el, "x", cc)
    img = render_capped(s, 270.0, el, 4, 4, 4, rng=np.random.default_rng(1))
    np.testing.assert_allclose(img[:3, :, 0], cc[1:, :, 0, 0], atol=1e-12)
    assert np.all(img[:3, :, 1] == 0)  # the faces turned away are never hit
    np.testing.assert_allclose(img[3], 0.5)  # the front row sees the front wall


@pytest.mark.parametrize("az,el", [(270.0, 45.0), (90.0, 45.0), (270.0, 52.0)])
def test_face_turned_away_shows_its_exact_sliver(az, el):
    """geometry: equal bars capped by ridges along x tilted by t, seen from el > t, show the
    face turned away from the view on a fraction (1 - tan t / tan el) / 2 of every bar row
    (its run along y, w / 2, minus the rise c / tan el, with c = (w / 2) tan t), at the same
    place in every pixel row.  This is the sliver that decides the cone figure of facets.md's
    painted ridges (el + 5 degrees): a regular sample lattice sees it in whole sub-rows of
    every pixel at once (the estimate jumps with the lattice, 26.2 / 27.2 / 30.5 dB at 8 / 9 /
    16 per side on two-photos), jittered strata see each pixel's fraction within 4 / s."""
    g = Grid(8.0, 8.0, 4, 4, 1.0)
    tilt = 40.0
    cc = np.zeros((*g.shape, 2, 3))
    away = 1 if az == 270.0 else 0  # face 1 looks towards +y, away from a viewer at az 270
    cc[..., away, 0] = 1.0
    s = ridges_for(g, np.full(g.shape, 1.3), np.full((*g.shape, 3), 0.5), tilt, "x", cc)
    frac = 0.5 * (1.0 - np.tan(np.radians(tilt)) / np.tan(np.radians(el)))
    inner = slice(0, 3) if az == 270.0 else slice(1, 4)  # the edge row sees the plate's wall
    for k in (8, 12, 16):
        img = render_capped(s, az, el, 4, 4, k, rng=np.random.default_rng(k))[inner, :, 0]
        assert np.all(np.abs(img - frac) <= 4.0 / k)
        assert abs(img.mean() - frac) < 1.5 / k ** 1.5
    lattice = render_capped(s, az, el, 4, 4, 8)[inner, :, 0]
    assert np.ptp(lattice) < 1e-12  # a lattice makes the same error in every pixel
    assert abs(lattice.mean() - frac) > 1e-3  # negative control: and here it errs
