"""The compiled design: what every emitter, validator and report reads.

A Design is frozen; its JSON form is canonical (sorted keys, fixed float format, no
timestamps) so that the same spec and seed give byte-identical ``design.json``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np

from .bands import BandRules, Bands, check_bands
from .geometry import FACE_NAMES, Grid
from .problem import View
from .viewing import Viewing


@dataclass(frozen=True)
class Segment:
    """A coloured vertical segment of one side face of one bar.

    Attributes
    ----------
    r, c : int, the bar.
    face : int, one of geometry.FACE_PX, FACE_NX, FACE_PY, FACE_NY.
    z0, z1 : float, mm above the anchor plane (0 <= z0 < z1 <= heights[r, c]).
    color : tuple of 3 floats, sRGB in [0, 1].
    palette_index : int, index into Design.palette, or -1 for full colour.
    """

    r: int
    c: int
    face: int
    z0: float
    z1: float
    color: tuple[float, float, float]
    palette_index: int = -1


@dataclass(frozen=True, eq=False)
class Caps:
    """The caps over a design's bars (issue 22; model/caps.py draws them).

    Attributes
    ----------
    shape : "ridges" (two faces per bar meeting at a ridge over its centre line).
    axis : "x" or "y", the direction the ridges run.
    heights : ndarray of shape (ny, nx), float64, mm of each ridge above its bar's top
        (``Design.heights``); 0 is a flat bar.
    colors : ndarray of shape (ny, nx, 2, 3), float64, sRGB of the two cap faces (face 0 looks
        towards the axis' low side: -y for axis x, -x for axis y).
    """

    shape: str
    axis: str
    heights: np.ndarray
    colors: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        """design.json's ``caps``."""
        return {"shape": self.shape, "axis": self.axis, "heights_mm": _r(self.heights),
                "colors": _r(self.colors)}

    @staticmethod
    def from_dict(d: dict[str, Any]) -> Caps:
        """Inverse of to_dict."""
        return Caps(str(d["shape"]), str(d["axis"]), np.asarray(d["heights_mm"], np.float64),
                    np.asarray(d["colors"], np.float64))


@dataclass(frozen=True)
class Design:
    """A coloured heightfield of bars on a base plate (geometry.md frame).

    Attributes
    ----------
    name : str, [a-z0-9_-]+ (validated by the spec loader).
    grid : Grid, plate size, bar counts and base thickness.
    heights : ndarray of shape (ny, nx), float64, mm above the base (>= h_min > 0).
    colors : ndarray of shape (ny, nx, 3), float64, sRGB in [0, 1]; the colour of the bar's
        top and of every side face not covered by a segment.
    segments : tuple of Segment, side-face colour segments (may be empty).
    palette : tuple of "#rrggbb" or None (full colour).
    palette_index : ndarray of shape (ny, nx), int64, or None; index of each bar's colour.
    base_color : tuple of 3 floats, sRGB colour of the base plate.
    views : tuple of View.
    spec : dict, the resolved spec it came from (JSON-able).
    seed : int.
    metrics : dict, JSON-able.
    bands : bands.Bands or None: with ``printer.process: fdm`` every bar is a stack of
        filament bands (the printable model); ``segments``, ``colors`` and
        ``palette_index`` are then derived from them (``banded``): a band's filament on its
        four sides, the top band's filament on the top (seen through it with
        translucency).
    caps : Caps or None: the bars' caps (``surface.shape: ridges``); None for flat bars (and
        then design.json has no ``caps`` key, so bars designs keep their bytes).
    """

    name: str
    grid: Grid
    heights: np.ndarray
    colors: np.ndarray
    views: tuple[View, ...] = ()
    segments: tuple[Segment, ...] = ()
    palette: tuple[str, ...] | None = None
    palette_index: np.ndarray | None = None
    base_color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    spec: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    metrics: dict[str, Any] = field(default_factory=dict)
    bands: Bands | None = None
    caps: Caps | None = None

    @property
    def w(self) -> float:
        """Bar width in mm."""
        return self.grid.w

    @cached_property
    def viewing(self) -> Viewing:
        """The viewing model the design is measured under (``spec["viewing"]``, viewing.md's
        defaults when absent): read once, by ``Viewing.from_dict``."""
        return Viewing.from_dict(self.spec.get("viewing") if isinstance(self.spec, dict) else None)

    @cached_property
    def band_rules(self) -> BandRules | None:
        """The printer's band rules (``spec["printer"]``), or None when the design is not
        printed in bands: read once, by ``BandRules.from_dict``."""
        return BandRules.from_dict(self.spec.get("printer") if isinstance(self.spec, dict) else None)

    def quantized(self, h_min: float, h_max: float, layer_mm: float | None = None) -> Design:
        """``quantize(self, ...)``: heights, segments and colours only (bands untouched;
        ``compiler.fdm.project.printable`` also bands a design)."""
        return quantize(self, h_min, h_max, layer_mm)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict (floats rounded to 1e-9 so the text is stable)."""
        from .. import __version__

        g = self.grid
        d: dict[str, Any] = {
            "format": "parallax-design/1",
            "name": self.name,
            "size_mm": [g.size_x, g.size_y],
            "bars": [g.nx, g.ny],
            "bar_width_mm": g.w,
            "base_mm": g.base,
            "heights_mm": _r(self.heights),
            "colors": _r(self.colors),
            "base_color": _r(np.asarray(self.base_color)),
            "views": [
                {"name": v.name, "azimuth": v.azimuth, "elevation": v.elevation, "weight": v.weight}
                for v in self.views
            ],
            "segments": [
                {
                    "bar": [s.r, s.c],
                    "face": FACE_NAMES[s.face],
                    "z_mm": _r(np.asarray([s.z0, s.z1])),
                    "color": _r(np.asarray(s.color)),
                    "palette_index": s.palette_index,
                }
                for s in self.segments
            ],
            "palette": list(self.palette) if self.palette is not None else None,
            "palette_index": (
                self.palette_index.astype(int).tolist() if self.palette_index is not None else None
            ),
            "spec": self.spec,
            "seed": self.seed,
            "versions": {"parallax": __version__, "numpy": np.__version__},
            "metrics": self.metrics,
        }
        if self.bands is not None:
            d["bands"] = self.bands.to_list()
        if self.caps is not None:
            d["caps"] = self.caps.to_dict()
        return d

    def to_json(self) -> str:
        """Canonical JSON text."""
        return canonical_json(self.to_dict())

    @staticmethod
    def from_dict(d: dict[str, Any]) -> Design:
        """Inverse of to_dict."""
        nx, ny = d["bars"]
        grid = Grid(float(d["size_mm"][0]), float(d["size_mm"][1]), int(nx), int(ny), float(d["base_mm"]))
        segs = tuple(
            Segment(
                int(s["bar"][0]), int(s["bar"][1]), FACE_NAMES.index(s["face"]),
                float(s["z_mm"][0]), float(s["z_mm"][1]), tuple(s["color"]), int(s["palette_index"]),
            )
            for s in d.get("segments", [])
        )
        pidx = d.get("palette_index")
        bands = d.get("bands")
        return Design(
            name=d["name"],
            grid=grid,
            heights=np.asarray(d["heights_mm"], dtype=np.float64),
            colors=np.asarray(d["colors"], dtype=np.float64),
            views=tuple(View(v["name"], v["azimuth"], v["elevation"], v.get("weight", 1.0))
                        for v in d.get("views", [])),
            segments=segs,
            palette=tuple(d["palette"]) if d.get("palette") else None,
            palette_index=np.asarray(pidx, dtype=np.int64) if pidx is not None else None,
            base_color=tuple(d.get("base_color", (1.0, 1.0, 1.0))),
            spec=d.get("spec", {}),
            seed=int(d.get("seed", 0)),
            metrics=d.get("metrics", {}),
            bands=Bands.from_lists((int(ny), int(nx)), bands) if bands is not None else None,
            caps=Caps.from_dict(d["caps"]) if d.get("caps") is not None else None,
        )

    @staticmethod
    def from_json(text: str) -> Design:
        """Parse design.json text."""
        return Design.from_dict(json.loads(text))


def _r(a: np.ndarray) -> Any:
    return np.round(np.asarray(a, dtype=np.float64), 9).tolist()


def canonical_json(obj: Any) -> str:
    """Deterministic JSON: sorted keys, compact separators, trailing newline."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False) + "\n"


def check_design(d: Design, h_min: float | None = None, h_max: float | None = None) -> None:
    """Internal invariants of a design (raises AssertionError)."""
    g = d.grid
    assert d.heights.shape == g.shape, f"heights {d.heights.shape}, expected {g.shape}"
    assert d.colors.shape == (*g.shape, 3), f"colors {d.colors.shape}"
    assert np.all(np.isfinite(d.heights)) and np.all(d.heights > 0), "heights must be finite, > 0"
    assert np.all((d.colors >= 0) & (d.colors <= 1)), "colours must be in [0, 1]"
    if h_min is not None:
        assert d.heights.min() >= h_min - 1e-9, f"min height {d.heights.min()} < {h_min}"
    if h_max is not None:
        assert d.heights.max() <= h_max + 1e-9, f"max height {d.heights.max()} > {h_max}"
    if d.caps is not None:
        cap = d.caps
        assert cap.shape == "ridges" and cap.axis in ("x", "y"), f"caps {cap.shape} {cap.axis}"
        assert cap.heights.shape == g.shape and np.all(np.isfinite(cap.heights)), "cap heights"
        assert np.all(cap.heights >= 0), "cap heights must be >= 0"
        assert cap.colors.shape == (*g.shape, 2, 3), f"cap colours {cap.colors.shape}"
        assert np.all((cap.colors >= 0) & (cap.colors <= 1)), "cap colours must be in [0, 1]"
    if d.bands is not None:
        assert d.palette is not None, "bands need a palette"
        check_bands(d.bands, d.heights, d.palette_index, len(d.palette), d.band_rules)


#: heights and segment bounds are kept to this grid (mm) when the printer has no layer height:
#: a tenth of a micron, far below any printer, far above the optimiser's rounding noise
HEIGHT_QUANTUM_MM = 1e-4


def height_quantum(h_min: float, h_max: float, layer_mm: float | None = None
                   ) -> tuple[float, float, float]:
    """(quantum, lowest, highest) height of ``quantize``: multiples of ``layer_mm`` inside
    [h_min, h_max] when the printer has layers and one lies there, else HEIGHT_QUANTUM_MM."""
    if layer_mm:
        k0, k1 = math.ceil(h_min / layer_mm - 1e-9), math.floor(h_max / layer_mm + 1e-9)
        if k0 <= k1:
            return layer_mm, k0 * layer_mm, k1 * layer_mm
    return HEIGHT_QUANTUM_MM, h_min, h_max


def quantize(d: Design, h_min: float, h_max: float, layer_mm: float | None = None) -> Design:
    """``d``'s heights, segments and colours on a printer's grids, so that equal designs have
    equal bytes.

    Heights and segment bounds go to multiples of ``layer_mm`` (when given, and when a layer
    lies in [h_min, h_max]) or of HEIGHT_QUANTUM_MM, then into [h_min, h_max]; colours go to
    8-bit sRGB (round(c * 255) / 255, which leaves palette colours, themselves k / 255, as
    they are).  The optimiser's last-bit differences between BLAS kernels (issue 18) vanish
    unless a value sits on a rounding boundary.  Segments that would become empty are dropped.
    Bands are left as they are: ``compiler.fdm.project.printable`` is quantize and the bands
    (what a build does).

    Parameters
    ----------
    d : Design.
    h_min, h_max : float, mm, the spec's height range (heights stay inside it).
    layer_mm : float or None, the printer's layer height.
    """
    q, lo, hi = height_quantum(h_min, h_max, layer_mm)

    def grid(z: np.ndarray) -> np.ndarray:
        return np.round(np.asarray(z, np.float64) / q) * q

    heights = np.clip(grid(d.heights), lo, hi)
    segments = []
    for s in d.segments:
        top = float(heights[s.r, s.c])
        z0, z1 = (min(float(v), top) for v in grid(np.array([s.z0, s.z1])))
        if z1 > z0:
            segments.append(replace(s, z0=max(z0, 0.0), z1=z1, color=_rgb8(s.color)))
    caps = d.caps
    if caps is not None:  # cap heights on the height grid, cap colours in 8 bits like the bars'
        caps = replace(caps, heights=np.maximum(grid(caps.heights), 0.0),
                       colors=np.round(np.asarray(caps.colors) * 255.0) / 255.0)
    return replace(d, heights=heights, colors=np.round(np.asarray(d.colors) * 255.0) / 255.0,
                   segments=tuple(segments), caps=caps)


def _rgb8(c: tuple[float, float, float]) -> tuple[float, float, float]:
    r, g, b = (round(float(v) * 255.0) / 255.0 for v in c)
    return (r, g, b)
