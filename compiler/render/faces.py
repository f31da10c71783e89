"""Smooth renderer with per-face colours (segment-aware optimisation) and its adjoint.

Like smooth.py, but every bar has five colours, ``faces[r, c, f]`` for f = geometry.FACE_*
(top, +x, -x, +y, -y).  Slot i of a ray is seen on its side (the face the ray enters
through) when the bar is at least ``off_out_i`` tall, and on its top otherwise, so its
colour is blended with a smooth side indicator ``s_i = A(h_i - off_out_i)``:

    col_i = (1 - s_i) * faces[cell_i, top] + s_i * faces[cell_i, face_i].

As k -> 0 this is the exact renderer shading each face with its own colour.  The
visibility weights are smooth.py's (same primitives, reused).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..model.geometry import FACE_TOP
from .kernel import compiled
from .rays import ViewRays
from .smooth import (
    DETERMINISTIC,
    NEVER,
    backtrace_fwd,
    backtrace_vjp,
    cummax_fwd,
    cummax_vjp,
    heaviside,
    weights_fwd,
    weights_vjp,
)

if TYPE_CHECKING:
    from .smooth_nb import FacesKernelCache


def side_fwd(h_flat: np.ndarray, rays: ViewRays, k: float, kind: str) -> tuple[np.ndarray, Any]:
    """Side indicator s (N, K) = A(h[cell] - off_out) and its cache (dA)."""
    h_ext = np.append(h_flat, NEVER)
    x = h_ext[rays.cell] - np.minimum(rays.off_out, 1e30)
    s, ds = heaviside(x, k, kind)
    return s, ds


def side_vjp(cache: np.ndarray, rays: ViewRays, d_s: np.ndarray) -> np.ndarray:
    """d_h (n_cells,) from d_s (N, K)."""
    d = np.bincount(rays.cell.ravel(), weights=(cache * d_s).ravel(), minlength=rays.n_cells + 1)
    return d[: rays.n_cells]


def face_blend_fwd(wgt: np.ndarray, s: np.ndarray, faces: np.ndarray, rays: ViewRays,
                   gain_top: np.ndarray | None = None, gain_side: np.ndarray | None = None,
                   ) -> tuple[np.ndarray, Any]:
    """Pixel colours (H, W, 3) from weights, side indicators and faces (n_cells, 5, 3); the
    optional gains (N, K) scale each slot's top and side colour (the sky's brightness)."""
    f_ext = np.vstack([faces.reshape(-1, 3), np.zeros((5, 3))])
    top = f_ext[rays.cell.astype(np.int64) * 5 + FACE_TOP]
    side = f_ext[rays.cell.astype(np.int64) * 5 + rays.face]
    if gain_top is not None:
        top = top * gain_top[..., None]
    if gain_side is not None:
        side = side * gain_side[..., None]
    col = top + s[..., None] * (side - top)
    ray_rgb = np.einsum("nk,nkc->nc", wgt, col)
    img = ray_rgb.reshape(rays.height, rays.width, rays.s * rays.s, 3).mean(axis=2)
    return img, (wgt, s, top, side, col, gain_top, gain_side)


def face_blend_vjp(cache: Any, rays: ViewRays, d_img: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(d_w (N, K), d_s (N, K), d_faces (n_cells, 5, 3)) from d_img."""
    wgt, s, top, side, col, gain_top, gain_side = cache
    ss = rays.s * rays.s
    d_ray = np.repeat(d_img.reshape(-1, 3) / ss, ss, axis=0)
    d_w = np.einsum("nkc,nc->nk", col, d_ray)
    d_col = wgt[..., None] * d_ray[:, None, :]
    d_s = np.einsum("nkc,nkc->nk", side - top, d_col)
    n5 = rays.n_cells * 5 + 5
    cell = rays.cell.astype(np.int64).ravel()
    top_key = cell * 5 + FACE_TOP
    side_key = cell * 5 + rays.face.ravel()
    d_f = np.zeros((n5, 3))
    sr = s.ravel()
    w_top = 1.0 - sr if gain_top is None else (1.0 - sr) * gain_top.ravel()
    w_side = sr if gain_side is None else sr * gain_side.ravel()
    for ch in range(3):
        dc = d_col[..., ch].ravel()
        d_f[:, ch] += np.bincount(top_key, weights=w_top * dc, minlength=n5)
        d_f[:, ch] += np.bincount(side_key, weights=w_side * dc, minlength=n5)
    return d_w, d_s, d_f[: rays.n_cells * 5].reshape(rays.n_cells, 5, 3)


@dataclass(frozen=True)
class FacesCache:
    """Everything render_faces_vjp needs."""

    rays: ViewRays
    arg: np.ndarray
    da: np.ndarray
    ds: np.ndarray
    blend: Any


def render_faces(
    heights: np.ndarray, faces: np.ndarray, rays: ViewRays, k: float, kind: str = "tanh",
    gain_top: np.ndarray | None = None, gain_side: np.ndarray | None = None,
) -> tuple[np.ndarray, FacesCache | FacesKernelCache]:
    """Smooth image of one view with per-face colours.

    Parameters
    ----------
    heights : ndarray (ny, nx), mm above the base.
    faces : ndarray (ny, nx, 5, 3), sRGB per face (index geometry.FACE_*).
    rays, k, kind : as smooth.render_smooth (deterministic kinds only).
    gain_top, gain_side : ndarray (N, K) or None, factors on each slot's top and side colour
        (the overcast sky's brightness there, held fixed: optimize/lighting.py).

    Runs the compiled kernel (smooth_nb.py) unless PARALLAX_KERNEL=numpy (kernel.py); the code
    below is the NumPy reference it is tested against.
    """
    if kind not in DETERMINISTIC:
        raise ValueError(f"render_faces supports {DETERMINISTIC}, got {kind!r}")
    if compiled():
        from .smooth_nb import faces_fwd  # numba loads only when a kernel runs

        return faces_fwd(heights, faces, rays, k, kind, gain_top, gain_side)
    h_flat = np.asarray(heights).ravel()
    y, bt = backtrace_fwd(h_flat, rays)
    m, arg = cummax_fwd(y)
    wgt, da = weights_fwd(m, k, kind)
    s, ds = side_fwd(h_flat, rays, k, kind)
    img, bl = face_blend_fwd(wgt, s, np.asarray(faces), rays, gain_top, gain_side)
    return img, FacesCache(bt, arg, da, ds, bl)


def render_faces_vjp(cache: FacesCache | FacesKernelCache, d_image: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Gradients (d_heights (ny, nx), d_faces (ny, nx, 5, 3)) of <d_image, image>."""
    if not isinstance(cache, FacesCache):  # the compiled kernel's forward made it
        from .smooth_nb import faces_vjp

        return faces_vjp(cache, d_image)
    rays = cache.rays
    d_w, d_s, d_f = face_blend_vjp(cache.blend, rays, d_image)
    d_m = weights_vjp(cache.da, d_w)
    d_y = cummax_vjp(cache.arg, d_m)
    d_h = backtrace_vjp(rays, d_y) + side_vjp(cache.ds, rays, d_s)
    g = rays.grid
    return d_h.reshape(g.shape), d_f.reshape(*g.shape, 5, 3)
