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
from collections.abc import Callable

import numpy as np

from ..model.bands import SIDE_FACES, TD_TRANSMITTANCE, BandRules, Bands, check_bands, merged
from ..model.color import srgb_decode, srgb_encode

__all__ = ["SIDE_FACES", "TD_TRANSMITTANCE", "BandRules", "Bands", "check_bands", "merged"]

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
