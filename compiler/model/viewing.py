"""What a person sees (../shared/viewing.md): the viewing model and the rays of each figure.

Four figures per view, all on the view's plate-anchored pixel grid (geometry.md):

- ``ideal``: orthographic along (az, el), unlit, each pixel the area average over its cell;
- ``cone``: the same at (az +- delta, el) and (az, el +- delta) (el clamped to [1, 90]);
- ``persp``: a near eye at E = c + D d(az, el), c the anchor-plane centre: pixel (i, j) shows
  the first surface on the line from E through its anchor point;
- ``lit``: persp, the surfaces lit by a uniform overcast sky (render/sky.py), in linear light.

``sample_rays`` makes the rays of one figure: anchors stratified s x s per pixel cell, either on
the fixed lattice (``jitter=None``) or jittered inside each stratum by a Generator, and a
direction per ray (one for orthographic views, towards the eye for ``persp`` / ``lit``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .geometry import Grid, horizontal_dir, pixel_anchors, tan_elevation, view_dir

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


@dataclass(frozen=True)
class RaySet:
    """Sample rays of one figure of one view: s x s per pixel, pixel-major (ray n belongs to
    pixel n // s^2), each anchored on the anchor plane and rising towards the viewer.

    px, py : (N,) anchor points, mm.  ux, uy : (N,) unit horizontal direction towards the
    viewer.  tan_el : (N,) rise per horizontal mm (inf: straight up).
    """

    height: int
    width: int
    s: int
    px: np.ndarray
    py: np.ndarray
    ux: np.ndarray
    uy: np.ndarray
    tan_el: np.ndarray

    @property
    def n_rays(self) -> int:
        """Number of rays N = height * width * s * s."""
        return int(self.px.size)


def jittered_anchors(grid: Grid, height: int, width: int, s: int, rng: np.random.Generator,
                     rows: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Stratified jittered anchors, shape (height, width, s, s) each: sub-cell (a, b) of pixel
    (i, j) holds one uniform draw inside it (pixel_anchors' layout, random offsets)."""
    i0, i1 = (0, height) if rows is None else rows
    n = i1 - i0
    jx = rng.random((n, width, s, s))
    jy = rng.random((n, width, s, s))
    jj = np.arange(width)[None, :, None, None] + (np.arange(s)[None, None, None, :] + jx) / s
    ii = np.arange(i0, i1)[:, None, None, None] + (np.arange(s)[None, None, :, None] + jy) / s
    return jj * (grid.size_x / width), grid.size_y - ii * (grid.size_y / height)


def sample_rays(grid: Grid, azimuth: float, elevation: float, height: int, width: int, s: int,
                distance_mm: float = math.inf, rng: np.random.Generator | None = None,
                rows: tuple[int, int] | None = None, shift: tuple[float, float] | None = None,
                centre: tuple[float, float] | None = None) -> RaySet:
    """The rays of a view: orthographic along (azimuth, elevation) when ``distance_mm`` is inf,
    else from the anchors towards the eye E = c + D d(azimuth, elevation).

    ``rng`` jitters the anchors inside their strata (a fresh, unbiased area estimate per
    draw); without it the anchors are geometry.pixel_anchors' fixed lattice (moved by
    ``shift`` sub-cells).  ``rows`` gives only image rows i0..i1-1 (the result has height
    i1 - i0).  ``centre`` is the anchor-plane centre c of the eye in this grid's frame (mm;
    default the grid's own centre: a tile of a plate keeps the plate's eye).
    """
    if rng is None:
        ax, ay = pixel_anchors(grid, height, width, s, shift, rows)
    else:
        ax, ay = jittered_anchors(grid, height, width, s, rng, rows)
    if rows is not None:
        height = rows[1] - rows[0]
    px, py = ax.ravel(), ay.ravel()
    n = px.size
    if math.isinf(distance_mm):
        ux, uy = horizontal_dir(azimuth)
        return RaySet(height, width, s, px, py, np.full(n, ux), np.full(n, uy),
                      np.full(n, tan_elevation(elevation)))
    d = view_dir(azimuth, elevation)
    cx, cy = (0.5 * grid.size_x, 0.5 * grid.size_y) if centre is None else centre
    ex = cx + distance_mm * d[0]
    ey = cy + distance_mm * d[1]
    ez = distance_mm * d[2]  # above the anchor plane
    vx, vy = ex - px, ey - py
    run = np.hypot(vx, vy)
    vertical = run < 1e-9 * max(grid.size_x, grid.size_y)
    safe = np.where(vertical, 1.0, run)
    ux = np.where(vertical, 0.0, vx / safe)
    uy = np.where(vertical, 0.0, vy / safe)
    tan_el = np.where(vertical, np.inf, ez / safe)
    return RaySet(height, width, s, px, py, ux, uy, tan_el)
