"""geometry.md's identities, checked on the exact renderer by known answers.

- A flat top at (essentially) the anchor plane, painted with an image, reproduces it exactly
  from every view (identity gives exactly zero error).
- A flat top at height h shows the painting shifted by h / tan(el) along the azimuth
  (checked at pixel level with shifts of a whole number of pixels).
- Elevation 90 shows the tops: bar colours, FACE_TOP, z = heights.
- A single tall bar seen from the four axis azimuths shows exactly its top and the side
  facing the viewer, at the heights the ray equations give.
- Rays entering the heightfield through the footprint's side see the plate's outer faces.
Plus the frame helpers in compiler/model/geometry.py (view_dir, pixel anchors, bar boxes).
No reference files; everything is computed from the formulas in geometry.md.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from compiler.model.geometry import (
    FACE_NX,
    FACE_NY,
    FACE_PX,
    FACE_PY,
    FACE_TOP,
    Grid,
    bar_box,
    pixel_anchors,
    view_dir,
)
from compiler.render.exact import render_exact, trace_hits
from compiler.render.rays import trace_view
from compiler.render.reference import render_reference

VIEWS = [(az, el) for az in (0.0, 37.0, 90.0, 160.0, 180.0, 225.0, 270.0, 300.0)
         for el in (10.0, 30.0, 60.0, 90.0)]


def painted(ny: int, nx: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0, 1, (ny, nx, 3))


# --- frame helpers --------------------------------------------------------------------------


@settings(max_examples=50, deadline=None, derandomize=True)
@given(az=st.floats(-720, 720), el=st.floats(0.1, 90))
def test_view_dir_is_unit_and_points_up(az, el):
    d = view_dir(az, el)
    assert math.isclose(float(np.linalg.norm(d)), 1.0, rel_tol=1e-12)
    assert math.isclose(d[2], math.sin(math.radians(el)), rel_tol=1e-12)
    ce = math.cos(math.radians(el))
    np.testing.assert_allclose(d[:2], [ce * math.cos(math.radians(az)),
                                       ce * math.sin(math.radians(az))], atol=1e-12)


def test_front_viewer_is_at_minus_y():
    d = view_dir(270.0, 30.0)
    assert d[1] < 0 and abs(d[0]) < 1e-15


def test_pixel_anchors_match_geometry_md():
    grid = Grid(6.0, 4.0, 6, 4, base=2.0)
    x, y = pixel_anchors(grid, 4, 6, s=1)
    for i in range(4):
        for j in range(6):
            assert x[i, j, 0, 0] == (j + 0.5) * 6.0 / 6
            assert y[i, j, 0, 0] == 4.0 - (i + 0.5) * 4.0 / 4


def test_bar_box_row_zero_is_far_edge():
    grid = Grid(4.0, 3.0, 4, 3, base=1.0)
    lo, hi = bar_box(grid, 0, 0, 2.0)
    np.testing.assert_array_equal(lo, [0.0, 2.0, 1.0])
    np.testing.assert_array_equal(hi, [1.0, 3.0, 3.0])


# --- identities -----------------------------------------------------------------------------


@pytest.mark.parametrize(("az", "el"), VIEWS)
@pytest.mark.parametrize("pix_per_bar", [1, 2])
def test_flat_anchor_plane_reproduces_painting(az, el, pix_per_bar):
    """Heights of 1e-7 mm: every ray sees the bar it is anchored in, from every view."""
    ny, nx = 5, 7
    grid = Grid(7.0, 5.0, nx, ny)
    colors = painted(ny, nx)
    heights = np.full((ny, nx), 1e-7)
    rays = trace_view(grid, az, el, 1e-7, height=ny * pix_per_bar, width=nx * pix_per_bar)
    img = render_exact(heights, colors, rays)
    want = np.repeat(np.repeat(colors, pix_per_bar, axis=0), pix_per_bar, axis=1)
    np.testing.assert_array_equal(img, want)


SHIFTS = [  # (az, el, (d_row, d_col) in bars towards the viewer, per bar width of shift)
    (0.0, 30.0, (0, 1)),
    (180.0, 60.0, (0, -1)),
    (90.0, 45.0, (-1, 0)),  # towards +y = smaller row
    (270.0, 20.0, (1, 0)),
    (45.0, 35.0, (-1, 1)),
    (225.0, 70.0, (1, -1)),
]


@pytest.mark.parametrize(("az", "el", "step"), SHIFTS)
@pytest.mark.parametrize("n_shift", [1, 2])
def test_flat_top_shifts_painting(az, el, step, n_shift):
    """Pixel p sees the top at p + (h / tan el) u: the painting moves by n_shift bars."""
    ny, nx = 8, 9
    grid = Grid(9.0, 8.0, nx, ny)
    colors = painted(ny, nx, seed=1)
    ux, uy = abs(math.cos(math.radians(az))), abs(math.sin(math.radians(az)))
    dist = n_shift * grid.w / max(ux, uy)  # horizontal distance moving n_shift whole bars
    h = dist * math.tan(math.radians(el))
    heights = np.full((ny, nx), h)
    rays = trace_view(grid, az, el, h, s=2)
    img = render_exact(heights, colors, rays)
    hits = trace_hits(heights, rays)
    dr, dc = step[0] * n_shift, step[1] * n_shift
    faces = hits.face.reshape(ny, nx, 4)
    checked = 0
    for r in range(ny):
        for c in range(nx):
            if 0 <= r + dr < ny and 0 <= c + dc < nx:
                np.testing.assert_array_equal(img[r, c], colors[r + dr, c + dc])
                assert (faces[r, c] == FACE_TOP).all()
                checked += 1
    assert checked == (ny - abs(dr)) * (nx - abs(dc))


@pytest.mark.parametrize("az", [0.0, 33.0, 90.0, 200.0, 270.0])
def test_elevation_90_shows_tops(az):
    ny, nx = 4, 6
    grid = Grid(6.0, 4.0, nx, ny)
    rng = np.random.default_rng(5)
    heights = rng.uniform(0.1, 5.0, (ny, nx))
    colors = painted(ny, nx, seed=2)
    rays = trace_view(grid, az, 90.0, 5.0, s=2)
    hits = trace_hits(heights, rays)
    np.testing.assert_array_equal(render_exact(heights, colors, rays), colors)
    assert (hits.face == FACE_TOP).all()
    cells = np.arange(ny * nx).reshape(ny, nx)
    np.testing.assert_array_equal(hits.cell.reshape(ny, nx, 4), np.repeat(cells[..., None], 4, 2))
    np.testing.assert_array_equal(hits.z.reshape(ny, nx, 4), np.repeat(heights[..., None], 4, 2))


# one tall bar (r0, c0) = (3, 3) on a 7 x 7 plate of 0.01 mm bars; per axis azimuth: the face
# facing the viewer, and for an anchor (x, y) behind or on the bar the distances along u at
# which the ray leaves (s_in) and enters (s_out, from the viewer's side) the bar's column
TALL = [
    (0.0, FACE_PX, lambda x, y, x0, x1, y0, y1: (x0 - x, x1 - x) if x < x1 and y0 < y < y1 else None),
    (180.0, FACE_NX, lambda x, y, x0, x1, y0, y1: (x - x1, x - x0) if x > x0 and y0 < y < y1 else None),
    (90.0, FACE_PY, lambda x, y, x0, x1, y0, y1: (y0 - y, y1 - y) if y < y1 and x0 < x < x1 else None),
    (270.0, FACE_NY, lambda x, y, x0, x1, y0, y1: (y - y1, y - y0) if y > y0 and x0 < x < x1 else None),
]


@pytest.mark.parametrize(("az", "face", "span"), TALL)
@pytest.mark.parametrize("el", [20.0, 45.0, 70.0])
def test_single_tall_bar_side_faces(az, face, span, el):
    n, r0, c0, tall = 7, 3, 3, 2.5
    grid = Grid(7.0, 7.0, n, n)
    heights = np.full((n, n), 0.01)
    heights[r0, c0] = tall
    rays = trace_view(grid, az, el, tall, s=2)
    hits = trace_hits(heights, rays)
    x, y = pixel_anchors(grid, n, n, s=2)
    x, y = x.ravel(), y.ravel()
    tan_el = math.tan(math.radians(el))
    x0, x1 = c0 * 1.0, (c0 + 1) * 1.0
    y0, y1 = 7.0 - (r0 + 1), 7.0 - r0
    tall_cell = r0 * n + c0
    n_side = 0
    for i in range(x.size):
        own = int((7.0 - y[i]) // 1.0) * n + int(x[i] // 1.0)
        sp = span(x[i], y[i], x0, x1, y0, y1)
        # a ray anchored on the tall bar itself (s_in < 0) sees its side too if it leaves low
        if sp is not None and sp[1] * tan_el <= tall:
            want = (tall_cell, face, sp[1] * tan_el)
            n_side += 1
        elif sp is not None and sp[0] * tan_el <= tall:
            want = (tall_cell, FACE_TOP, tall)
        else:
            want = (own, FACE_TOP, 0.01)
        got = (int(hits.cell[i]), int(hits.face[i]), float(hits.z[i]))
        assert got[:2] == want[:2], f"ray {i} at ({x[i]}, {y[i]}): got {got}, want {want}"
        assert math.isclose(got[2], want[2], abs_tol=1e-12)
    assert n_side > 0
    seen = set(np.unique(hits.face[hits.cell == tall_cell]).tolist())
    assert face in seen and seen <= {FACE_TOP, face}
    if el >= 45.0:  # steep enough that rays landing on the bar's own cell see its top
        assert FACE_TOP in seen


@pytest.mark.parametrize(("az", "face", "edge"), [
    (0.0, FACE_PX, "right"), (180.0, FACE_NX, "left"), (90.0, FACE_PY, "far"),
    (270.0, FACE_NY, "near"), (20.0, None, "right"), (250.0, None, "near")])
def test_rays_entering_through_footprint_side(az, face, edge):
    """All bars 3 mm tall at el 30: the reach (5.2 mm) leaves the 4 x 4 mm plate, so rays
    near the edge facing the viewer come in low from outside and hit the plate's outer
    side face at height s_out * tan(el), s_out the distance to the footprint edge."""
    grid = Grid(4.0, 4.0, 4, 4)
    heights = np.full((4, 4), 3.0)
    el = 30.0
    rays = trace_view(grid, az, el, 3.0, s=2)
    hits = trace_hits(heights, rays)
    ref = render_reference(heights, painted(4, 4), grid, az, el, s=2)
    np.testing.assert_array_equal(hits.face.reshape(ref.face.shape), ref.face)
    np.testing.assert_allclose(hits.z.reshape(ref.z.shape), ref.z, atol=1e-9)
    side = hits.face != FACE_TOP
    assert side.any()
    if face is not None:
        x, y = (a.ravel() for a in pixel_anchors(grid, 4, 4, s=2))
        dist = {"right": 4.0 - x, "left": x, "far": 4.0 - y, "near": y}[edge]
        tan_el = math.tan(math.radians(el))
        expect_side = dist * tan_el <= 3.0
        np.testing.assert_array_equal(side, expect_side)
        assert (hits.face[side] == face).all()
        np.testing.assert_allclose(hits.z[side], dist[side] * tan_el, atol=1e-12)
