"""The compiled design: what every emitter, validator and report reads.

A Design is frozen; its JSON form is canonical (sorted keys, fixed float format, no
timestamps) so that the same spec and seed give byte-identical ``design.json``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..fdm.bands import (
    SIDE_FACES,
    BandRules,
    Bands,
    bands_of_runs,
    check_bands,
    layer_counts,
    merged,
    optimal_bands,
    seen_top_colors,
    side_votes,
)
from .geometry import FACE_NAMES, Grid
from .problem import View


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

    @property
    def w(self) -> float:
        """Bar width in mm."""
        return self.grid.w

    def quantized(self, h_min: float, h_max: float, layer_mm: float | None = None) -> Design:
        """This design kept to what a printer can make (``quantize``)."""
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
    if d.bands is not None:
        assert d.palette is not None, "bands need a palette"
        check_bands(d.bands, d.heights, d.palette_index, len(d.palette),
                    BandRules.of_spec(d.spec))


#: heights and segment bounds are kept to this grid (mm) when the printer has no layer height:
#: a tenth of a micron, far below any printer, far above the optimiser's rounding noise
HEIGHT_QUANTUM_MM = 1e-4


def quantize(d: Design, h_min: float, h_max: float, layer_mm: float | None = None) -> Design:
    """``d`` kept to what a printer can make, so that equal designs have equal bytes.

    Heights and segment bounds go to multiples of ``layer_mm`` (when given, and when a layer
    lies in [h_min, h_max]) or of HEIGHT_QUANTUM_MM, then into [h_min, h_max]; colours go to
    8-bit sRGB (round(c * 255) / 255, which leaves palette colours, themselves k / 255, as
    they are).  The optimiser's last-bit differences between BLAS kernels (issue 18) vanish
    unless a value sits on a rounding boundary.  Segments that would become empty are dropped.

    Parameters
    ----------
    d : Design.
    h_min, h_max : float, mm, the spec's height range (heights stay inside it).
    layer_mm : float or None, the printer's layer height.
    """
    q = HEIGHT_QUANTUM_MM
    lo, hi = h_min, h_max
    if layer_mm:
        k0, k1 = math.ceil(h_min / layer_mm - 1e-9), math.floor(h_max / layer_mm + 1e-9)
        if k0 <= k1:
            q, lo, hi = layer_mm, k0 * layer_mm, k1 * layer_mm

    def grid(z: np.ndarray) -> np.ndarray:
        return np.round(np.asarray(z, np.float64) / q) * q

    heights = np.clip(grid(d.heights), lo, hi)
    segments = []
    for s in d.segments:
        top = float(heights[s.r, s.c])
        z0, z1 = (min(float(v), top) for v in grid(np.array([s.z0, s.z1])))
        if z1 > z0:
            segments.append(replace(s, z0=max(z0, 0.0), z1=z1, color=_rgb8(s.color)))
    out = replace(d, heights=heights, colors=np.round(np.asarray(d.colors) * 255.0) / 255.0,
                  segments=tuple(segments))
    if d.bands is not None:
        out = replace(out, bands=_fit_bands(d.bands, heights, grid))
    rules = BandRules.of_spec(d.spec)
    if rules is not None and d.palette and (out.bands is not None or d.palette_index is not None):
        out = banded(out, rules)
    return out


def _fit_bands(bands: Bands, heights: np.ndarray, grid: Any) -> Bands:
    """Bands snapped to the height grid of ``quantize`` and cut at the (quantised) bar tops."""
    top = grid(bands.top)
    last = np.zeros(bands.n_bands, bool)
    last[bands.start[1:] - 1] = True
    hb = np.asarray(heights, np.float64).reshape(-1)[bands.bar]
    top = np.where(last, hb, np.minimum(top, hb))
    keep = last | (top > 0)
    bottom = np.zeros_like(top)
    # drop bands that became empty: their top is not above the kept band below
    for _ in range(2):
        start = np.concatenate([[0], np.cumsum(np.bincount(bands.bar[keep],
                                                           minlength=len(bands.start) - 1))])
        t, b = top[keep], np.zeros(int(keep.sum()))
        b[1:] = t[:-1]
        b[start[:-1][np.diff(start) > 0]] = 0.0
        bottom = np.zeros_like(top)
        bottom[keep] = b
        keep = keep & (last | (top > bottom))
    start = np.concatenate([[0], np.cumsum(np.bincount(bands.bar[keep],
                                                       minlength=len(bands.start) - 1))])
    return merged(bands.shape, start, top[keep], bands.index[keep])


def nearest_index(palette_rgb: np.ndarray, rgb: Any) -> np.ndarray:
    """Index of the palette colour nearest each colour of ``rgb`` (..., 3)."""
    pal = np.asarray(palette_rgb, np.float64)
    c = np.asarray(rgb, np.float64)
    return np.argmin(((c[..., None, :] - pal) ** 2).sum(axis=-1), axis=-1).astype(np.int64)


def banded(d: Design, rules: BandRules) -> Design:
    """``d`` printed as stacks of filament bands (bands.py), with its side segments, top
    colours and top palette indices derived from the bands.

    A design that has no bands yet (the optimiser made side segments) is projected
    deterministically: per bar and layer, the filament nearest in colour to what the sides
    show there (the squared colour distance summed over the sides a view sees: the
    filament most of them show when they agree), banded into runs of at least
    ``min_band_layers`` layers with the top band in the top colour (``project_bands``).
    With ``palette_max``, filaments are dropped one at a time (the one whose loss costs
    the projection least; faces then take the nearest remaining filament) until at most
    that many are used, the base's filament always among them.

    Parameters
    ----------
    d : Design with a palette, heights on the layer grid.
    rules : BandRules.
    """
    from .color import hex_to_rgb

    assert d.palette, "bands need a palette"
    pal = np.array([hex_to_rgb(p) for p in d.palette])
    base_k = int(nearest_index(pal, d.base_color))
    bands = d.bands if d.bands is not None else project_bands(d, rules, pal, base_k)
    top = bands.top_index()
    colors = pal[top]
    if rules.translucency and rules.td_mm is not None:
        colors = np.round(seen_top_colors(bands, pal, np.asarray(rules.td_mm), base_k)
                          * 255.0) / 255.0
    return replace(d, bands=bands, colors=colors, palette_index=top,
                   segments=band_segments(bands, pal, colors))


def band_segments(bands: Bands, palette_rgb: np.ndarray, colors: np.ndarray
                  ) -> tuple[Segment, ...]:
    """The side segments that colour a banded design for every reader of segments (the
    exact renderer, POV-Ray, SCAD, STEP, the full-colour mesh): each band on the four
    sides, except a top band whose filament is the bar's colour (the sides show it already)."""
    pal = np.asarray(palette_rgb, np.float64)
    nx = bands.shape[1]
    flat = np.asarray(colors, np.float64).reshape(-1, 3)
    bar = bands.bar
    own = np.all(np.abs(pal[bands.index] - flat[bar]) <= 1e-12, axis=1)
    need = ~(bands.is_top & own)
    segs = []
    bottom = bands.bottom
    for b in np.flatnonzero(need).tolist():
        r, c = divmod(int(bar[b]), nx)
        k = int(bands.index[b])
        rgb = (float(pal[k, 0]), float(pal[k, 1]), float(pal[k, 2]))
        z0, z1 = float(bottom[b]), float(bands.top[b])
        segs += [Segment(r, c, f, z0, z1, rgb, k) for f in SIDE_FACES]
    return tuple(segs)


def project_bands(d: Design, rules: BandRules, palette_rgb: np.ndarray, base_k: int) -> Bands:
    """The deterministic projection of a segment design onto bands (see ``banded``)."""
    g = d.grid
    ny, nx = g.shape
    n = ny * nx
    pal = np.asarray(palette_rgb, np.float64)
    layers = layer_counts(d.heights, rules.layer_mm).reshape(-1)
    top_k = (np.asarray(d.palette_index, np.int64).reshape(-1) if d.palette_index is not None
             else nearest_index(pal, np.asarray(d.colors).reshape(-1, 3)))
    segs = d.segments
    sbar = np.array([s.r * nx + s.c for s in segs], np.int64)
    sface = np.array([s.face for s in segs], np.int64)
    sz = np.array([[s.z0, s.z1] for s in segs], np.float64).reshape(-1, 2)
    sk = np.array([s.palette_index if s.palette_index >= 0 else
                   int(nearest_index(pal, s.color)) for s in segs], np.int64)
    order = np.argsort(sbar, kind="stable")
    sbar, sface, sz, sk = sbar[order], sface[order], sz[order], sk[order]
    top_w = g.w / rules.layer_mm  # a top counts as much as that many face-layers (its area)
    # a filament's cost where the sides show others: their squared colour distance
    dist2 = ((pal[:, None, :] - pal[None, :, :]) ** 2).sum(axis=2)

    def solve(allowed: np.ndarray | None) -> tuple[list, float]:
        runs: list = []
        total = 0.0
        for a in range(0, n, 4096):
            b = min(n, a + 4096)
            depth = int(layers[a:b].max())
            i0, i1 = np.searchsorted(sbar, [a, b])
            votes = side_votes(b - a, depth, rules.layer_mm, len(pal), top_k[a:b],
                               sbar[i0:i1] - a, sface[i0:i1], sz[i0:i1, 0], sz[i0:i1, 1],
                               sk[i0:i1])
            top_cost = top_w * dist2[top_k[a:b]]
            r, cost = optimal_bands(votes @ dist2, layers[a:b], rules.min_band_layers,
                                    top_cost=top_cost, top=top_k[a:b] if allowed is None else None,
                                    allowed=allowed)
            runs += r
            total += float(cost.sum())
        return runs, total

    runs, _ = solve(None)
    used = sorted({k for bar in runs for _, k in bar} | {base_k})
    k_max = rules.palette_max
    if k_max is not None and len(used) > k_max:
        allowed = np.zeros(len(pal), bool)
        allowed[used] = True
        while int(allowed.sum()) > k_max:
            trials = []
            for c in np.flatnonzero(allowed).tolist():
                if c == base_k:
                    continue
                a2 = allowed.copy()
                a2[c] = False
                trials.append((solve(a2)[1], c))
            allowed[min(trials)[1]] = False
        runs, _ = solve(allowed)
    return bands_of_runs((ny, nx), runs, d.heights, rules.layer_mm)


def _rgb8(c: tuple[float, float, float]) -> tuple[float, float, float]:
    r, g, b = (round(float(v) * 255.0) / 255.0 for v in c)
    return (r, g, b)
