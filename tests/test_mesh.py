"""Mesh tests: compiler.mesh.build_mesh / split_by_palette / check_mesh.

What is checked, on seeded random designs (checkerboards, equal heights, runs of equal
colour, side segments, palettes) and on hand-made cases:

* an independent edge-manifold test written here (collections.Counter over the
  triangles' edges, by index and by position), besides mesh.edge_report;
* manifold3d accepts every mesh (status, genus 0, one piece) and its volume is the design's
  exact volume size_x * size_y * base + w^2 * sum(h);
* bounding box, and the colour of every triangle against the design (top = bar colour,
  wall = taller bar's side colour or its Segment, base = base colour);
* mesh economy (a flat plate is 20 triangles), determinism, banded meshes (what the
  streamed writers use) and the streamed check (StreamCheck) with its negative controls.

No reference files; nothing to regenerate.
"""

from __future__ import annotations

import itertools
from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from compiler.mesh import (
    StreamCheck,
    build_mesh,
    check_mesh,
    design_volume,
    edge_report,
    iter_mesh,
    split_by_palette,
)
from compiler.model.color import hex_to_rgb
from compiler.model.design import Design, Segment
from compiler.model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, Grid

PALETTE = ("#ffffff", "#000000", "#00aeef", "#ec008c")


def random_design(rng: np.random.Generator, nx: int, ny: int, *, levels: int = 4,
                  n_colors: int = 3, checker: bool = False, n_segments: int = 0,
                  palette: bool = False, w: float = 1.0, base: float = 1.0,
                  step: float = 0.5, name: str = "t") -> Design:
    """A small random design: heights on multiples of ``step`` (so equal heights occur),
    colours from a few choices (so merges occur), optionally a checkerboard of heights,
    side segments and a palette."""
    h = (rng.integers(1, levels + 1, (ny, nx)) * step).astype(np.float64)
    if checker:
        parity = np.add.outer(np.arange(ny), np.arange(nx)) % 2
        h = np.where(parity == 0, h.max() + step, h)
    if palette:
        pidx = rng.integers(0, len(PALETTE), (ny, nx)).astype(np.int64)
        table = np.array([hex_to_rgb(p) for p in PALETTE])
    else:
        pidx = None
        table = rng.random((n_colors, 3))
    choice = pidx if pidx is not None else rng.integers(0, len(table), (ny, nx))
    colors = table[choice]
    segs: dict[tuple[int, int, int], Segment] = {}
    for _ in range(n_segments):
        r, c = int(rng.integers(ny)), int(rng.integers(nx))
        face = int(rng.choice([FACE_PX, FACE_NX, FACE_PY, FACE_NY]))
        z0 = float(rng.integers(0, 4)) * step / 2
        z1 = min(z0 + step, float(h[r, c]))
        if z1 <= z0:
            continue
        k = int(rng.integers(len(PALETTE)))
        segs[(r, c, face)] = Segment(r, c, face, z0, z1, hex_to_rgb(PALETTE[k]),
                                     k if palette else -1)
    return Design(name, Grid(nx * w, ny * w, nx, ny, base), h, colors,
                  segments=tuple(segs.values()),
                  palette=PALETTE if palette else None, palette_index=pidx,
                  base_color=hex_to_rgb(PALETTE[0]))


def independent_edge_check(vertices: np.ndarray, faces: np.ndarray) -> None:
    """Edge-manifold test written without mesh.py: every directed edge once, its reverse
    once; and by position (vertex copies merged) every directed edge is balanced."""
    directed = Counter()
    for a, b, c in faces.tolist():
        assert len({a, b, c}) == 3, f"degenerate triangle {(a, b, c)}"
        for e in ((a, b), (b, c), (c, a)):
            directed[e] += 1
    for (a, b), n in directed.items():
        assert n == 1, f"directed edge {(a, b)} used {n} times"
        assert directed.get((b, a)) == 1, f"edge {(a, b)} has no opposite half-edge"
    # by position: T-junctions or cracks would leave unbalanced edges here too
    pos = [tuple(p) for p in np.round(vertices, 9).tolist()]
    bypos = Counter()
    for a, b, c in faces.tolist():
        for u, v in ((a, b), (b, c), (c, a)):
            bypos[(pos[u], pos[v])] += 1
    for (u, v), n in bypos.items():
        assert bypos.get((v, u)) == n, f"positional edge {u}->{v} unbalanced"


def expected_face_color(d: Design, centroid: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """The colour geometry.md / design.py give the surface at a triangle's centroid."""
    g, w = d.grid, d.grid.w
    x, y, z = centroid
    ax = int(np.argmax(np.abs(normal)))
    if ax == 2 or z < g.base:
        if ax == 2 and normal[2] > 0:
            r, c = int((g.size_y - y) // w), int(x // w)
            return d.colors[r, c]
        return np.asarray(d.base_color)
    if ax == 0:
        face = FACE_PX if normal[0] > 0 else FACE_NX
        c = round(x / w) - (1 if face == FACE_PX else 0)
        r = int((g.size_y - y) // w)
    else:
        face = FACE_PY if normal[1] > 0 else FACE_NY
        r = round((g.size_y - y) / w) - (1 if face == FACE_NY else 0)
        c = int(x // w)
    zr = z - g.base
    best = None
    for s in d.segments:
        if (s.r, s.c, s.face) == (r, c, face) and s.z0 <= zr and (best is None or s.z0 >= best.z0):
            best = s
    if best is not None and zr <= best.z1:
        return np.asarray(best.color)
    return d.colors[r, c]


def _normals(m):
    v = m.vertices[m.faces]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True), v.mean(axis=1)


CASES = [
    dict(nx=1, ny=1),
    dict(nx=2, ny=2, checker=True),
    dict(nx=5, ny=3, levels=1, n_colors=1),
    dict(nx=6, ny=6, levels=2, n_colors=2),
    dict(nx=7, ny=5, checker=True, n_segments=12),
    dict(nx=8, ny=8, levels=3, n_segments=30),
    dict(nx=9, ny=4, palette=True, n_segments=10),
    dict(nx=12, ny=12, levels=6, n_colors=2, w=0.8, base=0.6),
    dict(nx=10, ny=10, checker=True, palette=True, levels=2),
]


@pytest.mark.parametrize("band_rows", [None, 1, 3], ids=["whole", "band1", "band3"])
@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(f"{k}{v}" for k, v in c.items()))
def test_random_designs_closed_and_exact(case, seed, band_rows):
    """Whole, and meshed in bands of 1 or 3 rows (what the streamed emitters write)."""
    rng = np.random.default_rng(seed)
    d = random_design(rng, **case)
    m = build_mesh(d, band_rows)
    independent_edge_check(m.vertices, m.faces)
    rep = check_mesh(m, design_volume(d))
    assert rep["genus"] == 0 and rep["pieces"] == 1
    g = d.grid
    np.testing.assert_allclose(m.vertices.min(axis=0), [0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(m.vertices.max(axis=0),
                               [g.size_x, g.size_y, g.base + d.heights.max()], atol=1e-12)
    normal, centroid = _normals(m)
    for k in range(m.n_triangles):
        want = expected_face_color(d, centroid[k], normal[k])
        np.testing.assert_array_equal(m.face_colors[k], want, err_msg=f"triangle {k}")


def test_checkerboard_corners_are_manifold():
    # every interior corner of this grid is a checkerboard corner
    n = 6
    h = np.where(np.add.outer(np.arange(n), np.arange(n)) % 2 == 0, 3.0, 1.0)
    d = Design("cb", Grid(n, n, n, n, 1.0), h, np.full((n, n, 3), 0.5))
    m = build_mesh(d)
    rep = check_mesh(m, design_volume(d))
    assert rep["genus"] == 0
    # 25 checkerboard edges from z = base + 1 to base + 3: the top vertex has one copy per
    # tall column; the bottom one is shared (the four columns meet in the slab below)
    unique_pos = np.unique(m.vertices, axis=0)
    assert len(m.vertices) - len(unique_pos) == (n - 1) ** 2
    assert edge_report(m)["bad_multiplicity"] == 0


def test_flat_plate_is_minimal():
    d = Design("flat", Grid(20.0, 10.0, 20, 10, 1.0), np.full((10, 20), 2.0),
               np.full((10, 20, 3), 0.25), base_color=(0.25, 0.25, 0.25))
    m = build_mesh(d)
    check_mesh(m, design_volume(d))
    # top 2, bottom 2, four sides each a base rectangle and a bar-side rectangle
    assert m.n_triangles == 20


def test_merging_reduces_triangles():
    rng = np.random.default_rng(3)
    d = random_design(rng, 16, 16, levels=2, n_colors=1)
    m = build_mesh(d)
    check_mesh(m, design_volume(d))
    # unmerged: 2 per top + >= 2 per wall rectangle
    assert m.n_triangles < 2 * 16 * 16 + 2 * 2 * 16 * 16


def test_mesh_is_deterministic():
    d = random_design(np.random.default_rng(7), 9, 7, checker=True, n_segments=10,
                      palette=True)
    a, b = build_mesh(d), build_mesh(d)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_array_equal(a.face_colors, b.face_colors)
    np.testing.assert_array_equal(a.face_palette, b.face_palette)


def test_palette_indices_on_faces():
    d = random_design(np.random.default_rng(2), 6, 6, palette=True, n_segments=8)
    m = build_mesh(d)
    table = np.array([hex_to_rgb(p) for p in PALETTE])
    assert set(np.unique(m.face_palette).tolist()) <= set(range(len(PALETTE)))
    np.testing.assert_array_equal(m.face_colors, table[m.face_palette])


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("checker", [False, True])
def test_split_by_palette_closed_parts_tile_the_volume(seed, checker):
    d = random_design(np.random.default_rng(seed), 9, 8, palette=True, checker=checker,
                      n_segments=6)
    parts = split_by_palette(build_mesh(d))
    g = d.grid
    assert [k for k, _ in parts] == sorted({*d.palette_index.ravel().tolist(), 0})
    total = 0.0
    for k, part in parts:
        independent_edge_check(part.vertices, part.faces)
        rep = check_mesh(part, pieces=None)
        want = g.w ** 2 * float(d.heights[d.palette_index == k].sum())
        if k == 0:  # base colour is palette entry 0
            want += g.size_x * g.size_y * g.base
            assert rep["pieces"] == 1
        assert rep["volume"] == pytest.approx(want, rel=1e-9)
        assert np.all(part.face_palette == k)
        total += rep["volume"]
    assert total == pytest.approx(design_volume(d), rel=1e-9)


def test_split_full_colour_is_empty():
    d = random_design(np.random.default_rng(0), 4, 4)
    assert split_by_palette(build_mesh(d)) == []


def test_check_mesh_rejects_defects():
    d = random_design(np.random.default_rng(0), 4, 4)
    m = build_mesh(d)
    flipped = type(m)(m.vertices, m.faces[:, ::-1].copy(), m.face_colors, m.face_palette)
    with pytest.raises(AssertionError, match="volume"):
        check_mesh(flipped)
    holed = type(m)(m.vertices, m.faces[1:], m.face_colors[1:], m.face_palette[1:])
    with pytest.raises(AssertionError, match="edges not shared"):
        check_mesh(holed)
    with pytest.raises(AssertionError, match="volume"):
        check_mesh(m, volume=design_volume(d) * 1.01)


@pytest.mark.slow
def test_128_banded_mesh_and_outputs(tmp_path):
    """A 128 x 128 design (4 bands of 32 rows) is one closed manifold with manifold3d, and
    its 3MF and OBJ are written.  Times are measured in bench/bench_mesh.py, not here."""
    from compiler.emit import EMITTERS, EmitContext

    rng = np.random.default_rng(0)
    for palette in (False, True):
        d = random_design(rng, 128, 128, levels=30, n_colors=4096, step=0.1,
                          palette=palette, n_segments=2000, name="big")
        ctx = EmitContext(d, tmp_path)
        m = ctx.mesh()
        for fmt in ("3mf", "obj"):
            assert EMITTERS[fmt](ctx)
        check_mesh(m, design_volume(d))
        for _, part in split_by_palette(m):
            check_mesh(part, pieces=None)


_H = st.sampled_from([0.3, 0.3 + 1e-7, 0.3 + 1e-5, 1.0, 2.5, 2.5 + 1e-9])


@st.composite
def _designs(draw):
    ny, nx = draw(st.integers(1, 5)), draw(st.integers(1, 5))
    h = np.array(draw(st.lists(_H, min_size=nx * ny, max_size=nx * ny))).reshape(ny, nx)
    h = h + np.array(draw(st.lists(st.sampled_from([0.0, 0.0, 0.137]), min_size=nx * ny,
                                   max_size=nx * ny))).reshape(ny, nx)
    pidx = np.array(draw(st.lists(st.integers(0, 2), min_size=nx * ny,
                                  max_size=nx * ny))).reshape(ny, nx)
    segs = {}
    for _ in range(draw(st.integers(0, 8))):
        r, c = draw(st.integers(0, ny - 1)), draw(st.integers(0, nx - 1))
        face = draw(st.sampled_from([FACE_PX, FACE_NX, FACE_PY, FACE_NY]))
        z0 = draw(st.floats(0, 1)) * h[r, c]
        z1 = min(float(h[r, c]), z0 + draw(st.sampled_from([1e-8, 1e-6, 0.1, 9.0])))
        if z1 > z0:
            segs[(r, c, face)] = Segment(r, c, face, z0, z1, (0.0, 0.0, 0.0),
                                         draw(st.integers(0, 2)))
    w = draw(st.sampled_from([0.4, 1.0, 2.0]))
    base = draw(st.sampled_from([0.2, 1.0]))
    pal = PALETTE[:3]
    colors = np.array([hex_to_rgb(p) for p in pal])[pidx]
    return Design("hyp", Grid(nx * w, ny * w, nx, ny, base), h, colors,
                  segments=tuple(segs.values()), palette=pal, palette_index=pidx)


@settings(max_examples=60, deadline=None)
@given(_designs(), st.sampled_from([None, 1, 2, 4]))
def test_property_any_small_design_is_closed(d, band_rows):
    """Near-equal heights (1e-9 .. 1e-5 mm apart), tiny segments, any bar width, meshed
    whole or in bands; the streamed check agrees with the whole-mesh one."""
    m = build_mesh(d, band_rows)
    independent_edge_check(m.vertices, m.faces)
    check_mesh(m, design_volume(d))
    check = StreamCheck()
    for ch in iter_mesh(d, band_rows):
        check.feed(ch)
    assert check.finish()["triangles"] == m.n_triangles
    assert check.volume == pytest.approx(design_volume(d), rel=1e-9)
    total = 0.0
    for _, part in split_by_palette(d, band_rows):
        total += check_mesh(part, pieces=None)["volume"]
    assert total == pytest.approx(design_volume(d), rel=1e-9)


def _chunks(d, band_rows):
    return list(iter_mesh(d, band_rows))


def _feed_all(chunks):
    check = StreamCheck()
    for ch in chunks:
        check.feed(ch)
    return check.finish()


def test_streamed_bands_concatenate_to_the_banded_mesh():
    d = random_design(np.random.default_rng(21), 11, 10, checker=True, n_segments=25,
                      palette=True)
    chunks = _chunks(d, 3)
    assert len(chunks) == 4  # rows 0-2, 3-5, 6-8, 9
    m = build_mesh(d, 3)
    np.testing.assert_array_equal(np.vstack([c.vertices for c in chunks]), m.vertices)
    np.testing.assert_array_equal(np.vstack([c.faces for c in chunks]), m.faces)
    np.testing.assert_array_equal(np.vstack([c.colors for c in chunks]), m.face_colors)
    for c in chunks:
        np.testing.assert_array_equal(c.corners, m.vertices[c.faces])
    # faces only use vertices of their own band or the previous band's last corner row
    for prev, c in itertools.pairwise(chunks):
        used = np.unique(c.faces)
        old = used[used < c.first]
        assert set(old.tolist()) <= set(prev.carry.tolist())
    stats = _feed_all(chunks)
    assert stats["volume"] == pytest.approx(design_volume(d), rel=1e-12)


def test_stream_check_finds_defects():
    from dataclasses import replace

    d = random_design(np.random.default_rng(22), 7, 9, n_segments=10)
    chunks = _chunks(d, 2)
    _feed_all(chunks)  # the intact stream passes

    def broken(k, faces):
        out = list(chunks)
        out[k] = replace(out[k], faces=faces, corners=m_vertices[faces])
        return out

    m_vertices = build_mesh(d, 2).vertices
    mid = chunks[1]
    with pytest.raises(AssertionError, match="without a partner"):
        _feed_all(broken(1, mid.faces[1:]))  # a hole
    flipped = mid.faces.copy()
    flipped[0] = flipped[0][::-1]
    with pytest.raises(AssertionError, match=r"used twice|without a partner"):
        _feed_all(broken(1, flipped))  # one triangle inside out
    doubled = np.vstack([mid.faces, mid.faces[:1]])
    with pytest.raises(AssertionError, match="used twice"):
        _feed_all(broken(1, doubled))
    degenerate = mid.faces.copy()
    degenerate[0, 1] = degenerate[0, 0]
    with pytest.raises(AssertionError, match="degenerate"):
        _feed_all(broken(1, degenerate))
    with pytest.raises(AssertionError, match=r"at the end|without a partner"):
        _feed_all(chunks[:-1])  # the stream stops early
    inside_out = [replace(c, faces=c.faces[:, ::-1], corners=c.corners[:, ::-1]) for c in chunks]
    with pytest.raises(AssertionError, match="volume"):
        _feed_all(inside_out)


def test_band_memory_is_bounded_by_the_band():
    """Streaming keeps only one band's faces: a 4x taller grid streams in bands of the same
    size (the bar count per band depends on nx only)."""
    from compiler.mesh.heightfield import band_rows_for

    assert band_rows_for(128) == 32 and band_rows_for(1024) == 4 and band_rows_for(10**5) == 4
    d = random_design(np.random.default_rng(23), 16, 64, levels=3)
    sizes = [len(c.faces) for c in _chunks(d, 8)]
    assert len(sizes) == 8 and max(sizes) < 2 * min(sizes)
