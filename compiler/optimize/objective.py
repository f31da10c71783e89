"""The objective: weighted per-view MSE of the smooth render plus regularisers, with gradient.

``f(x) -> (value, gradient)`` for scipy's L-BFGS-B (``jac=True``).  x packs the free
parameters: heights (ny * nx, mm) then colours (ny * nx * 3, sRGB), or one of the two in
block coordinate descent.

Regularisers (each off when its weight is 0; both are corrected versions of the paper's
equations 9 and 10, whose printed signs would *reward* approaching the bounds and height
differences):
- barrier: ``-lam_b * mean(log((h - h_min) / span) + log((h_max - h) / span))``, >= 0 inside
  the bounds up to a constant and +inf at them, pushing heights inwards.
- neighbour: ``lam_n * mean |h_i - h_j|`` over 4-neighbour pairs, smoothed as
  ``sqrt(d^2 + eps^2)`` so that its gradient exists at d = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model.geometry import Grid
from ..model.problem import ViewTarget
from ..render.faces import render_faces, render_faces_vjp
from ..render.rays import ViewRays
from ..render.smooth import DETERMINISTIC, render_smooth, render_smooth_vjp


def view_mse_fwd(img: np.ndarray, target: ViewTarget) -> tuple[float, np.ndarray]:
    """Alpha-weighted MSE over pixels and channels, and d mse / d img (H, W, 3)."""
    wsum = float(target.alpha.sum())
    if wsum <= 0:
        return 0.0, np.zeros_like(img)
    diff = img - target.rgb
    wa = target.alpha[..., None] / (3.0 * wsum)
    return float((wa * diff * diff).sum()), 2.0 * wa * diff


def barrier(h: np.ndarray, h_min: float, h_max: float) -> tuple[float, np.ndarray]:
    """Log barrier (value, gradient) as in the module docstring, with lam = 1."""
    span = h_max - h_min
    lo = np.maximum(h - h_min, 1e-12) / span
    hi = np.maximum(h_max - h, 1e-12) / span
    n = h.size
    val = -float(np.log(lo).sum() + np.log(hi).sum()) / n
    grad = (-1.0 / (lo * span) + 1.0 / (hi * span)) / n
    return val, grad


def neighbour(h: np.ndarray, eps: float) -> tuple[float, np.ndarray]:
    """Smoothed L1 of 4-neighbour height differences (value, gradient), lam = 1."""
    grad = np.zeros_like(h)
    val = 0.0
    pairs = 0
    for axis in (0, 1):
        d = np.diff(h, axis=axis)
        r = np.sqrt(d * d + eps * eps)
        val += float(r.sum())
        pairs += d.size
        g = d / r
        if axis == 0:
            grad[1:, :] += g
            grad[:-1, :] -= g
        else:
            grad[:, 1:] += g
            grad[:, :-1] -= g
    pairs = max(pairs, 1)
    return val / pairs, grad / pairs


@dataclass
class Objective:
    """Loss of a design on a grid level; call with the packed free parameters.

    Attributes
    ----------
    grid : Grid of this level.
    rays : list of ViewRays, one per target.
    targets : list of ViewTarget.
    weights : ndarray (V,), view weights normalised to sum 1.
    h_min, h_max : float, mm.
    k : float, mm, width of the smooth Heaviside.
    kind : str, Heaviside kind.
    free : "both", "heights" or "colors".
    fixed_h, fixed_c : the parameters that are not free.
    lam_barrier, lam_neighbour : regulariser weights.
    rng : Generator for the stochastic Heavisides (fresh draws at every call).
    sample_seed : int or None; if given, every call draws the stochastic Heavisides' samples
        from a Generator made anew from it (common random numbers), so that within one solve
        the objective is a deterministic function of x and L-BFGS-B's line search holds.
    faces : colours are per face, shape (ny, nx, 5, 3) (render/faces.py), not per bar.
    gains : per entry of ``rays``, None (unlit) or the slot gains (top, side, seen) of
        optimize.lighting.slot_gains, each (N, K): the overcast sky's brightness, held fixed.
    """

    grid: Grid
    rays: list[ViewRays]
    targets: list[ViewTarget]
    weights: np.ndarray
    h_min: float
    h_max: float
    k: float
    kind: str = "tanh"
    free: str = "both"
    fixed_h: np.ndarray | None = None
    fixed_c: np.ndarray | None = None
    lam_barrier: float = 0.0
    lam_neighbour: float = 0.0
    rng: np.random.Generator | None = None
    faces: bool = False
    sample_seed: int | None = None
    gains: list | None = None
    nfev: int = 0
    last: dict = field(default_factory=dict)

    @property
    def color_shape(self) -> tuple[int, ...]:
        """Shape of the colour array: (ny, nx, 3), or (ny, nx, 5, 3) with faces."""
        return (*self.grid.shape, 5, 3) if self.faces else (*self.grid.shape, 3)

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(heights (ny, nx), colours of color_shape) from x."""
        n = self.grid.nx * self.grid.ny
        if self.free == "both":
            return x[:n].reshape(self.grid.shape), x[n:].reshape(self.color_shape)
        if self.free == "heights":
            assert self.fixed_c is not None
            return x.reshape(self.grid.shape), self.fixed_c
        assert self.fixed_h is not None
        return self.fixed_h, x.reshape(self.color_shape)

    def pack(self, h: np.ndarray, c: np.ndarray) -> np.ndarray:
        """x from heights and colours for the current ``free`` block."""
        if self.free == "both":
            return np.concatenate([h.ravel(), c.ravel()])
        return (h if self.free == "heights" else c).ravel().copy()

    def bounds(self) -> list[tuple[float, float]]:
        """Box bounds for L-BFGS-B."""
        n = self.grid.nx * self.grid.ny
        hb = [(self.h_min, self.h_max)] * n
        cb = [(0.0, 1.0)] * (int(np.prod(self.color_shape)))
        return {"both": hb + cb, "heights": hb, "colors": cb}[self.free]

    def __call__(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """(loss, gradient) at x."""
        self.nfev += 1
        h, c = self.unpack(x)
        rng = np.random.default_rng(self.sample_seed) if self.sample_seed is not None else self.rng
        d_h = np.zeros(self.grid.shape)
        d_c = np.zeros(self.color_shape)
        mse = 0.0
        gains = self.gains if self.gains is not None else [None] * len(self.rays)
        for rays, target, wv, g in zip(self.rays, self.targets, self.weights, gains, strict=True):
            # a lit term with bar colours renders as faces that all share their bar's colour,
            # so the gradient sees a bar's side turn into its (brighter) top as it moves
            as_faces = self.faces or (g is not None and self.kind in DETERMINISTIC)
            if as_faces:
                cf = c if self.faces else np.repeat(c[:, :, None, :], 5, axis=2)
                img, fcache = render_faces(h, cf, rays, self.k, self.kind,
                                           *((None, None) if g is None else g[:2]))
            else:
                img, cache = render_smooth(h, c, rays, self.k, self.kind, rng,
                                           None if g is None else g[2])
            val, d_img = view_mse_fwd(img, target)
            mse += wv * val
            if as_faces:
                gh, gc = render_faces_vjp(fcache, wv * d_img)
                if not self.faces:
                    gc = gc.sum(axis=2)
            else:
                gh, gc = render_smooth_vjp(cache, wv * d_img)
            d_h += gh
            d_c += gc
        f = mse
        if self.lam_barrier > 0:
            v, g = barrier(h, self.h_min, self.h_max)
            f += self.lam_barrier * v
            d_h += self.lam_barrier * g
        if self.lam_neighbour > 0:
            v, g = neighbour(h, eps=0.01 * self.grid.w)
            f += self.lam_neighbour * v
            d_h += self.lam_neighbour * g
        self.last = {"loss": f, "smooth_mse": mse}
        if self.free == "both":
            grad = np.concatenate([d_h.ravel(), d_c.ravel()])
        else:
            grad = (d_h if self.free == "heights" else d_c).ravel()
        return f, grad
