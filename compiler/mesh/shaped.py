"""The whole mesh of a design of any shape: flat bars through mesh.build (the banded
heightfield mesher), capped bars (``Design.caps``, issue 22) through mesh.capped.  The mesh stage
and the emitters that take a whole mesh (3MF, STL, OBJ, POV-Ray's mesh scene) call this."""

from __future__ import annotations

from typing import Any

from ..model.surface import surface_of
from .build import Mesh, build_mesh
from .capped import capped_mesh


def design_mesh(design: Any, band_rows: int | None = None) -> Mesh:
    """Closed, outward-oriented 2-manifold of ``design`` (mesh.build.build_mesh for bars; for
    capped bars mesh.capped.capped_mesh: walls, cap faces and base, one colour per face)."""
    if design.caps is None:
        return build_mesh(design, band_rows)
    m = capped_mesh(surface_of(design))[0]
    return Mesh(m.vertices, m.faces, m.face_colors, m.face_palette, design)
