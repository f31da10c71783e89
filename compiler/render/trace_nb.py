"""Compiled ray traversal (numba): what each view ray hits, and how much sky each hit sees.

These are the fast paths of ``exact.trace_hits`` (over ``rays.trace_rays``' slot arrays) and of
``sky.irradiance_reference``: the same cells, the same tests, the same floating-point
expressions, walked ray by ray with a 2-D DDA instead of materialised (N, K) slot arrays, so
the results are bit-for-bit those of the NumPy reference (tests/test_viewing.py).  Parallel
over rays (``prange``), compiled once per machine (``cache=True``).

Conventions (rays.py): a ray leaves the anchor point p towards the viewer along the horizontal
unit direction (ux, uy), rising ``tan_el`` mm per horizontal mm.  Plate rows grow towards -y,
so the DDA runs in (x, v = size_y - y).  Slot 0 is the anchor cell (entered at s = 0), slot
m >= 1 is entered at the m-th grid-line crossing (x lines first on ties) and left at the next;
a slot shorter than ``ZERO_LEN`` bar widths (a corner graze) is skipped; cells outside the
footprint never block (unless periodic, where cells wrap).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, FACE_TOP

ZERO_LEN = 1e-9
_OPTS = {"cache": True, "nogil": True, "fastmath": False}


@nb.njit(**_OPTS)
def _first_line(p: float, u: float, w: float) -> tuple[float, int]:
    """(first cell index, step) along one axis for speed u (step 0: never crosses)."""
    if u > 0:
        return math.floor(p / w), 1
    if u < 0:
        return math.ceil(p / w) - 1, -1
    return math.floor(p / w), 0


@nb.njit(**_OPTS)
def _crossing(i0: float, k: int, step: int, p: float, u: float, w: float) -> float:
    """Distance of the k-th grid-line crossing (as rays._axis_crossings computes it)."""
    if step > 0:
        return ((i0 + 1 + k) * w - p) / u
    if step < 0:
        return ((i0 - k) * w - p) / u
    return math.inf


@nb.njit(parallel=True, **_OPTS)
def trace_hits_nb(h_flat, nx, ny, w, size_y, px, py, ux, uy, tan_el, reach, periodic):
    """Hit (cell, face, z above the anchor plane) of every ray; cell -1 if a ray met no bar."""
    n = px.shape[0]
    cell_out = np.full(n, -1, np.int64)
    face_out = np.zeros(n, np.int8)
    z_out = np.zeros(n)
    top_h = h_flat.max()
    for r in nb.prange(n):
        vx, vv = ux[r], -uy[r]
        pv = size_y - py[r]
        cx0, sx = _first_line(px[r], vx, w)
        cv0, sv = _first_line(pv, vv, w)
        t = tan_el[r]
        vertical = math.isinf(t)
        kx = 0
        kv = 0
        nxt_x = _crossing(cx0, kx, sx, px[r], vx, w)
        nxt_v = _crossing(cv0, kv, sv, pv, vv, w)
        col = int(cx0)
        row = int(cv0)
        s_in = 0.0
        best = -1
        best_s_out = 0.0
        best_x = False
        m = 0
        while True:
            if nxt_x <= nxt_v:
                s_out, exit_x = nxt_x, True
            else:
                s_out, exit_x = nxt_v, False
            if m > 0 and s_in > reach[r]:
                break
            if periodic:
                rr, cc = row % ny, col % nx
                inside = True
            else:
                rr, cc = row, col
                inside = 0 <= row < ny and 0 <= col < nx
            valid = inside and (m == 0 or s_out - s_in > ZERO_LEN * w)
            if valid:
                off = 0.0 if vertical else s_in * t
                if h_flat[rr * nx + cc] >= off:
                    best = rr * nx + cc
                    best_s_out = s_out
                    best_x = exit_x
            if vertical or math.isinf(s_out):
                break
            if s_out * t > top_h:
                break  # no later slot can block: the ray is above every bar
            # step to the next slot through the crossing that ends this one
            if exit_x:
                kx += 1
                col += sx
                nxt_x = _crossing(cx0, kx, sx, px[r], vx, w)
            else:
                kv += 1
                row += sv
                nxt_v = _crossing(cv0, kv, sv, pv, vv, w)
            s_in = s_out
            m += 1
        if best < 0:
            continue
        h = h_flat[best]
        cell_out[r] = best
        if not vertical and h >= best_s_out * t:
            z_out[r] = best_s_out * t
            if best_x:
                face_out[r] = FACE_PX if ux[r] > 0 else FACE_NX
            else:
                face_out[r] = FACE_PY if uy[r] > 0 else FACE_NY
        else:
            z_out[r] = h
            face_out[r] = FACE_TOP
    return cell_out, face_out, z_out


@nb.njit(**_OPTS)
def _blocked(h_flat, nx, ny, w, size_y, x, y, z0, dx, dy, t, skip_first, periodic, cap, top_h):
    """Does the shadow ray from (x, y, z0) along horizontal (dx, dy), rising t, meet a bar?"""
    vx, vv = dx, -dy
    pv = size_y - y
    cx0, sx = _first_line(x, vx, w)
    cv0, sv = _first_line(pv, vv, w)
    kx = 0
    kv = 0
    nxt_x = _crossing(cx0, kx, sx, x, vx, w)
    nxt_v = _crossing(cv0, kv, sv, pv, vv, w)
    col = int(cx0)
    row = int(cv0)
    s_in = 0.0
    m = 0
    while True:
        if nxt_x <= nxt_v:
            s_out, exit_x = nxt_x, True
        else:
            s_out, exit_x = nxt_v, False
        if z0 + s_in * t > top_h or s_in > cap:
            return False
        if periodic:
            rr, cc = row % ny, col % nx
            inside = True
        else:
            rr, cc = row, col
            inside = 0 <= row < ny and 0 <= col < nx
            if not inside and m > 0:
                # left the footprint: nothing outside blocks, and it never comes back
                return False
        if inside and not (m == 0 and skip_first) and (m == 0 or s_out - s_in > ZERO_LEN * w):
            if h_flat[rr * nx + cc] >= z0 + s_in * t:
                return True
        if math.isinf(s_out):
            return False
        if exit_x:
            kx += 1
            col += sx
            nxt_x = _crossing(cx0, kx, sx, x, vx, w)
        else:
            kv += 1
            row += sv
            nxt_v = _crossing(cv0, kv, sv, pv, vv, w)
        s_in = s_out
        m += 1


@nb.njit(parallel=True, **_OPTS)
def irradiance_nb(h_flat, nx, ny, w, size_y, x, y, z, face, dirs, weights, periodic, cap):
    """Normalised sky irradiance E of every surface point (sky.irradiance_reference)."""
    n = x.shape[0]
    out = np.zeros(n)
    k_dirs = dirs.shape[0]
    top_h = h_flat.max()
    for i in nb.prange(n):
        f = face[i]
        nrm_x = 0.0
        nrm_y = 0.0
        nrm_z = 0.0
        if f == FACE_TOP:
            nrm_z = 1.0
        elif f == FACE_PX:
            nrm_x = 1.0
        elif f == FACE_NX:
            nrm_x = -1.0
        elif f == FACE_PY:
            nrm_y = 1.0
        else:
            nrm_y = -1.0
        acc = 0.0
        for k in range(k_dirs):
            cos = nrm_x * dirs[k, 0] + nrm_y * dirs[k, 1] + nrm_z * dirs[k, 2]
            if cos <= 0.0:
                continue
            run = math.hypot(dirs[k, 0], dirs[k, 1])
            if run <= 0.0:
                acc += weights[k] * cos
                continue
            t = dirs[k, 2] / run
            if not _blocked(h_flat, nx, ny, w, size_y, x[i], y[i], z[i], dirs[k, 0] / run,
                            dirs[k, 1] / run, t, f == FACE_TOP, periodic, cap, top_h):
                acc += weights[k] * cos
        out[i] = acc
    return out
