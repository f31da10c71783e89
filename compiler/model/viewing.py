"""What a person sees (../shared/viewing.md): the viewing model and the rays of each figure.

Four figures per view, all on the view's plate-anchored pixel grid (geometry.md):

- ``ideal``: orthographic along (az, el), unlit, each pixel the area average over its cell;
- ``cone``: the same at (az +- delta, el) and (az, el +- delta) (el clamped to [1, 90]);
- ``persp``: a near eye at E = c + D d(az, el), c the anchor-plane centre: pixel (i, j) shows
  the first surface on the line from E through its anchor point;
- ``lit``: persp, the surfaces lit by a uniform overcast sky (render/sky.py), in linear light.

This module is the record (Viewing) and its pure helpers (cone_directions, is_infinite,
sky_directions, IDEAL); the rays of a figure are render/sampling.py's (RaySet, sample_rays).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

FIGURES = ("ideal", "cone", "persp", "lit")
LIGHTS = ("overcast", "none")
#: viewing.md's defaults
DEFAULT_CONE_DEG = 5.0
DEFAULT_DISTANCE_MM = 350.0


@dataclass(frozen=True)
class Viewing:
    """The viewing model of a spec (``viewing:``), viewing.md's defaults.

    Attributes
    ----------
    cone_deg : float, half-angle delta of the cone figure, degrees (0 = none).
    distance_mm : float, eye distance D of persp and lit (math.inf = the ideal viewer's
        orthographic rays).
    light : "overcast" or "none" (lit is then persp, unlit).
    """

    cone_deg: float = DEFAULT_CONE_DEG
    distance_mm: float = DEFAULT_DISTANCE_MM
    light: str = "overcast"

    @property
    def ideal(self) -> bool:
        """The paper's viewer: no cone, no near eye, no light."""
        return self.cone_deg == 0 and math.isinf(self.distance_mm) and self.light == "none"

    @property
    def near(self) -> bool:
        """Whether persp and lit have a near eye (a finite ``distance_mm``)."""
        return not math.isinf(self.distance_mm)

    def to_dict(self) -> dict:
        """JSON-able (inf as the string "inf"): what design.json's ``spec.viewing`` holds."""
        d = self.distance_mm
        return {"cone_deg": self.cone_deg, "distance_mm": "inf" if math.isinf(d) else d,
                "light": self.light}

    @staticmethod
    def from_dict(d: Mapping[str, Any] | None) -> Viewing:
        """Inverse of ``to_dict``; missing keys (or no dict) take viewing.md's defaults.

        The one reader of the dict form (design.json, the emitters, the viewer).  It does not
        validate: user input is checked by the spec reader, which builds a Viewing itself.
        """
        d = d or {}
        dist = d.get("distance_mm", DEFAULT_DISTANCE_MM)
        return Viewing(cone_deg=float(d.get("cone_deg", DEFAULT_CONE_DEG)),
                       distance_mm=math.inf if is_infinite(dist) else float(dist),
                       light=str(d.get("light", "overcast")))


def is_infinite(value: Any) -> bool:
    """Whether a distance as written (the string "inf", or a float) means the ideal viewer's
    infinitely far eye: the one rule for ``viewing.distance_mm`` text."""
    if isinstance(value, str):
        return value == "inf"
    return isinstance(value, float) and math.isinf(value) and value > 0


#: directions of the overcast sky's quadrature (render/sky.py's irradiance, POV-Ray's lights)
SKY_N = 48


def sky_directions(n: int = SKY_N) -> tuple[np.ndarray, np.ndarray]:
    """(directions (n, 3) unit vectors over the upper hemisphere, weights (n,)): equal solid
    angle, weights such that an unoccluded top face receives exactly 1."""
    k = np.arange(n) + 0.5
    z = 1.0 - k / n
    phi = k * np.pi * (3.0 - np.sqrt(5.0))
    r = np.sqrt(1.0 - z * z)
    dirs = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    return dirs, np.full(n, 1.0 / float(np.sum(z)))


#: the paper's viewer: orthographic, exactly on the direction, unlit
IDEAL = Viewing(cone_deg=0.0, distance_mm=math.inf, light="none")


def cone_directions(azimuth: float, elevation: float, delta: float) -> list[tuple[float, float]]:
    """The four directions of the cone figure: (az +- delta, el), (az, el +- delta), el in [1, 90]."""
    clamp = lambda e: min(max(e, 1.0), 90.0)  # noqa: E731
    return [((azimuth + delta) % 360.0, elevation), ((azimuth - delta) % 360.0, elevation),
            (azimuth, clamp(elevation + delta)), (azimuth, clamp(elevation - delta))]
