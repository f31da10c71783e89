"""Tile plan of a tiled optimisation: cores, halo, colouring, and the tiles' sub-problems.

Occlusion is local: a ray of view v rises ``tan(el)`` mm per mm towards the viewer, so it
can only be blocked by bars within ``reach = h_max / tan(el)`` mm of its anchor
(``render/rays.py``).  The grid is cut into *cores* (disjoint rectangles of bars, aligned
to every view's pixel grid); a tile is a core plus a *halo* of ``halo >= ceil(reach / w) + 1``
bars on every side (clipped at the plate edge).

A tile's sub-problem (:func:`tile_problem`) is the plate cut to the tile's box with the
targets cropped to it; :func:`core_mask` keeps the pixels whose rays cross a core bar and
:func:`masked` re-weights the views by their share of the plate's alpha.  The schedule that
uses them is in ``driver``; the tile solves are in ``solve``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np

from ...model import budget
from ...model.budget import ViewGrid
from ...model.geometry import Grid, view_dir
from ...model.problem import Problem
from ...render.rays import ViewRays

# ----------------------------------------------------------------------------- plan


@dataclass(frozen=True)
class Tile:
    """One tile of a plan.

    Attributes
    ----------
    index : (ti, tj), tile row and column.
    core : (r0, r1, c0, c1), bars of the core, rows r0..r1-1 and columns c0..c1-1.
    box : (R0, R1, C0, C1), the core dilated by the halo and clipped to the grid.
    color : int, colouring class in [0, m * m).
    """

    index: tuple[int, int]
    core: tuple[int, int, int, int]
    box: tuple[int, int, int, int]
    color: int

    @property
    def key(self) -> str:
        """Stable name, ``t<ti>_<tj>``."""
        return f"t{self.index[0]}_{self.index[1]}"

    def local_core(self) -> tuple[int, int, int, int]:
        """The core in the box's own bar coordinates."""
        r0, r1, c0, c1 = self.core
        return (r0 - self.box[0], r1 - self.box[0], c0 - self.box[2], c1 - self.box[2])


@dataclass(frozen=True)
class TilePlan:
    """Tiles of a grid with their halo and colouring (see the module docstring).

    Attributes
    ----------
    shape : (ny, nx) of the grid.
    tile : (ty, tx), requested core size in bars (cores are balanced near it).
    halo : int, halo width in bars.
    period : int, m of the m x m colouring.
    tiles : tuple of Tile, row-major.
    """

    shape: tuple[int, int]
    tile: tuple[int, int]
    halo: int
    period: int
    tiles: tuple[Tile, ...]

    def rounds(self) -> list[list[Tile]]:
        """Tiles grouped by colour (rounds of a sweep), empty classes dropped."""
        groups: dict[int, list[Tile]] = {}
        for t in self.tiles:
            groups.setdefault(t.color, []).append(t)
        return [groups[k] for k in sorted(groups)]


def view_grids(problem: Problem) -> list[ViewGrid]:
    """The budget's view records of a problem's views (direction and sample grid)."""
    return [ViewGrid(v.azimuth, v.elevation, v.alpha.shape) for v in problem.views]


def lowest_elevations(problem: Problem) -> list[float]:
    """Per view, the lowest elevation (degrees) of any ray the objective traces (terms.py): the
    view's own; the cone's lowest (``budget.lowest_elevation``) when the cone term is on; and,
    with a near eye, the eye's elevation seen from the plate corner farthest from it (persp
    and lit rays converge to the eye E = c + D d(az, el) of the whole plate)."""
    from ..terms import kinds

    mix = kinds(problem.viewing)
    vw, g = problem.viewing, problem.grid
    cx, cy = (0.5 * g.size_x, 0.5 * g.size_y) if problem.centre is None else problem.centre
    out = []
    for v in problem.views:
        els = [v.elevation]
        if "cone" in mix:
            els.append(budget.lowest_elevation(v.elevation, vw.cone_deg))
        if "lit" in mix and vw.near and v.elevation < 90:
            d = view_dir(v.azimuth, v.elevation)
            ex, ey, ez = cx + vw.distance_mm * d[0], cy + vw.distance_mm * d[1], vw.distance_mm * d[2]
            run = max(math.hypot(ex - x, ey - y) for x in (0.0, g.size_x) for y in (0.0, g.size_y))
            els.append(math.degrees(math.atan2(ez, run)))
        out.append(min(els))
    return out


def halo_bars(problem: Problem) -> int:
    """Halo width in bars: max over views of ``ceil((h_max / tan(el) + max(p, w)) / w)``, at
    the lowest elevation of the view's rays (:func:`lowest_elevations`: the cone and the near
    eye's parallax widen it).

    With pixels no larger than bars (p <= w) this is ``ceil(reach / w) + 1``
    (:func:`compiler.model.budget.halo_bars`, the one copy of the rule).  The sky's shadow
    rays reach farther still (down to the horizon); they are not covered: a tile's sky
    irradiance sees the occluders in its box only (``test_tile_sky_near_the_plate_sky``).
    """
    views = [ViewGrid(v.azimuth, el, v.alpha.shape) for v, el in zip(problem.views, lowest_elevations(problem),
                                                                       strict=True)]
    return budget.halo_bars(problem.grid, problem.h_max, views)


def pixel_unit(problem: Problem) -> tuple[int, int]:
    """(rows, cols): tile edges on multiples of these fall on every view's pixel edges."""
    return budget.pixel_unit(problem.grid, [v.alpha.shape for v in problem.views])


def _split(n: int, size: int, unit: int) -> list[int]:
    """Edges 0 = e0 < e1 < ... = n of about ``size`` bars each, on multiples of ``unit``."""
    k = max(1, math.ceil(n / size))
    edges = sorted({round(i * n / k / unit) * unit for i in range(k)} | {n})
    return [e for e in edges if e <= n]


def plan_tiles(problem: Problem, tile: tuple[int, int] | int, halo: int | None = None) -> TilePlan:
    """Cut the grid into cores of about ``tile`` bars with a halo and a colouring.

    Parameters
    ----------
    problem : Problem (``repeat`` must be None).
    tile : (ty, tx) or int, core size in bars (rows, columns).
    halo : int or None, halo width in bars (default :func:`halo_bars`); rounded up to the
        pixel unit so that every box is pixel-aligned too.
    """
    ty, tx = (tile, tile) if isinstance(tile, int) else tuple(tile)
    if ty < 1 or tx < 1:
        raise ValueError(f"tile must be at least 1 x 1 bars, got {ty} x {tx}")
    ny, nx = problem.grid.shape
    ur, uc = pixel_unit(problem)
    need = halo_bars(problem) if halo is None else int(halo)
    halo = budget.halo_on_unit(need, (ur, uc))
    re, ce = _split(ny, ty, ur), _split(nx, tx, uc)
    # cores along an axis with several tiles; an axis with one tile never repeats a colour
    inner = [b - a for e in (re, ce) if len(e) > 2 for a, b in itertools.pairwise(e)]
    smin = min(inner) if inner else max(ny, nx)
    m = 1 + math.ceil(halo / smin)
    tiles = []
    for i, (r0, r1) in enumerate(itertools.pairwise(re)):
        for j, (c0, c1) in enumerate(itertools.pairwise(ce)):
            box = (max(0, r0 - halo), min(ny, r1 + halo), max(0, c0 - halo), min(nx, c1 + halo))
            tiles.append(Tile((i, j), (r0, r1, c0, c1), box, (i % m) * m + (j % m)))
    return TilePlan((ny, nx), (ty, tx), halo, m, tuple(tiles))


# ----------------------------------------------------------------------------- sub-problems


def pixel_rows(n_bars: int, n_px: int, a: int, b: int) -> slice:
    """Pixels (rows or columns) of ``n_px`` over ``n_bars`` bars that bars ``a..b-1`` cover."""
    return slice(a * n_px // n_bars, b * n_px // n_bars)


def tile_problem(problem: Problem, tile: Tile) -> Problem:
    """The sub-problem of a tile's box: sub-grid and cropped targets (alpha not yet masked),
    and the plate's anchor-plane centre in the box's frame (the near eye stays the plate's)."""
    g = problem.grid
    r0, r1, c0, c1 = tile.box
    sub = Grid((c1 - c0) * g.w, (r1 - r0) * g.w, c1 - c0, r1 - r0, g.base)
    cx, cy = (0.5 * g.size_x, 0.5 * g.size_y) if problem.centre is None else problem.centre
    # box x = plate x - c0 w; box y = plate y - (ny - r1) w (y grows towards row 0)
    centre = (cx - c0 * g.w, cy - (g.ny - r1) * g.w)
    views = []
    for v in problem.views:
        h, w = v.alpha.shape
        rs, cs = pixel_rows(g.ny, h, r0, r1), pixel_rows(g.nx, w, c0, c1)
        views.append(replace(v, rgb=np.ascontiguousarray(v.rgb[rs, cs]), alpha=np.ascontiguousarray(v.alpha[rs, cs])))
    return replace(problem, grid=sub, views=tuple(views), repeat=None, centre=centre)


def trace_tile(problem: Problem, s: int) -> list[ViewRays]:
    """Rays of every view on a (sub-)problem's grid at its targets' sample grids."""
    from ..schedule import trace_all

    return trace_all(problem, problem.grid, s, False)


def core_mask(problem: Problem, core: tuple[int, int, int, int], rays: list[ViewRays]) -> list[np.ndarray]:
    """Per view, (H, W) bool: pixels one of whose rays crosses a core bar."""
    nx = problem.grid.nx
    r0, r1, c0, c1 = core
    out = []
    for v, ry in zip(problem.views, rays, strict=True):
        valid = ry.cell != ry.n_cells
        rr, cc = np.divmod(np.where(valid, ry.cell, 0), nx)
        hit = valid & (rr >= r0) & (rr < r1) & (cc >= c0) & (cc < c1)
        out.append(hit.any(axis=1).reshape(v.alpha.shape[0], v.alpha.shape[1], -1).any(axis=2))
    return out


def kept_pixels(problem: Problem, core: tuple[int, int, int, int], rays: list[ViewRays], s: int
                ) -> list[np.ndarray]:
    """Per view, (H, W) bool: the pixels a tile's loss keeps, those one of whose rays crosses
    a core bar: the ideal rays ``rays`` and, with the viewing model on, the lattice rays (at
    ``s``) of every other term the objective traces (cone directions, the plate's near eye)."""
    out = core_mask(problem, core, rays)
    if problem.viewing.ideal:
        return out
    from ..terms import make_terms

    n = len(problem.views)
    for t in make_terms(problem, problem.grid, problem.viewing, np.full(n, 1.0 / n), s, None, False):
        if t.kind != "ideal":
            out[t.view] = out[t.view] | core_mask(replace(problem, views=(t.target,)), core, [t.rays])[0]
    return out


def anchor_mask(problem: Problem, core: tuple[int, int, int, int]) -> list[np.ndarray]:
    """Per view, (H, W) bool: pixels anchored in the core (each plate pixel is in one core)."""
    g = problem.grid
    r0, r1, c0, c1 = core
    out = []
    for v in problem.views:
        h, w = v.alpha.shape
        m = np.zeros((h, w), bool)
        m[pixel_rows(g.ny, h, r0, r1), pixel_rows(g.nx, w, c0, c1)] = True
        out.append(m)
    return out


def masked(problem: Problem, masks: list[np.ndarray], alpha_totals: list[float]) -> Problem:
    """Alpha zeroed outside ``masks``; view weights scaled by the kept alpha's share of the
    plate's (``alpha_totals``), so the tile loss is proportional to the plate loss."""
    views = []
    for v, m, tot in zip(problem.views, masks, alpha_totals, strict=True):
        a = np.where(m, v.alpha, 0.0)
        share = float(a.sum()) / tot if tot > 0 else 0.0
        views.append(replace(v, view=replace(v.view, weight=v.weight * share), alpha=a))
    return replace(problem, views=tuple(views))


def view_weights(problem: Problem) -> np.ndarray | None:
    """View weights normalised to sum 1, or None when they are all zero (nothing is seen)."""
    w = np.array([v.weight for v in problem.views], np.float64)
    return w / w.sum() if w.sum() > 0 else None
