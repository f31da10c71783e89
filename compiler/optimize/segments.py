"""Side segments: the paper's post-optimisation projection, done exactly.

With heights fixed, every ray of every view sees one top or one point of one side face.
Each side face is cut into vertical segments of length ``seg`` (at least the printer's
resolution 25.4 / dpi and one layer) with boundaries z = phase + seg, phase + 2 seg, ... above
the anchor plane (schedule.segment_phase keeps them clear of the heights where a regular
lattice of rays meets the sides); a segment's colour is the weighted mean of the targets over
the rays that hit it (the least-squares optimum under the per-ray loss, as in colors.py), and a top's colour
likewise.  Faces and segments no ray sees keep the bar's colour and are not emitted.
With a palette every top and segment takes the palette entry of least summed squared error.
"""

from __future__ import annotations

import math

import numpy as np

from ..model.design import Segment
from ..model.geometry import FACE_TOP
from ..model.problem import ViewTarget
from ..render.exact import trace_hits
from ..render.rays import ViewRays
from .colors import box_lsq, pixel_system, ray_targets


def segment_bins(z: np.ndarray, top: np.ndarray, seg_mm: float, phase_mm: float, nbins: int
                 ) -> np.ndarray:
    """Segment index of each hit (0 for tops): bin 1 is [0, phase + seg) (never shorter than a
    segment), bin b > 1 is [phase + (b - 1) seg, phase + b seg)."""
    b = np.floor((z - phase_mm) / seg_mm).astype(np.int64) + 1
    return np.where(top, 0, np.clip(b, 1, nbins - 1))


def bin_count(hmax: float, seg_mm: float, phase_mm: float) -> int:
    """Number of segment bins that cover [0, hmax]."""
    return max(2, math.ceil(max(0.0, hmax - phase_mm) / seg_mm) + 1)


def bin_range(zb: int, seg_mm: float, phase_mm: float) -> tuple[float, float]:
    """[z0, z1) of segment bin zb (segment_bins)."""
    if zb <= 1:
        return 0.0, float(phase_mm + seg_mm)
    return float(phase_mm + (zb - 1) * seg_mm), float(phase_mm + zb * seg_mm)


def _choose(num: np.ndarray, den: np.ndarray, palette: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Colours (n, 3) and palette indices (n,) (-1 without palette) from sufficient statistics."""
    if palette is None:
        return np.clip(num / den[:, None], 0.0, 1.0), np.full(den.shape, -1, np.int64)
    pal = np.asarray(palette, np.float64)
    cost = den[:, None] * (pal * pal).sum(axis=1)[None, :] - 2.0 * num @ pal.T
    idx = np.argmin(cost, axis=1).astype(np.int64)
    return pal[idx], idx


def fit_segments(
    heights: np.ndarray,
    colors: np.ndarray,
    rays_list: list[ViewRays],
    targets: list[ViewTarget],
    weights: np.ndarray,
    seg_mm: float,
    palette: np.ndarray | None = None,
    seg_phase: float = 0.0,
) -> tuple[np.ndarray, tuple[Segment, ...], np.ndarray | None]:
    """Top colours (ny, nx, 3), side segments, and top palette indices (or None).

    Parameters
    ----------
    heights : ndarray (ny, nx), mm above the base.
    colors : ndarray (ny, nx, 3), current bar colours (kept for unseen tops).
    rays_list, targets, weights : the views (weights sum to 1).
    seg_mm : float, segment length in mm (>= printer resolution and layer height).
    seg_phase : float, mm, where the segment grid starts (segment_bins).
    palette : ndarray (P, 3) or None.
    """
    ny, nx = heights.shape
    n = ny * nx
    hmax = float(heights.max())
    nbins = bin_count(hmax, seg_mm, seg_phase)
    nkeys = n * 5 * nbins
    den = np.zeros(nkeys)
    num = np.zeros((nkeys, 3))
    keys = []
    for rays, target, wv in zip(rays_list, targets, weights, strict=True):
        hits = trace_hits(heights, rays)
        rgb, wr = ray_targets(rays, target, wv)
        zbin = segment_bins(hits.z, hits.face == FACE_TOP, seg_mm, seg_phase, nbins)
        key = (hits.cell * 5 + hits.face) * nbins + zbin
        keys.append(key)
        den += np.bincount(key, weights=wr, minlength=nkeys)
        for ch in range(3):
            num[:, ch] += np.bincount(key, weights=wr * rgb[:, ch], minlength=nkeys)
    seen = np.flatnonzero(den > 0)
    col, pidx = _choose(num[seen], den[seen], palette)
    if palette is None:
        # refine under the pixel-level loss (rays of one pixel may see several faces)
        compact = np.full(nkeys, -1, np.int64)
        compact[seen] = np.arange(seen.size)
        a, b = pixel_system([compact[k] for k in keys], seen.size, rays_list, targets, weights)
        col = box_lsq(a, b, col)
    face = (seen // nbins) % 5
    cell = seen // (5 * nbins)
    zb = seen % nbins
    tops = face == FACE_TOP
    top_rgb = colors.reshape(-1, 3).copy()
    top_rgb[cell[tops]] = col[tops]
    top_idx = None
    if palette is not None:
        pal = np.asarray(palette, np.float64)
        near = ((top_rgb[:, None, :] - pal[None]) ** 2).sum(axis=2)
        top_idx = np.argmin(near, axis=1).astype(np.int64)
        top_idx[cell[tops]] = pidx[tops]
        top_rgb = pal[top_idx]
        top_idx = top_idx.reshape(ny, nx)
    segs = []
    hflat = heights.ravel()
    for i in np.flatnonzero(~tops):
        cl = int(cell[i])
        z0, z1 = bin_range(int(zb[i]), seg_mm, seg_phase)
        z1 = min(z1, float(hflat[cl]))
        if z1 <= z0:
            continue
        segs.append(Segment(cl // nx, cl % nx, int(face[i]), z0, z1,
                            (float(col[i, 0]), float(col[i, 1]), float(col[i, 2])), int(pidx[i])))
    return top_rgb.reshape(ny, nx, 3), merge_segments(segs), top_idx


def merge_segments(segs: list[Segment]) -> tuple[Segment, ...]:
    """Join vertically adjacent segments of one face with identical colour (exact: no change)."""
    out: list[Segment] = []
    for s in sorted(segs, key=lambda s: (s.r, s.c, s.face, s.z0)):
        p = out[-1] if out else None
        if (p is not None and (p.r, p.c, p.face) == (s.r, s.c, s.face) and abs(p.z1 - s.z0) < 1e-12
                and p.color == s.color and p.palette_index == s.palette_index):
            out[-1] = Segment(p.r, p.c, p.face, p.z0, s.z1, p.color, p.palette_index)
        else:
            out.append(s)
    return tuple(out)


def fit_faces(
    heights: np.ndarray, colors: np.ndarray, rays_list: list[ViewRays], targets: list[ViewTarget],
    weights: np.ndarray,
) -> np.ndarray:
    """Exact per-face colour step: faces (ny, nx, 5, 3), one colour per top and per side face
    (unseen faces take the bar's colour); the colour model of render/faces.py."""
    hmax = float(heights.max()) + 1.0
    top, segs, _ = fit_segments(heights, colors, rays_list, targets, weights, seg_mm=hmax)
    faces = np.repeat(top[:, :, None, :], 5, axis=2)
    for sg in segs:
        faces[sg.r, sg.c, sg.face] = sg.color
    return faces
