"""Meshes of a design: the heightfield mesher (``heightfield``), whole meshes and filament
solids (``build``), the whole mesh of any shape (``shaped``), their checks (``check``) and the
one streaming policy with its spool (``stream``)."""

from .build import (
    Mesh,
    base_palette_index,
    build_mesh,
    design_field,
    design_volume,
    iter_field_chunks,
    iter_mesh,
    mesh_chunk,
    palette_fields,
    split_by_palette,
)
from .check import StreamCheck, check_mesh, edge_report, zero_area_triangles
from .heightfield import Z_EPS, Field, MeshChunk, band_rows_for
from .shaped import design_mesh

__all__ = [
    "Z_EPS", "Field", "Mesh", "MeshChunk", "StreamCheck", "band_rows_for", "base_palette_index",
    "build_mesh", "check_mesh", "design_field", "design_mesh", "design_volume", "edge_report", "iter_field_chunks",
    "iter_mesh", "mesh_chunk", "palette_fields", "split_by_palette", "zero_area_triangles",
]
