"""Mesh streams for the mesh emitters (3MF, STL, OBJ).

A small design's mesh is built whole once (``EmitContext.mesh``, checked by the pipeline
with manifold3d) and handed to the writers as one chunk.  Above ``mesh_stream_bars`` bars
(default 256 x 256) nothing whole is built: the writers consume ``compiler.mesh.iter_mesh``
band by band, so memory is bounded by a band of rows (about 4096 bars), not by the grid,
and each stream is checked on the fly by ``compiler.mesh.StreamCheck`` (closed, oriented,
positive volume), whose figures go to ``ctx.stats["mesh"]`` for metrics.json.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

#: default of ``options["mesh_stream_bars"]``: designs with more bars are streamed
MESH_STREAM_BARS = 256 * 256


def streaming(ctx: Any) -> bool:
    """True when the design is meshed band by band instead of whole."""
    ny, nx = ctx.design.grid.shape
    return nx * ny > int(ctx.options.get("mesh_stream_bars", MESH_STREAM_BARS))


def rgb8(rgb: np.ndarray) -> np.ndarray:
    """sRGB floats (..., 3) in [0, 1] -> uint8 (..., 3)."""
    return np.clip(np.rint(np.asarray(rgb, np.float64) * 255.0), 0, 255).astype(np.uint8)


def whole_chunks(ctx: Any) -> Iterator[Any]:
    """The whole design's mesh as MeshChunks (one chunk, or bands when streaming)."""
    from ..mesh import iter_mesh, mesh_chunk

    if streaming(ctx):
        yield from _checked(ctx, "whole", iter_mesh(ctx.design, _band_rows(ctx)))
    else:
        yield mesh_chunk(ctx.mesh())


def part_streams(ctx: Any) -> list[tuple[int, Callable[[], Iterator[Any]]]]:
    """Filament solids of a palette design: (palette index, () -> MeshChunks) each.

    Not streaming, these are ``split_by_palette`` of the cached mesh (empty parts left
    out); streaming, each part is meshed band by band when its stream is consumed (an empty
    part yields no triangles).
    """
    from ..mesh import iter_field_chunks, mesh_chunk, palette_fields, split_by_palette

    if not streaming(ctx):
        return [(k, lambda part=part: iter([mesh_chunk(part)]))
                for k, part in split_by_palette(ctx.mesh())]
    rows = _band_rows(ctx)
    return [(k, lambda k=k, f=f, dz=dz: _checked(ctx, f"part {k}",
                                                 iter_field_chunks(f, dz, rows)))
            for k, f, dz in palette_fields(ctx.design)]


def _band_rows(ctx: Any) -> int | None:
    """``options["mesh_band_rows"]``: rows per streamed band (default: about 4096 bars)."""
    rows = ctx.options.get("mesh_band_rows")
    return int(rows) if rows else None


def whole_colour_table(ctx: Any) -> np.ndarray:
    """Every colour the whole mesh may use, as sorted distinct uint8 rows (K, 3)."""
    from ..mesh import design_field

    if streaming(ctx):
        cols = design_field(ctx.design).colors
    else:
        cols = ctx.mesh().face_colors
    return np.unique(rgb8(cols).reshape(-1, 3), axis=0)


def colour_ids(table: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    """Index of each colour of ``rgb`` (m, 3) floats in ``table`` (sorted uint8 rows)."""
    code = (table.astype(np.int64) * np.array([65536, 256, 1])).sum(axis=1)
    want = (rgb8(rgb).astype(np.int64).reshape(-1, 3) * np.array([65536, 256, 1])).sum(axis=1)
    ids = np.searchsorted(code, want)
    if len(want) and (ids.max() >= len(code) or np.any(code[ids] != want)):
        raise ValueError("a face colour is missing from the colour table")
    return ids


def _checked(ctx: Any, label: str, chunks: Iterator[Any]) -> Iterator[Any]:
    """Pass chunks through a StreamCheck; record its figures under ctx.stats["mesh"]."""
    from ..mesh import StreamCheck

    check = StreamCheck()
    for ch in chunks:
        check.feed(ch)
        yield ch
    if check.triangles == 0 and label != "whole":
        return
    stats = check.finish()
    mesh_stats = ctx.stats.setdefault("mesh", {"streamed": True})
    if label == "whole":
        mesh_stats.update({"triangles": stats["triangles"], "vertices": stats["vertices"],
                           "volume": round(stats["volume"], 6)})
    else:
        parts = mesh_stats.setdefault("per_part", [])
        if not any(p["index"] == int(label.split()[1]) for p in parts):
            parts.append({"index": int(label.split()[1]), "triangles": stats["triangles"]})
            parts.sort(key=lambda p: p["index"])
