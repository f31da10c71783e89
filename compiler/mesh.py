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

from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from .design import Design
from .meshbuild import Z_EPS as Z_EPS  # re-exported
from .meshbuild import Field, MeshChunk, band_rows_for, iter_mesh_field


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


def hex_to_rgb(text: str) -> tuple[float, float, float]:
    """'#rrggbb' -> sRGB floats in [0, 1]."""
    t = text.lstrip("#")
    return (int(t[0:2], 16) / 255.0, int(t[2:4], 16) / 255.0, int(t[4:6], 16) / 255.0)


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
    """The mesher's Field of a whole design (bars on the base plate, colours, segments)."""
    g = design.grid
    ny, nx = g.shape
    heights = np.asarray(design.heights, dtype=np.float64)
    pidx = (np.asarray(design.palette_index, dtype=np.int64) if design.palette_index is not None
            else np.full((ny, nx), -1, np.int64))
    base_pal = base_palette_index(design)
    rows = [np.column_stack([np.asarray(design.colors, np.float64).reshape(-1, 3),
                             pidx.reshape(-1)])]
    rows.append(np.array([[*design.base_color, base_pal]], dtype=np.float64))
    if design.segments:
        rows.append(np.array([[*s.color, s.palette_index] for s in design.segments],
                             dtype=np.float64))
    colors, palette, ids = _colour_table(np.vstack(rows))
    top_key = ids[: ny * nx].reshape(ny, nx)
    base_key = int(ids[ny * nx])
    segs: dict[tuple[int, int, int], list[tuple[float, float, int]]] = {}
    for s, k in zip(design.segments, ids[ny * nx + 1:], strict=True):
        segs.setdefault((s.r, s.c, s.face), []).append((g.base + s.z0, g.base + s.z1, int(k)))
    return Field(w=g.w, size_y=g.size_y, base=g.base, tops=g.base + heights, top_key=top_key,
                 bottom_key=np.full((ny, nx), base_key, np.int64), base_key=base_key,
                 segs=segs, colors=colors, palette=palette)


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

    Approximation: a side Segment with another palette index is a surface colour of zero
    thickness; it is printed in its bar's top filament (the segment colour is kept in the
    full-colour mesh and 3MF colour group only).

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
    for k, f, dz in palette_fields(source):
        verts, faces, key = _concat(iter_field_chunks(f, dz, band_rows))
        if not len(faces):  # a zero-thickness base's filament with no bars
            continue
        out.append((k, Mesh(verts, faces, f.colors[key], np.full(len(faces), k, np.int64),
                            source)))
    return out


class StreamCheck:
    """Checks a streamed mesh band by band, in memory bounded by a band.

    Every directed edge must occur once and be matched by its reverse (closed, oriented
    2-manifold by edges) within the band that makes it or the next one: an edge still
    open after a band must lie on that band's last corner row (``MeshChunk.carry``).
    Indices must be in range and no triangle degenerate.  The enclosed volume is summed.
    The whole-mesh ``check_mesh`` (with manifold3d) is what tests use on small grids.
    """

    def __init__(self) -> None:
        self.triangles = 0
        self.vertices = 0
        self.volume = 0.0
        self._open = np.zeros((0, 2), np.int64)

    def feed(self, ch: MeshChunk) -> None:
        """Check one chunk (raises AssertionError on a defect)."""
        f = ch.faces
        if ch.first != self.vertices:
            raise AssertionError(f"chunk starts at vertex {ch.first}, expected {self.vertices}")
        self.vertices += len(ch.vertices)
        self.triangles += len(f)
        if len(f) and (f.min() < 0 or f.max() >= self.vertices):
            raise AssertionError("face index out of range")
        if not np.all(np.isfinite(ch.vertices)):
            raise AssertionError("non-finite vertex")
        bad = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
        if bad.any():
            raise AssertionError(f"{int(bad.sum())} degenerate triangles")
        c = ch.corners
        self.volume += float(np.einsum("ij,ij->i", c[:, 0], np.cross(c[:, 1], c[:, 2])).sum()
                             / 6.0)
        edges = np.vstack([self._open, np.column_stack([f.reshape(-1),
                                                        f[:, [1, 2, 0]].reshape(-1)])])
        n = max(self.vertices, 1)
        d = edges[:, 0] * n + edges[:, 1]
        uniq, count = np.unique(d, return_counts=True)
        if np.any(count > 1):
            raise AssertionError(f"{int(np.sum(count > 1))} directed edges used twice")
        matched = np.isin(edges[:, 1] * n + edges[:, 0], uniq)
        rest = edges[~matched]
        carry = np.asarray(ch.carry, np.int64)
        ok = np.isin(rest, carry).all(axis=1)
        if not ok.all():
            raise AssertionError(f"{int((~ok).sum())} edges without a partner (mesh not closed)")
        self._open = rest

    def finish(self) -> dict[str, float]:
        """After the last chunk: no edge open, positive volume -> stats."""
        if len(self._open):
            raise AssertionError(f"{len(self._open)} edges without a partner at the end")
        if self.volume <= 0:
            raise AssertionError(f"volume {self.volume} <= 0 (inward faces?)")
        return {"triangles": self.triangles, "vertices": self.vertices, "volume": self.volume}


def edge_report(mesh: Mesh) -> dict[str, int]:
    """Independent edge-manifold test on vertex indices.

    Returns
    -------
    dict with ``edges`` (undirected), ``bad_multiplicity`` (undirected edges not used by
    exactly two triangles), ``bad_orientation`` (directed edges used twice or without
    their reverse) and ``degenerate`` (triangles repeating a vertex).
    """
    f = np.asarray(mesh.faces, dtype=np.int64)
    nv = max(int(mesh.vertices.shape[0]), 1)
    a = f.reshape(-1)
    b = f[:, [1, 2, 0]].reshape(-1)
    directed = a * nv + b
    undirected = np.minimum(a, b) * nv + np.maximum(a, b)
    _, ucount = np.unique(undirected, return_counts=True)
    dkeys, dcount = np.unique(directed, return_counts=True)
    rev = b * nv + a
    has_rev = np.isin(rev, dkeys)
    degenerate = int(np.sum((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])))
    return {
        "edges": int(ucount.size),
        "bad_multiplicity": int(np.sum(ucount != 2)),
        "bad_orientation": int(np.sum(dcount != 1) + np.sum(~has_rev)),
        "degenerate": degenerate,
    }


def _pieces(faces: np.ndarray, nv: int) -> int:
    """Number of edge-connected pieces (manifold's decompose() is slow on thousands)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    a = faces.reshape(-1)
    b = faces[:, [1, 2, 0]].reshape(-1)
    graph = coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(nv, nv))
    _, labels = connected_components(graph, directed=False)
    used = np.zeros(nv, bool)
    used[a] = True
    return int(np.unique(labels[used]).size)


def check_mesh(mesh: Mesh, volume: float | None = None, pieces: int | None = 1,
               rtol: float = 1e-6) -> dict[str, float]:
    """Check that a mesh is a closed, oriented 2-manifold (raises AssertionError).

    Checks: finite vertices and valid indices; every edge shared by exactly two triangles
    with opposite orientation (``edge_report``); positive volume, equal to ``volume`` if
    given (mm^3, relative tolerance ``rtol``); and manifold3d's own check: status NoError,
    Euler characteristic 2 * pieces (genus 0 for one piece; any genus with pieces=None), the same volume.

    Parameters
    ----------
    mesh : Mesh.
    volume : expected volume in mm^3 (e.g. ``design_volume(design)``), or None.
    pieces : expected number of connected pieces, each of genus 0; or None to accept any
        number of pieces of any genus (filament meshes: one filament's bars can form a ring
        around other bars, a solid of genus 1).

    Returns
    -------
    dict with ``triangles``, ``vertices``, ``volume`` (ours), ``manifold_volume``,
    ``genus`` and ``pieces``.
    """
    import manifold3d

    v, f = mesh.vertices, mesh.faces
    assert v.ndim == 2 and v.shape[1] == 3, f"vertices shape {v.shape}"
    assert f.ndim == 2 and f.shape[1] == 3, f"faces shape {f.shape}"
    assert np.all(np.isfinite(v)), "non-finite vertex"
    assert f.size and f.min() >= 0 and f.max() < len(v), "face index out of range"
    assert mesh.face_colors.shape == (len(f), 3), "face_colors shape"
    assert mesh.face_palette.shape == (len(f),), "face_palette shape"
    rep = edge_report(mesh)
    assert rep["bad_multiplicity"] == 0, f"{rep['bad_multiplicity']} edges not shared by 2 faces"
    assert rep["bad_orientation"] == 0, f"{rep['bad_orientation']} badly oriented edges"
    assert rep["degenerate"] == 0, f"{rep['degenerate']} degenerate triangles"
    vol = mesh.volume()
    assert vol > 0, f"volume {vol} <= 0 (inward faces?)"
    if volume is not None:
        assert abs(vol - volume) <= rtol * volume, f"volume {vol}, expected {volume}"
    m = manifold3d.Manifold(manifold3d.Mesh(
        vert_properties=np.ascontiguousarray(v, dtype=np.float32),
        tri_verts=np.ascontiguousarray(f, dtype=np.uint32)))
    status = m.status()
    assert status == manifold3d.Error.NoError, f"manifold3d status {status}"
    n_pieces = _pieces(f, len(v))
    genus = int(m.genus())
    if pieces is not None:
        # manifold's genus is 1 - chi/2 for the whole mesh; k genus-0 pieces give 1 - k
        assert genus == 1 - n_pieces, f"genus {genus} with {n_pieces} pieces"
        assert n_pieces == pieces, f"{n_pieces} pieces, expected {pieces}"
    mvol = float(m.volume())
    if volume is not None:
        # vertices are float32 inside manifold3d
        assert abs(mvol - volume) <= max(1e-4 * volume, 1e-3), f"manifold volume {mvol}"
    return {"triangles": len(f), "vertices": len(v), "volume": vol,
            "manifold_volume": mvol, "genus": genus, "pieces": n_pieces}
