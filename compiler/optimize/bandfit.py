"""Exact band steps: for fixed heights, the best bands of every bar and the best palette.

The band analogue of ``optimize.segments.fit_segments``: with hard visibility every ray of
every view sees one bar top or one point of one bar side; a band colours all four sides of
its bar over its layers, so the sufficient statistics of the per-ray loss pool the four
sides per (bar, layer) (``band_stats``).  For fixed heights the cost of filament k on layer
j of bar i is ``den |p_k|^2 - 2 num . p_k`` (plus a constant), the top's likewise, and
``bands.optimal_bands`` finds the cheapest banding exactly (runs of at least
``min_band_layers`` layers, the top band's filament the top colour).  ``choose_palette``
picks the K filaments of a larger list that minimise that same loss (greedy forward
selection, then exchanges until none helps); ``nominal_palette`` is the baseline that picks
the filaments nearest the targets' main colours.

The translucent blend of bands.seen_top_colors is not modelled here (it couples a top to
the band beneath); fit opaque, then render with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..fdm.bands import BandRules, Bands, bands_of_runs, layer_counts, optimal_bands, select_subset
from ..model.geometry import FACE_TOP


@dataclass(frozen=True)
class BandStats:
    """Per-ray loss statistics of fixed heights, per bar and layer (sides pooled) and per
    top: sums of weight (den), weight x target (num, sRGB) and weight x |target|^2 (sq).

    Attributes
    ----------
    shape : (ny, nx) of the bars.
    heights : (ny, nx) mm above the base.
    layer_mm : float.
    layers : (n,) int, layers of each bar.
    den_side, num_side : (n, L) and (n, L, 3).
    den_top, num_top : (n,) and (n, 3).
    sq : float, sum of w |T|^2 over all rays (the loss's constant).
    """

    shape: tuple[int, int]
    heights: np.ndarray
    layer_mm: float
    layers: np.ndarray
    den_side: np.ndarray
    num_side: np.ndarray
    den_top: np.ndarray
    num_top: np.ndarray
    sq: float

    def costs(self, palette_rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(side cost (n, L, P), top cost (n, P)) of each filament, loss units without the
        constant ``sq``."""
        pal = np.asarray(palette_rgb, np.float64)
        p2 = (pal * pal).sum(axis=1)
        side = self.den_side[..., None] * p2 - 2.0 * self.num_side @ pal.T
        top = self.den_top[:, None] * p2 - 2.0 * self.num_top @ pal.T
        return side, top


def band_stats(heights: np.ndarray, rays_list: list, targets: list, weights: np.ndarray,
               layer_mm: float) -> BandStats:
    """The statistics of ``heights`` seen by the rays of every view.

    Parameters
    ----------
    heights : ndarray (ny, nx), mm above the base, on the layer grid.
    rays_list : list of render.rays.ViewRays, one per view.
    targets : list of problem.ViewTarget, same order.
    weights : ndarray (views,), the views' loss weights (summing to 1).
    layer_mm : float.
    """
    from ..render.exact import trace_hits
    from .colors import ray_targets

    h = np.asarray(heights, np.float64)
    n = h.size
    layers = layer_counts(h, layer_mm).reshape(-1)
    depth = int(layers.max())
    den_side = np.zeros(n * depth)
    num_side = np.zeros((n * depth, 3))
    den_top = np.zeros(n)
    num_top = np.zeros((n, 3))
    sq = 0.0
    for rays, target, wv in zip(rays_list, targets, weights, strict=True):
        hits = trace_hits(h, rays)
        rgb, wr = ray_targets(rays, target, float(wv))
        sq += float((wr * (rgb * rgb).sum(axis=1)).sum())
        top = hits.face == FACE_TOP
        den_top += np.bincount(hits.cell[top], weights=wr[top], minlength=n)
        side = ~top
        cell = hits.cell[side]
        j = np.clip((hits.z[side] / layer_mm).astype(np.int64), 0, layers[cell] - 1)
        key = cell * depth + j
        den_side += np.bincount(key, weights=wr[side], minlength=n * depth)
        for ch in range(3):
            num_top[:, ch] += np.bincount(hits.cell[top], weights=wr[top] * rgb[top, ch],
                                          minlength=n)
            num_side[:, ch] += np.bincount(key, weights=wr[side] * rgb[side, ch],
                                           minlength=n * depth)
    return BandStats(h.shape, h, float(layer_mm), layers, den_side.reshape(n, depth),
                     num_side.reshape(n, depth, 3), den_top, num_top, sq)


#: per-band cost that breaks ties (faces no view sees) towards fewer colour changes
TIE_RUN_COST = 1e-12


def fit_bands(stats: BandStats, palette_rgb: np.ndarray, rules: BandRules,
              allowed: np.ndarray | None = None, top: np.ndarray | None = None,
              run_cost: float = TIE_RUN_COST) -> tuple[Bands, float]:
    """The best bands for fixed heights: (Bands, per-ray loss).

    Parameters
    ----------
    stats : BandStats of the heights.
    palette_rgb : (P, 3) sRGB filaments.
    rules : BandRules (``min_band_layers``).
    allowed : (P,) bool or None, filaments that may be used.
    top : (ny, nx) int or None, fixed top filaments (else chosen with the bands).
    run_cost : per-band cost (bands.optimal_bands).
    """
    side, top_cost = stats.costs(palette_rgb)
    runs, cost = optimal_bands(side, stats.layers, rules.min_band_layers, top_cost=top_cost,
                               top=None if top is None else np.asarray(top).reshape(-1),
                               allowed=allowed, run_cost=run_cost)
    bands = bands_of_runs(stats.shape, runs, stats.heights, stats.layer_mm)
    return bands, float(cost.sum()) + stats.sq


def choose_palette(stats: BandStats, filaments_rgb: np.ndarray, k: int, rules: BandRules,
                   keep: tuple[int, ...] = ()) -> tuple[list[int], float]:
    """The ``k`` filaments (indices into ``filaments_rgb``) whose best bands have the least
    loss: greedy forward selection from ``keep`` (e.g. the base's filament), then exchanges
    of one member for one non-member while the loss drops.  Deterministic (ties by index).

    Returns (sorted indices, loss).
    """
    fil = np.asarray(filaments_rgb, np.float64)
    n = len(fil)
    side, top = stats.costs(fil)

    def loss(members: list[int]) -> float:
        allowed = np.zeros(n, bool)
        allowed[members] = True
        _, cost = optimal_bands(side, stats.layers, rules.min_band_layers, top_cost=top,
                                allowed=allowed)
        return float(cost.sum()) + stats.sq

    return select_subset(loss, n, k, keep)


def nominal_palette(targets: list, filaments_rgb: np.ndarray, k: int,
                    keep: tuple[int, ...] = (), iterations: int = 20) -> list[int]:
    """The baseline: the filaments nominally closest to the targets' ``k`` main colours
    (k-means of the target pixels, farthest-point start, then the nearest unused filament
    to each centre, ``keep`` first).  Deterministic."""
    pix = np.vstack([t.rgb.reshape(-1, 3)[t.alpha.reshape(-1) > 0] for t in targets])
    centres = [pix.mean(axis=0)]
    while len(centres) < k:
        d = np.min([((pix - c) ** 2).sum(axis=1) for c in centres], axis=0)
        centres.append(pix[int(np.argmax(d))])
    c = np.array(centres)
    for _ in range(iterations):
        lab = np.argmin(((pix[:, None, :] - c[None]) ** 2).sum(axis=2), axis=1)
        for i in range(k):
            if np.any(lab == i):
                c[i] = pix[lab == i].mean(axis=0)
    fil = np.asarray(filaments_rgb, np.float64)
    chosen = list(dict.fromkeys(keep))
    for centre in c:
        if len(chosen) >= k:
            break
        order = np.argsort(((fil - centre) ** 2).sum(axis=1), kind="stable")
        chosen.append(int(next(j for j in order if j not in chosen)))
    return sorted(chosen)
