"""Independent checks of meshes: whole (``check_mesh``, with manifold3d) and streamed
band by band in bounded memory (``StreamCheck``)."""

from __future__ import annotations

import numpy as np

from .build import Mesh
from .heightfield import MeshChunk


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
        flat = zero_area_triangles(c)
        if flat:
            raise AssertionError(f"{flat} triangles of zero area in float32")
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


def zero_area_triangles(corners: np.ndarray) -> int:
    """Triangles of zero area once their corners (m, 3, 3) mm are written in float32, as
    STL and 3MF store them (a slicer's "degenerate facets")."""
    c = np.asarray(corners, np.float32).astype(np.float64)
    if not len(c):
        return 0
    cross = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
    return int(np.sum(np.einsum("ij,ij->i", cross, cross) == 0.0))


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
    with opposite orientation (``edge_report``); no triangle of zero area in float32
    (``zero_area_triangles``); positive volume, equal to ``volume`` if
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
    flat = zero_area_triangles(v[f])
    assert flat == 0, f"{flat} triangles of zero area in float32"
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
