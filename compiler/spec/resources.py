"""The spec's resource checks: the rays the optimiser and the renders would hold, against
``limits:``, from the one budget (``compiler.model.budget``)."""

from __future__ import annotations

from ..model import budget
from ..model.budget import ViewGrid
from .records import Spec, ViewSpec


def view_grids(spec: Spec) -> list[ViewGrid]:
    """The budget's view records of a spec's views (direction and sample grid)."""
    return [ViewGrid(v.azimuth, v.elevation, spec.view_shape(v)) for v in spec.views]


def tiling(spec: Spec) -> tuple[int, int] | None:
    """(tx, ty) of a tiled build (optimize.tile, or AUTO_TILE above AUTO_TILE_BARS), else None."""
    return spec.tiling()


def cells_per_ray(spec: Spec, v: ViewSpec) -> int:
    """Bars a ray of view ``v`` crosses, at most (compiler.model.budget.cells_per_ray)."""
    return budget.cells_per_ray(spec.grid, spec.surface.height_mm[1], v.azimuth, v.elevation,
                                spec.viewing.cone_deg, bool(spec.repeat))


def full_plate_cells(spec: Spec) -> int:
    """Optimiser ray cells of the whole plate (a repeating design's border pass)."""
    return budget.full_plate_cells(spec.grid, spec.surface.height_mm[1], view_grids(spec),
                                   spec.render.supersample, spec.viewing.cone_deg)


def ray_counts(spec: Spec) -> tuple[int, int]:
    """(optimiser ray cells, render rays): the rays the optimiser traces at once times the
    bars each crosses (limits.ray_cells), and the rays of the exact metrics and POV-Ray renders
    of all views (limits.render_rays)."""
    views = view_grids(spec)
    cells = budget.ray_cells(spec.grid, spec.surface.height_mm[1], views, spec.render.supersample,
                             spec.viewing.cone_deg, tiling(spec), spec.repeat)
    return cells, budget.render_rays(views, spec.render.metrics_supersample)


def check_rays(spec: Spec) -> None:
    cells, renders = ray_counts(spec)
    lim = spec.limits
    at_ss = "render.supersample" if "render.supersample" in spec.locs else "limits.ray_cells" \
        if "limits.ray_cells" in spec.locs else "views"
    if cells > lim.ray_cells:
        raise spec.error(at_ss, f"the optimiser would trace {cells} ray cells at once (views' "
                         f"pixels x render.supersample^2 = {spec.render.supersample}^2 x the bars "
                         f"each ray crosses), more than limits.ray_cells = {lim.ray_cells}",
                         "lower render.supersample or views[].resolution, tile the grid "
                         "(optimize.tile), or raise limits.ray_cells (about 1 KB of memory per ray cell)")
    at_ms = "render.metrics_supersample" if "render.metrics_supersample" in spec.locs else \
        "limits.render_rays" if "limits.render_rays" in spec.locs else "views"
    if renders > lim.render_rays:
        raise spec.error(at_ms, f"the metrics would render {renders} rays (views' pixels x "
                         f"render.metrics_supersample^2 = {spec.render.metrics_supersample}^2), "
                         f"more than limits.render_rays = {lim.render_rays}",
                         "lower render.metrics_supersample or views[].resolution, or raise "
                         "limits.render_rays (about 150 bytes of memory per ray)")
