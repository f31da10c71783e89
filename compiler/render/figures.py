"""Exact renders of the four figures of ../shared/viewing.md (ideal, cone, persp, lit).

Every figure is a hard-visibility render (exact.py's hits and shading) of the view's
plate-anchored pixel grid with s x s rays per pixel: orthographic along the view (ideal), along
each of the four cone directions (cone), from the near eye (persp), and from the near eye with
the overcast sky's irradiance applied in linear light (lit, sky.py).  Anchors are stratified
and jittered by a seeded Generator (``sampling.sample_rays``), so an estimate does not depend
on where a fixed lattice of samples falls; the compiled traversal (trace_nb.py) finds the hits
unless ``PARALLAX_KERNEL=numpy`` asks for the NumPy reference (rays.trace_rays +
exact.trace_hits).  Views are rendered in blocks of image rows (memory bounded).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.color import srgb_decode, srgb_encode
from ..model.geometry import Grid
from ..model.surface import Surface
from ..model.viewing import Viewing, cone_directions
from .exact import Hits, shade, trace_hits
from .kernel import compiled
from .rays import reach_of, trace_rays
from .sampling import RaySet, sample_rays
from .sky import irradiance

#: rays per block of image rows
BLOCK_RAYS = 1 << 17


@dataclass(frozen=True)
class BarField:
    """Flat-topped bars as the exact renderer reads them: heights (ny, nx) mm above the base,
    bar colours (ny, nx, 3) sRGB, side segments (design.Segment), the grid, and whether the
    field repeats (a periodic unit: rays wrap around it).  A design's bars are its
    ``model.surface.surface_of(design)``; a BarField is for what is not a design (a floor, a
    repeating unit, a test's heights)."""

    grid: Grid
    heights: np.ndarray
    colors: np.ndarray
    segments: tuple = ()
    periodic: bool = False

    @staticmethod
    def of(surface: Surface) -> BarField:
        """The bars of a flat-topped model surface (``shape == "bars"``), not repeating."""
        assert surface.shape == "bars", f"not flat bars: {surface.shape!r}"
        return BarField(surface.grid, surface.heights, surface.colors, surface.segments)


#: what the render entry points take: a model Surface (any shape) or a BarField
Renderable = BarField | Surface


def _bars(surface: Renderable) -> BarField:
    return surface if isinstance(surface, BarField) else BarField.of(surface)


def hits_of(surface: Renderable, rays: RaySet, h_max: float) -> Hits:
    """What every ray of flat bars meets first, with the hit points' plate coordinates."""
    surface = _bars(surface)
    g = surface.grid
    if compiled():
        from .trace_nb import trace_hits_nb

        reach = reach_of(g, rays.tan_el, h_max, surface.periodic)
        cell, face, z = trace_hits_nb(np.ascontiguousarray(surface.heights, np.float64).ravel(),
                                      g.nx, g.ny, g.w, g.size_y, rays.px, rays.py, rays.ux,
                                      rays.uy, rays.tan_el, reach, surface.periodic)
        assert np.all(cell >= 0), "a ray met no bar"
    else:
        h = trace_hits(surface.heights, trace_rays(g, rays, h_max, surface.periodic))
        cell, face, z = h.cell, h.face, h.z
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(np.isinf(rays.tan_el), 0.0, z / rays.tan_el)
    return Hits(cell=cell, face=face, z=z, x=rays.px + rays.ux * s, y=rays.py + rays.uy * s)


def shade_rays(surface: Renderable, rays: RaySet, lit: bool, h_max: float) -> np.ndarray:
    """Seen colour (N, 3) sRGB of every ray: flat, or lit by the overcast sky."""
    surface = _bars(surface)
    hits = hits_of(surface, rays, h_max)
    rgb = shade(hits, surface.colors, surface.segments)
    if not lit:
        return rgb
    e = irradiance(surface.heights, surface.grid, hits.x, hits.y, hits.z, hits.face,
                   surface.periodic)
    return srgb_encode(srgb_decode(rgb) * e[:, None])


def render_rays(surface: Renderable, azimuth: float, elevation: float, height: int, width: int,
                s: int, distance_mm: float = math.inf, lit: bool = False,
                rng: np.random.Generator | None = None, shift: tuple[float, float] | None = None,
                ) -> np.ndarray:
    """Image (height, width, 3) sRGB: each pixel the mean of its s x s rays' seen colours
    (jittered by ``rng``, else on the lattice of sampling.sample_rays moved by ``shift``)."""
    surface = _bars(surface)
    h_max = float(np.max(surface.heights))
    step = max(1, BLOCK_RAYS // max(1, width * s * s))
    out = np.empty((height, width, 3))
    for i0 in range(0, height, step):
        i1 = min(height, i0 + step)
        rays = sample_rays(surface.grid, azimuth, elevation, height, width, s, distance_mm, rng,
                           rows=(i0, i1), shift=shift)
        rgb = shade_rays(surface, rays, lit, h_max)
        out[i0:i1] = rgb.reshape(i1 - i0, width, s * s, 3).mean(axis=2)
    return out


def figure_images(surface: Renderable, azimuth: float, elevation: float, height: int, width: int,
                  s: int, figure: str, viewing: Viewing, rng: np.random.Generator | None = None
                  ) -> list[np.ndarray]:
    """The render(s) of one figure: one image, four for the cone.  A model Surface of another
    shape than flat bars is rendered by its exact renderer (capped bars: render/capfigures.py)."""
    if not isinstance(surface, BarField) and surface.shape != "bars":
        from .capfigures import capped_figure_images

        return capped_figure_images(surface, azimuth, elevation, height, width, s, figure, viewing,
                                    rng)
    if figure == "ideal":
        return [render_rays(surface, azimuth, elevation, height, width, s, rng=rng)]
    if figure == "cone":
        return [render_rays(surface, a, e, height, width, s, rng=rng)
                for a, e in cone_directions(azimuth, elevation, viewing.cone_deg)]
    if figure == "persp":
        return [render_rays(surface, azimuth, elevation, height, width, s, viewing.distance_mm,
                            rng=rng)]
    if figure == "lit":
        return [render_rays(surface, azimuth, elevation, height, width, s, viewing.distance_mm,
                            lit=viewing.light == "overcast", rng=rng)]
    raise ValueError(f"unknown figure {figure!r}")
