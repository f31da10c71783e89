"""Exact colour steps: for fixed heights, the best colour of every bar (or face segment).

With hard visibility each ray of each view sees exactly one bar, so the colours that
minimise the summed squared error over rays are weighted means of the targets over the rays
that see each bar (and, with a palette, the palette entry of least summed squared error).
Per-ray weights are the view weight times the pixel's alpha over the view's normaliser, so
these are the same weights as the loss (geometry.md's MSE), applied per ray.
"""

from __future__ import annotations

import numpy as np

from ..model.problem import ViewTarget
from ..render.exact import Hits, render_exact, trace_hits
from ..render.rays import ViewRays


def ray_targets(rays: ViewRays, target: ViewTarget, weight: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-ray target colour (N, 3) and loss weight (N,) for one view."""
    ss = rays.s * rays.s
    wsum = float(target.alpha.sum())
    rgb = np.repeat(target.rgb.reshape(-1, 3), ss, axis=0)
    scale = weight / (3.0 * wsum * ss) if wsum > 0 else 0.0
    wr = np.repeat(target.alpha.ravel(), ss) * scale
    return rgb, wr


def color_sums(
    heights: np.ndarray, rays_list: list[ViewRays], targets: list[ViewTarget], weights: np.ndarray,
    hits: list[Hits] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sufficient statistics per bar: (sum w, sum w T (n, 3), sum w |T|^2)."""
    n = heights.size
    den = np.zeros(n)
    num = np.zeros((n, 3))
    sq = np.zeros(n)
    for i, (rays, target, wv) in enumerate(zip(rays_list, targets, weights, strict=True)):
        ht = hits[i] if hits is not None else trace_hits(heights, rays)
        rgb, wr = ray_targets(rays, target, wv)
        den += np.bincount(ht.cell, weights=wr, minlength=n)
        for ch in range(3):
            num[:, ch] += np.bincount(ht.cell, weights=wr * rgb[:, ch], minlength=n)
        sq += np.bincount(ht.cell, weights=wr * (rgb * rgb).sum(axis=1), minlength=n)
    return den, num, sq


def best_colors(
    heights: np.ndarray,
    colors: np.ndarray,
    rays_list: list[ViewRays],
    targets: list[ViewTarget],
    weights: np.ndarray,
    palette: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Exact colour step.

    Returns
    -------
    colors : ndarray (ny, nx, 3); bars no ray sees keep their colour (or nearest palette entry).
    palette_index : ndarray (ny, nx) int64, or None without a palette.
    """
    den, num, _ = color_sums(heights, rays_list, targets, weights)
    cur = colors.reshape(-1, 3).copy()
    seen = den > 0
    if palette is None:
        cur[seen] = num[seen] / den[seen, None]
        return np.clip(cur, 0.0, 1.0).reshape(colors.shape), None
    pal = np.asarray(palette, np.float64)
    # sum_rays w |P - T|^2 = den |P|^2 - 2 P.num + const
    cost = den[:, None] * (pal * pal).sum(axis=1)[None, :] - 2.0 * num @ pal.T
    # unseen bars: nearest palette colour to their current colour
    near = ((cur[:, None, :] - pal[None, :, :]) ** 2).sum(axis=2)
    idx = np.where(seen, np.argmin(cost, axis=1), np.argmin(near, axis=1))
    return pal[idx].reshape(colors.shape), idx.reshape(heights.shape).astype(np.int64)


def exact_mse(
    heights: np.ndarray,
    colors: np.ndarray,
    rays_list: list[ViewRays],
    targets: list[ViewTarget],
    weights: np.ndarray,
    segments: tuple = (),
) -> tuple[float, list[float]]:
    """Weighted total and per-view alpha-weighted MSE of the exact render."""
    per = []
    for rays, target in zip(rays_list, targets, strict=True):
        img = render_exact(heights, colors, rays, segments)
        wsum = float(target.alpha.sum())
        d = (img - target.rgb) ** 2
        per.append(float((target.alpha[..., None] * d).sum() / (3.0 * wsum)) if wsum > 0 else 0.0)
    return float(np.dot(weights, per)), per


def pixel_system(
    keys: list[np.ndarray], n_keys: int, rays_list: list[ViewRays], targets: list[ViewTarget], weights: np.ndarray
):
    """Sparse least-squares system of the real (pixel-level) loss for fixed visibility.

    ``keys[v][n]`` is the colour unknown that ray n of view v sees (a bar, or a face segment).
    Returns (A, B): A (pixels, n_keys) CSR with sqrt-weighted ray fractions, B (pixels, 3), so
    that the weighted exact MSE is |A X - B|^2 for colours X (n_keys, 3).
    """
    import scipy.sparse as sp

    rows, cols, vals, rhs = [], [], [], []
    off = 0
    for key, rays, target, wv in zip(keys, rays_list, targets, weights, strict=True):
        ss = rays.s * rays.s
        px = np.arange(rays.n_rays) // ss
        wsum = float(target.alpha.sum())
        sw = np.sqrt(wv * target.alpha.ravel() / (3.0 * wsum)) if wsum > 0 else np.zeros(target.alpha.size)
        # rays of zero-weight pixels may see unknowns that are not in the system (key < 0)
        keep = key >= 0
        rows.append(px[keep] + off)
        cols.append(key[keep])
        vals.append(sw[px[keep]] / ss)
        rhs.append(target.rgb.reshape(-1, 3) * sw[:, None])
        off += target.alpha.size
    a = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(off, n_keys))
    return a, np.vstack(rhs)


def box_lsq(a, b: np.ndarray, x0: np.ndarray, iters: int = 60) -> np.ndarray:
    """min |A X - B|^2 over X in [0, 1]^(n, 3): FISTA (accelerated projected gradient) from x0.

    The Lipschitz constant is bounded by the largest row-sum times column-sum of |A|
    (Schur's test), so no eigenvalue solve is needed and the iteration is monotone-safe.
    """
    at = a.T.tocsr()
    absa = abs(a)
    lip = float(np.max(absa.sum(axis=1))) * float(np.max(absa.sum(axis=0)))
    if lip <= 0:
        return x0
    step = 1.0 / lip
    x = np.clip(x0, 0.0, 1.0)
    y = x.copy()
    t = 1.0
    for _ in range(iters):
        g = at @ (a @ y - b)
        x_new = np.clip(y - step * g, 0.0, 1.0)
        t_new = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * t * t))
        y = x_new + ((t - 1.0) / t_new) * (x_new - x)
        x, t = x_new, t_new
    return x


def ls_colors(
    heights: np.ndarray,
    colors: np.ndarray,
    rays_list: list[ViewRays],
    targets: list[ViewTarget],
    weights: np.ndarray,
    iters: int = 60,
) -> np.ndarray:
    """Exact colour step under the pixel-level loss (full colour): best_colors' per-ray mean,
    refined by box-constrained least squares over the pixels' ray mixtures."""
    c0, _ = best_colors(heights, colors, rays_list, targets, weights)
    keys = [trace_hits(heights, r).cell for r in rays_list]
    a, b = pixel_system(keys, heights.size, rays_list, targets, weights)
    return box_lsq(a, b, c0.reshape(-1, 3), iters).reshape(colors.shape)


def blur_mse(
    heights: np.ndarray, colors: np.ndarray, rays_list: list[ViewRays], targets: list[ViewTarget],
    weights: np.ndarray, sigma: float = 1.0, segments: tuple = (),
) -> float:
    """Perceived error: weighted MSE of the exact render and the target, both Gaussian-blurred
    (sigma in pixels, per channel) as the eye blurs neighbouring pixels at viewing distance."""
    from scipy.ndimage import gaussian_filter

    tot = 0.0
    for rays, target, wv in zip(rays_list, targets, weights, strict=True):
        img = render_exact(heights, colors, rays, segments)
        a = target.alpha[..., None]
        blur = [gaussian_filter(x * a, (sigma, sigma, 0)) for x in (img, target.rgb)]
        wsum = float(target.alpha.sum())
        if wsum > 0:
            tot += wv * float((a * (blur[0] - blur[1]) ** 2).sum() / (3.0 * wsum))
    return tot


def dither_palette(
    heights: np.ndarray, ideal: np.ndarray, palette: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Floyd-Steinberg error diffusion of per-bar ideal colours (ny, nx, 3) onto a palette,
    in serpentine row order.  Returns (colours, indices)."""
    ny, nx = heights.shape
    work = ideal.astype(np.float64).copy()
    idx = np.zeros((ny, nx), np.int64)
    pal = np.asarray(palette, np.float64)
    for r in range(ny):
        cols = range(nx) if r % 2 == 0 else range(nx - 1, -1, -1)
        step = 1 if r % 2 == 0 else -1
        for c in cols:
            k = int(np.argmin(((pal - work[r, c]) ** 2).sum(axis=1)))
            idx[r, c] = k
            err = work[r, c] - pal[k]
            if 0 <= c + step < nx:
                work[r, c + step] += err * 7 / 16
            if r + 1 < ny:
                if 0 <= c - step < nx:
                    work[r + 1, c - step] += err * 3 / 16
                work[r + 1, c] += err * 5 / 16
                if 0 <= c + step < nx:
                    work[r + 1, c + step] += err * 1 / 16
    return pal[idx], idx


def color_step(
    heights: np.ndarray, colors: np.ndarray, rays_list: list[ViewRays], targets: list[ViewTarget],
    weights: np.ndarray, palette: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """The exact colour step: pixel-level least squares in full colour (ls_colors), the per-ray
    palette argmin with a palette (best_colors).  Returns (colours, palette indices or None)."""
    if palette is None:
        return ls_colors(heights, colors, rays_list, targets, weights), None
    return best_colors(heights, colors, rays_list, targets, weights, palette)
