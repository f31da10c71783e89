"""Binary STL: ``<name>.stl`` of the whole mesh and, with a palette, one closed solid per
filament ``<name>-<k>-<rrggbb>.stl`` (k = palette index; a banded design's by slot, k = t of
extruder T t), for slicers that want separate files (names from compiler.model.outputs).  Bytes are
deterministic (fixed header, float32 little-endian, no timestamps).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..model.names import NAME_RE
from ..model.outputs import filament_stl, format_files

if TYPE_CHECKING:
    from .registry import EmitContext

_HEX_RE = re.compile(r"#?[0-9a-fA-F]{6}")

_STL_DTYPE = np.dtype([("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def _records(corners: np.ndarray) -> bytes:
    """50-byte STL records of triangles given by their corners (m, 3, 3) mm."""
    v = np.asarray(corners, np.float64)
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = n / np.where(norm > 0, norm, 1.0)
    rec = np.zeros(len(v), dtype=_STL_DTYPE)
    rec["normal"] = n
    rec["v"] = v
    return rec.tobytes()


def _header(label: str) -> bytes:
    return f"binary STL {label}".encode("ascii")[:80].ljust(80, b" ")


def stl_bytes(vertices: np.ndarray, faces: np.ndarray, label: str = "parallax") -> bytes:
    """Binary STL of a triangle mesh.

    Parameters
    ----------
    vertices : ndarray of shape (V, 3), float, mm.
    faces : ndarray of shape (F, 3), int, counter-clockwise seen from outside.
    label : ASCII text for the 80-byte header (must not start with "solid").

    Returns
    -------
    bytes, 84 + 50 * F long.
    """
    v = np.asarray(vertices, np.float64)[np.asarray(faces, np.int64)]
    return _header(label) + np.uint32(len(v)).tobytes() + _records(v)


class StlWriter:
    """Binary STL written as triangles arrive (the count is patched in at ``close``).

    ``with StlWriter(path, label) as w: w.add(chunk.corners)`` gives the same bytes as
    ``stl_bytes`` of the concatenated triangles.
    """

    def __init__(self, path: Path, label: str):
        self.path = Path(path)
        self.count = 0
        self._fh = open(self.path, "wb")
        self._fh.write(_header(label) + b"\0\0\0\0")

    def add(self, corners: np.ndarray) -> None:
        """Append triangles given by their corners (m, 3, 3) mm."""
        if len(corners):
            self._fh.write(_records(corners))
            self.count += len(corners)

    def close(self) -> None:
        if self.count >= 2**32:
            raise ValueError(f"{self.path.name}: {self.count} triangles do not fit an STL")
        self._fh.seek(80)
        self._fh.write(np.uint32(self.count).tobytes())
        self._fh.close()

    def __enter__(self) -> StlWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        if exc[0] is None:
            self.close()
        else:
            self._fh.close()


def read_stl(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of a binary STL: (corners (F, 3, 3) float32 mm, normals (F, 3))."""
    n = int(np.frombuffer(data, "<u4", 1, 80)[0])
    rec = np.frombuffer(data, _STL_DTYPE, n, 84)
    return rec["v"].copy(), rec["normal"].copy()


def filament_stl_name(name: str, index: int, hex_colour: str) -> str:
    """``<name>-<k>-<rrggbb>.stl`` (outputs.filament_stl) with the name and colour re-validated."""
    if not NAME_RE.fullmatch(name):
        raise ValueError(f"design name {name!r} does not match [a-z0-9_-]+")
    if not _HEX_RE.fullmatch(hex_colour):
        raise ValueError(f"palette colour {hex_colour!r} is not #rrggbb")
    return filament_stl(name, index, hex_colour)


def stl_paths(ctx: EmitContext) -> tuple[Path, dict[int, Path]]:
    """(whole-mesh STL path, {palette index: filament STL path}) of a context.

    A banded design's filament STLs are named by slot (``<name>-<t>-<rrggbb>.stl`` with t
    the slot index, its extruder T t: printing.slots), so that Cura users load file t on
    extruder t + 1; other designs' by palette index."""
    d = ctx.design
    out = Path(ctx.out_dir)
    filament_stl_name(d.name, 0, "000000")  # re-validates the name
    whole = out / format_files(d.name, "stl")[0]
    if not d.palette:
        return whole, {}
    if d.bands is not None:
        from ..fdm.printing import slot_of

        return whole, {k: out / filament_stl_name(d.name, t, d.palette[k])
                       for k, t in slot_of(d).items()}
    return whole, {k: out / filament_stl_name(d.name, k, p) for k, p in enumerate(d.palette)}


class StlSink:
    """The STL files of a design, fed chunk by chunk: ``sink(None, chunk)`` for the whole
    mesh, ``sink(k, chunk)`` for filament k; each file is opened at its first chunk.
    ``close()`` finishes them and returns their paths, whole mesh first, then filaments by
    palette index (a filament with no triangles is deleted and left out)."""

    def __init__(self, ctx: EmitContext):
        self.name = ctx.design.name
        self.whole, self.parts = stl_paths(ctx)
        self.writers: dict[int | None, StlWriter] = {}

    def __call__(self, k: int | None, chunk: Any) -> None:
        w = self.writers.get(k)
        if w is None:
            w = self.writers[k] = (StlWriter(self.whole, self.name) if k is None else
                                   StlWriter(self.parts[k], f"{self.name} filament {k}"))
        w.add(chunk.corners)

    def close(self) -> list[Path]:
        paths = []
        for k in sorted(self.writers, key=lambda k: -1 if k is None else k):
            w = self.writers[k]
            w.close()
            if w.count == 0 and k is not None:  # a zero-thickness base's filament, no bars
                w.path.unlink()
                continue
            paths.append(w.path)
        return paths


def filament_sources(ctx: EmitContext) -> list[tuple[int, Any]]:
    """(palette index, () -> MeshChunks) of each filament solid as files without vertex
    identity (STL, and the Cura 3MF, whose vertices Cura hands CuraEngine as positions) must
    carry it: a banded design's band solids with every vertex copy moved
    ``stacks.SEPARATION_MM`` into its own solid (``iter_stacks(separate=...)``), so that a
    slicer merging vertices by position (CuraEngine: within 0.03 mm) still reads a
    2-manifold; each checked as it streams (StreamCheck: closed, oriented).  Other palette
    designs' parts as ``part_streams``."""
    from ..mesh.stream import part_streams, streaming

    d = ctx.design
    if d.bands is None or not d.palette:
        return part_streams(ctx)
    from ..mesh.build import band_stacks
    from ..mesh.check import StreamCheck
    from ..mesh.heightfield import band_rows_for
    from ..mesh.stacks import SEPARATION_MM, iter_stacks
    from ..model.color import hex_to_rgb

    rows = ctx.options.mesh_band_rows if streaming(ctx) else None
    rows = int(rows) if rows else band_rows_for(d.grid.nx)

    def stream(k: int, st: Any) -> Any:
        from dataclasses import replace

        rgb = np.array([hex_to_rgb(d.palette[k])])
        check = StreamCheck()
        for ch in iter_stacks(st, rows, separate=SEPARATION_MM):
            check.feed(ch)
            yield replace(ch, colors=rgb[ch.key], palette=np.full(len(ch.key), k, np.int64))
        if check.triangles:
            check.finish()

    return [(k, lambda k=k, st=st: stream(k, st)) for k, st in band_stacks(d)]


def stls_with_3mf(ctx: EmitContext) -> bool:
    """Whether the 3MF emitter also writes the STLs: ``options.threemf_stl``, or when None,
    when ``stl`` is not among the design's outputs (the stl emitter writes them then)."""
    if ctx.options.threemf_stl is not None:
        return bool(ctx.options.threemf_stl)
    return "stl" not in (ctx.design.spec.get("outputs") or ())


def write_stls(ctx: EmitContext) -> list[Path]:
    """Write ``<name>.stl`` and, with a palette, one STL per filament.

    Meshes are streamed band by band above ``options["mesh_stream_bars"]``
    (compiler.emit.meshio), so memory stays bounded by a band.

    Parameters
    ----------
    ctx : EmitContext (design, out_dir, mesh, options, stats).

    Returns
    -------
    list of Path written, whole mesh first, then filaments by palette index.
    """
    from ..mesh.stream import whole_chunks

    sink = StlSink(ctx)
    for ch in whole_chunks(ctx):
        sink(None, ch)
    for k, stream in filament_sources(ctx):
        for ch in stream():
            sink(k, ch)
    return sink.close()


def emit(ctx: EmitContext) -> list[Path]:
    """Emitter entry point (``EMITTERS["stl"]``): see ``write_stls``."""
    from .registry import check_size

    check_size(ctx, "stl")
    paths = write_stls(ctx)
    d = ctx.design
    if d.bands is not None and d.palette and "3mf" not in (d.spec.get("outputs") or ()):
        from ..fdm.printing import slot_of, write_print_md

        _, by_k = stl_paths(ctx)
        files = {f"slot:{t}": f"`{by_k[k].name}`" for k, t in slot_of(d).items() if k in by_k}
        md = write_print_md(d, Path(ctx.out_dir), files)
        paths += [md] if md is not None else []
    return paths
