"""A design printed in filament bands: the projection of a design onto bands, exactly.

``compiler.fdm.bands`` works on arrays; this module takes a ``Design`` (model/design.py) and
makes it printable on a multi-filament FDM printer (``printer.process: fdm``):

* ``printable``: ``design.quantize`` (heights on the layer grid, 8-bit colours), the bands cut
  at the quantised tops (``fit_bands``), then ``banded``;
* ``banded``: every bar a stack of filament bands, the side segments, top colours and top
  palette indices derived from them (``band_segments``); a design without bands (the optimiser
  made side segments) is projected by the exact band DP (``project_bands``);
* ``nearest_index``: the palette colour nearest each colour.

The filament subset under ``palette_max`` is ``bands.select_subset``'s (the one subset search).
Heights are mm above the anchor plane (geometry.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from ..model.color import hex_to_rgb
from ..model.design import Design, Segment, height_quantum, quantize
from .bands import (
    SIDE_FACES,
    BandRules,
    Bands,
    bands_of_runs,
    layer_counts,
    merged,
    optimal_bands,
    seen_top_colors,
    select_subset,
    side_votes,
)
from .plate import plan_bands, plan_of_bands

#: bars whose side votes are gathered at once by ``project_bands`` (votes are bars x layers x P)
VOTE_BARS = 4096


def printable(d: Design, h_min: float, h_max: float, layer_mm: float | None = None) -> Design:
    """``d`` kept to what its printer can make: ``quantize``, and with band rules
    (``d.band_rules``) and a palette, the design in bands (``banded``).

    Parameters
    ----------
    d : Design.
    h_min, h_max : float, mm, the spec's height range.
    layer_mm : float or None, the printer's layer height.
    """
    out = quantize(d, h_min, h_max, layer_mm)
    if d.bands is not None:
        out = replace(out, bands=fit_bands(d.bands, out.heights, layer_grid(h_min, h_max, layer_mm)))
    rules = d.band_rules
    if rules is not None and d.palette and (out.bands is not None or d.palette_index is not None):
        out = banded(out, rules)
    return out


def layer_grid(h_min: float, h_max: float, layer_mm: float | None) -> Callable[[np.ndarray], np.ndarray]:
    """The rounding of heights that ``quantize`` applies (z -> nearest multiple of its quantum)."""
    q = height_quantum(h_min, h_max, layer_mm)[0]
    return lambda z: np.round(np.asarray(z, np.float64) / q) * q


def fit_bands(bands: Bands, heights: np.ndarray, grid: Callable[[np.ndarray], np.ndarray]) -> Bands:
    """Bands snapped to the height grid of ``quantize`` and cut at the (quantised) bar tops."""
    top = grid(bands.top)
    last = np.zeros(bands.n_bands, bool)
    last[bands.start[1:] - 1] = True
    hb = np.asarray(heights, np.float64).reshape(-1)[bands.bar]
    top = np.where(last, hb, np.minimum(top, hb))
    keep = last | (top > 0)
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
    With ``changes: layer`` the bands then follow the plate plan nearest them
    (``plate.plan_of_bands``: the identity on bands the optimiser planned per layer).
    With ``palette_max``, at most that many filaments are used, the base's filament always
    among them: the subset of the filaments the projection used whose projection costs
    least (``bands.select_subset``); faces then take the nearest remaining filament.

    Parameters
    ----------
    d : Design with a palette, heights on the layer grid.
    rules : BandRules.
    """
    assert d.palette, "bands need a palette"
    pal = np.array([hex_to_rgb(p) for p in d.palette])
    base_k = int(nearest_index(pal, d.base_color))
    bands = d.bands if d.bands is not None else project_bands(d, rules, pal, base_k)
    if rules.per_layer:  # one filament per layer over the plate: the nearest plan (plate.py)
        bands = plan_bands(plan_of_bands(bands, d.heights, rules.layer_mm, rules.min_band_layers,
                                         len(pal)), d.heights, rules.layer_mm)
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


def _segment_arrays(d: Design, pal: np.ndarray) -> tuple[np.ndarray, ...]:
    """(flat bar, face, (S, 2) z, palette index) of ``d``'s segments, sorted by bar."""
    nx = d.grid.nx
    segs = d.segments
    sbar = np.array([s.r * nx + s.c for s in segs], np.int64)
    sface = np.array([s.face for s in segs], np.int64)
    sz = np.array([[s.z0, s.z1] for s in segs], np.float64).reshape(-1, 2)
    sk = np.array([s.palette_index if s.palette_index >= 0 else
                   int(nearest_index(pal, s.color)) for s in segs], np.int64)
    order = np.argsort(sbar, kind="stable")
    return sbar[order], sface[order], sz[order], sk[order]


def project_bands(d: Design, rules: BandRules, palette_rgb: np.ndarray, base_k: int) -> Bands:
    """The deterministic projection of a segment design onto bands (see ``banded``)."""
    ny, nx = d.grid.shape
    n = ny * nx
    pal = np.asarray(palette_rgb, np.float64)
    layers = layer_counts(d.heights, rules.layer_mm).reshape(-1)
    top_k = (np.asarray(d.palette_index, np.int64).reshape(-1) if d.palette_index is not None
             else nearest_index(pal, np.asarray(d.colors).reshape(-1, 3)))
    sbar, sface, sz, sk = _segment_arrays(d, pal)
    top_w = d.grid.w / rules.layer_mm  # a top counts as much as that many face-layers (its area)
    # a filament's cost where the sides show others: their squared colour distance
    dist2 = ((pal[:, None, :] - pal[None, :, :]) ** 2).sum(axis=2)

    def solve(allowed: np.ndarray | None) -> tuple[list, float]:
        runs: list = []
        total = 0.0
        for a in range(0, n, VOTE_BARS):
            b = min(n, a + VOTE_BARS)
            i0, i1 = np.searchsorted(sbar, [a, b])
            votes = side_votes(b - a, int(layers[a:b].max()), rules.layer_mm, len(pal), top_k[a:b],
                               sbar[i0:i1] - a, sface[i0:i1], sz[i0:i1, 0], sz[i0:i1, 1],
                               sk[i0:i1])
            r, cost = optimal_bands(votes @ dist2, layers[a:b], rules.min_band_layers,
                                    top_cost=top_w * dist2[top_k[a:b]],
                                    top=top_k[a:b] if allowed is None else None, allowed=allowed)
            runs += r
            total += float(cost.sum())
        return runs, total

    runs, _ = solve(None)
    used = sorted({k for bar in runs for _, k in bar} | {base_k})
    k_max = rules.palette_max
    if k_max is not None and len(used) > k_max:
        def mask(members: list[int]) -> np.ndarray:
            allowed = np.zeros(len(pal), bool)
            allowed[[used[i] for i in members]] = True
            return allowed

        members, _ = select_subset(lambda m: solve(mask(m))[1], len(used), k_max,
                                   keep=(used.index(base_k),))
        runs, _ = solve(mask(members))
    return bands_of_runs((ny, nx), runs, d.heights, rules.layer_mm)
