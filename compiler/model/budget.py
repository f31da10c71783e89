"""The resource budget of a design: how far rays reach, what they cross, tiles and halos.

One copy of each rule, as pure functions of plain numbers and model records (no spec
reading), used by the spec checker (``compiler.spec``), the tiler (``optimize.tiled.plan``),
the optimiser (a repeating unit's border pass), the build stages (auto-tiling) and the ray
tracer (``render.rays``).

Geometry (../shared/geometry.md): a ray of a view at elevation ``el`` rises ``tan(el)`` mm per
mm towards the viewer, so no bar of height <= h_max blocks it beyond ``h_max / tan(el)`` mm of
its anchor (its *reach*).  The cone figure (viewing.md) tilts a view by up to ``cone_deg``, so
budgets that cover every ray the optimiser traces use the cone's lowest elevation.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from .geometry import Grid, tan_elevation

#: grids with more bars than this are optimised in tiles (AUTO_TILE) unless optimize.tile
#: is given: the untiled optimiser's rays and state grow with the whole grid
AUTO_TILE_BARS = 256 * 256
AUTO_TILE = (128, 128)
#: the lowest elevation (degrees) a cone-tilted view is traced at
MIN_ELEVATION = 1.0


@dataclass(frozen=True)
class ViewGrid:
    """What the budget needs of one view: direction (degrees) and sample grid (H, W) pixels."""

    azimuth: float
    elevation: float
    shape: tuple[int, int]


def reach_mm(h_max: float, tan_el):
    """Horizontal reach (mm) of a ray rising ``tan_el`` mm per mm: ``h_max / tan_el``, 0 straight up.

    ``tan_el`` : float, or ndarray of any shape (then an ndarray of that shape, float64).
    """
    if isinstance(tan_el, np.ndarray):
        with np.errstate(divide="ignore"):
            return np.where(np.isinf(tan_el), 0.0, h_max / tan_el)
    t = float(tan_el)
    return 0.0 if math.isinf(t) else h_max / t


def view_reach_mm(h_max: float, elevation: float) -> float:
    """Reach (mm) of a view's rays at ``elevation`` degrees."""
    return reach_mm(h_max, tan_elevation(elevation))


def lowest_elevation(elevation: float, cone_deg: float) -> float:
    """The lowest elevation (degrees) of a view's cone: ``el - cone``, at least MIN_ELEVATION;
    a view straight above (90) is traced straight above."""
    if elevation >= 90:
        return 90.0
    return max(elevation - cone_deg, MIN_ELEVATION)


def cone_reach_mm(h_max: float, elevation: float, cone_deg: float) -> float:
    """Reach (mm) of the lowest ray of a view's cone."""
    return view_reach_mm(h_max, lowest_elevation(elevation, cone_deg))


def cells_per_ray(grid: Grid, h_max: float, azimuth: float, elevation: float, cone_deg: float,
                  periodic: bool) -> int:
    """Bars a ray of a view crosses, at most: its slice (reach / w along the azimuth, plus the
    anchor cell and one for rounding), at the cone's lowest elevation; within the grid's
    ``nx + ny + 1`` unless the design repeats (``periodic``: rays wrap)."""
    reach = cone_reach_mm(h_max, elevation, cone_deg)
    a = math.radians(azimuth)
    k = math.ceil(reach / grid.w * (abs(math.cos(a)) + abs(math.sin(a))) + 1e-9) + 2
    return k if periodic else min(k, grid.nx + grid.ny + 1)


def pixel_mm(grid: Grid, shape: tuple[int, int]) -> float:
    """The larger side (mm) of a view's pixel, and at least a bar."""
    h, w = shape
    return max(grid.size_y / h, grid.size_x / w, grid.w)


def halo_bars(grid: Grid, h_max: float, views: Iterable[ViewGrid]) -> int:
    """Tile halo in bars: max over views of ``ceil((h_max / tan(el) + p) / w)``, at least 1.

    A pixel is kept by a tile when one of its rays crosses the core; its other rays start up
    to a pixel ``p`` from that one and travel up to ``reach`` towards the viewer, so they stay
    inside ``reach + p`` of the core.  A tiled optimisation with the viewing model passes each
    view at the lowest elevation of its rays (the cone's, the near eye's: optimize.tiled.plan).
    """
    best = 1
    for v in views:
        reach = view_reach_mm(h_max, v.elevation)
        best = max(best, math.ceil((reach + pixel_mm(grid, v.shape)) / grid.w - 1e-9))
    return best


def pixel_unit(grid: Grid, shapes: Iterable[tuple[int, int]]) -> tuple[int, int]:
    """(rows, cols): tile edges on multiples of these fall on every view's pixel edges."""
    ur = uc = 1
    for h, w in shapes:
        ur = math.lcm(ur, grid.ny // math.gcd(grid.ny, h))
        uc = math.lcm(uc, grid.nx // math.gcd(grid.nx, w))
    return ur, uc


def halo_on_unit(need: int, unit: tuple[int, int]) -> int:
    """A halo of at least ``need`` bars on a multiple of both pixel units (boxes stay aligned)."""
    u = math.lcm(*unit)
    return math.ceil(need / u) * u


def halo_bound(grid: Grid, h_max: float, views: Sequence[ViewGrid]) -> int:
    """An upper bound of a tiled plan's halo (the plan's, plus one unit for balanced cores)."""
    unit = pixel_unit(grid, [v.shape for v in views])
    return halo_on_unit(halo_bars(grid, h_max, views), unit) + math.lcm(*unit)


def auto_tiled(tile, repeat, nx: int, ny: int, auto_bars: int | None = None) -> bool:
    """The grid is tiled although the spec gave no ``optimize.tile``: no repeat unit and more
    than ``auto_bars`` (AUTO_TILE_BARS) bars."""
    limit = AUTO_TILE_BARS if auto_bars is None else auto_bars
    return not tile and repeat is None and nx * ny > limit


def tiling(tile, repeat, nx: int, ny: int, auto_bars: int | None = None,
           auto_tile: tuple[int, int] | None = None) -> tuple[int, int] | None:
    """The tile size of a build (``optimize.tile`` as given, or AUTO_TILE when
    :func:`auto_tiled`), or None for an untiled one."""
    if auto_tiled(tile, repeat, nx, ny, auto_bars):
        tile = AUTO_TILE if auto_tile is None else auto_tile
    return (int(tile[0]), int(tile[1])) if tile else None


def piece_shapes(grid: Grid, h_max: float, views: Sequence[ViewGrid], tile: tuple[int, int] | None,
                 repeat: tuple[int, int] | None) -> tuple[tuple[int, int], ...]:
    """(H, W) per view of the pixels the optimiser holds at once: the whole view, the repeat
    unit's share of it (``repeat`` = (ux, uy) bars), or for a tiled build (``tile``) an upper
    bound of one tile's box with its halo."""
    halo = halo_bound(grid, h_max, views) if tile else 0
    out = []
    for v in views:
        h, w = v.shape
        if tile:
            by, bx = min(grid.ny, tile[1] + 2 * halo), min(grid.nx, tile[0] + 2 * halo)
            out.append((min(h, math.ceil(by * h / grid.ny) + 1), min(w, math.ceil(bx * w / grid.nx) + 1)))
        elif repeat:
            out.append((h * repeat[1] // grid.ny, w * repeat[0] // grid.nx))
        else:
            out.append((h, w))
    return tuple(out)


def ray_cells(grid: Grid, h_max: float, views: Sequence[ViewGrid], supersample: int, cone_deg: float,
              tile: tuple[int, int] | None, repeat: tuple[int, int] | None) -> int:
    """Optimiser ray cells held at once (limits.ray_cells): over views, the pixels of the piece
    optimised at once x supersample^2 x the bars each ray crosses."""
    s = supersample
    shapes = piece_shapes(grid, h_max, views, tile, repeat)
    return sum(h * w * s * s * cells_per_ray(grid, h_max, v.azimuth, v.elevation, cone_deg, bool(repeat))
               for (h, w), v in zip(shapes, views, strict=True))


def full_plate_cells(grid: Grid, h_max: float, views: Sequence[ViewGrid], supersample: int,
                     cone_deg: float) -> int:
    """Optimiser ray cells of the whole plate (a repeating design's border pass: every view's
    whole sample grid, non-periodic rays)."""
    s = supersample
    return sum(math.prod(v.shape) * s * s * cells_per_ray(grid, h_max, v.azimuth, v.elevation, cone_deg, False)
               for v in views)


def render_rays(views: Iterable[ViewGrid], metrics_supersample: int) -> int:
    """Rays of the exact metrics and POV-Ray renders of all views (limits.render_rays)."""
    ms = metrics_supersample
    return sum(math.prod(v.shape) * ms * ms for v in views)


def border_width(grid: Grid, h_max: float, elevations: Iterable[float], cone_deg: float) -> int:
    """Bars from the plate's edge within which a repeating unit's periodic solution is wrong:
    the farthest a ray reaches across bars (the cone's lowest ray of the lowest view), plus one;
    1 when every view is straight above, at most the grid's longer side."""
    els = [lowest_elevation(el, cone_deg) for el in elevations if el < 90]
    if not els:
        return 1
    reach = view_reach_mm(h_max, min(els))
    return min(max(grid.nx, grid.ny), math.ceil(reach / grid.w) + 1)
