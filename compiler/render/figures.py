"""Exact renders of the four figures of ../shared/viewing.md (ideal, cone, persp, lit).

Every figure is a hard-visibility render (exact.py's hits and shading) of the view's
plate-anchored pixel grid with s x s rays per pixel: orthographic along the view (ideal), along
each of the four cone directions (cone), from the near eye (persp), and from the near eye with
the overcast sky's irradiance applied in linear light (lit, sky.py).  Anchors are stratified
and jittered by a seeded Generator (``viewing.sample_rays``), so an estimate does not depend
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
from ..model.viewing import RaySet, Viewing, cone_directions, sample_rays
from .exact import Hits, shade, trace_hits
from .kernel import compiled
from .rays import reach_of, trace_rays
from .sky import irradiance

#: rays per block of image rows
BLOCK_RAYS = 1 << 17


@dataclass(frozen=True)
class Surface:
    """What the renders need of a design: heights (ny, nx) mm above the base, bar colours
    (ny, nx, 3) sRGB, side segments (design.Segment), the grid, and whether it repeats."""

    grid: Grid
    heights: np.ndarray
    colors: np.ndarray
    segments: tuple = ()
    periodic: bool = False


def hits_of(surface: Surface, rays: RaySet, h_max: float) -> Hits:
    """What every ray meets first, with the hit points' plate coordinates."""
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


def shade_rays(surface: Surface, rays: RaySet, lit: bool, h_max: float) -> np.ndarray:
    """Seen colour (N, 3) sRGB of every ray: flat, or lit by the overcast sky."""
    hits = hits_of(surface, rays, h_max)
    rgb = shade(hits, surface.colors, surface.segments)
    if not lit:
        return rgb
    e = irradiance(surface.heights, surface.grid, hits.x, hits.y, hits.z, hits.face,
                   surface.periodic)
    return srgb_encode(srgb_decode(rgb) * e[:, None])


def render_rays(surface: Surface, azimuth: float, elevation: float, height: int, width: int,
                s: int, distance_mm: float = math.inf, lit: bool = False,
                rng: np.random.Generator | None = None, shift: tuple[float, float] | None = None,
                ) -> np.ndarray:
    """Image (height, width, 3) sRGB: each pixel the mean of its s x s rays' seen colours
    (jittered by ``rng``, else on the lattice of viewing.sample_rays moved by ``shift``)."""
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


def figure_images(surface: Surface, azimuth: float, elevation: float, height: int, width: int,
                  s: int, figure: str, viewing: Viewing, rng: np.random.Generator | None = None
                  ) -> list[np.ndarray]:
    """The render(s) of one figure: one image, four for the cone."""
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
