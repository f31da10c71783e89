"""The exact (hard-visibility) renderer agrees with the slow reference renderer.

Checks compiler/render/rays.py + exact.py against compiler/render/reference.py (per-ray loop,
ray-box slab tests straight from geometry.md) on random small fields: per ray the bar, the
face and the hit height, and the image; many azimuths (axis-aligned and arbitrary, none an
odd multiple of 45 so that no sub-ray passes exactly through a grid corner), elevations
10..90, images coarser and finer than the bar grid, non-square grids, and the periodic mode
against the centre tile of a 3 x 3 tiling.  Bars, faces and colours must be equal exactly;
hit heights to 1e-9 mm (two formulas for the same number).  Also: the smooth renderer with
a tiny Heaviside width k matches the exact image (MSE < 1e-4 on pixels whose rays are not
within 20 k of a visibility edge) for tanh, erfc and circle, and its error falls as k -> 0.
No reference files.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from compiler.model.geometry import Grid
from compiler.render.exact import render_exact, trace_hits
from compiler.render.rays import trace_view
from compiler.render.reference import RefHits, render_reference, render_reference_tile
from compiler.render.smooth import DETERMINISTIC, backtrace_fwd, cummax_fwd, render_smooth

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


def far_from_diagonals(az: float) -> bool:
    """Odd multiples of 45 send s = 2 sub-rays exactly through grid corners (ties)."""
    a = az % 90.0
    return abs(a - 45.0) > 0.5


azimuths = st.one_of(
    st.sampled_from([0.0, 90.0, 180.0, 270.0, 30.0, 200.0, 333.3]),
    # subnormal azimuths make rays.py divide by ~1e-310 (an overflow warning, nothing more)
    st.floats(0.0, 360.0, allow_subnormal=False, exclude_max=True).filter(far_from_diagonals),
)
elevations = st.one_of(
    st.sampled_from([10.0, 45.0, 60.0, 89.0, 90.0]), st.floats(10.0, 90.0, allow_subnormal=False)
)


def anchors_off_lines(n_bars: int, n_pix: int, s: int) -> bool:
    """No sub-ray anchor lies on a grid line (there the anchor cell is a tie)."""
    u = (np.arange(n_pix)[:, None] + (np.arange(s)[None, :] + 0.5) / s) * n_bars / n_pix
    frac = u - np.round(u)
    return bool(np.all(np.abs(frac) > 1e-6))


def random_field(seed: int, ny: int, nx: int, w: float, h_lo: float, h_hi: float):
    rng = np.random.default_rng(seed)
    heights = rng.uniform(h_lo, h_hi, (ny, nx)) * w
    colors = rng.uniform(0, 1, (ny, nx, 3))
    return heights, colors


def assert_same_hits(hits, ref: RefHits, nx: int) -> None:
    shape = ref.row.shape
    cell = hits.cell.reshape(shape)
    np.testing.assert_array_equal(cell // nx, ref.row, err_msg="hit bar row")
    np.testing.assert_array_equal(cell % nx, ref.col, err_msg="hit bar column")
    np.testing.assert_array_equal(hits.face.reshape(shape), ref.face, err_msg="hit face")
    np.testing.assert_allclose(hits.z.reshape(shape), ref.z, rtol=0, atol=1e-9, err_msg="z")


@SETTINGS
@given(seed=st.integers(0, 2**31), az=azimuths, el=elevations,
       ny=st.integers(1, 5), nx=st.integers(1, 5), w=st.sampled_from([1.0, 0.7, 2.5]),
       res=st.sampled_from([(None, None), (3, 4), (7, 6)]), s=st.sampled_from([1, 2]))
def test_exact_matches_reference(seed, az, el, ny, nx, w, res, s):
    grid = Grid(nx * w, ny * w, nx, ny, base=1.5)
    heights, colors = random_field(seed, ny, nx, w, 0.05, 4.0)
    h_max = 4.0 * w
    height, width = res
    assume(anchors_off_lines(ny, height or ny, s) and anchors_off_lines(nx, width or nx, s))
    rays = trace_view(grid, az, el, h_max, height=height, width=width, s=s)
    ref = render_reference(heights, colors, grid, az, el, height=height, width=width, s=s)
    assert_same_hits(trace_hits(heights, rays), ref, nx)
    np.testing.assert_array_equal(render_exact(heights, colors, rays), ref.image())


@SETTINGS
@given(seed=st.integers(0, 2**31), az=azimuths, el=st.floats(30.0, 90.0),
       ny=st.integers(1, 4), nx=st.integers(1, 4), s=st.sampled_from([1, 2]))
def test_periodic_matches_tiled_reference(seed, az, el, ny, nx, s):
    w = 1.0
    grid = Grid(nx * w, ny * w, nx, ny)
    # keep every ray inside the 3 x 3 tiling: reach h_max / tan(el) below one unit
    h_max = 0.95 * min(nx, ny) * w * math.tan(math.radians(min(el, 89.0)))
    assume(h_max > 0.2)
    heights, colors = random_field(seed, ny, nx, w, 0.05, h_max / w)
    rays = trace_view(grid, az, el, h_max, s=s, periodic=True)
    ref = render_reference_tile(heights, colors, grid, az, el, s=s)
    assert_same_hits(trace_hits(heights, rays), ref, nx)
    np.testing.assert_array_equal(render_exact(heights, colors, rays), ref.image())


@pytest.mark.parametrize("az", [0.0, 15.0, 90.0, 137.0, 180.0, 250.0, 270.0, 301.0])
@pytest.mark.parametrize("el", [10.0, 25.0, 60.0, 90.0])
def test_exact_matches_reference_8x6(az, el):
    """A larger fixed field, s = 2, tall bars so that long rays leave through the side."""
    grid = Grid(8.0, 6.0, 8, 6)
    heights, colors = random_field(int(az * 10 + el), 6, 8, 1.0, 0.1, 6.0)
    rays = trace_view(grid, az, el, 6.0, s=2)
    ref = render_reference(heights, colors, grid, az, el, s=2)
    assert_same_hits(trace_hits(heights, rays), ref, 8)


def test_float32_offsets_match():
    """The float32 option of trace_view gives the same hits away from ties."""
    grid = Grid(6.0, 6.0, 6, 6)
    heights, _ = random_field(3, 6, 6, 1.0, 0.1, 4.0)
    for az in (20.0, 110.0, 250.0):
        h64 = trace_hits(heights, trace_view(grid, az, 30.0, 4.0))
        h32 = trace_hits(heights, trace_view(grid, az, 30.0, 4.0, dtype=np.float32))
        np.testing.assert_array_equal(h64.cell, h32.cell)
        np.testing.assert_array_equal(h64.face, h32.face)
        np.testing.assert_allclose(h64.z, h32.z, atol=1e-5)


def test_crossings_count_cells_within_reach():
    """rays.crossings counts exactly the valid (ray, cell) slots: a horizontal ray at az 0
    anchored at x = 0.25 w with reach 2.6 w crosses its own cell and cells at s_in = 0.75,
    1.75 (reach 2.6) -> 3 slots, clipped by the footprint near the +x edge."""
    grid = Grid(4.0, 1.0, 4, 1)
    rays = trace_view(grid, 0.0, 45.0, 2.6, s=2)
    # s = 2 anchors at x = 0.25, 0.75, ... 3.75; slots are cells in [x, x + 2.6] on the grid
    per_anchor = []
    for j in range(4):
        for b in range(2):
            x = j + (b + 0.5) / 2
            per_anchor.append(sum(1 for c in range(4) if c + 1 > x and c - x <= 2.6 + 1e-12))
    assert rays.crossings == 2 * sum(per_anchor)


def _edge_margin(heights, rays) -> np.ndarray:
    """Per pixel, the smallest |M_i| over its rays' slots: its distance (mm) to a visibility
    edge, where the hard and the smooth step differ most."""
    y, _ = backtrace_fwd(heights.ravel(), rays)
    m, _ = cummax_fwd(y)
    margin = np.where(rays.cell == rays.n_cells, np.inf, np.abs(m)).min(axis=1)
    return margin.reshape(rays.height, rays.width, -1).min(axis=2)


@pytest.mark.parametrize("kind", DETERMINISTIC)
@pytest.mark.parametrize(("az", "el"), [(250.0, 30.0), (20.0, 55.0), (137.0, 15.0), (0.0, 80.0)])
def test_smooth_tiny_k_matches_exact(kind, az, el):
    grid = Grid(12.0, 12.0, 12, 12)
    heights, colors = random_field(9, 12, 12, 1.0, 0.3, 4.0)
    rays = trace_view(grid, az, el, 4.0, s=2)
    exact = render_exact(heights, colors, rays)
    k = 1e-4
    away = _edge_margin(heights, rays) > 20 * k
    assert away.mean() > 0.9
    img = render_smooth(heights, colors, rays, k, kind)[0]
    assert np.mean((img - exact)[away] ** 2) < 1e-4
    assert np.abs(img - exact)[away].max() < 1e-2


@pytest.mark.parametrize("kind", DETERMINISTIC)
def test_smooth_tends_to_exact_as_k_shrinks(kind):
    grid = Grid(10.0, 10.0, 10, 10)
    heights, colors = random_field(4, 10, 10, 1.0, 0.3, 4.0)
    rays = trace_view(grid, 250.0, 30.0, 4.0, s=2)
    exact = render_exact(heights, colors, rays)
    mse = [float(np.mean((render_smooth(heights, colors, rays, k, kind)[0] - exact) ** 2))
           for k in (1.0, 0.3, 0.1, 0.03, 0.01, 1e-3, 1e-5)]
    assert all(b < a for a, b in itertools.pairwise(mse)), mse
    assert mse[-1] < 1e-4


@pytest.mark.parametrize("az", [45.0, 135.0, 225.0, 315.0])
def test_diagonal_views_match_reference_with_shifted_subrays(az):
    """At odd multiples of 45 degrees a regular sub-ray grid runs through bar corners; the
    shifted stratification of geometry.pixel_anchors (s > 1) avoids those ties, so the exact
    renderer and the ray-box reference agree ray for ray there too."""
    grid = Grid(6.0, 6.0, 6, 6)
    heights, colors = random_field(11, 6, 6, 1.0, 0.05, 4.0)
    rays = trace_view(grid, az, 45.0, 4.0, s=2)
    ref = render_reference(heights, colors, grid, az, 45.0, s=2)
    assert_same_hits(trace_hits(heights, rays), ref, 6)


def test_grazing_elevation_stays_bounded():
    """At el -> 0 the reach h_max / tan(el) is clamped to the footprint: few slots per ray."""
    grid = Grid(32.0, 32.0, 32, 32)
    rays = trace_view(grid, 0.0, 0.05, 4.0, s=1)
    assert rays.cell.shape[1] <= 2 * 32 + 4
    heights, colors = random_field(3, 32, 32, 1.0, 0.1, 4.0)
    assert render_exact(heights, colors, rays).shape == (32, 32, 3)


@pytest.mark.parametrize(("az", "el", "res", "s"), [
    (0.0, 45.0, None, 4), (33.0, 40.0, (11, 9), 3), (225.0, 30.0, (20, 14), 2),
    (137.5, 90.0, None, 1)])
def test_render_view_in_row_blocks_is_bit_identical(az, el, res, s):
    """render_view (blocks of image rows, bounded memory) = one whole-view trace."""
    from compiler.model.design import Segment
    from compiler.render.exact import render_exact, render_view

    rng = np.random.default_rng(3)
    g = Grid(12.0, 9.0, 12, 9, 1.0)
    h = rng.uniform(0.1, 4.0, g.shape)
    c = rng.random((*g.shape, 3))
    segs = (Segment(2, 3, 1, 0.2, 1.5, (1.0, 0.0, 0.0)), Segment(5, 7, 3, 0.0, 3.0, (0, 1, 0)))
    hh, ww = res or g.shape
    whole = render_exact(h, c, trace_view(g, az, el, 4.0, hh, ww, s), segs)
    for block in (1, ww * s * s, 3 * ww * s * s + 5, 10**9):  # 1 row at a time .. all rows
        np.testing.assert_array_equal(
            render_view(h, c, g, az, el, 4.0, hh, ww, s, segs, block_rays=block), whole)
