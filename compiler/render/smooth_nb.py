"""Compiled (numba) forward and adjoint of the smooth renderers (smooth.py, faces.py).

The NumPy reference's model, walked ray by ray instead of as (N, K) slot arrays.  Along a ray
the running maximum M_i only changes at a few slots (the *events*: a new maximum, a tie, the
anchor); elsewhere a_i = A(-M_i) repeats, w_i = a_{i-1} - a_i = 0 and A' is the run's, so
only events cost a Heaviside, a colour gather and scatters.  Per ray:

1. skip the slots seen with certainty (M so low that A = 1 and A' = 0 exactly in float64:
   no colour, no gradient), a branch-free running max;
2. list the events (branch-free: each slot's index is written, the count grows if it is one)
   up to the slot where A saturates to exactly 0 (M only grows, so every later weight and
   derivative is 0 too);
3. forward: colour = sum over events of w_e c_e.  Adjoint: d_c += w_e d_ray at each event,
   and a run of slots between events sends sum_j (d_w_j - d_w_{j+1}) A' = (d_w_start -
   d_w_next_event) A' to the bar holding M, so d_w is only needed at events.

The forward keeps the first slot of step 2 per ray (4 bytes a ray) and the range of bars the
events of each block of pixels touch; the adjoint recomputes the rest from the inputs (the
cache holds no (N, K) intermediates).  The Heaviside expressions are smooth.heaviside's, but
tanh's A is computed as 1 / (1 + exp(-2z)) (libm's tanh is 4x slower, and NumPy's own SIMD
tanh differs from libm's in the last bit anyway) and every kind saturates exactly beyond
|x / k| > SATURATE.  Sums run in a different order than NumPy's einsum / bincount: results
agree to rounding, and bit for bit where the arithmetic is the same (tests/test_kernels.py).

Scatter-adds are race-free and deterministic whatever the number of threads: rays are cut
into fixed chunks of CHUNK_PIXELS pixels; each chunk (one prange iteration) accumulates into
its own buffer over the band of bars its rays' events touch (a chunk of image rows touches a
band of grid rows), and the bands are summed per bar in chunk order, in parallel over blocks
of bars.  Views with fewer than PARALLEL_SLOTS slots run serial twins of the same drivers (a
parallel region costs more than such a view's work): same chunks, same sums, same bytes.
Compiled once per machine (``cache=True``), each twin on its first use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from .rays import ViewRays

#: kind -> code of the deterministic Heavisides the kernels implement
KINDS = {"tanh": 0, "erfc": 1, "circle": 2}
#: height of the sentinel slot (smooth.NEVER): it never blocks
NEVER = -1e30
#: pixels per adjoint chunk (the unit of parallel work and of the scatter buffers; a multiple
#: of FWD_BLOCK)
CHUNK_PIXELS = 1024
#: pixels per forward block (parallel work, and the unit of the adjoint's bands)
FWD_BLOCK = 128
#: cells per block of the final reduction
_BLOCK = 4096
#: views with fewer ray slots (N * K) run the serial twins of the drivers
PARALLEL_SLOTS = 1 << 17
#: the chunk buffers may hold at most this many values per cell slot (else chunks merge)
_BUF_FACTOR = 8
_BUF_MIN = 1 << 21
#: accumulator values per cell: d_h and 3 colours (smooth), d_h and 5 x 3 face colours
SMOOTH_STRIDE = 4
FACES_STRIDE = 16
#: |x / k| beyond which the reference's A (smooth.heaviside) is exactly 0 or 1 and A' = 0 in
#: float64 (tanh(20) rounds to 1; exp(-800) and erfc(28) underflow); circle never saturates
SATURATE = (20.0, 40.0, math.inf)
_SQRT2 = math.sqrt(2.0)
_SQRT_2PI = math.sqrt(2.0 * math.pi)
_OPTS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}
#: per-ray helpers are inlined into the loops over rays (LLVM leaves the larger ones as calls)
_INLINE = {**_OPTS, "inline": "always"}


@nb.njit(**_OPTS)
def _z(x: float, k: float, inv_k: float, kind: int) -> float:
    """x / k as _step computes it (the saturation tests must agree with _step's)."""
    return x / k if kind == 1 else x * inv_k


@nb.njit(**_OPTS)
def _step(x: float, k: float, inv_k: float, kind: int, sat: float) -> tuple[float, float]:
    """A(x) and dA/dx (smooth.heaviside), exactly (1, 0) or (0, 0) beyond |x / k| > sat."""
    z = _z(x, k, inv_k, kind)
    if z > sat:
        return 1.0, 0.0
    if z < -sat:
        return 0.0, 0.0
    if kind == 0:
        e = math.exp(-2.0 * z)  # (1 + tanh z) / 2 = 1 / (1 + e^-2z)
        q = 1.0 / (1.0 + e)
        return q, 2.0 * inv_k * e * q * q
    if kind == 1:
        return 0.5 * math.erfc(-z / _SQRT2), math.exp(-0.5 * z * z) / (_SQRT_2PI * k)
    r = math.sqrt(x * x + k * k)
    return 0.5 * (1.0 + x / r), 0.5 * k * k / (r * r * r)


@nb.njit(**_INLINE)
def _skip_seen(h, cell, off, r, k, inv_k, kind, sat):
    """First slot of ray r whose running max M leaves A's saturated top (the anchor at most)."""
    kk = cell.shape[1]
    m = -math.inf
    for i in range(kk - 1):
        m = max(m, h[cell[r, i]] - off[r, i])
        if _z(-m, k, inv_k, kind) <= sat:
            return i
    return kk - 1


@nb.njit(**_INLINE)
def _events(h, cell, off, r, i0, k, inv_k, kind, sat, ev):
    """Write ray r's events from slot i0 into ev (new maxima and ties, the slot where A
    saturates to 0, else the anchor); returns their number."""
    kk = cell.shape[1]
    m = -math.inf
    cnt = 0
    for i in range(i0, kk - 1):
        y = h[cell[r, i]] - off[r, i]
        ev[cnt] = i
        cnt += y >= m
        m = max(m, y)
        if _z(-m, k, inv_k, kind) < -sat:
            return cnt
    ev[cnt] = kk - 1
    return cnt + 1


@nb.njit(**_OPTS)
def _band(cell, r, ev, cnt, n_cells, lo, hi):
    """(lo, hi) widened by the bars of ray r's events (the only ones its adjoint writes)."""
    for e in range(cnt):
        ci = cell[r, ev[e]]
        if ci != n_cells:
            lo, hi = min(lo, ci), max(hi, ci)
    return lo, hi


# --- forward: blocks of pixels in parallel ------------------------------------------------------


@nb.njit(**_OPTS)
def _slot_color(f, ci, face, s, g_top, g_side):
    """Per-face colour of one slot, top * g_top + s * (side * g_side - top * g_top) per
    channel, and the bracket (the colour's derivative in s)."""
    t0, t1, t2 = f[ci, 0] * g_top, f[ci, 1] * g_top, f[ci, 2] * g_top
    b = 3 * face
    d0, d1, d2 = f[ci, b] * g_side - t0, f[ci, b + 1] * g_side - t1, f[ci, b + 2] * g_side - t2
    return t0 + s * d0, t1 + s * d1, t2 + s * d2, d0, d1, d2


@nb.njit(**_INLINE)
def _ray_rgb(h, c, cell, off, gain, has_gain, r, ev, cnt, k, inv_k, kind, sat):
    """Colour of ray r of the smooth renderer from its events (h, c with the sentinel row)."""
    kk = cell.shape[1]
    acc0 = acc1 = acc2 = 0.0
    a_prev = 1.0
    for e in range(cnt):
        i = ev[e]
        ci = cell[r, i]
        a = 0.0 if i == kk - 1 else _step(off[r, i] - h[ci], k, inv_k, kind, sat)[0]
        w = (a_prev - a) * gain[r, i] if has_gain else a_prev - a
        acc0 += w * c[ci, 0]
        acc1 += w * c[ci, 1]
        acc2 += w * c[ci, 2]
        a_prev = a
    return acc0, acc1, acc2


@nb.njit(**_INLINE)
def _face_ray_rgb(h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, r, ev, cnt, k, inv_k,
                  kind, sat):
    """Colour of ray r of the per-face renderer from its events (f: (n_cells + 1, 15))."""
    kk, n_cells = cell.shape[1], h.shape[0] - 1
    acc0 = acc1 = acc2 = 0.0
    a_prev = 1.0
    for e in range(cnt):
        i = ev[e]
        ci = cell[r, i]
        a = 0.0 if i == kk - 1 else _step(off[r, i] - h[ci], k, inv_k, kind, sat)[0]
        w = a_prev - a
        if w != 0.0 and ci != n_cells:
            s = _step(h[ci] - min(off_out[r, i], 1e30), k, inv_k, kind, sat)[0]
            col = _slot_color(f, ci, face[r, i], s, gt[r, i] if has_gt else 1.0,
                              gs[r, i] if has_gs else 1.0)
            acc0 += w * col[0]
            acc1 += w * col[1]
            acc2 += w * col[2]
        a_prev = a
    return acc0, acc1, acc2


@nb.njit(**_OPTS)
def _fwd_out(cell, ss, n_cells):
    """Empty (image, start, lo, hi) of a forward over cell's rays."""
    n_pix = cell.shape[0] // ss
    n_blk = (n_pix + FWD_BLOCK - 1) // FWD_BLOCK
    return (np.empty((n_pix, 3)), np.empty(cell.shape[0], np.int32),
            np.full(n_blk, n_cells, np.int64), np.full(n_blk, -1, np.int64))


@nb.njit(**_OPTS)
def _smooth_block(blk, h, c, cell, off, gain, has_gain, ss, k, kind, img, start, lo, hi):
    """Pixels blk * FWD_BLOCK ... of the smooth renderer into img, start, lo[blk], hi[blk]."""
    n_cells, inv_k, sat = h.shape[0] - 1, 1.0 / k, SATURATE[kind]
    ev = np.empty(cell.shape[1] + 1, np.int64)
    b_lo, b_hi = n_cells, -1
    for p in range(blk * FWD_BLOCK, min(img.shape[0], (blk + 1) * FWD_BLOCK)):
        s0 = s1 = s2 = 0.0
        for r in range(p * ss, (p + 1) * ss):
            i0 = _skip_seen(h, cell, off, r, k, inv_k, kind, sat)
            start[r] = i0
            cnt = _events(h, cell, off, r, i0, k, inv_k, kind, sat, ev)
            b_lo, b_hi = _band(cell, r, ev, cnt, n_cells, b_lo, b_hi)
            r0, r1, r2 = _ray_rgb(h, c, cell, off, gain, has_gain, r, ev, cnt, k, inv_k, kind, sat)
            s0 += r0
            s1 += r1
            s2 += r2
        img[p, 0], img[p, 1], img[p, 2] = s0 / ss, s1 / ss, s2 / ss
    lo[blk], hi[blk] = b_lo, b_hi


@nb.njit(**_OPTS)
def _faces_block(blk, h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind, img,
                 start, lo, hi):
    """Pixels blk * FWD_BLOCK ... of the per-face renderer (f: (n + 1, 15), black last)."""
    n_cells, inv_k, sat = h.shape[0] - 1, 1.0 / k, SATURATE[kind]
    ev = np.empty(cell.shape[1] + 1, np.int64)
    b_lo, b_hi = n_cells, -1
    for p in range(blk * FWD_BLOCK, min(img.shape[0], (blk + 1) * FWD_BLOCK)):
        s0 = s1 = s2 = 0.0
        for r in range(p * ss, (p + 1) * ss):
            i0 = _skip_seen(h, cell, off, r, k, inv_k, kind, sat)
            start[r] = i0
            cnt = _events(h, cell, off, r, i0, k, inv_k, kind, sat, ev)
            b_lo, b_hi = _band(cell, r, ev, cnt, n_cells, b_lo, b_hi)
            r0, r1, r2 = _face_ray_rgb(h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, r,
                                       ev, cnt, k, inv_k, kind, sat)
            s0 += r0
            s1 += r1
            s2 += r2
        img[p, 0], img[p, 1], img[p, 2] = s0 / ss, s1 / ss, s2 / ss
    lo[blk], hi[blk] = b_lo, b_hi


# The drivers, each in a parallel and a serial twin (small problems: a parallel region costs
# more than the work, and far more on a loaded machine).  Returns of the forwards: (image
# (n_pixels, 3), first event slot of each ray, (lo, hi) of the bars the events of each block
# of FWD_BLOCK pixels touch); h (n + 1,) and c (n + 1, 3) end with the sentinel (NEVER, black).


@nb.njit(parallel=True, **_OPTS)
def smooth_forward(h, c, cell, off, gain, has_gain, ss, k, kind):
    """The smooth renderer's image, blocks of pixels in parallel."""
    img, start, lo, hi = _fwd_out(cell, ss, h.shape[0] - 1)
    for blk in nb.prange(lo.shape[0]):
        _smooth_block(blk, h, c, cell, off, gain, has_gain, ss, k, kind, img, start, lo, hi)
    return img, start, lo, hi


@nb.njit(**_OPTS)
def smooth_forward_serial(h, c, cell, off, gain, has_gain, ss, k, kind):
    """smooth_forward on one thread."""
    img, start, lo, hi = _fwd_out(cell, ss, h.shape[0] - 1)
    for blk in range(lo.shape[0]):
        _smooth_block(blk, h, c, cell, off, gain, has_gain, ss, k, kind, img, start, lo, hi)
    return img, start, lo, hi


@nb.njit(parallel=True, **_OPTS)
def faces_forward(h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind):
    """The per-face renderer's image, blocks of pixels in parallel."""
    img, start, lo, hi = _fwd_out(cell, ss, h.shape[0] - 1)
    for blk in nb.prange(lo.shape[0]):
        _faces_block(blk, h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind,
                     img, start, lo, hi)
    return img, start, lo, hi


@nb.njit(**_OPTS)
def faces_forward_serial(h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind):
    """faces_forward on one thread."""
    img, start, lo, hi = _fwd_out(cell, ss, h.shape[0] - 1)
    for blk in range(lo.shape[0]):
        _faces_block(blk, h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind,
                     img, start, lo, hi)
    return img, start, lo, hi


# --- adjoint: one chunk of pixels per prange iteration, each with its own buffer ------------------


@nb.njit(**_INLINE)
def _ray_adjoint(h, c, cell, off, gain, has_gain, r, ev, cnt, k, inv_k, kind, sat, g0, g1, g2,
                 buf, lo):
    """Scatter ray r's d_h and d_c into buf[(cell - lo) * 4 + (0, 1, 2, 3)]; (g0, g1, g2) is
    the ray's share of d_image."""
    kk, n_cells = cell.shape[1], h.shape[0] - 1
    a_prev, da_run, dw_run, arg, m = 1.0, 0.0, 0.0, n_cells, -math.inf
    for e in range(cnt):
        i = ev[e]
        ci = cell[r, i]
        y = h[ci] - off[r, i]
        if i == kk - 1:
            a, da = 0.0, 0.0
        elif y > m:
            a, da = _step(-y, k, inv_k, kind, sat)
        else:  # a tie: the later slot holds the maximum (smooth.cummax_fwd), A unchanged
            a, da = a_prev, da_run
        m = max(m, y)
        gi = gain[r, i] if has_gain else 1.0
        dw = 0.0
        if ci != n_cells and (da_run != 0.0 or da != 0.0):
            dw = (c[ci, 0] * g0 + c[ci, 1] * g1 + c[ci, 2] * g2) * gi
        if da_run != 0.0 and arg != n_cells:
            buf[(arg - lo) * 4] += (dw_run - dw) * da_run
        w = (a_prev - a) * gi
        if w != 0.0 and ci != n_cells:
            b = (ci - lo) * 4
            buf[b + 1] += w * g0
            buf[b + 2] += w * g1
            buf[b + 3] += w * g2
        a_prev, da_run, dw_run, arg = a, da, dw, ci


@nb.njit(**_OPTS)
def _face_scatter(buf, b, fc, s, ds, e0, e1, e2, g_top, g_side, dc0, dc1, dc2):
    """d_h of the side indicator and d_faces of one seen slot into buf[b:b + 16]."""
    buf[b] += ds * (e0 * dc0 + e1 * dc1 + e2 * dc2)
    wt, wsd = (1.0 - s) * g_top, s * g_side
    buf[b + 1] += wt * dc0
    buf[b + 2] += wt * dc1
    buf[b + 3] += wt * dc2
    q = b + 1 + 3 * fc
    buf[q] += wsd * dc0
    buf[q + 1] += wsd * dc1
    buf[q + 2] += wsd * dc2


@nb.njit(**_INLINE)
def _face_ray_adjoint(h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, r, ev, cnt, k,
                      inv_k, kind, sat, g0, g1, g2, buf, lo):
    """Scatter ray r's d_h and d_faces into buf[(cell - lo) * 16 + (0, 1 + 3 * face + ch)]."""
    kk, n_cells = cell.shape[1], h.shape[0] - 1
    a_prev, da_run, dw_run, arg, m = 1.0, 0.0, 0.0, n_cells, -math.inf
    for e in range(cnt):
        i = ev[e]
        ci = cell[r, i]
        y = h[ci] - off[r, i]
        if i == kk - 1:
            a, da = 0.0, 0.0
        elif y > m:
            a, da = _step(-y, k, inv_k, kind, sat)
        else:
            a, da = a_prev, da_run
        m = max(m, y)
        w = a_prev - a
        dw = 0.0
        if ci != n_cells and (w != 0.0 or da_run != 0.0 or da != 0.0):
            g_top, g_side = gt[r, i] if has_gt else 1.0, gs[r, i] if has_gs else 1.0
            s, ds = _step(h[ci] - min(off_out[r, i], 1e30), k, inv_k, kind, sat)
            fc = face[r, i]
            c0, c1, c2, e0, e1, e2 = _slot_color(f, ci, fc, s, g_top, g_side)
            dw = c0 * g0 + c1 * g1 + c2 * g2
            if w != 0.0:
                _face_scatter(buf, (ci - lo) * 16, fc, s, ds, e0, e1, e2, g_top, g_side,
                              w * g0, w * g1, w * g2)
        if da_run != 0.0 and arg != n_cells:
            buf[(arg - lo) * 16] += (dw_run - dw) * da_run
        a_prev, da_run, dw_run, arg = a, da, dw, ci


@nb.njit(**_OPTS)
def _reduce_block(blk, buf, lo, hi, span, stride, d_h, d_x):
    """Bars blk * _BLOCK ... of the per-bar sums of the chunk buffers, chunk by chunk in order."""
    c0, c1 = blk * _BLOCK, min(d_h.shape[0], (blk + 1) * _BLOCK)
    for q in range(lo.shape[0]):
        for j in range(max(c0, lo[q]), min(c1, hi[q] + 1)):
            base = span[q] + (j - lo[q]) * stride
            d_h[j] += buf[base]
            for t in range(stride - 1):
                d_x[j, t] += buf[base + 1 + t]


@nb.njit(parallel=True, **_OPTS)
def reduce_bands(buf, lo, hi, span, n_cells, stride):
    """(d_h (n,), the rest (n, stride - 1)) from the chunk buffers, blocks of bars in parallel."""
    d_h, d_x = np.zeros(n_cells), np.zeros((n_cells, stride - 1))
    for blk in nb.prange((n_cells + _BLOCK - 1) // _BLOCK):
        _reduce_block(blk, buf, lo, hi, span, stride, d_h, d_x)
    return d_h, d_x


@nb.njit(**_OPTS)
def reduce_bands_serial(buf, lo, hi, span, n_cells, stride):
    """reduce_bands on one thread."""
    d_h, d_x = np.zeros(n_cells), np.zeros((n_cells, stride - 1))
    for blk in range((n_cells + _BLOCK - 1) // _BLOCK):
        _reduce_block(blk, buf, lo, hi, span, stride, d_h, d_x)
    return d_h, d_x


@nb.njit(**_OPTS)
def _smooth_chunk(q, h, c, cell, off, gain, has_gain, ss, k, kind, start, d_img, chunk_pix, lo,
                  span, buf):
    """Chunk q's rays of the smooth renderer's adjoint into its part of buf."""
    inv_k, sat = 1.0 / k, SATURATE[kind]
    part = buf[span[q] : span[q + 1]]
    ev = np.empty(cell.shape[1] + 1, np.int64)
    for p in range(q * chunk_pix, min(d_img.shape[0], (q + 1) * chunk_pix)):
        g0, g1, g2 = d_img[p, 0] / ss, d_img[p, 1] / ss, d_img[p, 2] / ss
        for r in range(p * ss, (p + 1) * ss):
            cnt = _events(h, cell, off, r, start[r], k, inv_k, kind, sat, ev)
            _ray_adjoint(h, c, cell, off, gain, has_gain, r, ev, cnt, k, inv_k, kind, sat, g0, g1,
                         g2, part, lo[q])


@nb.njit(**_OPTS)
def _faces_chunk(q, h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind, start,
                 d_img, chunk_pix, lo, span, buf):
    """Chunk q's rays of the per-face renderer's adjoint into its part of buf."""
    inv_k, sat = 1.0 / k, SATURATE[kind]
    part = buf[span[q] : span[q + 1]]
    ev = np.empty(cell.shape[1] + 1, np.int64)
    for p in range(q * chunk_pix, min(d_img.shape[0], (q + 1) * chunk_pix)):
        g0, g1, g2 = d_img[p, 0] / ss, d_img[p, 1] / ss, d_img[p, 2] / ss
        for r in range(p * ss, (p + 1) * ss):
            cnt = _events(h, cell, off, r, start[r], k, inv_k, kind, sat, ev)
            _face_ray_adjoint(h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, r, ev, cnt,
                              k, inv_k, kind, sat, g0, g1, g2, part, lo[q])


@nb.njit(parallel=True, **_OPTS)
def smooth_adjoint(h, c, cell, off, gain, has_gain, ss, k, kind, start, d_img, chunk_pix, lo,
                   span):
    """Chunk buffers of the smooth renderer's adjoint (summed by reduce_bands), in parallel."""
    buf = np.zeros(span[-1])
    for q in nb.prange(lo.shape[0]):
        _smooth_chunk(q, h, c, cell, off, gain, has_gain, ss, k, kind, start, d_img, chunk_pix, lo,
                      span, buf)
    return buf


@nb.njit(**_OPTS)
def smooth_adjoint_serial(h, c, cell, off, gain, has_gain, ss, k, kind, start, d_img, chunk_pix,
                          lo, span):
    """smooth_adjoint on one thread."""
    buf = np.zeros(span[-1])
    for q in range(lo.shape[0]):
        _smooth_chunk(q, h, c, cell, off, gain, has_gain, ss, k, kind, start, d_img, chunk_pix, lo,
                      span, buf)
    return buf


@nb.njit(parallel=True, **_OPTS)
def faces_adjoint(h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind, start,
                  d_img, chunk_pix, lo, span):
    """Chunk buffers of the per-face renderer's adjoint, in parallel."""
    buf = np.zeros(span[-1])
    for q in nb.prange(lo.shape[0]):
        _faces_chunk(q, h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind, start,
                     d_img, chunk_pix, lo, span, buf)
    return buf


@nb.njit(**_OPTS)
def faces_adjoint_serial(h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind,
                         start, d_img, chunk_pix, lo, span):
    """faces_adjoint on one thread."""
    buf = np.zeros(span[-1])
    for q in range(lo.shape[0]):
        _faces_chunk(q, h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind, start,
                     d_img, chunk_pix, lo, span, buf)
    return buf


# --- Python side: caches and the functions smooth.py / faces.py dispatch to -----------------------


def plan_chunks(lo: np.ndarray, hi: np.ndarray, n_cells: int, stride: int
                ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """(pixels per chunk, lo, hi, buffer offsets) of the adjoint's chunks, from the forward's
    bands (lo, hi) per FWD_BLOCK pixels.

    Depends on the rays and heights only, never on the thread count (so the sums are the same
    with any number of threads).  Where bands are wide (wrapping rays touch the whole unit)
    neighbouring chunks merge until the buffers hold at most _BUF_FACTOR values per output.
    """
    chunk = max(CHUNK_PIXELS // FWD_BLOCK, 1) * FWD_BLOCK
    cap = max(_BUF_FACTOR * n_cells * stride, _BUF_MIN)
    while True:
        at = np.arange(0, lo.size, chunk // FWD_BLOCK)
        c_lo, c_hi = np.minimum.reduceat(lo, at), np.maximum.reduceat(hi, at)
        sizes = np.maximum(c_hi - c_lo + 1, 0) * stride
        if int(sizes.sum()) <= cap or c_lo.size <= 1:
            break
        chunk *= 2
    span = np.zeros(c_lo.size + 1, np.int64)
    np.cumsum(sizes, out=span[1:])
    return chunk, c_lo, c_hi, span


def _parallel(rays: ViewRays) -> bool:
    """Is the view big enough for the parallel drivers?"""
    return rays.cell.size >= PARALLEL_SLOTS and nb.get_num_threads() > 1


def _slots(rays: ViewRays) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(cell, off, off_out, face) as the kernels are compiled for (contiguous int32, float64,
    float64, int8): float32 rays are widened (exactly) rather than compiled a second time."""
    return (np.ascontiguousarray(rays.cell, np.int32), np.ascontiguousarray(rays.off, np.float64),
            np.ascontiguousarray(rays.off_out, np.float64), np.ascontiguousarray(rays.face, np.int8))


def _slot_array(a: np.ndarray | None, rays: ViewRays) -> tuple[np.ndarray, bool]:
    """A per-slot factor as a contiguous float64 (N, K) array, or a dummy and False."""
    if a is None:
        return np.ones((1, 1)), False
    out = np.ascontiguousarray(a, dtype=np.float64)
    assert out.shape == rays.cell.shape, f"got a gain of shape {out.shape}, expected {rays.cell.shape}"
    return out, True


def _with_sentinel(a: np.ndarray, rays: ViewRays, width: int, fill: float) -> np.ndarray:
    """A float64 copy (n_cells + 1, width) of per-bar values, the sentinel row set to fill (a
    copy: the cache must not see later edits of the caller's arrays)."""
    flat = np.asarray(a, dtype=np.float64).reshape(-1, width)
    assert flat.shape[0] == rays.n_cells, f"got {flat.shape[0]} bars, expected {rays.n_cells}"
    out = np.empty((rays.n_cells + 1, width))
    out[:-1] = flat
    out[-1] = fill
    return out


@dataclass(frozen=True)
class SmoothKernelCache:
    """What smooth_vjp needs: the inputs and each ray's first event slot (no (N, K) arrays)."""

    rays: ViewRays
    heights: np.ndarray  # (n_cells + 1,), NEVER last
    colors: np.ndarray  # (n_cells + 1, 3), black last
    k: float
    kind: int
    gain: np.ndarray  # (N, K), or a dummy when has_gain is False
    has_gain: bool
    start: np.ndarray  # (N,) int32
    bands: tuple[np.ndarray, np.ndarray]  # (lo, hi) per FWD_BLOCK pixels


@dataclass(frozen=True)
class FacesKernelCache:
    """What faces_vjp needs: the inputs and each ray's first event slot."""

    rays: ViewRays
    heights: np.ndarray  # (n_cells + 1,)
    faces: np.ndarray  # (n_cells + 1, 15)
    k: float
    kind: int
    gain_top: np.ndarray
    gain_side: np.ndarray
    has_top: bool
    has_side: bool
    start: np.ndarray
    bands: tuple[np.ndarray, np.ndarray]


def smooth_fwd(heights: np.ndarray, colors: np.ndarray, rays: ViewRays, k: float, kind: str,
               gain: np.ndarray | None = None) -> tuple[np.ndarray, SmoothKernelCache]:
    """smooth.render_smooth for the deterministic kinds: (image (H, W, 3), cache)."""
    h = _with_sentinel(heights, rays, 1, NEVER).ravel()
    c = _with_sentinel(colors, rays, 3, 0.0)
    g, has_gain = _slot_array(gain, rays)
    code = KINDS[kind]
    cell, off, _, _ = _slots(rays)
    run = smooth_forward if _parallel(rays) else smooth_forward_serial
    img, start, lo, hi = run(h, c, cell, off, g, has_gain, rays.s * rays.s, float(k), code)
    cache = SmoothKernelCache(rays, h, c, float(k), code, g, has_gain, start, (lo, hi))
    return img.reshape(rays.height, rays.width, 3), cache


def smooth_vjp(cache: SmoothKernelCache, d_image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """smooth.render_smooth_vjp: (d_heights (ny, nx), d_colors (ny, nx, 3))."""
    rays = cache.rays
    d_img = np.ascontiguousarray(d_image, dtype=np.float64).reshape(-1, 3)
    chunk, lo, hi, span = plan_chunks(*cache.bands, rays.n_cells, SMOOTH_STRIDE)
    cell, off, _, _ = _slots(rays)
    par = _parallel(rays)
    adjoint = smooth_adjoint if par else smooth_adjoint_serial
    buf = adjoint(cache.heights, cache.colors, cell, off, cache.gain, cache.has_gain,
                  rays.s * rays.s, cache.k, cache.kind, cache.start, d_img, chunk, lo, span)
    reduce = reduce_bands if par else reduce_bands_serial
    d_h, d_c = reduce(buf, lo, hi, span, rays.n_cells, SMOOTH_STRIDE)
    g = rays.grid
    return d_h.reshape(g.shape), d_c.reshape(*g.shape, 3)


def faces_fwd(heights: np.ndarray, faces: np.ndarray, rays: ViewRays, k: float, kind: str,
              gain_top: np.ndarray | None = None, gain_side: np.ndarray | None = None,
              ) -> tuple[np.ndarray, FacesKernelCache]:
    """faces.render_faces: (image (H, W, 3), cache)."""
    h = _with_sentinel(heights, rays, 1, NEVER).ravel()
    f = _with_sentinel(faces, rays, 15, 0.0)
    gt, has_top = _slot_array(gain_top, rays)
    gs, has_side = _slot_array(gain_side, rays)
    code = KINDS[kind]
    run = faces_forward if _parallel(rays) else faces_forward_serial
    img, start, lo, hi = run(h, f, *_slots(rays), gt, gs, has_top, has_side, rays.s * rays.s,
                             float(k), code)
    cache = FacesKernelCache(rays, h, f, float(k), code, gt, gs, has_top, has_side, start, (lo, hi))
    return img.reshape(rays.height, rays.width, 3), cache


def faces_vjp(cache: FacesKernelCache, d_image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """faces.render_faces_vjp: (d_heights (ny, nx), d_faces (ny, nx, 5, 3))."""
    rays = cache.rays
    d_img = np.ascontiguousarray(d_image, dtype=np.float64).reshape(-1, 3)
    chunk, lo, hi, span = plan_chunks(*cache.bands, rays.n_cells, FACES_STRIDE)
    par = _parallel(rays)
    adjoint = faces_adjoint if par else faces_adjoint_serial
    buf = adjoint(cache.heights, cache.faces, *_slots(rays), cache.gain_top, cache.gain_side,
                  cache.has_top, cache.has_side, rays.s * rays.s, cache.k, cache.kind, cache.start,
                  d_img, chunk, lo, span)
    reduce = reduce_bands if par else reduce_bands_serial
    d_h, d_f = reduce(buf, lo, hi, span, rays.n_cells, FACES_STRIDE)
    g = rays.grid
    return d_h.reshape(g.shape), d_f.reshape(*g.shape, 5, 3)
