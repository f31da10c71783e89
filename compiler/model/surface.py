"""The surface model seam: what the mesher, the POV-Ray scene, the viewer (and, next, the
renderers and validation) read of a design's geometry.

A design's surface is a heightfield over the footprint (geometry.md): one column per bar on
the base plate, whose top may be flat (today's bars) or, with a cap, faceted (issue 22).
Readers ask a ``Surface`` for:

* ``grid``, ``heights`` (ny, nx) mm above the anchor plane (the column's flat part: the
  whole bar for bars, the cap's foot for a faceted top), ``colors`` (ny, nx, 3) sRGB of each
  bar's top and uncovered sides, ``base_color``, ``palette_index``, ``bands``;
* ``segments`` (design order) and ``side_segments()``: the coloured pieces of side faces,
  grouped by (r, c, face); ``side_pieces``: the colour runs of one exposed side interval;
* ``faces(r, c)``: every planar face of one bar with its outward normal, its corners and its
  colour (what a mesher or a scene writes for a shape it does not know in advance).

``Bars`` is the one implementation (flat tops, the paper's bars); ``surface_of`` is the one
place a design's shape is chosen, so a second shape is a new implementation here plus what
each reader does with its ``faces``.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import cached_property
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from .faces import FACE_NORMALS as FACE_NORMALS  # re-exported: the seam's records
from .faces import Face as Face
from .geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, FACE_TOP, Grid

if TYPE_CHECKING:
    from .bands import Bands
    from .design import Design, Segment

#: (r, c, face) -> that side face's segments, in design order
SideSegments = Mapping[tuple[int, int, int], tuple["Segment", ...]]


class Surface(Protocol):
    """What readers need of a design's geometry (see the module docstring)."""

    shape: str
    grid: Grid
    heights: np.ndarray
    colors: np.ndarray
    base_color: tuple[float, float, float]
    palette_index: np.ndarray | None
    bands: Bands | None
    segments: tuple[Segment, ...]

    def side_segments(self) -> SideSegments: ...

    def side_pieces(self, r: int, c: int, face: int, lo: float, hi: float
                    ) -> list[tuple[float, float, Any]]: ...

    def faces(self, r: int, c: int) -> tuple[Face, ...]: ...


class Bars:
    """Today's surface: every bar a box with a flat top (geometry.md), side segments on its
    walls, bands for an FDM print."""

    shape = "bars"

    def __init__(self, design: Design):
        self.design = design
        self.grid = design.grid
        self.heights = np.asarray(design.heights, np.float64)
        self.colors = np.asarray(design.colors, np.float64)
        self.base_color = design.base_color
        self.palette_index = design.palette_index
        self.bands = design.bands
        self.segments = design.segments

    @cached_property
    def _by_face(self) -> dict[tuple[int, int, int], tuple[Segment, ...]]:
        out: dict[tuple[int, int, int], list[Segment]] = {}
        for s in self.segments:
            out.setdefault((s.r, s.c, s.face), []).append(s)
        return {k: tuple(v) for k, v in out.items()}

    def side_segments(self) -> SideSegments:
        """(r, c, face) -> the segments of that side face, in design order (keys in order of
        first appearance)."""
        return self._by_face

    def side_pieces(self, r: int, c: int, face: int, lo: float, hi: float
                    ) -> list[tuple[float, float, Any]]:
        """Pieces (z0, z1, colour) of the interval lo..hi (mm above the anchor plane) of one
        side face: segment colours where its segments lie, the bar colour elsewhere."""
        bar = self.colors[r, c]
        out, cur = [], lo
        for s in sorted(self._by_face.get((r, c, face), ()), key=lambda s: s.z0):
            s0, s1 = max(s.z0, cur), min(s.z1, hi)
            if s1 <= s0:
                continue
            if s0 > cur:
                out.append((cur, s0, bar))
            out.append((s0, s1, s.color))
            cur = s1
        if cur < hi:
            out.append((cur, hi, bar))
        return out

    def faces(self, r: int, c: int) -> tuple[Face, ...]:
        """The five faces of bar (r, c) above the anchor plane: its top and its four sides
        from the anchor plane to the top (hidden parts included), outward normals."""
        g = self.grid
        w = g.w
        x0, x1 = c * w, (c + 1) * w
        y0, y1 = g.size_y - (r + 1) * w, g.size_y - r * w
        z0, z1 = g.base, g.base + float(self.heights[r, c])
        quads = {
            FACE_TOP: [(x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)],
            FACE_PX: [(x1, y0, z0), (x1, y1, z0), (x1, y1, z1), (x1, y0, z1)],
            FACE_NX: [(x0, y1, z0), (x0, y0, z0), (x0, y0, z1), (x0, y1, z1)],
            FACE_PY: [(x1, y1, z0), (x0, y1, z0), (x0, y1, z1), (x1, y1, z1)],
            FACE_NY: [(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)],
        }
        col = self.colors[r, c]
        return tuple(Face(k, np.array(FACE_NORMALS[k]), np.array(q, np.float64), col)
                     for k, q in quads.items())


def surface_of(design: Design) -> Surface:
    """The surface of ``design``: the one place its shape is chosen (``Design.caps``: capped
    bars, model/caps.py; else flat bars)."""
    caps = design.caps
    if caps is None:
        return Bars(design)
    from .caps import Ridges

    assert caps.shape == "ridges", f"unknown cap shape {caps.shape!r}"
    return Ridges(design.grid, design.heights, design.colors, caps.heights, caps.axis,
                  caps.colors, base_color=design.base_color)
