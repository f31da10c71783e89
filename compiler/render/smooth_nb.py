"""Compiled (numba) forward and adjoint of the smooth renderers (smooth.py, faces.py).

The NumPy reference's model, walked ray by ray instead of as (N, K) slot arrays.  Along a ray
the running maximum M_i only changes at a few slots (the *events*: a new maximum, a tie, the
anchor); elsewhere a_i = A(-M_i) repeats, w_i = a_{i-1} - a_i = 0 and A' is the run's, so
only events cost a Heaviside, a colour gather and scatters.  Per ray (smooth_ray_nb.py):

1. skip the slots seen with certainty (M so low that A = 1 and A' = 0 exactly in float64:
   no colour, no gradient), a branch-free running max;
2. list the events (branch-free: each slot's index is written, the count grows if it is one)
   up to the slot where A saturates to exactly 0 (M only grows, so every later weight and
   derivative is 0 too);
3. forward: colour = sum over events of w_e c_e.  Adjoint: d_c += w_e d_ray at each event,
   and a run of slots between events sends sum_j (d_w_j - d_w_{j+1}) A' = (d_w_start -
   d_w_next_event) A' to the bar holding M, so d_w is only needed at events.

The forward keeps each ray's events (8 bytes a ray: their slots as the bits of a uint64 for
rays of at most 64 slots, so the adjoint does not walk the slots again; else the first slot of
step 2) and the range of bars the events of each block of pixels touch; the adjoint recomputes
the rest from the inputs (the cache holds no (N, K) intermediates).  The Heaviside
expressions are smooth.heaviside's, but tanh's A is computed as 1 / (1 + exp(-2z)) (libm's
tanh is 4x slower, and NumPy's own SIMD tanh differs from libm's in the last bit anyway) and
every kind saturates exactly beyond |x / k| > SATURATE.  Sums run in a different order than
NumPy's einsum / bincount: results agree to rounding, and bit for bit where the arithmetic is
the same (tests/test_kernels.py).

Scatter-adds are race-free and deterministic whatever the number of threads: rays are cut
into fixed chunks of CHUNK_PIXELS pixels; each chunk (one prange iteration) zeroes and
accumulates into its own buffer over the band of bars its rays' events touch (a chunk of
image rows touches a band of grid rows), and the bands are summed per bar in chunk order, in
parallel over blocks of bars that zero their own outputs.  So a forward is one parallel
region and an adjoint two (no parallel np.zeros regions around them), and every prange hands
out its iterations one at a time (numba's parallel chunk size 1: a thread that finishes, or a
core that another job leaves free, takes the next block instead of waiting on a static half).
Which thread runs an iteration never changes a sum.  Views with fewer than PARALLEL_SLOTS
slots run serial twins of the same drivers (a parallel region costs more than such a view's
work): same chunks, same sums, same bytes.  Compiled once per machine (``cache=True``), each
twin on its first use.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numba as nb
import numpy as np

from .rays import ViewRays
from .smooth_ray_nb import (
    KINDS,
    NEVER,
    OPTS,
    SATURATE,
    events_band,
    face_ray_adjoint,
    face_ray_rgb,
    keep_events,
    ray_adjoint,
    ray_rgb,
    recall_events,
    skip_seen,
)

__all__ = ["KINDS", "NEVER", "SATURATE", "FacesKernelCache", "SmoothKernelCache", "faces_fwd",
           "faces_vjp", "plan_chunks", "smooth_fwd", "smooth_vjp"]

#: pixels per adjoint chunk (the unit of parallel work and of the scatter buffers; a multiple
#: of FWD_BLOCK)
CHUNK_PIXELS = 1024
#: pixels per forward block (parallel work, and the unit of the adjoint's bands)
FWD_BLOCK = 64
#: chunks a view's adjoint is cut into at least, when it has that many forward blocks
MIN_CHUNKS = 16
#: cells per block of the final reduction
_BLOCK = 4096
#: views with fewer ray slots (N * K) run the serial twins of the drivers
PARALLEL_SLOTS = 1 << 17
#: chunk buffers with fewer values are summed on the calling thread (a parallel region costs
#: more than such a sum)
REDUCE_PARALLEL = 1 << 16
#: the chunk buffers may hold at most this many values per cell slot (else chunks merge)
_BUF_FACTOR = 8
_BUF_MIN = 1 << 21
#: accumulator values per cell: d_h and 3 colours (smooth), d_h and 5 x 3 face colours
SMOOTH_STRIDE = 4
FACES_STRIDE = 16
#: iterations numba hands a thread at a time in every prange of these drivers
_PAR_CHUNK = 1


# --- forward: blocks of pixels -------------------------------------------------------------------


@nb.njit(**OPTS)
def _fwd_out(cell, ss):
    """Uninitialised (image, start, lo, hi) of a forward over cell's rays (every block writes
    its own pixels, starts and band)."""
    n_pix = cell.shape[0] // ss
    n_blk = (n_pix + FWD_BLOCK - 1) // FWD_BLOCK
    return (np.empty((n_pix, 3)), np.empty(cell.shape[0], np.uint64), np.empty(n_blk, np.int64),
            np.empty(n_blk, np.int64))


@nb.njit(**OPTS)
def _smooth_block(blk, h, c, cell, off, gain, has_gain, ss, k, kind, img, start, lo, hi):
    """Pixels blk * FWD_BLOCK ... of the smooth renderer into img, start, lo[blk], hi[blk]."""
    n_cells, inv_k, sat = h.shape[0] - 1, 1.0 / k, SATURATE[kind]
    ev = np.empty(cell.shape[1] + 1, np.int64)
    b_lo, b_hi = n_cells, -1
    for p in range(blk * FWD_BLOCK, min(img.shape[0], (blk + 1) * FWD_BLOCK)):
        s0 = s1 = s2 = 0.0
        for r in range(p * ss, (p + 1) * ss):
            i0 = skip_seen(h, cell, off, r, k, inv_k, kind, sat)
            cnt, b_lo, b_hi = events_band(h, cell, off, r, i0, k, inv_k, kind, sat, ev, b_lo, b_hi)
            start[r] = keep_events(ev, cnt, cell.shape[1])
            r0, r1, r2 = ray_rgb(h, c, cell, off, gain, has_gain, r, ev, cnt, k, inv_k, kind, sat)
            s0 += r0
            s1 += r1
            s2 += r2
        img[p, 0], img[p, 1], img[p, 2] = s0 / ss, s1 / ss, s2 / ss
    lo[blk], hi[blk] = b_lo, b_hi


@nb.njit(**OPTS)
def _faces_block(blk, h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind, img,
                 start, lo, hi):
    """Pixels blk * FWD_BLOCK ... of the per-face renderer (f: (n + 1, 15), black last)."""
    n_cells, inv_k, sat = h.shape[0] - 1, 1.0 / k, SATURATE[kind]
    ev = np.empty(cell.shape[1] + 1, np.int64)
    b_lo, b_hi = n_cells, -1
    for p in range(blk * FWD_BLOCK, min(img.shape[0], (blk + 1) * FWD_BLOCK)):
        s0 = s1 = s2 = 0.0
        for r in range(p * ss, (p + 1) * ss):
            i0 = skip_seen(h, cell, off, r, k, inv_k, kind, sat)
            cnt, b_lo, b_hi = events_band(h, cell, off, r, i0, k, inv_k, kind, sat, ev, b_lo, b_hi)
            start[r] = keep_events(ev, cnt, cell.shape[1])
            r0, r1, r2 = face_ray_rgb(h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, r,
                                      ev, cnt, k, inv_k, kind, sat)
            s0 += r0
            s1 += r1
            s2 += r2
        img[p, 0], img[p, 1], img[p, 2] = s0 / ss, s1 / ss, s2 / ss
    lo[blk], hi[blk] = b_lo, b_hi


# The drivers, each in a parallel and a serial twin (small problems: a parallel region costs
# more than the work, and far more on a loaded machine).  Returns of the forwards: (image
# (n_pixels, 3), each ray's events (keep_events), (lo, hi) of the bars the events of each block
# of FWD_BLOCK pixels touch); h (n + 1,) and c (n + 1, 3) end with the sentinel (NEVER, black).
# The Python side runs the parallel twins under numba's parallel chunk size _PAR_CHUNK (set
# from Python: a kernel that sets it cannot be cached).


@nb.njit(parallel=True, **OPTS)
def smooth_forward(h, c, cell, off, gain, has_gain, ss, k, kind):
    """The smooth renderer's image, blocks of pixels in parallel."""
    img, start, lo, hi = _fwd_out(cell, ss)
    for blk in nb.prange(lo.shape[0]):
        _smooth_block(blk, h, c, cell, off, gain, has_gain, ss, k, kind, img, start, lo, hi)
    return img, start, lo, hi


@nb.njit(**OPTS)
def smooth_forward_serial(h, c, cell, off, gain, has_gain, ss, k, kind):
    """smooth_forward on one thread."""
    img, start, lo, hi = _fwd_out(cell, ss)
    for blk in range(lo.shape[0]):
        _smooth_block(blk, h, c, cell, off, gain, has_gain, ss, k, kind, img, start, lo, hi)
    return img, start, lo, hi


@nb.njit(parallel=True, **OPTS)
def faces_forward(h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind):
    """The per-face renderer's image, blocks of pixels in parallel."""
    img, start, lo, hi = _fwd_out(cell, ss)
    for blk in nb.prange(lo.shape[0]):
        _faces_block(blk, h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind,
                     img, start, lo, hi)
    return img, start, lo, hi


@nb.njit(**OPTS)
def faces_forward_serial(h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind):
    """faces_forward on one thread."""
    img, start, lo, hi = _fwd_out(cell, ss)
    for blk in range(lo.shape[0]):
        _faces_block(blk, h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind,
                     img, start, lo, hi)
    return img, start, lo, hi


# --- adjoint: one chunk of pixels per prange iteration, each with its own buffer ------------------


@nb.njit(**OPTS)
def _reduce_block(blk, buf, lo, hi, span, stride, d_h, d_x):
    """Bars blk * _BLOCK ... of the per-bar sums of the chunk buffers, chunk by chunk in order
    (the block's outputs zeroed first: they are allocated uninitialised)."""
    c0, c1 = blk * _BLOCK, min(d_h.shape[0], (blk + 1) * _BLOCK)
    d_h[c0:c1] = 0.0
    d_x[c0:c1] = 0.0
    for q in range(lo.shape[0]):
        for j in range(max(c0, lo[q]), min(c1, hi[q] + 1)):
            base = span[q] + (j - lo[q]) * stride
            d_h[j] += buf[base]
            for t in range(stride - 1):
                d_x[j, t] += buf[base + 1 + t]


@nb.njit(parallel=True, **OPTS)
def reduce_bands(buf, lo, hi, span, n_cells, stride):
    """(d_h (n,), the rest (n, stride - 1)) from the chunk buffers, blocks of bars in parallel."""
    d_h, d_x = np.empty(n_cells), np.empty((n_cells, stride - 1))
    for blk in nb.prange((n_cells + _BLOCK - 1) // _BLOCK):
        _reduce_block(blk, buf, lo, hi, span, stride, d_h, d_x)
    return d_h, d_x


@nb.njit(**OPTS)
def reduce_bands_serial(buf, lo, hi, span, n_cells, stride):
    """reduce_bands on one thread."""
    d_h, d_x = np.empty(n_cells), np.empty((n_cells, stride - 1))
    for blk in range((n_cells + _BLOCK - 1) // _BLOCK):
        _reduce_block(blk, buf, lo, hi, span, stride, d_h, d_x)
    return d_h, d_x


@nb.njit(**OPTS)
def _smooth_chunk(q, h, c, cell, off, gain, has_gain, ss, k, kind, start, d_img, chunk_pix, lo,
                  span, buf):
    """Chunk q's rays of the smooth renderer's adjoint into its part of buf (zeroed here)."""
    inv_k, sat = 1.0 / k, SATURATE[kind]
    part = buf[span[q] : span[q + 1]]
    part[:] = 0.0
    ev = np.empty(cell.shape[1] + 1, np.int64)
    for p in range(q * chunk_pix, min(d_img.shape[0], (q + 1) * chunk_pix)):
        g0, g1, g2 = d_img[p, 0] / ss, d_img[p, 1] / ss, d_img[p, 2] / ss
        for r in range(p * ss, (p + 1) * ss):
            cnt = recall_events(h, cell, off, r, start[r], k, inv_k, kind, sat, ev)
            ray_adjoint(h, c, cell, off, gain, has_gain, r, ev, cnt, k, inv_k, kind, sat, g0, g1,
                        g2, part, lo[q])


@nb.njit(**OPTS)
def _faces_chunk(q, h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind, start,
                 d_img, chunk_pix, lo, span, buf):
    """Chunk q's rays of the per-face renderer's adjoint into its part of buf (zeroed here)."""
    inv_k, sat = 1.0 / k, SATURATE[kind]
    part = buf[span[q] : span[q + 1]]
    part[:] = 0.0
    ev = np.empty(cell.shape[1] + 1, np.int64)
    for p in range(q * chunk_pix, min(d_img.shape[0], (q + 1) * chunk_pix)):
        g0, g1, g2 = d_img[p, 0] / ss, d_img[p, 1] / ss, d_img[p, 2] / ss
        for r in range(p * ss, (p + 1) * ss):
            cnt = recall_events(h, cell, off, r, start[r], k, inv_k, kind, sat, ev)
            face_ray_adjoint(h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, r, ev, cnt,
                             k, inv_k, kind, sat, g0, g1, g2, part, lo[q])


@nb.njit(parallel=True, **OPTS)
def smooth_adjoint(h, c, cell, off, gain, has_gain, ss, k, kind, start, d_img, chunk_pix, lo,
                   span):
    """Chunk buffers of the smooth renderer's adjoint (summed by reduce_bands), in parallel."""
    buf = np.empty(span[-1])
    for q in nb.prange(lo.shape[0]):
        _smooth_chunk(q, h, c, cell, off, gain, has_gain, ss, k, kind, start, d_img, chunk_pix, lo,
                      span, buf)
    return buf


@nb.njit(**OPTS)
def smooth_adjoint_serial(h, c, cell, off, gain, has_gain, ss, k, kind, start, d_img, chunk_pix,
                          lo, span):
    """smooth_adjoint on one thread."""
    buf = np.empty(span[-1])
    for q in range(lo.shape[0]):
        _smooth_chunk(q, h, c, cell, off, gain, has_gain, ss, k, kind, start, d_img, chunk_pix, lo,
                      span, buf)
    return buf


@nb.njit(parallel=True, **OPTS)
def faces_adjoint(h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind, start,
                  d_img, chunk_pix, lo, span):
    """Chunk buffers of the per-face renderer's adjoint, in parallel."""
    buf = np.empty(span[-1])
    for q in nb.prange(lo.shape[0]):
        _faces_chunk(q, h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind, start,
                     d_img, chunk_pix, lo, span, buf)
    return buf


@nb.njit(**OPTS)
def faces_adjoint_serial(h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind,
                         start, d_img, chunk_pix, lo, span):
    """faces_adjoint on one thread."""
    buf = np.empty(span[-1])
    for q in range(lo.shape[0]):
        _faces_chunk(q, h, f, cell, off, off_out, face, gt, gs, has_gt, has_gs, ss, k, kind, start,
                     d_img, chunk_pix, lo, span, buf)
    return buf


# --- Python side: caches and the functions smooth.py / faces.py dispatch to -----------------------


@nb.njit(**OPTS)
def _chunk_bands(lo, hi, per, stride, cap):
    """plan_chunks' loop: chunks of per blocks, doubled until their buffers fit in cap."""
    while True:
        n_q = (lo.shape[0] + per - 1) // per
        c_lo, c_hi = np.empty(n_q, np.int64), np.empty(n_q, np.int64)
        span = np.zeros(n_q + 1, np.int64)
        for q in range(n_q):
            b0, b1 = q * per, min(lo.shape[0], (q + 1) * per)
            c_lo[q], c_hi[q] = lo[b0:b1].min(), hi[b0:b1].max()
            span[q + 1] = span[q] + max(c_hi[q] - c_lo[q] + 1, 0) * stride
        if span[-1] <= cap or n_q <= 1:
            return per, c_lo, c_hi, span
        per *= 2


def plan_chunks(lo: np.ndarray, hi: np.ndarray, n_cells: int, stride: int
                ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """(pixels per chunk, lo, hi, buffer offsets) of the adjoint's chunks, from the forward's
    bands (lo, hi) per FWD_BLOCK pixels.

    Chunks are CHUNK_PIXELS, or smaller so that a view has MIN_CHUNKS of them when it has that
    many blocks (small views still give both threads work).  Depends on the image size, rays
    and heights only, never on the thread count (so the sums are the same with any number of
    threads).  Where bands are wide (wrapping rays touch the whole unit) neighbouring chunks
    merge until the buffers hold at most _BUF_FACTOR values per output.
    """
    per = max(CHUNK_PIXELS // FWD_BLOCK, 1)
    per = max(min(per, -(-lo.size // MIN_CHUNKS)), 1)
    cap = max(_BUF_FACTOR * n_cells * stride, _BUF_MIN)
    per, c_lo, c_hi, span = _chunk_bands(np.ascontiguousarray(lo, np.int64),
                                         np.ascontiguousarray(hi, np.int64), per, stride, cap)
    return per * FWD_BLOCK, c_lo, c_hi, span


def _parallel(rays: ViewRays) -> bool:
    """Is the view big enough for the parallel drivers?"""
    return rays.cell.size >= PARALLEL_SLOTS and nb.get_num_threads() > 1


@contextmanager
def _scheduled(par: bool) -> Iterator[None]:
    """numba's parallel chunk size _PAR_CHUNK for a parallel twin's prange, the caller's
    restored after (numba keeps it per thread; its own parallel_chunksize context is one
    shared object, so not safe for concurrent callers)."""
    saved = nb.set_parallel_chunksize(_PAR_CHUNK) if par else None
    try:
        yield
    finally:
        if saved is not None:
            nb.set_parallel_chunksize(saved)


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
    start: np.ndarray  # (N,) uint64: each ray's events (smooth_ray_nb.keep_events)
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
    par = _parallel(rays)
    with _scheduled(par):
        run = smooth_forward if par else smooth_forward_serial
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
    reduce = reduce_bands if par and span[-1] >= REDUCE_PARALLEL else reduce_bands_serial
    with _scheduled(par):
        buf = adjoint(cache.heights, cache.colors, cell, off, cache.gain, cache.has_gain,
                      rays.s * rays.s, cache.k, cache.kind, cache.start, d_img, chunk, lo, span)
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
    par = _parallel(rays)
    with _scheduled(par):
        run = faces_forward if par else faces_forward_serial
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
    reduce = reduce_bands if par and span[-1] >= REDUCE_PARALLEL else reduce_bands_serial
    with _scheduled(par):
        buf = adjoint(cache.heights, cache.faces, *_slots(rays), cache.gain_top, cache.gain_side,
                      cache.has_top, cache.has_side, rays.s * rays.s, cache.k, cache.kind,
                      cache.start, d_img, chunk, lo, span)
        d_h, d_f = reduce(buf, lo, hi, span, rays.n_cells, FACES_STRIDE)
    g = rays.grid
    return d_h.reshape(g.shape), d_f.reshape(*g.shape, 5, 3)
