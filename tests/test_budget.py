"""compiler.model.budget: the one copy of reach, halo, cells per ray, auto-tiling, ray counts
and border width.

The ``_old_*`` functions are the copies the budget replaced, written out from the tree at
018db66 (spec/language.py ``_tiling``, ``_halo_bars``, ``piece_shapes``, ``cells_per_ray``,
``full_plate_cells``, ``ray_counts``; optimize/tiled/plan.py ``halo_bars``; optimize/run.py
``border_width``; render/rays.py ``reach_of``; build/stages.py's auto-tiling), with the spec or
problem replaced by the plain numbers they read.  The table below must give the same numbers
from both.  Nothing to regenerate.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from compiler.model import budget
from compiler.model.budget import ViewGrid
from compiler.model.geometry import Grid, tan_elevation

# ----------------------------------------------------------------------------- the old copies


def _old_tiling(tile, repeat, nx, ny):
    if not tile and repeat is None and nx * ny > 256 * 256:
        tile = (128, 128)
    return (int(tile[0]), int(tile[1])) if tile else None


def _old_halo_bars_spec(g, h_max, views):
    need, ur, uc = 1, 1, 1
    for _az, el, (h, w) in views:
        t = tan_elevation(el)
        reach = 0.0 if math.isinf(t) else h_max / t
        p = max(g.size_y / h, g.size_x / w, g.w)
        need = max(need, math.ceil((reach + p) / g.w))
        ur = math.lcm(ur, g.ny // math.gcd(g.ny, h))
        uc = math.lcm(uc, g.nx // math.gcd(g.nx, w))
    u = math.lcm(ur, uc)
    return math.ceil(need / u) * u + u


def _old_piece_shapes(g, h_max, views, tile, repeat):
    halo = _old_halo_bars_spec(g, h_max, views) if tile else 0
    out = []
    for _az, _el, (h, w) in views:
        if tile:
            by, bx = min(g.ny, tile[1] + 2 * halo), min(g.nx, tile[0] + 2 * halo)
            out.append((min(h, math.ceil(by * h / g.ny) + 1), min(w, math.ceil(bx * w / g.nx) + 1)))
        elif repeat:
            out.append((h * repeat[1] // g.ny, w * repeat[0] // g.nx))
        else:
            out.append((h, w))
    return tuple(out)


def _old_cells_per_ray(g, h_max, az, el_v, cone, repeat):
    el = max(min(el_v, 90.0) - cone, 1.0) if el_v < 90 else 90.0
    t = tan_elevation(el)
    reach = 0.0 if math.isinf(t) else h_max / t
    a = math.radians(az)
    k = math.ceil(reach / g.w * (abs(math.cos(a)) + abs(math.sin(a))) + 1e-9) + 2
    return k if repeat else min(k, g.nx + g.ny + 1)


def _old_full_plate_cells(g, h_max, views, s, cone, repeat):
    return sum(math.prod(shape) * s * s * min(_old_cells_per_ray(g, h_max, az, el, cone, repeat), g.nx + g.ny + 1)
               for az, el, shape in views)


def _old_ray_counts(g, h_max, views, s, ms, cone, tile, repeat):
    cells = sum(h * w * s * s * _old_cells_per_ray(g, h_max, az, el, cone, repeat)
                for (h, w), (az, el, _) in zip(_old_piece_shapes(g, h_max, views, tile, repeat), views, strict=True))
    renders = sum(math.prod(shape) * ms * ms for _, _, shape in views)
    return cells, renders


def _old_plan_halo(g, h_max, views):
    best = 1
    for _az, el, (h, wd) in views:
        t = tan_elevation(el)
        reach = 0.0 if math.isinf(t) else h_max / t
        p = max(g.size_y / h, g.size_x / wd, g.w)
        best = max(best, math.ceil((reach + p) / g.w - 1e-9))
    return best


def _old_border_width(g, h_max, views, cone):
    els = [max(el - cone, 1.0) for _, el, _ in views if el < 90]
    if not els:
        return 1
    reach = h_max / math.tan(math.radians(min(els)))
    return min(max(g.nx, g.ny), math.ceil(reach / g.w) + 1)


# ----------------------------------------------------------------------------- the table

GRIDS = [Grid(40.0, 40.0, 32, 32, 1.0), Grid(24.0, 12.0, 24, 12, 1.0), Grid(300.0, 300.0, 512, 512, 1.0),
         Grid(8.0, 8.0, 8, 8, 0.6)]
VIEW_SETS = [
    [(0.0, 45.0, None)],
    [(0.0, 45.0, None), (180.0, 45.0, None)],
    [(30.0, 25.0, None), (200.0, 65.0, (2, 2)), (90.0, 90.0, None)],
    [(45.0, 5.0, (4, 4)), (300.0, 89.5, None)],
    [(135.0, 1.5, None)],
]
H_MAX = [0.5, 4.0, 12.0]
CONES = [0.0, 3.0, 30.0]


def _cases():
    for g, vs, h_max, cone in itertools.product(GRIDS, VIEW_SETS, H_MAX, CONES):
        views = [(az, el, shape or (g.ny, g.nx)) for az, el, shape in vs]
        if any(g.ny % h or g.nx % w for _, _, (h, w) in views):
            continue
        yield g, views, h_max, cone


CASES = list(_cases())


def _grids(views):
    return [ViewGrid(az, el, shape) for az, el, shape in views]


def test_the_table_is_not_trivial() -> None:
    """The table covers halos of several widths and both clipped and unclipped cells per ray."""
    halos = {_old_plan_halo(g, h, v) for g, v, h, _ in CASES}
    cells = {_old_cells_per_ray(g, h, az, el, c, False) == g.nx + g.ny + 1
             for g, v, h, c in CASES for az, el, _ in v}
    assert len(CASES) > 100 and len(halos) > 10 and cells == {True, False}


@pytest.mark.parametrize("case", range(len(CASES)))
def test_agrees_with_the_old_copies(case: int) -> None:
    g, views, h_max, cone = CASES[case]
    vg = _grids(views)
    for az, el, _ in views:
        for periodic in (False, True):
            assert budget.cells_per_ray(g, h_max, az, el, cone, periodic) == \
                _old_cells_per_ray(g, h_max, az, el, cone, periodic)
    assert budget.halo_bars(g, h_max, vg) == _old_plan_halo(g, h_max, views)
    assert budget.border_width(g, h_max, [el for _, el, _ in views], cone) == \
        _old_border_width(g, h_max, views, cone)
    for s, ms in ((1, 8), (2, 4)):
        assert budget.full_plate_cells(g, h_max, vg, s, cone) == \
            _old_full_plate_cells(g, h_max, views, s, cone, False)
        for tile, repeat in ((None, None), ((16, 8), None), (None, (4, 4)), (None, (g.nx, g.ny))):
            old = _old_ray_counts(g, h_max, views, s, ms, cone, tile, repeat)
            assert budget.piece_shapes(g, h_max, vg, tile, repeat) == _old_piece_shapes(g, h_max, views, tile, repeat)
            assert (budget.ray_cells(g, h_max, vg, s, cone, tile, repeat), budget.render_rays(vg, ms)) == old


def test_halo_bound_is_the_old_spec_bound_and_covers_the_plan() -> None:
    """The spec checker's halo bound is the plan's halo on the pixel unit plus one unit; it
    equals the old spec copy wherever that copy's missing 1e-9 made no difference."""
    for g, views, h_max, _ in CASES:
        vg = _grids(views)
        unit = budget.pixel_unit(g, [v.shape for v in vg])
        plan = budget.halo_on_unit(budget.halo_bars(g, h_max, vg), unit)
        bound = budget.halo_bound(g, h_max, vg)
        assert plan < bound
        old = _old_halo_bars_spec(g, h_max, views)
        # the old copy rounded (reach + p) / w up without the plan's 1e-9: where that ratio is a
        # whole number give or take rounding (el 45, tan = 0.999...), it was one bar wider
        no_eps = max(1, max(math.ceil((budget.view_reach_mm(h_max, v.elevation) + budget.pixel_mm(g, v.shape)) / g.w)
                            for v in vg))
        if no_eps == budget.halo_bars(g, h_max, vg):
            assert bound == old
        else:
            assert plan < bound <= old


def test_auto_tiling_rule() -> None:
    for tile, repeat, nx, ny in itertools.product((None, [], [64, 32]), (None, (8, 8)), (256, 257, 1024), (256, 300)):
        assert budget.tiling(tile, repeat, nx, ny) == _old_tiling(tile, repeat, nx, ny)
    assert budget.auto_tiled(None, None, 257, 256) and not budget.auto_tiled(None, None, 256, 256)
    assert not budget.auto_tiled([64, 64], None, 1024, 1024) and not budget.auto_tiled(None, (8, 8), 1024, 1024)
    assert budget.tiling(None, None, 8, 8, auto_bars=32, auto_tile=(4, 4)) == (4, 4)


def test_reach_scalar_and_array() -> None:
    """h_max / tan(el), 0 straight up; arrays element-wise (render.rays' form)."""
    assert budget.reach_mm(4.0, math.inf) == 0.0
    assert budget.view_reach_mm(4.0, 45.0) == pytest.approx(4.0)
    assert budget.view_reach_mm(3.0, 90.0) == 0.0
    t = np.array([math.inf, 1.0, 0.5, 0.0])
    with np.errstate(divide="ignore"):
        old = np.where(np.isinf(t), 0.0, 2.0 / t)
    got = budget.reach_mm(2.0, t)
    assert isinstance(got, np.ndarray) and np.array_equal(got, old)
    assert budget.lowest_elevation(10.0, 30.0) == budget.MIN_ELEVATION
    assert budget.lowest_elevation(90.0, 30.0) == 90.0
    assert budget.cone_reach_mm(1.0, 50.0, 5.0) == pytest.approx(1.0)


def test_border_width_straight_above_and_capped() -> None:
    g = Grid(8.0, 8.0, 8, 8, 1.0)
    assert budget.border_width(g, 4.0, [90.0, 90.0], 5.0) == 1
    assert budget.border_width(g, 4.0, [2.0], 0.0) == 8
    assert budget.border_width(g, 4.0, [60.0], 0.0) == 4  # ceil(4 / tan 60 = 2.31) + 1
