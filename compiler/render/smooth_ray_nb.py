"""Per-ray pieces of the compiled smooth renderers (smooth_nb.py drives them over blocks of
pixels and chunks of rays): the Heaviside, the events of a ray, its colour and its adjoint.

A ray is a row r of the (N, K) slot arrays cell / off (rays.ViewRays); h (n + 1,) and the
colours end with the sentinel (NEVER, black).  The model and the event walk are described in
smooth_nb.py's docstring.  The helpers that sit in the loops over rays are inlined into them
(``inline="always"``: LLVM leaves the larger ones as calls otherwise).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numba.cpython.unsafe.numbers import trailing_zeros

#: kind -> code of the deterministic Heavisides the kernels implement
KINDS = {"tanh": 0, "erfc": 1, "circle": 2}
#: height of the sentinel slot (smooth.NEVER): it never blocks
NEVER = -1e30
#: |x / k| beyond which the reference's A (smooth.heaviside) is exactly 0 or 1 and A' = 0 in
#: float64 (tanh(20) rounds to 1; exp(-800) and erfc(28) underflow); circle never saturates
SATURATE = (20.0, 40.0, math.inf)
_SQRT2 = math.sqrt(2.0)
_SQRT_2PI = math.sqrt(2.0 * math.pi)
#: options of every kernel (compiled once per machine: cache=True)
OPTS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}
INLINE = {**OPTS, "inline": "always"}
#: rays of at most this many slots keep their events as the bits of a uint64 (else the first
#: event slot, and the adjoint walks the slots again)
MASK_SLOTS = 64


@nb.njit(**OPTS)
def z_of(x: float, k: float, inv_k: float, kind: int) -> float:
    """x / k as step computes it (the saturation tests must agree with step's)."""
    return x / k if kind == 1 else x * inv_k


@nb.njit(**OPTS)
def step(x: float, k: float, inv_k: float, kind: int, sat: float) -> tuple[float, float]:
    """A(x) and dA/dx (smooth.heaviside), exactly (1, 0) or (0, 0) beyond |x / k| > sat."""
    z = z_of(x, k, inv_k, kind)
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


@nb.njit(**INLINE)
def skip_seen(h, cell, off, r, k, inv_k, kind, sat):
    """First slot of ray r whose running max M leaves A's saturated top (the anchor at most)."""
    kk = cell.shape[1]
    m = -math.inf
    for i in range(kk - 1):
        m = max(m, h[cell[r, i]] - off[r, i])
        if z_of(-m, k, inv_k, kind) <= sat:
            return i
    return kk - 1


@nb.njit(**INLINE)
def events(h, cell, off, r, i0, k, inv_k, kind, sat, ev):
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
        if z_of(-m, k, inv_k, kind) < -sat:
            return cnt
    ev[cnt] = kk - 1
    return cnt + 1


@nb.njit(**INLINE)
def keep_events(ev, cnt, kk):
    """What the forward keeps of a ray's events for the adjoint (8 bytes): their slots as
    bits when the ray has at most MASK_SLOTS slots, else the first one (ev[0], i0)."""
    if kk > MASK_SLOTS:
        return np.uint64(ev[0])
    m = np.uint64(0)
    for e in range(cnt):
        m |= np.uint64(1) << np.uint64(ev[e])
    return m


@nb.njit(**INLINE)
def recall_events(h, cell, off, r, kept, k, inv_k, kind, sat, ev):
    """Ray r's events into ev from what keep_events kept (the bits in increasing order, or the
    slots walked again from the first event); returns their number."""
    if cell.shape[1] > MASK_SLOTS:
        return events(h, cell, off, r, np.int64(kept), k, inv_k, kind, sat, ev)
    cnt = 0
    m = kept
    while m:
        ev[cnt] = trailing_zeros(m)
        cnt += 1
        m &= m - np.uint64(1)
    return cnt


@nb.njit(**INLINE)
def events_band(h, cell, off, r, i0, k, inv_k, kind, sat, ev, lo, hi):
    """events() for the forward, also widening (lo, hi) by the bars of the events (the only
    ones the ray's adjoint writes; not the sentinel n_cells): (count, lo, hi)."""
    kk, n_cells = cell.shape[1], h.shape[0] - 1
    m = -math.inf
    cnt = 0
    for i in range(i0, kk - 1):
        ci = cell[r, i]
        y = h[ci] - off[r, i]
        ev[cnt] = i
        new = y >= m
        cnt += new
        lo = min(lo, ci if new else lo)  # the sentinel's n_cells never lowers lo
        hi = max(hi, ci if new and ci != n_cells else hi)
        m = max(m, y)
        if z_of(-m, k, inv_k, kind) < -sat:
            return cnt, lo, hi
    ev[cnt] = kk - 1
    ci = cell[r, kk - 1]
    if ci != n_cells:
        lo, hi = min(lo, ci), max(hi, ci)
    return cnt + 1, lo, hi


@nb.njit(**OPTS)
def slot_color(f, ci, face, s, g_top, g_side):
    """Per-face colour of one slot, top * g_top + s * (side * g_side - top * g_top) per
    channel, and the bracket (the colour's derivative in s)."""
    t0, t1, t2 = f[ci, 0] * g_top, f[ci, 1] * g_top, f[ci, 2] * g_top
    b = 3 * face
    d0, d1, d2 = f[ci, b] * g_side - t0, f[ci, b + 1] * g_side - t1, f[ci, b + 2] * g_side - t2
    return t0 + s * d0, t1 + s * d1, t2 + s * d2, d0, d1, d2


@nb.njit(**INLINE)
def ray_rgb(h, c, cell, off, gain, has_gain, r, ev, cnt, k, inv_k, kind, sat):
    """Colour of ray r of the smooth renderer from its events (h, c with the sentinel row)."""
    kk = cell.shape[1]
    acc0 = acc1 = acc2 = 0.0
    a_prev = 1.0
    for e in range(cnt):
        i = ev[e]
        ci = cell[r, i]
        a = 0.0 if i == kk - 1 else step(off[r, i] - h[ci], k, inv_k, kind, sat)[0]
        w = (a_prev - a) * gain[r, i] if has_gain else a_prev - a
        acc0 += w * c[ci, 0]
        acc1 += w * c[ci, 1]
        acc2 += w * c[ci, 2]
        a_prev = a
    return acc0, acc1, acc2


@nb.njit(**INLINE)
def face_ray_rgb(h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, r, ev, cnt, k, inv_k,
                  kind, sat):
    """Colour of ray r of the per-face renderer from its events (f: (n_cells + 1, 15))."""
    kk, n_cells = cell.shape[1], h.shape[0] - 1
    acc0 = acc1 = acc2 = 0.0
    a_prev = 1.0
    for e in range(cnt):
        i = ev[e]
        ci = cell[r, i]
        a = 0.0 if i == kk - 1 else step(off[r, i] - h[ci], k, inv_k, kind, sat)[0]
        w = a_prev - a
        if w != 0.0 and ci != n_cells:
            s = step(h[ci] - min(off_out[r, i], 1e30), k, inv_k, kind, sat)[0]
            col = slot_color(f, ci, face[r, i], s, gt[r, i] if has_gt else 1.0,
                              gs[r, i] if has_gs else 1.0)
            acc0 += w * col[0]
            acc1 += w * col[1]
            acc2 += w * col[2]
        a_prev = a
    return acc0, acc1, acc2



# --- adjoint of one ray --------------------------------------------------------------------------


@nb.njit(**INLINE)
def ray_adjoint(h, c, cell, off, gain, has_gain, r, ev, cnt, k, inv_k, kind, sat, g0, g1, g2,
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
            a, da = step(-y, k, inv_k, kind, sat)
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


@nb.njit(**OPTS)
def face_scatter(buf, b, fc, s, ds, e0, e1, e2, g_top, g_side, dc0, dc1, dc2):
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


@nb.njit(**INLINE)
def face_ray_adjoint(h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, r, ev, cnt, k,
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
            a, da = step(-y, k, inv_k, kind, sat)
        else:
            a, da = a_prev, da_run
        m = max(m, y)
        w = a_prev - a
        dw = 0.0
        if ci != n_cells and (w != 0.0 or da_run != 0.0 or da != 0.0):
            g_top, g_side = gt[r, i] if has_gt else 1.0, gs[r, i] if has_gs else 1.0
            s, ds = step(h[ci] - min(off_out[r, i], 1e30), k, inv_k, kind, sat)
            fc = face[r, i]
            c0, c1, c2, e0, e1, e2 = slot_color(f, ci, fc, s, g_top, g_side)
            dw = c0 * g0 + c1 * g1 + c2 * g2
            if w != 0.0:
                face_scatter(buf, (ci - lo) * 16, fc, s, ds, e0, e1, e2, g_top, g_side,
                              w * g0, w * g1, w * g2)
        if da_run != 0.0 and arg != n_cells:
            buf[(arg - lo) * 16] += (dw_run - dw) * da_run
        a_prev, da_run, dw_run, arg = a, da, dw, ci


