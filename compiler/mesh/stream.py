"""Mesh streams for the mesh emitters (3MF, STL, OBJ).

A small design's mesh is built whole once (``EmitContext.mesh``, checked by the pipeline
with manifold3d) and handed to the writers as one chunk.  Above ``EmitOptions.mesh_stream_bars`` bars
(default 256 x 256) nothing whole is built: the writers consume ``compiler.mesh.iter_mesh``
band by band, so memory is bounded by a band of rows (about 4096 bars), not by the grid,
and each stream is checked on the fly by ``compiler.mesh.StreamCheck`` (closed, oriented,
positive volume), whose figures go to ``ctx.stats["mesh"]`` for metrics.json.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..model.color import rgb8
from ..model.design import Design

#: default of ``mesh_stream_bars``: designs with more bars are streamed
MESH_STREAM_BARS = 256 * 256
#: outputs written from the triangle mesh (pov only in its default ``mesh`` geometry)
MESH_OUTPUTS = ("3mf", "stl", "obj")


class StreamOptions(Protocol):
    """The options the streams read (compiler.emit.EmitOptions has them)."""

    mesh_stream_bars: int | None
    mesh_band_rows: int | None


class StreamContext(Protocol):
    """What the streams read of an emitter's context (compiler.emit.EmitContext)."""

    design: Design
    out_dir: Path
    options: StreamOptions
    stats: dict[str, Any]
    spool: MeshSpool | None

    def mesh(self) -> Any: ...


def streams(grid: Any, mesh_stream_bars: int | None = None) -> bool:
    """The one streaming policy: True when a design on ``grid`` is meshed band by band
    instead of whole (more than ``mesh_stream_bars`` bars, default MESH_STREAM_BARS)."""
    limit = MESH_STREAM_BARS if mesh_stream_bars is None else mesh_stream_bars
    return grid.nx * grid.ny > int(limit)


def streaming(ctx: StreamContext) -> bool:
    """``streams`` for an emitter's context."""
    return streams(ctx.design.grid, ctx.options.mesh_stream_bars)


def needs_whole_mesh(outputs: tuple[str, ...], pov_geometry: str = "mesh") -> bool:
    """Whether any of ``outputs`` is written from the triangle mesh."""
    pov_mesh = "pov" in outputs and pov_geometry == "mesh"
    return pov_mesh or any(o in MESH_OUTPUTS for o in outputs)


def whole_chunks(ctx: StreamContext) -> Iterator[Any]:
    """The whole design's mesh as MeshChunks (one chunk, or bands when streaming).

    Streaming with a spool (``ctx.spool``: the pipeline gives its emitters one and closes it
    after them), the first complete pass also saves the chunks to it (an unnamed temporary
    file in its folder); later passes (OBJ, POV-Ray after the 3MF) replay it instead of
    meshing again.
    """
    from .build import design_field, iter_field_chunks, mesh_chunk

    if not streaming(ctx):
        yield mesh_chunk(ctx.mesh())
        return
    spool = ctx.spool
    if spool is not None and spool.complete:
        yield from spool.replay()
        return
    f = design_field(ctx.design)
    if spool is None:
        yield from _checked(ctx, None, iter_field_chunks(f, 0.0, _band_rows(ctx)))
        return
    spool.start(f.colors, f.palette)
    try:
        for ch in _checked(ctx, None, iter_field_chunks(f, 0.0, _band_rows(ctx))):
            spool.write(ch)
            yield ch
    except BaseException:
        spool.close()
        raise
    spool.complete = True


class MeshSpool:
    """MeshChunks of one mesh saved to an unnamed temporary file, for replay.

    Per chunk: first vertex id, vertices, faces, colour ids (into the field's colour and
    palette tables, stored once) and the carried ids; corner positions are rebuilt on replay
    from the chunk's and the previous chunk's vertices (a band's faces only use those).
    """

    def __init__(self, folder: Any):
        self.folder = Path(folder)
        self.fh: Any = None
        self.colors, self.palette = np.zeros((0, 3)), np.zeros(0, np.int64)
        self.n = 0
        self.complete = False

    def start(self, colors: np.ndarray, palette: np.ndarray) -> None:
        """Begin a recording (the file opens here: an unused spool costs nothing)."""
        import tempfile

        self.close()
        self.fh = tempfile.TemporaryFile(dir=self.folder)
        self.colors, self.palette = np.asarray(colors), np.asarray(palette)
        self.n = 0
        self.complete = False

    def write(self, ch: Any) -> None:
        for a in (np.array([ch.first], np.int64), ch.vertices, ch.faces,
                  np.asarray(ch.key, np.int32), ch.carry):
            np.save(self.fh, np.ascontiguousarray(a), allow_pickle=False)
        self.n += 1

    def replay(self) -> Iterator[Any]:
        from .heightfield import MeshChunk

        self.fh.seek(0)
        prev_first, prev_v = 0, np.zeros((0, 3))
        for _ in range(self.n):
            first, verts, faces, key, carry = (np.load(self.fh, allow_pickle=False)
                                               for _ in range(5))
            first = int(first[0])
            here = faces >= first
            corners = np.empty((*faces.shape, 3))
            corners[here] = verts[faces[here] - first]
            corners[~here] = prev_v[faces[~here] - prev_first]
            yield MeshChunk(first=first, vertices=verts, faces=faces, key=key.astype(np.int64),
                            corners=corners, carry=carry, colors=self.colors[key],
                            palette=self.palette[key])
            prev_first, prev_v = first, verts

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()
            self.fh = None


def part_streams(ctx: StreamContext) -> list[tuple[int, Callable[[], Iterator[Any]]]]:
    """Filament solids of a palette design: (palette index, () -> MeshChunks) each (the
    band solids of a banded design, mesh.build.part_sources).

    Not streaming, these are ``split_by_palette`` of the cached mesh (empty parts left
    out); streaming, each part is meshed band by band when its stream is consumed (an empty
    part yields no triangles).
    """
    from .build import mesh_chunk, part_sources, split_by_palette

    if not streaming(ctx):
        return [(k, lambda part=part: iter([mesh_chunk(part)]))
                for k, part in split_by_palette(ctx.mesh())]
    return [(k, lambda k=k, src=src: _checked(ctx, k, src()))
            for k, src in part_sources(ctx.design, _band_rows(ctx))]


def _band_rows(ctx: StreamContext) -> int | None:
    """``options.mesh_band_rows``: rows per streamed band (default: about 4096 bars)."""
    rows = ctx.options.mesh_band_rows
    return int(rows) if rows else None


def whole_colour_table(ctx: StreamContext) -> np.ndarray:
    """Every colour the whole mesh may use, as sorted distinct uint8 rows (K, 3)."""
    from .build import design_field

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


def _checked(ctx: StreamContext, part: int | None, chunks: Iterator[Any]) -> Iterator[Any]:
    """Pass chunks through a StreamCheck; record its figures under ctx.stats["mesh"]
    (``part``: the filament solid's palette index, None for the whole mesh)."""
    from .check import StreamCheck

    check = StreamCheck()
    for ch in chunks:
        check.feed(ch)
        yield ch
    if check.triangles == 0 and part is not None:
        return
    stats = check.finish()
    mesh_stats = ctx.stats.setdefault("mesh", {"streamed": True})
    if part is None:
        mesh_stats.update({"triangles": stats["triangles"], "vertices": stats["vertices"],
                           "volume": round(stats["volume"], 6)})
        return
    parts = mesh_stats.setdefault("per_part", [])
    if not any(p["index"] == part for p in parts):
        parts.append({"index": part, "triangles": stats["triangles"]})
        parts.sort(key=lambda p: p["index"])
