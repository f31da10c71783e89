"""viewing.md's figures of a capped surface (issue 22), rendered by render/capped.py.

``capped_figure_images`` has the signature of render.figures.figure_images, so build.metrics'
``figures_of`` scores a capped design exactly as it scores bars (same figures, samples and
seeds).  Its lit figure shades each hit by the sky's irradiance of its face's normal from
render/capsky.py, with self-occlusion; ``LIT_MODEL`` says which model that is (metrics.json records it).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..model.viewing import Viewing, cone_directions
from .capped import render_capped
from .capsky import lit_occluded

#: the lit figure's sky model (render/capsky.py)
LIT_MODEL = "overcast sky per face normal with self-occlusion (render/capsky.lit_occluded: shadow rays)"


def capped_figure_images(surface: Any, azimuth: float, elevation: float, height: int, width: int,
                         s: int, figure: str, viewing: Viewing, rng: np.random.Generator | None = None
                         ) -> list[np.ndarray]:
    """The render(s) of one figure of a capped surface: one image, four for the cone."""
    if figure == "ideal":
        return [render_capped(surface, azimuth, elevation, height, width, s, rng=rng)]
    if figure == "cone":
        return [render_capped(surface, a, e, height, width, s, rng=rng)
                for a, e in cone_directions(azimuth, elevation, viewing.cone_deg)]
    if figure == "persp":
        return [render_capped(surface, azimuth, elevation, height, width, s, viewing.distance_mm,
                              rng=rng)]
    if figure == "lit":
        lit = lit_occluded if viewing.light == "overcast" else None
        return [render_capped(surface, azimuth, elevation, height, width, s, viewing.distance_mm,
                              rng=rng, lit=lit)]
    raise ValueError(f"unknown figure {figure!r}")
