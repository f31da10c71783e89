"""Differentiable renderer (the paper's formula) and its hand-written adjoint.

For a ray with slots i = 1..K ordered from the viewer's side (rays.py), the back-traced
boundary of slot i is ``y_i = h_i - off_i`` (mm; off_i = tan(el) * distance of the slot's
near edge from the anchor), the running maximum is ``M_i = max_{j <= i} y_j`` and

    colour = sum_i c_i * (a_{i-1} - a_i),   a_i = A(-M_i),  a_0 = 1,  a_K = 0,

with a smooth Heaviside A of width k (mm).  With the hard step A(x) = [x > 0] this is the
exact renderer: slot i is seen iff no earlier slot blocks (M_{i-1} <= 0) and it does
(y_i > 0).  a_K = 0 because the anchor slot always blocks (h >= h_min > 0), which keeps
the weights a partition of unity for any k.

Each primitive is a forward returning ``(out, cache)`` next to its VJP ``(cache, d_out)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.special import erfc

from .kernel import compiled
from .rays import ViewRays

if TYPE_CHECKING:
    from .smooth_nb import SmoothKernelCache

HEAVISIDES = ("tanh", "erfc", "circle", "circle-distance", "log")
DETERMINISTIC = ("tanh", "erfc", "circle")
_SQRT2 = np.sqrt(2.0)
_SQRT_2PI = np.sqrt(2.0 * np.pi)
#: height of the sentinel slot: it never blocks, and stays finite inside every Heaviside
NEVER = -1e30
#: blend_fwd switches to its sparse path below this fraction of non-zero weights
_SPARSE_BELOW = 0.5


# --- smooth Heaviside A(x / k) and its derivative -------------------------------------------


def heaviside(x: np.ndarray, k: float, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """A(x) and dA/dx for a smooth step of width k (x and k in mm).

    tanh: (1 + tanh(x/k)) / 2; erfc: the Gaussian CDF with sigma k; circle:
    (1 + x / sqrt(x^2 + k^2)) / 2.  The stochastic kinds use the probabilities of circle
    (circle-distance) and tanh (log) here; see :func:`sample_visibility`.
    """
    if kind in ("tanh", "log"):
        # in place: this runs on every (ray, slot) and temporaries cost more than tanh
        t = np.tanh(np.multiply(x, 1.0 / k, out=np.empty(np.shape(x))))
        da = np.multiply(t, t, out=np.empty_like(t))
        np.subtract(1.0, da, out=da)
        da *= 0.5 / k
        t += 1.0
        t *= 0.5
        return t, da
    if kind == "erfc":
        z = x / k
        return 0.5 * erfc(-z / _SQRT2), np.exp(-0.5 * z * z) / (_SQRT_2PI * k)
    if kind in ("circle", "circle-distance"):
        r = np.sqrt(x * x + k * k)
        return 0.5 * (1.0 + x / r), 0.5 * k * k / (r * r * r)
    raise ValueError(f"unknown heaviside {kind!r}; expected one of {HEAVISIDES}")


# --- primitive 1: gather heights and back-trace -----------------------------------------------


def backtrace_fwd(h_flat: np.ndarray, rays: ViewRays) -> tuple[np.ndarray, Any]:
    """y = h[cell] - off, shape (N, K); invalid slots get -1e30 (they never block; finite so
    that every Heaviside, circle's x / sqrt(x^2 + k^2) included, stays finite)."""
    h_ext = np.append(h_flat, NEVER)
    return h_ext[rays.cell] - rays.off, rays


def backtrace_vjp(cache: ViewRays, d_y: np.ndarray) -> np.ndarray:
    """d_h (n_cells,) from d_y (N, K): scatter-add over every slot that reads the bar."""
    rays = cache
    d = np.bincount(rays.cell.ravel(), weights=d_y.ravel(), minlength=rays.n_cells + 1)
    return d[: rays.n_cells]


# --- primitive 2: running maximum along each ray --------------------------------------------


def cummax_fwd(y: np.ndarray) -> tuple[np.ndarray, Any]:
    """M_i = max_{j <= i} y_j along axis 1, and the arg-max of each M_i."""
    # one column at a time: ufunc.accumulate along a short axis 1 runs a tiny inner loop
    # per ray and is several times slower than K whole-column passes
    n, k = y.shape
    m = np.empty_like(y)
    arg = np.zeros((n, k), np.int32)
    m[:, 0] = y[:, 0]
    for i in range(1, k):
        np.maximum(m[:, i - 1], y[:, i], out=m[:, i])
    new = y >= m  # slot i sets a new running max (ties: the later slot wins)
    for i in range(1, k):
        arg[:, i] = arg[:, i - 1]
        np.copyto(arg[:, i], np.int32(i), where=new[:, i])
    return m, arg


def cummax_vjp(cache: np.ndarray, d_m: np.ndarray) -> np.ndarray:
    """d_y: each M_i passes its gradient to its arg-max."""
    arg = cache
    n, k = arg.shape
    flat = (np.arange(n, dtype=np.int64)[:, None] * k + arg).ravel()
    return np.bincount(flat, weights=d_m.ravel(), minlength=n * k).reshape(n, k)


# --- primitive 3: visibility weights -----------------------------------------------------------


def weights_fwd(m: np.ndarray, k: float, kind: str) -> tuple[np.ndarray, Any]:
    """w_i = a_{i-1} - a_i with a_i = A(-M_i), a_0 = 1 and the anchor slot's a_K = 0."""
    a, da = heaviside(-m, k, kind)
    a[:, -1] = 0.0
    da[:, -1] = 0.0
    wgt = np.empty_like(a)
    np.subtract(1.0, a[:, 0], out=wgt[:, 0])
    np.subtract(a[:, :-1], a[:, 1:], out=wgt[:, 1:])
    return wgt, da


def weights_vjp(cache: np.ndarray, d_w: np.ndarray) -> np.ndarray:
    """d_M from d_w: a_i enters w_i with -1 and w_{i+1} with +1; da/dM = -A'(-M)."""
    da = cache
    d_m = np.empty_like(d_w)
    np.subtract(d_w[:, :-1], d_w[:, 1:], out=d_m[:, :-1])  # = -d_a
    d_m[:, -1] = 0.0
    d_m *= da
    return d_m


# --- primitive 4: blend colours and average rays into pixels ----------------------------------


def blend_fwd(wgt: np.ndarray, c_flat: np.ndarray, rays: ViewRays) -> tuple[np.ndarray, Any]:
    """Pixel colours (H, W, 3) = mean over each pixel's rays of sum_i w_i c[cell_i]."""
    # channel-major colours: np.take from a contiguous 1-D table is the fastest gather
    c_ext = np.zeros((3, c_flat.shape[0] + 1))
    c_ext[:, :-1] = c_flat.T
    ray_rgb = np.empty((rays.n_rays, 3))
    # with a narrow Heaviside most weights are exactly 0 (tanh saturates in float64), so
    # blend only the non-zero slots when they are few; results equal up to summation order
    nz = np.flatnonzero(wgt)
    sparse = None
    if nz.size < _SPARSE_BELOW * wgt.size:
        w_nz = wgt.ravel()[nz]
        cell_nz = rays.cell.ravel()[nz].astype(np.intp)
        ray_nz = nz // wgt.shape[1]
        sparse = (w_nz, cell_nz, ray_nz)
        for ch in range(3):
            ray_rgb[:, ch] = np.bincount(
                ray_nz, weights=w_nz * np.take(c_ext[ch], cell_nz), minlength=rays.n_rays
            )
    else:
        gathered = np.empty(rays.cell.shape)  # one buffer for the three channels
        for ch in range(3):
            np.take(c_ext[ch], rays.cell, out=gathered, mode="clip")  # clip: unbuffered out
            ray_rgb[:, ch] = np.einsum("nk,nk->n", wgt, gathered)
    img = ray_rgb.reshape(rays.height, rays.width, rays.s * rays.s, 3).mean(axis=2)
    return img, (wgt, c_ext, rays, sparse)


def blend_vjp(cache: Any, d_img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(d_w (N, K), d_c (n_cells, 3)) from d_img (H, W, 3)."""
    wgt, c_ext, rays, sparse = cache
    ss = rays.s * rays.s
    d_ray = np.repeat(d_img.reshape(-1, 3) / ss, ss, axis=0)
    cell = None if sparse else rays.cell.ravel().astype(np.intp)  # intp once, not 3x
    d_w = np.empty_like(wgt)
    d_c = np.zeros((rays.n_cells, 3))
    tmp = np.empty_like(wgt)
    for ch in range(3):
        # d_w = sum over channels of c[cell] * d_ray, gathered into reused buffers
        np.take(c_ext[ch], rays.cell, out=d_w if ch == 0 else tmp, mode="clip")
        if ch == 0:
            d_w *= d_ray[:, :1]
        else:
            tmp *= d_ray[:, ch : ch + 1]
            d_w += tmp
        if sparse:  # d_c only gets contributions from slots with non-zero weight
            w_nz, cell_nz, ray_nz = sparse
            contrib = w_nz * np.take(d_ray[:, ch], ray_nz)
            d_c[:, ch] += np.bincount(cell_nz, weights=contrib, minlength=rays.n_cells + 1)[
                : rays.n_cells
            ]
            continue
        np.multiply(wgt, d_ray[:, ch : ch + 1], out=tmp)
        d_c[:, ch] += np.bincount(cell, weights=tmp.ravel(), minlength=rays.n_cells + 1)[
            : rays.n_cells
        ]
    return d_w, d_c


# --- stochastic variants -------------------------------------------------------------------------


def sample_weights(m: np.ndarray, k: float, kind: str, rng: np.random.Generator) -> tuple[np.ndarray, Any]:
    """Hard weights from one uniform draw u per ray: a_i = [u < A(-M_i)].

    Since A(-M_i) falls monotonically along the ray, this is a Bernoulli draw of each
    slot's visibility with the smooth probabilities, consistent along the ray (equivalently,
    a hard render with the blocking threshold jittered by a draw from A').  The VJP is the
    straight-through one: the derivative of the expected weights (weights_vjp of the smooth A).
    """
    a, da = heaviside(-m, k, kind)
    a[:, -1] = 0.0
    da[:, -1] = 0.0
    u = rng.random((m.shape[0], 1))
    hard = (u < a).astype(np.float64)
    return -np.diff(hard, axis=1, prepend=1.0), da


# --- whole renderer ------------------------------------------------------------------------------


@dataclass(frozen=True)
class SmoothCache:
    """Everything render_smooth_vjp needs."""

    rays: ViewRays
    arg: np.ndarray
    da: np.ndarray
    blend: Any
    gain: np.ndarray | None = None


def render_smooth(
    heights: np.ndarray,
    colors: np.ndarray,
    rays: ViewRays,
    k: float,
    kind: str = "tanh",
    rng: np.random.Generator | None = None,
    gain: np.ndarray | None = None,
) -> tuple[np.ndarray, SmoothCache | SmoothKernelCache]:
    """Smooth image of one view.

    Parameters
    ----------
    heights : ndarray of shape (ny, nx) of rays.grid, mm above the base.
    colors : ndarray of shape (ny, nx, 3), sRGB.
    rays : ViewRays.
    k : float, mm, width of the smooth Heaviside (k -> 0 gives the exact image).
    kind : one of HEAVISIDES; the stochastic ones need ``rng``.
    gain : ndarray of shape (N, K) or None, a factor on each slot's colour (the overcast
        sky's brightness where that slot would be seen, held fixed: optimize/lighting.py).

    Returns
    -------
    image : ndarray of shape (rays.height, rays.width, 3).
    cache : SmoothCache (or, from the compiled kernel, SmoothKernelCache) for render_smooth_vjp.

    The deterministic kinds run the compiled kernel (smooth_nb.py) unless PARALLAX_KERNEL=numpy
    (kernel.py); the code below is the NumPy reference it is tested against.
    """
    if kind in DETERMINISTIC and compiled():
        from .smooth_nb import smooth_fwd  # numba loads only when a kernel runs

        return smooth_fwd(heights, colors, rays, k, kind, gain)
    y, bt = backtrace_fwd(np.asarray(heights).ravel(), rays)
    m, arg = cummax_fwd(y)
    if kind in DETERMINISTIC:
        wgt, da = weights_fwd(m, k, kind)
    elif kind in ("circle-distance", "log"):
        if rng is None:
            raise ValueError(f"heaviside {kind!r} is stochastic and needs rng=")
        wgt, da = sample_weights(m, k, kind, rng)
    else:
        raise ValueError(f"unknown heaviside {kind!r}; expected one of {HEAVISIDES}")
    img, bl = blend_fwd(wgt if gain is None else wgt * gain, np.asarray(colors).reshape(-1, 3), rays)
    return img, SmoothCache(rays=bt, arg=arg, da=da, blend=bl, gain=gain)


def render_smooth_vjp(cache: SmoothCache | SmoothKernelCache, d_image: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Gradients (d_heights (ny, nx), d_colors (ny, nx, 3)) of <d_image, image>."""
    if not isinstance(cache, SmoothCache):  # the compiled kernel's forward made it
        from .smooth_nb import smooth_vjp

        return smooth_vjp(cache, d_image)
    d_w, d_c = blend_vjp(cache.blend, d_image)
    if cache.gain is not None:
        d_w *= cache.gain
    d_m = weights_vjp(cache.da, d_w)
    d_y = cummax_vjp(cache.arg, d_m)
    d_h = backtrace_vjp(cache.rays, d_y)
    g = cache.rays.grid
    return d_h.reshape(g.shape), d_c.reshape(*g.shape, 3)
