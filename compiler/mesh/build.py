"""Design -> one closed, outward-oriented, watertight 2-manifold triangle mesh.

The mesh is built directly from the heightfield in O(bars), without booleans
(../shared/geometry.md frame: millimetres, base bottom at z = 0, bar tops at base + h), by
the heightfield mesher of ``compiler.meshbuild``: bar tops greedy-merged into rectangles,
walls only where neighbouring tops differ (coloured by the taller bar's side face and its
design.Segment pieces), the plate's outer walls and the bottom, triangulated without
T-junctions; checkerboard corners get one vertex copy per column (see that module).

``split_by_palette`` builds one closed solid per filament the same way (see its docstring
for the approximation made for side segments).  ``check_mesh`` verifies a mesh
independently (edge manifoldness, orientation, volume, manifold3d).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from ..model.color import hex_to_rgb
from ..model.design import Design
from ..model.surface import surface_of
from .heightfield import Z_EPS as Z_EPS  # re-exported
from .heightfield import Field, MeshChunk, band_rows_for, iter_mesh_field
from .stacks import Stacks, iter_stacks, stacks_of


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh in the geometry.md frame.

    Attributes
    ----------
    vertices : ndarray of shape (V, 3), float64, mm.
    faces : ndarray of shape (F, 3), int64, counter-clockwise seen from outside.
    face_colors : ndarray of shape (F, 3), float64, sRGB in [0, 1].
    face_palette : ndarray of shape (F,), int64, palette index of each triangle or -1.
    design : the Design it was built from (used by split_by_palette), or None.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_colors: np.ndarray
    face_palette: np.ndarray
    design: Design | None = field(default=None, repr=False)
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def n_triangles(self) -> int:
        """Number of triangles F."""
        return int(self.faces.shape[0])

    def volume(self) -> float:
        """Signed enclosed volume in mm^3 (divergence theorem)."""
        v = self.vertices[self.faces]
        return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


def design_volume(design: Design) -> float:
    """Exact volume of base and bars, mm^3: size_x * size_y * base + w^2 * sum(heights)."""
    g = design.grid
    return g.size_x * g.size_y * g.base + g.w * g.w * float(np.sum(design.heights))


def base_palette_index(design: Design) -> int:
    """Palette index printed for the base plate: the palette colour nearest ``base_color``.

    Returns -1 for a full-colour design.
    """
    if not design.palette:
        return -1
    pal = np.array([hex_to_rgb(p) for p in design.palette])
    return int(np.argmin(((pal - np.asarray(design.base_color)) ** 2).sum(axis=1)))


# ---------------------------------------------------------------------------------------
# public API


def _colour_table(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unique (r, g, b, palette) rows -> (colors (K,3), palette (K,), id per input row)."""
    table, inv = np.unique(rows, axis=0, return_inverse=True)
    return table[:, :3].copy(), table[:, 3].astype(np.int64), inv.reshape(-1).astype(np.int64)


def design_field(design: Design) -> Field:
    """The mesher's Field of a whole design (bars on the base plate, colours, segments), read
    through its surface model (compiler.model.surface)."""
    surf = surface_of(design)
    g = surf.grid
    ny, nx = g.shape
    heights = surf.heights
    pidx = (np.asarray(surf.palette_index, dtype=np.int64) if surf.palette_index is not None
            else np.full((ny, nx), -1, np.int64))
    base_pal = base_palette_index(design)
    segments = surf.segments
    rows = [np.column_stack([surf.colors.reshape(-1, 3), pidx.reshape(-1)])]
    rows.append(np.array([[*surf.base_color, base_pal]], dtype=np.float64))
    if segments:
        rows.append(np.array([[*s.color, s.palette_index] for s in segments], dtype=np.float64))
    colors, palette, ids = _colour_table(np.vstack(rows))
    top_key = ids[: ny * nx].reshape(ny, nx)
    base_key = int(ids[ny * nx])
    segs: dict[tuple[int, int, int], list[tuple[float, float, int]]] = {}
    for s, k in zip(segments, ids[ny * nx + 1:], strict=True):
        segs.setdefault((s.r, s.c, s.face), []).append((g.base + s.z0, g.base + s.z1, int(k)))
    return Field(w=g.w, size_y=g.size_y, base=g.base, tops=g.base + heights, top_key=top_key,
                 bottom_key=np.full((ny, nx), base_key, np.int64), base_key=base_key,
                 segs=segs, colors=colors, palette=palette)


def band_stacks(design: Design) -> list[tuple[int, Stacks]]:
    """The band solids of a banded design (``design.bands``): (palette index, Stacks) per
    filament, sorted by palette index: the union of the filament's bands over all bars
    (absolute z: base + band z), and for the base's filament (``base_palette_index``) the
    base plate too.  They tile the design's volume exactly."""
    assert design.bands is not None and design.palette
    g = design.grid
    b = design.bands
    n = g.nx * g.ny
    base_k = base_palette_index(design)
    bar, bottom, top, index = b.bar, g.base + b.bottom, g.base + b.top, b.index
    out = []
    for k in sorted(set(index.tolist()) | {base_k}):
        mine = index == k
        cells, z0, z1 = bar[mine], bottom[mine], top[mine]
        if k == base_k:
            cells = np.concatenate([np.arange(n), cells])
            z0 = np.concatenate([np.zeros(n), z0])
            z1 = np.concatenate([np.full(n, g.base), z1])
        out.append((k, stacks_of(g.w, g.size_y, g.shape, cells, z0, z1)))
    return out


def part_sources(design: Design, band_rows: int | None = None
                 ) -> list[tuple[int, Callable[[], Iterator[MeshChunk]]]]:
    """Filament solids of a palette design as chunk streams: (palette index, () ->
    MeshChunks with colours and palette indices) per filament, by palette index.  Banded
    designs give their band solids (``band_stacks``), others the columns of
    ``palette_fields``."""
    if design.bands is not None and design.palette:
        rows = band_rows if band_rows is not None else band_rows_for(design.grid.nx)

        def stream(k: int, st: Stacks) -> Iterator[MeshChunk]:
            rgb = np.array([hex_to_rgb(design.palette[k])])
            for ch in iter_stacks(st, rows):
                yield replace(ch, colors=rgb[ch.key], palette=np.full(len(ch.key), k, np.int64))

        return [(k, lambda k=k, st=st: stream(k, st)) for k, st in band_stacks(design)]
    return [(k, lambda f=f, dz=dz: iter_field_chunks(f, dz, band_rows))
            for k, f, dz in palette_fields(design)]


def palette_fields(design: Design) -> list[tuple[int, Field, float]]:
    """The Fields of split_by_palette: (palette index, Field, z offset) per filament."""
    if not design.palette or design.palette_index is None:
        return []
    g = design.grid
    ny, nx = g.shape
    pidx = np.asarray(design.palette_index, dtype=np.int64)
    heights = np.asarray(design.heights, dtype=np.float64)
    base_pal = base_palette_index(design)
    out: list[tuple[int, Field, float]] = []
    for k in sorted(set(pidx.reshape(-1).tolist()) | {base_pal}):
        rgb = np.array([hex_to_rgb(design.palette[k])])
        mine = pidx == k
        zero = np.zeros((ny, nx), np.int64)
        if k == base_pal:
            tops, base, dz = g.base + np.where(mine, heights, 0.0), g.base, 0.0
        else:
            tops, base, dz = np.where(mine, heights, 0.0), 0.0, g.base
        out.append((k, Field(w=g.w, size_y=g.size_y, base=base, tops=tops, top_key=zero,
                             bottom_key=zero, base_key=0, segs={}, colors=rgb,
                             palette=np.array([k], np.int64)), dz))
    return out


def iter_field_chunks(f: Field, dz: float = 0.0, band_rows: int | None = None
                      ) -> Iterator[MeshChunk]:
    """``iter_mesh_field`` with the field's z shifted by ``dz`` (filament parts) and the
    faces' colours and palette indices filled in."""
    rows = band_rows if band_rows is not None else band_rows_for(f.tops.shape[1])
    for ch in iter_mesh_field(f, rows):
        if dz:
            ch.vertices[:, 2] += dz
            ch.corners[:, :, 2] += dz
        yield replace(ch, colors=f.colors[ch.key], palette=f.palette[ch.key])


def iter_mesh(design: Design, band_rows: int | None = None) -> Iterator[MeshChunk]:
    """The mesh of ``build_mesh`` as a stream of bands (memory bounded by a band).

    Parameters
    ----------
    design : Design.
    band_rows : rows per band; default ``meshbuild.band_rows_for(nx)`` (about 4096 bars).

    Yields
    ------
    MeshChunk (global vertex ids; colour ids index ``design_field(design).colors``).
    """
    return iter_field_chunks(design_field(design), 0.0, band_rows)


def build_mesh(design: Design, band_rows: int | None = None) -> Mesh:
    """Mesh base plate and bars as one closed, outward-oriented 2-manifold.

    Parameters
    ----------
    design : Design, heights (ny, nx) mm above the base, colours (ny, nx, 3) sRGB,
        optional side segments and palette indices.
    band_rows : rows meshed at a time (merging of faces stops between bands); default
        ``meshbuild.band_rows_for(nx)``, the bands ``iter_mesh`` streams, so the whole
        mesh and the streamed one are the same.

    Returns
    -------
    Mesh
        vertices (V, 3) float64 mm in the geometry.md frame (base bottom z = 0), faces
        (F, 3) int64 outward, face_colors (F, 3) sRGB, face_palette (F,) int64 (-1 for
        full colour).  Bar tops carry the bar's colour and palette index, walls the taller
        bar's side colour or its covering Segment, the base ``base_color``.
    """
    f = design_field(design)
    verts, faces, key = _concat(iter_field_chunks(f, 0.0, band_rows))
    return Mesh(verts, faces, f.colors[key], f.palette[key], design)


def mesh_chunk(mesh: Mesh) -> MeshChunk:
    """A whole Mesh as one MeshChunk (for writers that take a stream of chunks)."""
    f = np.asarray(mesh.faces, np.int64)
    return MeshChunk(first=0, vertices=mesh.vertices, faces=f,
                     key=np.zeros(len(f), np.int64), corners=mesh.vertices[f],
                     carry=np.zeros(0, np.int64), colors=mesh.face_colors,
                     palette=mesh.face_palette)


def _concat(chunks: Iterator[MeshChunk]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    parts = list(chunks)
    if not parts:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    return (np.vstack([c.vertices for c in parts]), np.vstack([c.faces for c in parts]),
            np.concatenate([c.key for c in parts]))


def split_by_palette(source: Mesh | Design, band_rows: int | None = None
                     ) -> list[tuple[int, Mesh]]:
    """One closed solid per filament of a palette design, sorted by palette index.

    Filament k's solid is the union of the columns (z from base to base + h) of the bars
    whose ``palette_index`` is k, plus the whole base plate for the base's filament
    (``base_palette_index``).  Each is meshed as its own heightfield, so every part is
    closed and 2-manifold and the parts tile the design's volume exactly.

    A banded design (``design.bands``, printer.process fdm) gives its band solids instead:
    filament k's solid is the union of its bands (``band_stacks``), exactly what a filament
    changer prints, each closed and 2-manifold (compiler.mesh.stacks).

    Approximation (designs without bands): a side Segment with another palette index is a
    surface colour of zero thickness; it is printed in its bar's top filament (the segment
    colour is kept in the full-colour mesh and 3MF colour group only).

    Parameters
    ----------
    source : Mesh from build_mesh (with its design), or the Design itself.
    band_rows : as for build_mesh.

    Returns
    -------
    list of (palette index, Mesh); empty for a full-colour design.
    """
    if isinstance(source, Mesh):
        if "split" not in source._cache:
            source._cache["split"] = (split_by_palette(source.design, band_rows)
                                      if source.design else [])
        return list(source._cache["split"])
    out: list[tuple[int, Mesh]] = []
    for k, stream in part_sources(source, band_rows):
        chunks = list(stream())
        faces = (np.vstack([c.faces for c in chunks]) if chunks else np.zeros((0, 3), np.int64))
        if not len(faces):  # a zero-thickness base's filament with no bars
            continue
        verts = np.vstack([c.vertices for c in chunks])
        colors = np.vstack([c.colors for c in chunks])
        out.append((k, Mesh(verts, faces, colors, np.full(len(faces), k, np.int64), source)))
    return out
