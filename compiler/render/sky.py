"""The overcast sky of ../shared/viewing.md: irradiance of surface points, with self-occlusion.

A point x with outward normal n receives E(x) = (1/pi) integral over the upper hemisphere of
V(x, w) max(0, n . w) dw, V = 1 when the ray x + t w meets no bar.  The integral is the
quadrature of ``SKY_N`` directions spread with equal solid angle over the hemisphere (a
Fibonacci spiral, uniform in z), weighted so that an unoccluded top face receives exactly 1;
an unoccluded vertical face then receives 1/2 up to the quadrature (0.4998 with 48).  These
are the directions and weights of the independent checker (../shared/tools/viewcheck), whose
POV-Ray scene lights the print with one parallel light per direction.

A shadow ray leaves its point as a view ray leaves its anchor (rays.py): it rises along w,
and a cell entered at horizontal distance s blocks it iff the bar there is at least
z + s tan(el_w) tall; a top point's own bar never blocks it, a side point's ray starts in the
neighbouring cell (the point is moved ``NUDGE`` bar widths off its face).
"""

from __future__ import annotations

import numpy as np

from ..model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, FACE_TOP, Grid
from ..model.viewing import SKY_N, sky_directions
from .kernel import compiled
from .rays import reach_of, trace_rays
from .sampling import RaySet

#: side points are moved this many bar widths off their face, into the neighbouring cell
NUDGE = 1e-7
#: shadow rays traced per block by the NumPy reference
_BLOCK = 1 << 15
_NORMALS = {FACE_TOP: (0.0, 0.0, 1.0), FACE_PX: (1.0, 0.0, 0.0), FACE_NX: (-1.0, 0.0, 0.0),
            FACE_PY: (0.0, 1.0, 0.0), FACE_NY: (0.0, -1.0, 0.0)}


def normals(face: np.ndarray) -> np.ndarray:
    """Outward unit normals (N, 3) of faces given by geometry.FACE_* ids."""
    table = np.array([_NORMALS[f] for f in range(5)])
    return table[np.asarray(face, np.int64)]


def nudged(grid: Grid, x: np.ndarray, y: np.ndarray, face: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray]:
    """Side points moved NUDGE bar widths along their normal (into the neighbouring cell)."""
    n = normals(face)
    return x + n[:, 0] * (NUDGE * grid.w), y + n[:, 1] * (NUDGE * grid.w)


def irradiance(heights: np.ndarray, grid: Grid, x: np.ndarray, y: np.ndarray, z: np.ndarray,
               face: np.ndarray, periodic: bool = False, n_dirs: int = SKY_N) -> np.ndarray:
    """Normalised irradiance E (N,) of surface points under the overcast sky.

    Parameters
    ----------
    heights : ndarray (ny, nx), mm above the base.
    x, y : ndarray (N,), plate coordinates of the points (on their faces), mm.
    z : ndarray (N,), mm above the anchor plane.
    face : ndarray (N,), geometry.FACE_* of the face each point lies on.
    periodic : the grid repeats (a repeating unit).
    """
    xs, ys = nudged(grid, np.asarray(x, np.float64), np.asarray(y, np.float64), face)
    if not compiled():
        return irradiance_reference(heights, grid, xs, ys, z, face, periodic, n_dirs)
    from .trace_nb import irradiance_nb

    dirs, wts = sky_directions(n_dirs)
    cap = float(reach_of(grid, np.array([1e-300]), 1.0, periodic)[0])
    return irradiance_nb(np.ascontiguousarray(heights, np.float64).ravel(), grid.nx, grid.ny,
                         grid.w, grid.size_y, xs, ys, np.asarray(z, np.float64),
                         np.asarray(face, np.int8), dirs, wts, periodic, cap)


def irradiance_reference(heights: np.ndarray, grid: Grid, x: np.ndarray, y: np.ndarray,
                         z: np.ndarray, face: np.ndarray, periodic: bool = False,
                         n_dirs: int = SKY_N) -> np.ndarray:
    """``irradiance`` in NumPy over rays.trace_rays' slots (points already nudged)."""
    dirs, wts = sky_directions(n_dirs)
    cos = normals(face) @ dirs.T  # (N, n_dirs)
    h_ext = np.append(np.asarray(heights, np.float64).ravel(), -np.inf)
    h_top = float(h_ext.max())
    pt, dk = np.nonzero(cos > 0)
    run = np.hypot(dirs[:, 0], dirs[:, 1])
    lit = np.zeros(pt.size, bool)
    for b0 in range(0, pt.size, _BLOCK):
        i, k = pt[b0:b0 + _BLOCK], dk[b0:b0 + _BLOCK]
        rs = RaySet(1, i.size, 1, x[i], y[i], dirs[k, 0] / run[k], dirs[k, 1] / run[k],
                    dirs[k, 2] / run[k])
        rays = trace_rays(grid, rs, h_top, periodic)
        # off is s_in tan(el) from the ray's start; the start is z above the anchor plane
        blocks = h_ext[rays.cell] >= z[i][:, None] + rays.off
        top = np.asarray(face)[i] == FACE_TOP
        blocks[top, -1] = False  # a top point's own bar (the first slot, stored last)
        lit[b0:b0 + _BLOCK] = ~blocks.any(axis=1)
    contrib = np.where(lit, wts[dk] * cos[pt, dk], 0.0)
    return np.bincount(pt, weights=contrib, minlength=len(x))
