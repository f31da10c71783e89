"""Bars as stacks of filament bands: the printable model of a multi-filament FDM print.

With ``printer.process: fdm`` (the default with a palette) a bar is a stack of horizontal
bands, each a whole number of layers of one filament: the band's filament is the bar's
colour on all four sides at those heights and the top band's filament is the top colour.
That is what a filament changer prints (one colour change per band boundary in a column),
so the design that is scored, the mesh and the print are the same thing.

Everything here works on arrays (no Design: ``design.py`` imports this module):

* ``BandRules``: the printer's rules (layer grid, first layer, nozzle, thinnest band,
  translucency), read from a resolved spec (``BandRules.of_spec``);
* ``Bands``: the bands of a grid of bars, one run of bands per bar (CSR layout);
* ``optimal_bands``: given a cost per (bar, layer, filament), the cheapest valid banding
  (bands of at least ``min_band_layers`` layers, adjacent bands of different filaments, the
  top band's filament fixed or chosen) by dynamic programming, exactly;
* ``side_votes``: the cost of the deterministic projection of side-segment colours onto
  bands (per bar and layer, the filament the four sides show most);
* ``seen_top_colors``: the Beer-Lambert blend of a thin top band over the band beneath;
* ``slot_order``: which filament goes in which changer slot.

Heights are mm above the anchor plane (geometry.md), z = 0 at the base plate's top.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..model.color import srgb_decode, srgb_encode
from ..model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY

#: the four side faces a band colours
SIDE_FACES = (FACE_PX, FACE_NX, FACE_PY, FACE_NY)
#: fraction of light a band passes over one transmission distance, one way (docs/outputs-fdm.md)
TD_TRANSMITTANCE = 0.1


@dataclass(frozen=True)
class BandRules:
    """What a multi-filament FDM printer can make (spec ``printer:``, resolved).

    Attributes
    ----------
    layer_mm : float, layer height; band edges and bar heights are multiples of it above
        the anchor plane.
    first_layer_mm : float, the first layer's height (the base is first_layer_mm plus whole
        layers, so that the anchor plane lies on the printer's layer grid).
    nozzle_mm : float, nozzle diameter; a bar is at least two nozzle widths wide.
    min_band_layers : int >= 1, the thinnest band in layers (a bar shorter than that is one
        band).
    palette_max : int or None, at most this many filaments are used (``palette: {from: FILE,
        max: K}``).
    translucency : bool, tops are seen through the top band (``seen_top_colors``).
    td_mm : tuple of float (one per palette entry) or None, transmission distances.
    purge_mm3 : float, filament purged per colour change (print.md's estimate).
    changes : "tool" (a filament changer: every bar its own bands) or "layer" (one filament
        per layer over the whole plate: ``per_layer``, a single-extruder print).
    """

    layer_mm: float = 0.2
    first_layer_mm: float = 0.2
    nozzle_mm: float = 0.4
    min_band_layers: int = 2
    palette_max: int | None = None
    translucency: bool = False
    td_mm: tuple[float, ...] | None = None
    purge_mm3: float = 70.0
    changes: str = "tool"

    @property
    def per_layer(self) -> bool:
        """One filament per layer over the plate (``printer.changes: layer``)."""
        return self.changes == "layer"

    @property
    def min_band_mm(self) -> float:
        """Thinnest band, mm."""
        return self.min_band_layers * self.layer_mm

    @staticmethod
    def of_spec(spec: Mapping[str, Any] | None) -> BandRules | None:
        """The rules of a resolved spec (``Spec.to_dict()``, as design.json keeps it), or
        None when the design is not printed in bands (full colour, or ``process: polyjet``)."""
        return BandRules.from_dict((spec or {}).get("printer"))

    @staticmethod
    def from_dict(printer: Mapping[str, Any] | None) -> BandRules | None:
        """The rules of a resolved ``printer:`` dict (``Spec.to_dict()["printer"]``), or None
        when it does not print in bands; the one reader of that dict form."""
        printer = printer or {}
        if printer.get("process") != "fdm" or not printer.get("palette"):
            return None
        td = printer.get("td_mm")
        return BandRules(
            layer_mm=float(printer.get("layer_mm") or 0.2),
            first_layer_mm=float(printer.get("first_layer_mm", 0.2)),
            nozzle_mm=float(printer.get("nozzle_mm", 0.4)),
            min_band_layers=int(printer.get("min_band_layers", 2)),
            palette_max=printer.get("palette_max"),
            translucency=bool(printer.get("translucency", False)),
            td_mm=tuple(float(t) for t in td) if td else None,
            purge_mm3=float(printer.get("purge_mm3", 70.0)),
            changes=str(printer.get("changes", "tool")),
        )


@dataclass(frozen=True, eq=False)
class Bands:
    """The filament bands of every bar of a grid (bars in row-major order).

    Bar i = r * nx + c owns bands ``start[i] .. start[i + 1] - 1``, bottom to top; band b
    spans z from ``bottom[b]`` (0 for a bar's first band, else the top of the band below)
    to ``top[b]`` (mm above the anchor plane) and is printed in palette entry ``index[b]``.
    The bands of a bar cover [0, h] exactly and adjacent bands differ in filament.

    Attributes
    ----------
    shape : (ny, nx).
    start : ndarray of shape (ny * nx + 1,), int64.
    top : ndarray of shape (B,), float64, mm above the anchor plane.
    index : ndarray of shape (B,), int64, palette index.
    """

    shape: tuple[int, int]
    start: np.ndarray
    top: np.ndarray
    index: np.ndarray

    @property
    def n_bands(self) -> int:
        """Number of bands B."""
        return int(self.top.shape[0])

    @property
    def counts(self) -> np.ndarray:
        """Bands per bar, (ny, nx) int64."""
        return np.diff(self.start).reshape(self.shape)

    @property
    def bar(self) -> np.ndarray:
        """Flat bar index of every band, (B,) int64."""
        return np.repeat(np.arange(self.shape[0] * self.shape[1]), np.diff(self.start))

    @property
    def bottom(self) -> np.ndarray:
        """Bottom of every band, (B,) float64 mm (0 for a bar's first band)."""
        out = np.zeros_like(self.top)
        out[1:] = self.top[:-1]
        out[self.start[:-1][np.diff(self.start) > 0]] = 0.0
        return out

    @property
    def is_top(self) -> np.ndarray:
        """Whether each band is its bar's top band, (B,) bool."""
        out = np.zeros(self.n_bands, bool)
        out[self.start[1:][np.diff(self.start) > 0] - 1] = True
        return out

    def top_index(self) -> np.ndarray:
        """Palette index of every bar's top band, (ny, nx) int64."""
        return self.index[self.start[1:] - 1].reshape(self.shape)

    def heights(self) -> np.ndarray:
        """Top of every bar, (ny, nx) float64 mm."""
        return self.top[self.start[1:] - 1].reshape(self.shape)

    def of_bar(self, r: int, c: int) -> list[tuple[float, float, int]]:
        """Bands of bar (r, c): [(z0, z1, palette index), ...] bottom to top."""
        i = r * self.shape[1] + c
        a, b = int(self.start[i]), int(self.start[i + 1])
        out, z0 = [], 0.0
        for t, k in zip(self.top[a:b].tolist(), self.index[a:b].tolist(), strict=True):
            out.append((z0, t, int(k)))
            z0 = t
        return out

    def side_band(self, cell: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Band of a point on a bar's side: the band of bar ``cell`` (flat index) whose
        [bottom, top) holds ``z`` (the top band also holds its top), (N,) int64."""
        cell = np.asarray(cell, np.int64)
        z = np.asarray(z, np.float64)
        span = float(self.top.max(initial=0.0)) + 1.0
        key = self.bar * span + self.bottom
        j = np.searchsorted(key, cell * span + z, side="right") - 1
        return np.clip(np.maximum(j, self.start[cell]), self.start[cell], self.start[cell + 1] - 1)

    def with_index(self, index: np.ndarray) -> Bands:
        """The same bands with other filaments, adjacent equal ones merged."""
        return merged(self.shape, self.start, self.top, np.asarray(index, np.int64))

    def to_list(self) -> list:
        """JSON form: per row, per bar, [[z0, z1, palette index], ...] (floats to 1e-9)."""
        ny, nx = self.shape
        z1 = np.round(self.top, 9).tolist()
        z0 = np.round(self.bottom, 9).tolist()
        k = self.index.tolist()
        start = self.start.tolist()
        return [[[[z0[b], z1[b], k[b]] for b in range(start[r * nx + c], start[r * nx + c + 1])]
                 for c in range(nx)] for r in range(ny)]

    @staticmethod
    def from_lists(shape: tuple[int, int], rows: list) -> Bands:
        """Bands from the ``to_list`` form: per row, per bar, [[z0, z1, k], ...] (z0 is
        implied by the band below and may be left out: [[z1, k], ...])."""
        ny, nx = shape
        if len(rows) != ny or any(len(row) != nx for row in rows):
            raise ValueError(f"bands must be {ny} rows of {nx} bars")
        return Bands.from_flat(shape, [bar for row in rows for bar in row])

    @staticmethod
    def from_flat(shape: tuple[int, int], bars: list) -> Bands:
        """Bands from one list per bar (row-major) of (z0, z1, k) or (z1, k)."""
        ny, nx = shape
        if len(bars) != ny * nx:
            raise ValueError(f"{len(bars)} bars of bands for a {nx} x {ny} grid")
        start = np.zeros(ny * nx + 1, np.int64)
        tops: list[float] = []
        index: list[int] = []
        for i, bands in enumerate(bars):
            if not bands:
                raise ValueError(f"bar {divmod(i, nx)} has no bands")
            for b in bands:
                tops.append(float(b[-2]))
                index.append(int(b[-1]))
            start[i + 1] = len(tops)
        return merged(shape, start, np.array(tops, np.float64), np.array(index, np.int64))


def merged(shape: tuple[int, int], start: np.ndarray, top: np.ndarray, index: np.ndarray
           ) -> Bands:
    """Bands with adjacent bands of one bar and one filament joined."""
    start = np.asarray(start, np.int64)
    n = int(start[-1])
    if n == 0:
        return Bands(tuple(shape), start, np.zeros(0), np.zeros(0, np.int64))
    bar = np.repeat(np.arange(len(start) - 1), np.diff(start))
    # a band is dropped when the band above it (same bar) has the same filament
    same_above = np.zeros(n, bool)
    same_above[:-1] = (bar[1:] == bar[:-1]) & (index[1:] == index[:-1])
    keep = ~same_above
    counts = np.bincount(bar[keep], minlength=len(start) - 1)
    new_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return Bands(tuple(shape), new_start, np.asarray(top, np.float64)[keep].copy(),
                 np.asarray(index, np.int64)[keep].copy())


def layer_counts(heights: np.ndarray, layer_mm: float) -> np.ndarray:
    """Whole layers of each bar, (ny, nx) int64, at least 1."""
    return np.maximum(1, np.rint(np.asarray(heights, np.float64) / layer_mm)).astype(np.int64)


#: bars solved at once by ``optimal_bands`` (its back-pointers are bars x layers x filaments)
DP_BARS = 4096


def optimal_bands(cost: np.ndarray, n_layers: np.ndarray, min_layers: int,
                  top_cost: np.ndarray | None = None, top: np.ndarray | None = None,
                  allowed: np.ndarray | None = None, run_cost: float = 0.0
                  ) -> tuple[list[list[tuple[int, int]]], np.ndarray]:
    """The cheapest valid banding of every bar, exactly (dynamic programming).

    A bar of L layers is cut into runs of at least ``min_layers`` layers (one run when
    L < 2 * min_layers), each of one filament; the cost of a banding is the sum of
    ``cost[bar, layer, filament]`` over its layers plus ``top_cost[bar, filament]`` of the
    top run's filament.  Adjacent runs of one filament are merged (which never costs more).

    Parameters
    ----------
    cost : ndarray of shape (n, L, P), float; layers at or above a bar's n_layers are unused.
    n_layers : ndarray of shape (n,), int, 1 <= n_layers <= L.
    min_layers : int >= 1.
    top_cost : ndarray of shape (n, P) or None.
    top : ndarray of shape (n,) int or None: the top run's filament, fixed (-1: free).
    allowed : ndarray of shape (P,) bool or None: filaments that may be used.
    run_cost : float >= 0, added per band (a small one prefers fewer colour changes where
        the costs tie, e.g. on faces no view sees; a larger one trades image for purge).

    Returns
    -------
    runs : list (one per bar) of [(end layer, filament), ...] bottom to top, ends exclusive.
    cost : ndarray of shape (n,), float64, each bar's cost (inf when no filament is allowed).
    """
    cost = np.asarray(cost, np.float64)
    n, depth, p = cost.shape
    n_layers = np.asarray(n_layers, np.int64).reshape(-1)
    assert n_layers.shape == (n,) and (n == 0 or (n_layers.min() >= 1 and n_layers.max() <= depth))
    m = max(1, int(min_layers))
    extra = np.zeros((n, p)) if top_cost is None else np.asarray(top_cost, np.float64)
    if top is not None:
        fixed = np.asarray(top, np.int64).reshape(-1)
        block = np.zeros((n, p))
        rows = np.flatnonzero(fixed >= 0)
        block[rows] = np.inf
        block[rows, fixed[rows]] = 0.0
        extra = extra + block
    if allowed is not None:
        cost = np.where(np.asarray(allowed, bool)[None, None, :], cost, np.inf)
    out: list[list[tuple[int, int]]] = []
    total = np.zeros(n)
    for a in range(0, n, DP_BARS):
        b = min(n, a + DP_BARS)
        runs, total[a:b] = _dp(cost[a:b], n_layers[a:b], m, extra[a:b], float(run_cost))
        out += runs
    return out, total


def _dp(cost: np.ndarray, n_layers: np.ndarray, m: int, extra: np.ndarray, run_cost: float
        ) -> tuple[list[list[tuple[int, int]]], np.ndarray]:
    n, depth, p = cost.shape
    prefix = np.zeros((n, depth + 1, p))
    np.cumsum(cost, axis=1, out=prefix[:, 1:])
    with np.errstate(invalid="ignore"):
        prefix = np.nan_to_num(prefix, nan=np.inf, posinf=np.inf, neginf=-np.inf)
    f = np.full((n, depth + 1, p), np.inf)
    back = np.zeros((n, depth + 1, p), np.int32)
    g = np.full((n, depth + 1), np.inf)
    g[:, 0] = 0.0
    best = np.full((n, p), np.inf)
    arg = np.zeros((n, p), np.int32)
    for j in range(m, depth + 1):
        s = j - m
        with np.errstate(invalid="ignore"):
            val = g[:, s, None] + run_cost - prefix[:, s, :]
        val = np.nan_to_num(val, nan=np.inf, posinf=np.inf, neginf=-np.inf)
        better = val < best
        best = np.where(better, val, best)
        arg = np.where(better, s, arg)
        with np.errstate(invalid="ignore"):
            f[:, j] = np.nan_to_num(prefix[:, j] + best, nan=np.inf, posinf=np.inf,
                                    neginf=np.inf)
        back[:, j] = arg
        g[:, j] = f[:, j].min(axis=1)
    garg = np.argmin(f, axis=2)
    runs: list[list[tuple[int, int]]] = []
    total = np.zeros(n)
    for i in range(n):
        length = int(n_layers[i])
        whole = prefix[i, length] + extra[i] + run_cost  # one band
        k = int(np.argmin(f[i, length] + extra[i])) if length >= m else 0
        if length < m or not math.isfinite(float(f[i, length, k] + extra[i, k])):
            k = int(np.argmin(whole))
            runs.append([(length, k)])
            total[i] = whole[k]
            continue
        total[i] = f[i, length, k] + extra[i, k]
        j, stack = length, []
        while j > 0:
            stack.append((j, k))
            s = int(back[i, j, k])
            j = s
            if j > 0:
                k = int(garg[i, j])
        bar_runs: list[tuple[int, int]] = []
        for end, kk in reversed(stack):
            if bar_runs and bar_runs[-1][1] == kk:
                bar_runs[-1] = (end, kk)
            else:
                bar_runs.append((end, kk))
        runs.append(bar_runs)
    return runs, total


def bands_of_runs(shape: tuple[int, int], runs: list[list[tuple[int, int]]],
                  heights: np.ndarray, layer_mm: float) -> Bands:
    """Bands from ``optimal_bands``' runs: run ends in layers times ``layer_mm``, the top
    band ending at the bar's height exactly."""
    hflat = np.asarray(heights, np.float64).reshape(-1)
    start = np.zeros(len(runs) + 1, np.int64)
    tops: list[float] = []
    index: list[int] = []
    for i, bar in enumerate(runs):
        for end, k in bar[:-1]:
            tops.append(float(end) * layer_mm)  # as design.quantize writes heights: k * layer
            index.append(k)
        tops.append(float(hflat[i]))
        index.append(bar[-1][1])
        start[i + 1] = len(tops)
    return merged(shape, start, np.array(tops, np.float64), np.array(index, np.int64))


def side_votes(n_bars: int, depth: int, layer_mm: float, n_palette: int,
               bar_index: np.ndarray, seg_bar: np.ndarray, seg_face: np.ndarray,
               seg_z0: np.ndarray, seg_z1: np.ndarray, seg_index: np.ndarray) -> np.ndarray:
    """How much of each layer of each bar its sides show in each filament.

    A side face with segments (one the optimiser coloured: some view sees it) votes with
    its segments' filaments where they are and the bar's own filament elsewhere; a side
    face without any (no view sees it) has no say.  A bar without segments votes for its
    own filament.

    Parameters
    ----------
    n_bars, depth, layer_mm, n_palette : bars, layers, layer height (mm), filaments.
    bar_index : (n_bars,) int, each bar's own filament (its top colour).
    seg_bar, seg_face, seg_z0, seg_z1, seg_index : (S,) side segments: flat bar index,
        face (geometry.FACE_*), z range (mm above the anchor plane) and palette index;
        segments of one face do not overlap.

    Returns
    -------
    ndarray of shape (n_bars, depth, n_palette), float64, in face-layers.
    """
    seg_bar = np.asarray(seg_bar, np.int64)
    faces = np.zeros((n_bars, 5), bool)
    faces[seg_bar, np.asarray(seg_face, np.int64)] = True
    voters = np.maximum(faces.sum(axis=1), 1).astype(np.float64)
    votes = np.zeros((n_bars, depth, n_palette))
    own = np.asarray(bar_index, np.int64)
    votes[np.arange(n_bars), :, own] = voters[:, None]
    if len(seg_bar):
        j0 = np.floor(np.asarray(seg_z0) / layer_mm + 1e-9).astype(np.int64)
        j1 = np.ceil(np.asarray(seg_z1) / layer_mm - 1e-9).astype(np.int64)
        j1 = np.clip(np.maximum(j1, j0 + 1), 1, depth)
        j0 = np.clip(j0, 0, depth - 1)
        reps = np.maximum(j1 - j0, 0)
        sid = np.repeat(np.arange(len(seg_bar)), reps)
        first = np.repeat(np.cumsum(reps) - reps, reps)
        layer = j0[sid] + (np.arange(sid.size) - first)
        lo = np.maximum(np.asarray(seg_z0)[sid], layer * layer_mm)
        hi = np.minimum(np.asarray(seg_z1)[sid], (layer + 1) * layer_mm)
        frac = np.clip((hi - lo) / layer_mm, 0.0, 1.0)
        bars = seg_bar[sid]
        np.add.at(votes, (bars, layer, own[bars]), -frac)
        np.add.at(votes, (bars, layer, np.asarray(seg_index, np.int64)[sid]), frac)
    return votes


def blend_over(top_rgb: np.ndarray, below_rgb: np.ndarray, thickness_mm: np.ndarray,
               td_mm: np.ndarray) -> np.ndarray:
    """Seen colour of a band of ``thickness_mm`` over an opaque colour (Beer-Lambert).

    Light crosses the band twice (in, and back out after the diffuse surface beneath), and
    a filament passes TD_TRANSMITTANCE of the light over one transmission distance TD, so
    the share of the colour beneath is T = TD_TRANSMITTANCE ** (2 t / TD); the seen colour
    is (1 - T) top + T below in linear light.  Shapes broadcast: (..., 3) colours, (...)
    thicknesses and TDs.
    """
    t = np.asarray(thickness_mm, np.float64)
    td = np.maximum(np.asarray(td_mm, np.float64), 1e-9)
    share = TD_TRANSMITTANCE ** (2.0 * t / td)
    lin = (1.0 - share)[..., None] * srgb_decode(top_rgb) + share[..., None] * srgb_decode(below_rgb)
    return srgb_encode(lin)


def seen_top_colors(bands: Bands, palette_rgb: np.ndarray, td_mm: np.ndarray,
                    base_index: int) -> np.ndarray:
    """Colour every bar's top shows through its top band, (ny, nx, 3) sRGB: the top band's
    filament blended over the band beneath (the base's filament under a one-band bar)."""
    pal = np.asarray(palette_rgb, np.float64)
    td = np.asarray(td_mm, np.float64)
    last = bands.start[1:] - 1
    first = bands.start[:-1]
    k_top = bands.index[last]
    below = np.where(last > first, bands.index[np.maximum(last - 1, 0)], base_index)
    thick = bands.top[last] - bands.bottom[last]
    rgb = blend_over(pal[k_top], pal[below], thick, td[k_top])
    return rgb.reshape(*bands.shape, 3)


def slot_order(bands: Bands, base_index: int, n_palette: int) -> list[int]:
    """Palette indices in changer-slot order: the base's filament first, then every
    filament by the height of its first band (lowest first), ties by palette index.
    Filaments no band uses are left out (the base's filament is always in)."""
    first = np.full(n_palette, np.inf)
    if bands.n_bands:
        np.minimum.at(first, bands.index, bands.bottom)
    first[base_index] = -1.0
    used = [k for k in range(n_palette) if math.isfinite(first[k])]
    return sorted(used, key=lambda k: (first[k], k))


def check_bands(bands: Bands, heights: np.ndarray, top_index: np.ndarray | None,
                n_palette: int, rules: BandRules | None = None) -> None:
    """Invariants of a banding (raises AssertionError): every bar covered from 0 to its
    height, bands ascending and non-empty, adjacent bands of different filaments, the top
    band's filament the top colour's, palette indices in range; with ``rules``, band edges
    on the layer grid and every band but a lone one at least ``min_band_layers`` thick."""
    ny, nx = bands.shape
    h = np.asarray(heights, np.float64)
    assert h.shape == (ny, nx), f"bands of {bands.shape}, heights {h.shape}"
    counts = np.diff(bands.start)
    assert counts.min(initial=1) >= 1, "a bar without bands"
    assert np.allclose(bands.heights(), h, atol=1e-9, rtol=0), "bands do not reach the bar tops"
    thick = bands.top - bands.bottom
    assert np.all(thick > 0), "an empty band"
    assert bands.index.min(initial=0) >= 0 and bands.index.max(initial=0) < n_palette, \
        "band palette index out of range"
    bar = bands.bar
    same = (bar[1:] == bar[:-1]) & (bands.index[1:] == bands.index[:-1])
    assert not same.any(), "two adjacent bands of one filament"
    if top_index is not None:
        assert np.array_equal(bands.top_index(), np.asarray(top_index)), \
            "top band's filament differs from the top colour"
    if rules is not None:
        q = bands.top / rules.layer_mm
        assert np.all(np.abs(q - np.rint(q)) <= 1e-6), "a band edge off the layer grid"
        lone = np.repeat(counts == 1, counts)
        if rules.per_layer:  # a top band is a piece of a plate run (plate.py)
            lone = lone | bands.is_top
        thin = thick < rules.min_band_mm - 1e-6
        assert not np.any(thin & ~lone), f"a band thinner than {rules.min_band_layers} layers"
        if rules.per_layer:
            j0 = np.rint(bands.bottom / rules.layer_mm).astype(np.int64)
            j1 = np.rint(bands.top / rules.layer_mm).astype(np.int64)
            mark = np.zeros((int(j1.max(initial=0)) + 1, n_palette), np.int64)
            np.add.at(mark, (j0, bands.index), 1)
            np.add.at(mark, (j1, bands.index), -1)
            per_layer = (np.cumsum(mark, axis=0) > 0).sum(axis=1)
            assert per_layer.max(initial=0) <= 1, "changes: layer, but a layer holds two filaments"


def select_subset(loss: Callable[[list[int]], float], n: int, k: int,
                  keep: tuple[int, ...] = ()) -> tuple[list[int], float]:
    """The ``k`` of ``n`` items (sorted indices) of least ``loss(members)``, ``keep`` among
    them: greedy forward selection from ``keep``, then exchanges of one member for one
    non-member while the loss drops (first improvement).  Deterministic.  Returns
    (members, loss)."""
    chosen = sorted(set(keep))
    while len(chosen) < min(k, n):
        best = min((loss([*chosen, c]), c) for c in range(n) if c not in chosen)
        chosen = sorted([*chosen, best[1]])
    current = loss(chosen)
    improved = True
    while improved:
        improved = False
        for out in [c for c in chosen if c not in keep]:
            for cand in range(n):
                if cand in chosen:
                    continue
                trial = sorted([*(c for c in chosen if c != out), cand])
                value = loss(trial)
                if value < current - 1e-15:
                    chosen, current, improved = trial, value, True
                    break
            if improved:
                break
    return chosen, current
