"""Exact colour fits and exact losses over the objective's terms (terms.py), lit ones included.

For fixed heights every ray of every term sees one point of one face (hard visibility), and a
lit term sees it at its sky irradiance E (render/sky.py): seen = encode(E decode(c)) = g c with
the per-channel secant gain g (lighting.exact_gain).  With the gains fixed, the weighted
pixel-level loss over all terms is a linear least-squares problem in the colours of the
"keys" the rays see (one colour per bar, per face, or per face segment), solved with box
constraints [0, 1] by FISTA (colors.box_lsq), warm-started at the per-ray weighted means;
then the gains are recomputed at the new colours and the system solved again (``refine``
passes; a fixed point is exact).  With a palette each key takes the palette colour of least
exact summed error over the rays that see it.

``exact_loss`` is the loss these fits minimise, rendered exactly (the figures' renderer).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..model.color import srgb_decode, srgb_encode
from ..model.design import Segment
from ..model.geometry import FACE_TOP, Grid
from ..render.exact import Hits, shade
from ..render.figures import BarField, hits_of
from ..render.sky import irradiance
from .colors import box_lsq
from .lighting import exact_gain
from .segments import bin_count, bin_range, merge_segments, segment_bins
from .terms import Term


@dataclass(frozen=True)
class Seen:
    """What the rays of one term see for given heights: hits, and E per hit (None: unlit)."""

    hits: Hits
    e: np.ndarray | None


def look(heights: np.ndarray, grid: Grid, terms: list[Term], periodic: bool = False) -> list[Seen]:
    """Hits (and sky irradiance for lit terms) of every term's rays."""
    surf = BarField(grid, heights, np.zeros((*heights.shape, 3)), (), periodic)
    h_max = float(np.max(heights))
    out = []
    for t in terms:
        hits = hits_of(surf, t.origin, h_max)
        e = (irradiance(heights, grid, hits.x, hits.y, hits.z, hits.face, periodic)
             if t.lit else None)
        out.append(Seen(hits, e))
    return out


def _keys(hits: Hits, mode: str, seg_mm: float, nbins: int, phase_mm: float = 0.0) -> np.ndarray:
    if mode == "bars":
        return hits.cell
    if mode == "faces":
        return hits.cell * 5 + hits.face
    zbin = segment_bins(hits.z, hits.face == FACE_TOP, seg_mm, phase_mm, nbins)
    return (hits.cell * 5 + hits.face) * nbins + zbin


def row_weights(t: Term) -> tuple[np.ndarray, float]:
    """Per-pixel sqrt weights of a term's rows in the least-squares system, and 1 / s^2."""
    a = t.target.alpha.ravel()
    wsum = float(a.sum())
    sw = np.sqrt(t.weight * a / (3.0 * wsum)) if wsum > 0 else np.zeros(a.size)
    return sw, 1.0 / (t.origin.s * t.origin.s)


def _system(keys: list[np.ndarray], gains: list[np.ndarray], n_keys: int, terms: list[Term], ch: int):
    """CSR matrix A and right-hand side b of channel ch: weighted loss = |A x - b|^2."""
    import scipy.sparse as sp

    rows, cols, vals, rhs = [], [], [], []
    off = 0
    for key, g, t in zip(keys, gains, terms, strict=True):
        sw, inv = row_weights(t)
        px = np.arange(key.size) // (t.origin.s * t.origin.s)
        keep = (key >= 0) & (sw[px] > 0)
        rows.append(px[keep] + off)
        cols.append(key[keep])
        vals.append(sw[px[keep]] * inv * g[keep, ch])
        rhs.append(t.target.rgb.reshape(-1, 3)[:, ch] * sw)
        off += sw.size
    a = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(off, n_keys))
    return a, np.concatenate(rhs)


def _means(keys, gains, n_keys, terms) -> tuple[np.ndarray, np.ndarray]:
    """Per-key weighted least squares of the per-ray loss (den, num), each (n_keys, 3)."""
    den = np.zeros((n_keys, 3))
    num = np.zeros((n_keys, 3))
    for key, g, t in zip(keys, gains, terms, strict=True):
        sw, inv = row_weights(t)
        ss = t.origin.s * t.origin.s
        wr = np.repeat(sw * sw, ss) * inv
        tgt = np.repeat(t.target.rgb.reshape(-1, 3), ss, axis=0)
        for ch in range(3):
            den[:, ch] += np.bincount(key, weights=wr * g[:, ch] ** 2, minlength=n_keys)
            num[:, ch] += np.bincount(key, weights=wr * g[:, ch] * tgt[:, ch], minlength=n_keys)
    return den, num


def _gains(seen: list[Seen], keys: list[np.ndarray], colors: np.ndarray) -> list[np.ndarray]:
    out = []
    for s, key in zip(seen, keys, strict=True):
        if s.e is None:
            out.append(np.ones((key.size, 3)))
        else:
            out.append(exact_gain(colors[key], s.e))
    return out


def solve_keys(seen: list[Seen], keys: list[np.ndarray], n_keys: int, terms: list[Term],
               start: np.ndarray, palette: np.ndarray | None = None, iters: int = 60,
               refine: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Colours (n_keys, 3) of the keys the rays see, which keys are seen (bool), and palette
    indices (-1 without a palette); unseen keys keep ``start``."""
    colors = np.clip(np.asarray(start, np.float64).copy(), 0.0, 1.0)
    gains = _gains(seen, keys, colors)
    den, num = _means(keys, gains, n_keys, terms)
    used = den[:, 0] > 0
    if palette is not None:
        idx = _palette_choice(seen, keys, n_keys, terms, np.asarray(palette, np.float64))
        idx = np.where(used, idx, -1)
        colors[used] = np.asarray(palette, np.float64)[idx[used]]
        return colors, used, idx
    colors[used] = np.clip(num[used] / den[used], 0.0, 1.0)
    if all(sn.e is None for sn in seen):
        refine = 0  # no lit term: the gains are all 1 and do not depend on the colours
    for _ in range(refine + 1):
        for ch in range(3):
            a, b = _system(keys, gains, n_keys, terms, ch)
            colors[:, ch] = np.where(used, box_lsq(a, b[:, None], colors[:, ch:ch + 1], iters)[:, 0],
                                     colors[:, ch])
        gains = _gains(seen, keys, colors)
    return colors, used, np.full(n_keys, -1, np.int64)


def _palette_choice(seen, keys, n_keys, terms, pal: np.ndarray) -> np.ndarray:
    """Per key, the palette colour of least exact weighted squared error over its rays."""
    cost = np.zeros((n_keys, len(pal)))
    for s, key, t in zip(seen, keys, terms, strict=True):
        sw, inv = row_weights(t)
        ss = t.origin.s * t.origin.s
        wr = np.repeat(sw * sw, ss) * inv
        tgt = np.repeat(t.target.rgb.reshape(-1, 3), ss, axis=0)
        for p, rgb in enumerate(pal):
            col = np.broadcast_to(rgb, tgt.shape)
            if s.e is not None:
                col = srgb_encode(srgb_decode(col) * s.e[:, None])
            cost[:, p] += np.bincount(key, weights=wr * ((col - tgt) ** 2).sum(axis=1), minlength=n_keys)
    return np.argmin(cost, axis=1).astype(np.int64)


def fit_colors(heights: np.ndarray, colors: np.ndarray, grid: Grid, terms: list[Term],
               seg_mm: float | None = None, palette: np.ndarray | None = None,
               periodic: bool = False, seen: list[Seen] | None = None, quick: bool = False,
               seg_phase: float = 0.0,
               ) -> tuple[np.ndarray, tuple[Segment, ...], np.ndarray | None]:
    """The exact colour step over the terms.

    Without ``seg_mm``, one colour per bar; with it, bar tops and side segments of that
    length on the grid z = seg_phase, seg_phase + seg_mm, ... (segments.segment_bins; unseen
    pieces keep the bar colour and are not emitted).  ``quick``: fewer FISTA iterations and
    one gain refinement (the colour steps inside the descent, warm-started from the last
    phase's colours).  Returns (bar colours
    (ny, nx, 3), segments, palette indices (ny, nx) or None).
    """
    iters, refine = (25, 1) if quick else (60, 2)
    seen = look(heights, grid, terms, periodic) if seen is None else seen
    ny, nx = heights.shape
    n = nx * ny
    cur = np.asarray(colors, np.float64).reshape(-1, 3)
    if seg_mm is None:
        keys = [s.hits.cell for s in seen]
        col, _, idx = solve_keys(seen, keys, n, terms, cur, palette, iters, refine)
        pidx = _bar_palette(col, idx, palette)
        return col.reshape(ny, nx, 3), (), None if pidx is None else pidx.reshape(ny, nx)
    nbins = bin_count(float(np.max(heights)), seg_mm, seg_phase)
    keys = [_keys(s.hits, "segments", seg_mm, nbins, seg_phase) for s in seen]
    start = np.repeat(cur, 5 * nbins, axis=0)
    col, used, idx = solve_keys(seen, keys, n * 5 * nbins, terms, start, palette, iters, refine)
    key = np.arange(n * 5 * nbins)
    face = (key // nbins) % 5
    cell = key // (5 * nbins)
    tops = (face == FACE_TOP) & ((key % nbins) == 0)
    top = cur.copy()
    top[cell[tops & used]] = col[tops & used]
    top_idx = None
    if palette is not None:
        top_idx = _bar_palette(top, np.where(tops & used, idx, -1)[tops], palette)
        top = np.asarray(palette, np.float64)[top_idx.ravel()]
    hflat = np.asarray(heights, np.float64).ravel()
    segs = []
    for k in np.flatnonzero(used & (face != FACE_TOP)):
        cl, zb = int(cell[k]), int(k % nbins)
        z0, z1 = bin_range(zb, seg_mm, seg_phase)
        z1 = min(z1, float(hflat[cl]))
        if z1 <= z0:
            continue
        segs.append(Segment(cl // nx, cl % nx, int(face[k]), float(z0), float(z1),
                            (float(col[k, 0]), float(col[k, 1]), float(col[k, 2])), int(idx[k])))
    return (top.reshape(ny, nx, 3), merge_segments(segs),
            None if top_idx is None else top_idx.reshape(ny, nx))


def _bar_palette(colors: np.ndarray, idx: np.ndarray, palette: np.ndarray | None) -> np.ndarray | None:
    """Palette indices of bars: the chosen index, or the nearest palette colour when unseen."""
    if palette is None:
        return None
    pal = np.asarray(palette, np.float64)
    near = np.argmin(((colors[:, None, :] - pal[None]) ** 2).sum(axis=2), axis=1)
    return np.where(np.asarray(idx) >= 0, idx, near).astype(np.int64)


def exact_loss(heights: np.ndarray, colors: np.ndarray, grid: Grid, terms: list[Term],
               segments: tuple = (), periodic: bool = False, seen: list[Seen] | None = None,
               ) -> tuple[float, list[float]]:
    """Weighted exact loss over the terms and each term's MSE (its figure's MSE); ``seen``
    (``look`` at these heights) saves tracing the rays again."""
    seen = look(heights, grid, terms, periodic) if seen is None else seen
    return seen_loss(terms, seen, lambda sn: shade(sn.hits, colors, segments))


def seen_loss(terms: list, seen: list[Seen], colour_of: Callable[[Seen], np.ndarray]
              ) -> tuple[float, list[float]]:
    """Weighted exact loss over the terms and each term's MSE, each hit coloured
    ``colour_of(seen)`` (sRGB (N, 3), before the lit terms' sky); any surface's terms."""
    per, total = [], 0.0
    for t, sn in zip(terms, seen, strict=True):
        rgb = colour_of(sn)
        if sn.e is not None:
            rgb = srgb_encode(srgb_decode(rgb) * sn.e[:, None])
        o = t.origin
        img = rgb.reshape(o.height, o.width, o.s * o.s, 3).mean(axis=2)
        a = t.target.alpha
        wsum = float(a.sum())
        mse = float((a[..., None] * (img - t.target.rgb) ** 2).sum() / (3.0 * wsum)) if wsum > 0 else 0.0
        per.append(mse)
        total += t.weight * mse
    return total, per
