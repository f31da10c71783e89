"""One planar face of a bar (``Face``) and the outward normals of a box's faces: the records
model.surface's shapes (flat bars, and model.caps' capped bars) describe their faces with.
model.surface re-exports both."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, FACE_TOP

#: outward unit normal of each geometry.FACE_* of a box
FACE_NORMALS = {FACE_TOP: (0.0, 0.0, 1.0), FACE_PX: (1.0, 0.0, 0.0), FACE_NX: (-1.0, 0.0, 0.0),
                FACE_PY: (0.0, 1.0, 0.0), FACE_NY: (0.0, -1.0, 0.0)}


@dataclass(frozen=True)
class Face:
    """One planar face of a bar.

    kind : int, geometry.FACE_* for the faces of a box (a cap's faces, issue 22, get their own).
    normal : (3,) float64, outward unit normal.
    corners : (k, 3) float64, mm in the geometry.md frame (base bottom z = 0), counter-clockwise
        seen from outside.
    color : (3,) float64 sRGB (a side's uncovered colour; its segments lie over it).
    """

    kind: int
    normal: np.ndarray
    corners: np.ndarray
    color: np.ndarray
