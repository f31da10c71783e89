"""The band step of a multi-filament FDM design under the pixel loss (issue 17).

With heights fixed, every ray of every term sees one bar top or one point of one bar side
(hard visibility; lit terms at their sky irradiance E).  A bar is a stack of filament bands
(bands.py): the key of a side hit is its bar and layer (a band colours all four sides), the
key of a top hit its bar, and each key takes one palette colour.  The figures compare the
*pixel* means with the targets, so a pixel that sees a top and two bands of other filaments
shows their area mix: that mix is how four filaments show a photograph, and the per-ray loss
(bandfit.fit_bands: each ray against its pixel's target, separable per key) cannot see it.

The pixel loss is a quadratic in the keys' contributions.  Per (key, pixel) pair it keeps
what the pair adds to the pixel for every palette colour (``v``, exact: lit rays as
encode(E decode(p))), and the current residual of every pixel; given all other keys, the
change of the loss when one key takes colour p is exact and costs one pass over its pairs.
Bars that share no pixel in any term do not interact, so a greedy colouring of the bars'
interaction graph gives groups whose bars are all updated at once: each bar's cheapest
banding under these conditional costs (bands.optimal_bands adds the costs of a bar's own
keys, so the n keys of one bar in one pixel are charged n |change|^2 each, a bound from above
on their joint change), then the exact change per bar, and a bar whose change does not lower
the loss keeps its bands.  The loss therefore never rises.
Two starts, the better kept: the continuous least-squares colours of the keys (the first
sweep rounds each group with the groups after it still continuous: error diffusion by the
loss itself), and the per-ray optimum (bandfit's DP, never worse than it); from each, sweeps
of iterated conditional modes until no bar changes.

``choose_filaments`` picks the K filaments of a longer list (``palette: {from: FILE, max:
K}``) by the least banded per-ray loss (greedy forward selection, then exchanges), with the
lit terms' irradiance in the costs; the pixel step then bands with the chosen ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..fdm.bands import BandRules, Bands, bands_of_runs, layer_counts, optimal_bands, select_subset
from ..fdm.plate import bar_runs, optimal_plan, plan_bands, plate_cost
from ..model.color import srgb_decode, srgb_encode
from ..model.geometry import FACE_TOP, Grid
from .fit import Seen, look, row_weights, solve_keys
from .terms import Term

#: per-band cost that breaks ties (keys no ray sees) towards fewer colour changes
RUN_COST = 1e-12
#: at most this many bytes for the per-pair colour table (else the per-ray band step)
PAIR_BYTES = 1 << 30


@dataclass
class _Pairs:
    """The pixel loss of a banded design as (key, pixel) pairs.

    key, px : (m,) int64, the pair's key (bar * (depth + 1) + slot; slot 0 the top, slot
        1 + j layer j of the sides) and pixel (over all terms).
    v : (m, P, 3) float32, what the pair adds to its pixel's mean colour for each palette colour.
    u : (m, 3) float64, what it adds now.
    w : (npx,) pixel weights (loss = sum_px w |colour - target|^2).
    r : (npx, 3) the current residual colour - target.
    t : (npx, 3) the targets.
    """

    key: np.ndarray
    px: np.ndarray
    v: np.ndarray
    u: np.ndarray
    w: np.ndarray
    r: np.ndarray
    t: np.ndarray

    def loss(self) -> float:
        return float((self.w[:, None] * self.r * self.r).sum())


def band_keys(seen: Seen, layers: np.ndarray, layer_mm: float) -> np.ndarray:
    """Key of every hit: bar * (depth + 1) for a top, bar * (depth + 1) + 1 + layer for a side."""
    depth = int(layers.max())
    cell, face, z = seen.hits.cell, seen.hits.face, seen.hits.z
    j = np.clip(np.floor(z / layer_mm).astype(np.int64), 0, layers[cell] - 1)
    return cell * (depth + 1) + np.where(face == FACE_TOP, 0, 1 + j)


def _ray_colors(rgb: np.ndarray, e: np.ndarray | None) -> np.ndarray:
    return rgb if e is None else srgb_encode(srgb_decode(rgb) * e[:, None])


def _pairs(seen: list[Seen], keys: list[np.ndarray], terms: list[Term], start: np.ndarray,
           palette: np.ndarray) -> _Pairs:
    pal = np.asarray(palette, np.float64)
    p = len(pal)
    all_key, all_px, weights, targets, rays = [], [], [], [], []
    off = 0
    for sn, key, t in zip(seen, keys, terms, strict=True):
        sw, _ = row_weights(t)
        ss = t.origin.s * t.origin.s
        px = np.arange(key.size) // ss
        keep = sw[px] > 0
        tgt = t.target.rgb.reshape(-1, 3)
        all_key.append(key[keep])
        all_px.append(px[keep] + off)
        rays.append((sn.e, np.flatnonzero(keep), ss, key.size))
        weights.append(sw * sw)
        targets.append(tgt)
        off += sw.size
    npx = off
    key = np.concatenate(all_key)
    pxl = np.concatenate(all_px)
    uniq, inv = np.unique(key * npx + pxl, return_inverse=True)
    m = uniq.size
    v = np.zeros((m, p, 3), np.float32)
    u = np.zeros((m, 3))
    cur = np.asarray(start, np.float64)
    pos = 0
    for (e, idx, ss, _), k in zip(rays, all_key, strict=True):
        sel = inv[pos:pos + idx.size]
        ee = None if e is None else e[idx]
        for q in range(p):
            col = _ray_colors(np.broadcast_to(pal[q], (idx.size, 3)), ee) / ss
            for ch in range(3):
                v[:, q, ch] += np.bincount(sel, weights=col[:, ch], minlength=m).astype(np.float32)
        col = _ray_colors(cur[k], ee) / ss
        for ch in range(3):
            u[:, ch] += np.bincount(sel, weights=col[:, ch], minlength=m)
        pos += idx.size
    pair_key, pair_px = uniq // npx, uniq % npx
    w = np.concatenate(weights)
    t = np.concatenate(targets)
    r = -t.copy()
    for ch in range(3):
        r[:, ch] += np.bincount(pair_px, weights=u[:, ch], minlength=npx)
    return _Pairs(pair_key, pair_px, v, u, w, r, t)


def _groups(bar_of_pair: np.ndarray, px: np.ndarray, n_bars: int, npx: int) -> np.ndarray:
    """Group of every bar: bars of one group share no pixel (greedy colouring, bars in order)."""
    import scipy.sparse as sp

    inc = sp.csr_matrix((np.ones(bar_of_pair.size), (bar_of_pair, px)), shape=(n_bars, npx))
    adj = (inc @ inc.T).tocsr()
    group = np.full(n_bars, -1, np.int64)
    for b in range(n_bars):
        nb = adj.indices[adj.indptr[b]:adj.indptr[b + 1]]
        used = set(group[nb].tolist())
        g = 0
        while g in used:
            g += 1
        group[b] = g
    return group


def _labels_of_runs(runs: list[list[tuple[int, int]]], depth: int) -> np.ndarray:
    """(bars, depth + 1) palette index per slot (slot 0 the top), -1 above a bar's top."""
    lab = np.full((len(runs), depth + 1), -1, np.int64)
    for i, bar in enumerate(runs):
        j0 = 0
        for end, k in bar:
            lab[i, 1 + j0:1 + end] = k
            j0 = end
        lab[i, 0] = bar[-1][1]
    return lab


def fit_bands_pixel(heights: np.ndarray, grid: Grid, terms: list[Term], palette: np.ndarray,
                    rules: BandRules, start: np.ndarray | None = None, periodic: bool = False,
                    allowed: np.ndarray | None = None, sweeps: int = 8,
                    seen: list[Seen] | None = None) -> tuple[Bands, dict]:
    """The bands of fixed heights (on the layer grid) under the pixel loss of ``terms``.

    Parameters
    ----------
    heights : (ny, nx) mm above the base, multiples of rules.layer_mm.
    grid : the heights' grid.  terms : the terms (fit.look's rays) to fit.
    palette : (P, 3) sRGB filaments.  rules : BandRules (layer_mm, min_band_layers).
    start : (ny, nx, 3) bar colours the continuous start is warm-started from, or None.
    allowed : (P,) bool, the filaments that may be used (None: all).
    sweeps : most sweeps over the groups.

    Returns (Bands, info: loss before and after each sweep, bars changed, groups).
    """
    h = np.asarray(heights, np.float64)
    pal = np.asarray(palette, np.float64)
    n = h.size
    layers = layer_counts(h, rules.layer_mm).reshape(-1)
    depth = int(layers.max())
    slots = depth + 1
    n_keys = n * slots
    seen = look(h, grid, terms, periodic) if seen is None else seen
    keys = [band_keys(s, layers, rules.layer_mm) for s in seen]
    block = np.zeros(len(pal)) if allowed is None else np.where(np.asarray(allowed, bool), 0.0, np.inf)
    # the per-ray optimum (each ray against its pixel's target): a start, and the answer when
    # there are too many pairs to hold
    ray_cost = _ray_costs(seen, keys, terms, pal, n_keys).reshape(n, slots, len(pal))
    ray_runs, _ = optimal_bands(ray_cost[:, 1:, :] + block, layers, rules.min_band_layers,
                                top_cost=ray_cost[:, 0, :], run_cost=RUN_COST)
    if sum(k.size for k in keys) * len(pal) * 12 > PAIR_BYTES:
        return bands_of_runs(h.shape, ray_runs, h, rules.layer_mm), {"per_ray": True, "loss": [float("nan")]}
    first = np.full((n_keys, 3), 0.5) if start is None else np.repeat(
        np.asarray(start, np.float64).reshape(-1, 3), slots, axis=0)
    cont, _, _ = solve_keys(seen, keys, n_keys, terms, first, None, 40, 1)
    pairs = _pairs(seen, keys, terms, cont, pal)
    u0, r0 = pairs.u.copy(), pairs.r.copy()
    bar_of_pair = pairs.key // slots
    group = _groups(bar_of_pair, pairs.px, n, pairs.w.size)
    order = np.argsort(group[bar_of_pair], kind="stable")
    cuts = np.searchsorted(group[bar_of_pair][order], np.arange(group.max() + 2))
    info: dict = {"groups": int(group.max()) + 1, "pairs": int(pairs.key.size)}
    best: tuple | None = None
    for name, runs0 in (("continuous", None), ("per-ray", ray_runs)):
        if runs0 is None:
            pairs.u, pairs.r = u0.copy(), r0.copy()
            runs_all: list = [None] * n
        else:
            _assign(pairs, runs0, slots)
            runs_all = list(runs0)
        losses, changes = [pairs.loss()], []
        for sweep in range(sweeps):
            changed = 0
            for g in range(int(group.max()) + 1):
                sel = order[cuts[g]:cuts[g + 1]]
                changed += _update(pairs, sel, np.flatnonzero(group == g), slots, layers, rules, block,
                                   runs_all)
            losses.append(pairs.loss())
            changes.append(changed)
            if changed == 0 and (sweep > 0 or runs0 is not None):
                break
        info[name] = {"loss": losses, "changed": changes}
        if best is None or losses[-1] < best[0]:
            best = (losses[-1], runs_all, name)
    assert best is not None
    info["start"] = best[2]
    info["loss"] = [best[0]]
    return bands_of_runs(h.shape, best[1], h, rules.layer_mm), info


def _assign(pairs: _Pairs, runs: list, slots: int) -> None:
    """Set the pairs' contributions and the residuals to a discrete banding."""
    lab = _labels_of_runs(runs, slots - 1).reshape(-1)[pairs.key]
    pairs.u = pairs.v[np.arange(pairs.key.size), np.maximum(lab, 0)].astype(np.float64)
    pairs.r = -pairs.t.copy()
    for ch in range(3):
        pairs.r[:, ch] += np.bincount(pairs.px, weights=pairs.u[:, ch], minlength=pairs.w.size)


def _update(pairs: _Pairs, sel: np.ndarray, bars: np.ndarray, slots: int, layers: np.ndarray,
            rules: BandRules, block: np.ndarray, runs_all: list) -> int:
    """One group's step: each bar's cheapest banding given the rest, kept where it lowers the
    exact loss.  Returns the number of bars whose bands changed."""
    p = block.size
    key, px = pairs.key[sel], pairs.px[sel]
    w = pairs.w[px]
    r = pairs.r[px]
    u = pairs.u[sel]
    v = pairs.v[sel].astype(np.float64)
    local = np.searchsorted(bars, key // slots)
    lk = local * slots + key % slots
    # a pixel's keys all belong to one bar of the group: n of them change together, and
    # |sum of n changes|^2 <= n sum |change|^2 bounds the loss change from above
    n_in_px = np.bincount(px)[px]
    cost = np.zeros((bars.size * slots, p))
    for q in range(p):
        dq = v[:, q] - u
        c = w * (2.0 * (r * dq).sum(axis=1) + n_in_px * (dq * dq).sum(axis=1))
        cost[:, q] = np.bincount(lk, weights=c, minlength=bars.size * slots)
    cost = cost.reshape(bars.size, slots, p)
    runs, _ = optimal_bands(cost[:, 1:, :] + block, layers[bars], rules.min_band_layers,
                            top_cost=cost[:, 0, :], run_cost=RUN_COST)
    lab = _labels_of_runs(runs, slots - 1)
    new_label = lab.reshape(-1)[lk]
    new_u = v[np.arange(sel.size), np.maximum(new_label, 0)]
    delta_px = new_u - pairs.u[sel]
    # exact change per bar: the group's bars share no pixel, so each pixel belongs to one bar
    upx, ipx = np.unique(px, return_inverse=True)
    d = np.zeros((upx.size, 3))
    np.add.at(d, ipx, delta_px)
    r_old = pairs.r[upx]
    gain = (pairs.w[upx][:, None] * ((r_old + d) ** 2 - r_old ** 2)).sum(axis=1)
    bar_px = np.zeros(upx.size, np.int64)
    bar_px[ipx] = local
    dbar = np.bincount(bar_px, weights=gain, minlength=bars.size)
    fresh = np.array([runs_all[b] is None for b in bars.tolist()])
    take = (dbar < -1e-15) | fresh
    changed = 0
    for i in np.flatnonzero(take).tolist():
        b = int(bars[i])
        if runs_all[b] != runs[i]:
            changed += 1
        runs_all[b] = runs[i]
    ok = take[local]
    pairs.u[sel[ok]] = new_u[ok]
    keep_px = take[bar_px]
    pairs.r[upx[keep_px]] = r_old[keep_px] + d[keep_px]
    return changed


def _ray_costs(seen: list[Seen], keys: list[np.ndarray], terms: list[Term], pal: np.ndarray,
               n_keys: int) -> np.ndarray:
    """(n_keys, P): the per-ray loss of every key in every colour (lit rays at their E)."""
    cost = np.zeros((n_keys, len(pal)))
    for sn, key, t in zip(seen, keys, terms, strict=True):
        sw, _ = row_weights(t)
        ss = t.origin.s * t.origin.s
        px = np.arange(key.size) // ss
        wr = (sw * sw)[px] / ss
        tgt = t.target.rgb.reshape(-1, 3)[px]
        for q in range(len(pal)):
            col = _ray_colors(np.broadcast_to(pal[q], (key.size, 3)), sn.e)
            cost[:, q] += np.bincount(key, weights=wr * ((col - tgt) ** 2).sum(axis=1), minlength=n_keys)
    return cost


def choose_filaments(heights: np.ndarray, grid: Grid, terms: list[Term], filaments: np.ndarray,
                     k: int, rules: BandRules, keep: tuple[int, ...] = (), periodic: bool = False,
                     seen: list[Seen] | None = None) -> list[int]:
    """The ``k`` filaments (sorted indices) whose best bands have the least per-ray loss over
    ``terms`` (lit terms at their irradiance): greedy forward selection from ``keep``, then
    exchanges of one member for one non-member while the loss drops.  Deterministic."""
    h = np.asarray(heights, np.float64)
    fil = np.asarray(filaments, np.float64)
    n = h.size
    layers = layer_counts(h, rules.layer_mm).reshape(-1)
    slots = int(layers.max()) + 1
    seen = look(h, grid, terms, periodic) if seen is None else seen
    keys = [band_keys(s, layers, rules.layer_mm) for s in seen]
    cost = _ray_costs(seen, keys, terms, fil, n * slots).reshape(n, slots, len(fil))

    def loss(members: list[int]) -> float:
        allowed = np.zeros(len(fil), bool)
        allowed[members] = True
        if rules.per_layer:
            return optimal_plan(plate_cost(cost[:, 1:, :], layers, cost[:, 0, :]), rules.min_band_layers,
                                allowed=allowed)[1]
        _, c = optimal_bands(cost[:, 1:, :], layers, rules.min_band_layers, top_cost=cost[:, 0, :],
                             allowed=allowed)
        return float(c.sum())

    return select_subset(loss, len(fil), k, keep)[0]


def _plate_setup(heights, grid, terms, palette, rules, periodic, seen):
    h = np.asarray(heights, np.float64)
    layers = layer_counts(h, rules.layer_mm).reshape(-1)
    slots = int(layers.max()) + 1
    seen = look(h, grid, terms, periodic) if seen is None else seen
    keys = [band_keys(s, layers, rules.layer_mm) for s in seen]
    return h, layers, slots, seen, keys


def plate_pixel_loss(heights: np.ndarray, grid: Grid, terms: list[Term], palette: np.ndarray,
                     rules: BandRules, plan: list[tuple[int, int]], periodic: bool = False,
                     seen: list[Seen] | None = None) -> float:
    """The pixel loss of ``terms`` (sum over pixels of w |pixel mean - target|^2, lit terms at
    their irradiance) of the heights banded by a plate plan (fdm.plate: [(end layer, filament)])."""
    pal = np.asarray(palette, np.float64)
    h, layers, slots, seen, keys = _plate_setup(heights, grid, terms, pal, rules, periodic, seen)
    pairs = _pairs(seen, keys, terms, np.zeros((h.size * slots, 3)), pal)
    _assign(pairs, bar_runs(plan, layers), slots)
    return pairs.loss()


def fit_plate_pixel(heights: np.ndarray, grid: Grid, terms: list[Term], palette: np.ndarray,
                    rules: BandRules, periodic: bool = False, allowed: np.ndarray | None = None,
                    sweeps: int = 16, seen: list[Seen] | None = None) -> tuple[Bands, dict]:
    """The bands of fixed heights with one filament per layer over the plate (``changes: layer``)
    under the pixel loss of ``terms``.

    Start: the exact optimum of the per-ray loss (fdm.plate.optimal_plan of the summed key costs).
    Then majorise-minimise the pixel loss: given the current residuals, the change of the loss
    when every key changes is at most sum over pairs w (2 r.d + n |d|^2) (n the pairs of the
    pixel: |sum of n changes|^2 <= n sum |change|^2), separable per key, hence per (layer,
    filament) over the plate; the plan DP minimises that bound exactly, the current plan costs 0,
    so the loss never rises.  A step is kept only when the exact loss drops.

    Returns (Bands, info: ``loss`` [final pixel loss], ``losses`` per step, ``plan``).
    """
    pal = np.asarray(palette, np.float64)
    p = len(pal)
    h, layers, slots, seen, keys = _plate_setup(heights, grid, terms, pal, rules, periodic, seen)
    n = h.size
    block = np.zeros(p) if allowed is None else np.where(np.asarray(allowed, bool), 0.0, np.inf)
    ray = _ray_costs(seen, keys, terms, pal, n * slots).reshape(n, slots, p)
    plan, _ = optimal_plan(plate_cost(ray[:, 1:, :], layers, ray[:, 0, :]) + block, rules.min_band_layers,
                           run_cost=RUN_COST)
    if sum(k.size for k in keys) * p * 12 > PAIR_BYTES:
        return plan_bands(plan, h, rules.layer_mm), {"per_ray": True, "loss": [float("nan")], "plan": plan}
    pairs = _pairs(seen, keys, terms, np.zeros((n * slots, 3)), pal)
    _assign(pairs, bar_runs(plan, layers), slots)
    losses = [pairs.loss()]
    n_in_px = np.bincount(pairs.px, minlength=pairs.w.size)[pairs.px]
    w = pairs.w[pairs.px]
    for _ in range(sweeps):
        r = pairs.r[pairs.px]
        cost = np.zeros((n * slots, p))
        for q in range(p):
            dq = pairs.v[:, q].astype(np.float64) - pairs.u
            c = w * (2.0 * (r * dq).sum(axis=1) + n_in_px * (dq * dq).sum(axis=1))
            cost[:, q] = np.bincount(pairs.key, weights=c, minlength=n * slots)
        cost = cost.reshape(n, slots, p)
        new, _ = optimal_plan(plate_cost(cost[:, 1:, :], layers, cost[:, 0, :]) + block,
                              rules.min_band_layers, run_cost=RUN_COST)
        if new == plan:
            break
        u, res = pairs.u, pairs.r
        _assign(pairs, bar_runs(new, layers), slots)
        if pairs.loss() >= losses[-1]:
            pairs.u, pairs.r = u, res
            break
        plan = new
        losses.append(pairs.loss())
    return plan_bands(plan, h, rules.layer_mm), {"loss": [losses[-1]], "losses": losses, "plan": plan}
