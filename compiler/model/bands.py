"""The records of a multi-filament FDM print that a design carries (compiler/fdm/bands.py has
the rest of the band model: the exact band DP, the Beer-Lambert blend, slots): ``BandRules``
(what the printer can make) and ``Bands`` (every bar's stack of filament bands), their merge
and their invariants (``check_bands``).  They live in model/ because Design, Problem and the
surface model hold them."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY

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
