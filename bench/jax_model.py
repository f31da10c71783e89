"""The smooth model of compiler/render/smooth.py written with JAX autograd (bench only).

This is the reference a user of the paper's method would write: gather the heights along
every ray, back-trace ``y = h[cell] - off``, running maximum with ``jax.lax.cummax``, tanh
visibility weights ``a_{i-1} - a_i`` with ``a_i = A(-M_i)`` and the anchor slot's
``a_K = 0``, blend the colours and average the s x s rays of each pixel; the gradient is
``jax.vjp`` of the image (equivalently, the gradient of ``sum(image * adjoint)``).
It is never imported by the compiler or by the tests.

All views are stacked into one (V, N, K) problem; views with fewer slots are padded on the
viewer's side with the sentinel cell (which never blocks), so the anchor slot stays last.
With several XLA host devices the view axis is sharded across them.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

_NEVER = -1e30


def stack_rays(rays_list: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """(cell (V, N, K) int32, off (V, N, K)) from ViewRays, left-padded with the sentinel."""
    k = max(r.cell.shape[1] for r in rays_list)
    n = rays_list[0].n_rays
    sentinel = rays_list[0].n_cells
    cell = np.full((len(rays_list), n, k), sentinel, np.int32)
    off = np.zeros((len(rays_list), n, k), rays_list[0].off.dtype)
    for v, r in enumerate(rays_list):
        kk = r.cell.shape[1]
        cell[v, :, k - kk :] = r.cell
        off[v, :, k - kk :] = r.off
    return cell, off


def make_model(rays_list: Sequence, k: float):
    """Jitted ``forward(h, c) -> images`` and ``forward_adjoint(h, c, adj) -> (images, d_h,
    d_c)`` for the views in rays_list (same grid, same image size and s).

    h : (n_cells,), c : (n_cells, 3), adj and images : (V, H, W, 3).
    Returns (forward, forward_adjoint, args) with device-placed ray arrays bound in.
    """
    r0 = rays_list[0]
    height, width, ss = r0.height, r0.width, r0.s * r0.s
    cell_np, off_np = stack_rays(rays_list)
    devices = jax.devices()
    if len(devices) > 1 and len(rays_list) % len(devices) == 0:
        mesh = jax.sharding.Mesh(np.array(devices), ("v",))
        spec = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("v"))
        cell = jax.device_put(cell_np, spec)
        off = jax.device_put(off_np, spec)
    else:
        cell, off = jnp.asarray(cell_np), jnp.asarray(off_np)

    def render(h, c, cell, off):
        h_ext = jnp.concatenate([h, jnp.full((1,), _NEVER, h.dtype)])
        c_ext = jnp.concatenate([c, jnp.zeros((1, 3), c.dtype)])
        y = h_ext[cell] - off
        m = jax.lax.cummax(y, axis=2)
        a = 0.5 * (1.0 + jnp.tanh(-m / k))
        a = a.at[..., -1].set(0.0)
        a_prev = jnp.concatenate([jnp.ones_like(a[..., :1]), a[..., :-1]], axis=-1)
        wgt = a_prev - a
        ray_rgb = jnp.einsum("vnk,vnkc->vnc", wgt, c_ext[cell])
        return ray_rgb.reshape(-1, height, width, ss, 3).mean(axis=3)

    @jax.jit
    def forward(h, c, cell, off):
        return render(h, c, cell, off)

    @jax.jit
    def forward_adjoint(h, c, adj, cell, off):
        img, pullback = jax.vjp(lambda hh, cc: render(hh, cc, cell, off), h, c)
        d_h, d_c = pullback(adj)
        return img, d_h, d_c

    return forward, forward_adjoint, (cell, off)
