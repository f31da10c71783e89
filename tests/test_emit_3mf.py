"""3MF / STL / OBJ emitter tests and the emitter registry.

3MF is compared by meaning, not bytes (STYLE.md 5): it is read back with lib3mf (the
reader a slicer uses) and checked for units, vertex and triangle counts, the colour of
every triangle, bounding box [0, size_x] x [0, size_y] x [0, base + max h], volume and
closedness; the palette variant for its slicer metadata (one volume per filament, each a
closed solid, extruder k + 1).  STL and OBJ are parsed back.  Determinism: writing twice
gives the same bytes.  No reference files; nothing to regenerate.
"""

from __future__ import annotations

import hashlib
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from test_mesh import independent_edge_check, random_design

from compiler.emit import EMITTERS, EmitContext, Skipped
from compiler.emit.stl import read_stl
from compiler.emit.threemf import BAMBU_CONFIG, PRUSA_CONFIG
from compiler.mesh import (
    Mesh,
    build_mesh,
    check_mesh,
    design_volume,
    split_by_palette,
)
from compiler.model.color import hex_to_rgb


def read_3mf(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """lib3mf read-back: (vertices (V,3), triangles (F,3), rgb8 per triangle (F,3),
    unit as lib3mf.ModelUnit value)."""
    import lib3mf

    wrapper = lib3mf.get_wrapper()
    model = wrapper.CreateModel()
    model.QueryReader("3mf").ReadFromFile(str(path))
    objs = model.GetMeshObjects()
    assert objs.MoveNext()
    obj = objs.GetCurrentMeshObject()
    assert not objs.MoveNext(), "expected exactly one mesh object"
    assert obj.IsManifoldAndOriented(), "lib3mf: not manifold and oriented"
    verts = np.array([list(p.Coordinates) for p in obj.GetVertices()], dtype=np.float64)
    tris = np.array([list(t.Indices) for t in obj.GetTriangleIndices()], dtype=np.int64)
    props = obj.GetAllTriangleProperties()
    groups = {}
    rgb = np.zeros((len(tris), 3), dtype=np.int64)
    for k, p in enumerate(props):
        assert p.PropertyIDs[0] == p.PropertyIDs[1] == p.PropertyIDs[2]
        if p.ResourceID not in groups:
            groups[p.ResourceID] = model.GetColorGroupByID(p.ResourceID)
        c = groups[p.ResourceID].GetColor(p.PropertyIDs[0])
        rgb[k] = (c.Red, c.Green, c.Blue)
    unit = int(model.GetUnit())
    return verts, tris, rgb, unit


def _write(d, tmp_path: Path, fmt: str) -> list[Path]:
    return EMITTERS[fmt](EmitContext(d, tmp_path))


def _rgb8(x):
    return np.clip(np.rint(np.asarray(x) * 255), 0, 255).astype(np.int64)


@pytest.mark.parametrize("seed", range(3))
def test_3mf_full_colour_round_trip(tmp_path, seed):
    d = random_design(np.random.default_rng(seed), 7, 5, checker=seed == 1, n_segments=8)
    paths = _write(d, tmp_path, "3mf")
    assert [p.name for p in paths] == ["t.3mf", "t.stl"]
    mesh = build_mesh(d)
    verts, tris, rgb, unit = read_3mf(paths[0])
    import lib3mf

    assert unit == lib3mf.ModelUnit.MilliMeter
    assert verts.shape == mesh.vertices.shape and tris.shape == mesh.faces.shape
    np.testing.assert_array_equal(tris, mesh.faces)
    np.testing.assert_array_equal(rgb, _rgb8(mesh.face_colors))
    g = d.grid
    np.testing.assert_allclose(verts.min(axis=0), [0, 0, 0], atol=1e-5)
    np.testing.assert_allclose(verts.max(axis=0),
                               [g.size_x, g.size_y, g.base + d.heights.max()], atol=1e-5)
    back = Mesh(verts, tris, rgb / 255.0, np.full(len(tris), -1))
    independent_edge_check(verts, tris)
    check_mesh(back, design_volume(d), rtol=1e-5)
    with zipfile.ZipFile(paths[0]) as z:
        assert z.namelist()[0] == "[Content_Types].xml"
        assert PRUSA_CONFIG not in z.namelist()


@pytest.mark.parametrize("checker", [False, True])
def test_3mf_palette_parts_and_slicer_metadata(tmp_path, checker):
    d = random_design(np.random.default_rng(4), 8, 8, palette=True, checker=checker,
                      n_segments=6, name="pal")
    paths = _write(d, tmp_path, "3mf")
    used = sorted({*d.palette_index.ravel().tolist(), 0})
    hexes = [d.palette[k].lstrip("#") for k in used]
    assert [p.name for p in paths] == (["pal.3mf", "pal.stl"]
                                       + [f"pal-{k}-{h}.stl" for k, h in zip(used, hexes, strict=True)])
    verts, tris, rgb, _ = read_3mf(paths[0])
    with zipfile.ZipFile(paths[0]) as z:
        prusa = z.read(PRUSA_CONFIG).decode()
        bambu = z.read(BAMBU_CONFIG).decode()
    vols = [(int(a), int(b), int(e)) for a, b, e in re.findall(
        r'<volume firstid="(\d+)" lastid="(\d+)">.*?key="extruder" value="(\d+)"', prusa, re.S)]
    assert [e for _, _, e in vols] == [k + 1 for k in used]
    assert vols[0][0] == 0 and vols[-1][1] == len(tris) - 1
    assert all(vols[i][1] + 1 == vols[i + 1][0] for i in range(len(vols) - 1))
    assert re.findall(r'<part id="\d+" subtype="normal_part"[^>]*>\s*<metadata key="name" '
                      r'value="[^"]+"/>\s*<metadata key="extruder" value="(\d+)"', bambu) \
        == [str(k + 1) for k in used]
    total = 0.0
    for (a, b, _), k in zip(vols, used, strict=True):
        part = tris[a:b + 1]
        # each volume is a closed solid of its own, in its filament colour
        keep = np.unique(part)
        remap = np.full(len(verts), -1)
        remap[keep] = np.arange(len(keep))
        m = Mesh(verts[keep], remap[part], rgb[a:b + 1] / 255.0, np.full(len(part), k))
        rep = check_mesh(m, pieces=None, rtol=1e-5)
        total += rep["volume"]
        np.testing.assert_array_equal(rgb[a:b + 1], np.broadcast_to(
            _rgb8(hex_to_rgb(d.palette[k])), (len(part), 3)))
    assert total == pytest.approx(design_volume(d), rel=1e-5)


def test_stl_whole_and_per_filament(tmp_path):
    d = random_design(np.random.default_rng(5), 6, 6, palette=True, name="s")
    paths = _write(d, tmp_path, "3mf")
    mesh = build_mesh(d)
    tri, normal = read_stl(paths[1].read_bytes())
    assert len(tri) == mesh.n_triangles
    np.testing.assert_allclose(tri, mesh.vertices[mesh.faces], atol=1e-5)
    vol = np.einsum("ij,ij->i", tri[:, 0].astype(float),
                    np.cross(tri[:, 1].astype(float), tri[:, 2].astype(float))).sum() / 6
    assert vol == pytest.approx(design_volume(d), rel=1e-5)
    assert np.allclose(np.linalg.norm(normal, axis=1), 1, atol=1e-5)
    total = 0.0
    for p in paths[2:]:
        t, _ = read_stl(p.read_bytes())
        t = t.astype(float)
        total += np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6
        assert p.read_bytes()[:80].startswith(b"binary STL")
    assert total == pytest.approx(design_volume(d), rel=1e-5)


def test_obj_and_mtl(tmp_path):
    d = random_design(np.random.default_rng(6), 5, 4, n_segments=5, name="o")
    po, pm = _write(d, tmp_path, "obj")
    assert (po.name, pm.name) == ("o.obj", "o.mtl")
    mesh = build_mesh(d)
    obj = po.read_text().splitlines()
    mtl = pm.read_text().splitlines()
    assert "mtllib o.mtl" in obj
    v = np.array([[float(x) for x in ln.split()[1:]] for ln in obj if ln.startswith("v ")])
    np.testing.assert_allclose(v, mesh.vertices, atol=1e-6)
    kd = {}
    name = None
    for ln in mtl:
        if ln.startswith("newmtl "):
            name = ln.split()[1]
            assert re.fullmatch(r"[A-Za-z0-9_]+", name)
        elif ln.startswith("Kd "):
            kd[name] = np.array([float(x) for x in ln.split()[1:]])
    faces, colour = [], []
    cur = None
    for ln in obj:
        if ln.startswith("usemtl "):
            cur = ln.split()[1]
        elif ln.startswith("f "):
            faces.append([int(x) - 1 for x in ln.split()[1:]])
            colour.append(kd[cur])
    faces = np.array(faces)
    assert len(faces) == mesh.n_triangles
    independent_edge_check(v, faces)
    # each face keeps its colour: compare as sets of (sorted triangle, colour)
    want = {(tuple(sorted(f)), tuple(_rgb8(c)))
            for f, c in zip(mesh.faces.tolist(), mesh.face_colors, strict=True)}
    got = {(tuple(sorted(f)), tuple(_rgb8(c)))
           for f, c in zip(faces.tolist(), colour, strict=True)}
    assert want == got
    assert len(kd) == len(np.unique(_rgb8(mesh.face_colors), axis=0))


@pytest.mark.parametrize("palette", [False, True])
def test_outputs_are_byte_deterministic(tmp_path, palette):
    d = random_design(np.random.default_rng(8), 9, 6, palette=palette, checker=True,
                      n_segments=6, name="det")
    digests = []
    for run in range(2):
        out = tmp_path / f"run{run}"
        out.mkdir()
        paths = _write(d, out, "3mf") + _write(d, out, "obj")
        digests.append({p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in paths})
    assert digests[0] == digests[1]


def test_3mf_zip_entries_have_fixed_dates(tmp_path):
    d = random_design(np.random.default_rng(0), 3, 3, name="z")
    with zipfile.ZipFile(_write(d, tmp_path, "3mf")[0]) as z:
        infos = z.infolist()
    assert all(i.date_time == (1980, 1, 1, 0, 0, 0) for i in infos)
    names = [i.filename for i in infos]
    assert names == ["[Content_Types].xml", *sorted(names[1:])]


def test_bad_name_is_refused(tmp_path):
    d = random_design(np.random.default_rng(0), 2, 2, name="Bad Name")
    for fmt in ("3mf", "obj"):
        with pytest.raises(ValueError, match="does not match"):
            _write(d, tmp_path, fmt)


def test_registry_is_lazy_and_complete():
    assert {"scad", "step", "3mf", "obj", "pov"} <= set(EMITTERS)
    code = ("import sys, compiler.emit as e; "
            "heavy = [m for m in ('lib3mf', 'manifold3d', 'build123d', 'OCP', "
            "'compiler.emit.threemf', 'compiler.emit.scad') if m in sys.modules]; "
            "print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=Path(__file__).resolve().parents[1])
    assert out.stdout.strip() == "[]"


def test_skipped_carries_format_and_reason():
    e = Skipped("step", "16384 solids > step_max_bars 4096; raise options.step_max_bars")
    assert e.format == "step" and "step_max_bars" in e.reason and str(e).startswith("step:")


def test_context_builds_and_caches_mesh(tmp_path):
    d = random_design(np.random.default_rng(0), 3, 3)
    ctx = EmitContext(d, str(tmp_path))
    assert isinstance(ctx.out_dir, Path)
    assert ctx.mesh() is ctx.mesh()


@pytest.mark.parametrize("fmt", ["3mf", "obj", "stl"])
def test_too_large_is_skipped_with_option_named(tmp_path, fmt):
    d = random_design(np.random.default_rng(0), 4, 4)
    ctx = EmitContext(d, tmp_path, options={"mesh_max_bars": 15})
    with pytest.raises(Skipped, match="4 x 4 = 16 bars exceeds the limit of 15 bars") as e:
        EMITTERS[fmt](ctx)
    assert e.value.format == fmt
    assert list(tmp_path.iterdir()) == []


def test_stls_written_once_when_stl_is_an_output(tmp_path):
    from dataclasses import replace

    d = random_design(np.random.default_rng(1), 4, 4, palette=True, name="once")
    d = replace(d, spec={"outputs": ["3mf", "stl"]})
    assert [p.name for p in _write(d, tmp_path, "3mf")] == ["once.3mf"]
    stls = [p.name for p in _write(d, tmp_path, "stl")]
    assert stls[0] == "once.stl" and len(stls) == 1 + len({*d.palette_index.ravel(), 0})


# ---------------------------------------------------------------------------------------
# streamed writers (compiler.mesh.stream): above mesh_stream_bars nothing whole is built

STREAM = {"mesh_stream_bars": 0, "mesh_band_rows": 2}


def _parse_obj(path: Path, mtl: Path) -> set:
    """{(corner positions, Kd)} of an OBJ's faces."""
    kd, cur = {}, None
    for line in mtl.read_text().splitlines():
        if line.startswith("newmtl "):
            cur = line.split()[1]
        elif line.startswith("Kd "):
            kd[cur] = tuple(line.split()[1:])
    verts, out, mat = [], set(), None
    for line in path.read_text().splitlines():
        if line.startswith("v "):
            verts.append(tuple(line.split()[1:]))
        elif line.startswith("usemtl "):
            mat = line.split()[1]
        elif line.startswith("f "):
            out.add((tuple(verts[int(i) - 1] for i in line.split()[1:]), kd[mat]))
    return out


@pytest.mark.parametrize("palette", [False, True])
def test_streamed_outputs_equal_whole_mesh_outputs(tmp_path, palette):
    d = random_design(np.random.default_rng(11), 9, 13, palette=palette, checker=True,
                      n_segments=20, name="big")
    whole_dir, stream_dir = tmp_path / "whole", tmp_path / "stream"
    whole_dir.mkdir()
    stream_dir.mkdir()
    mesh = build_mesh(d, band_rows=2)  # the bands the stream uses
    mesh._cache["split"] = split_by_palette(d, band_rows=2)
    whole = EmitContext(d, whole_dir, mesh=lambda: mesh)
    stream = EmitContext(d, stream_dir, options=STREAM)
    names = [p.name for p in EMITTERS["3mf"](whole) + EMITTERS["obj"](whole)]
    assert [p.name for p in EMITTERS["3mf"](stream) + EMITTERS["obj"](stream)] == names
    # 3MF: lib3mf reads the same vertices, triangles and triangle colours from both writers
    a, b = read_3mf(whole_dir / "big.3mf"), read_3mf(stream_dir / "big.3mf")
    np.testing.assert_allclose(a[0], b[0], atol=1e-6)
    for x, y in zip(a[1:], b[1:], strict=True):
        np.testing.assert_array_equal(x, y)
    with zipfile.ZipFile(whole_dir / "big.3mf") as za, zipfile.ZipFile(stream_dir / "big.3mf") as zb:
        assert za.namelist() == zb.namelist()
        for entry in (PRUSA_CONFIG, BAMBU_CONFIG):
            if palette:
                assert za.read(entry) == zb.read(entry)
    # STL: byte-identical (same triangles in the same order)
    for n in names:
        if n.endswith(".stl"):
            assert (whole_dir / n).read_bytes() == (stream_dir / n).read_bytes(), n
    # OBJ: the same faces with the same colours (grouped per band when streamed)
    assert _parse_obj(whole_dir / "big.obj", whole_dir / "big.mtl") == \
        _parse_obj(stream_dir / "big.obj", stream_dir / "big.mtl")
    # the stream was checked as it was written, and says so
    assert stream.stats["mesh"]["streamed"] is True
    assert stream.stats["mesh"]["triangles"] == len(mesh.faces)
    assert stream.stats["mesh"]["volume"] == pytest.approx(design_volume(d), rel=1e-9)
    if palette:
        assert [p["index"] for p in stream.stats["mesh"]["per_part"]] == \
            sorted({*d.palette_index.ravel().tolist(), 0})


def test_streamed_3mf_is_byte_deterministic_and_zip_ordered(tmp_path):
    d = random_design(np.random.default_rng(12), 6, 9, palette=True, n_segments=5, name="sd")
    digests = []
    for run in range(2):
        out = tmp_path / f"run{run}"
        out.mkdir()
        paths = EMITTERS["3mf"](EmitContext(d, out, options=STREAM))
        # nothing but the outputs is left behind (the triangles' temporary file is gone)
        assert sorted(q.name for q in out.iterdir()) == sorted(q.name for q in paths)
        p = paths[0]
        digests.append(hashlib.sha256(p.read_bytes()).hexdigest())
        with zipfile.ZipFile(p) as z:
            infos = z.infolist()
            assert z.testzip() is None
        assert all(i.date_time == (1980, 1, 1, 0, 0, 0) for i in infos)
        names = [i.filename for i in infos]
        assert names == ["[Content_Types].xml", *sorted(names[1:])]
    assert digests[0] == digests[1]


def test_streamed_emitters_never_build_the_whole_mesh(tmp_path):
    d = random_design(np.random.default_rng(13), 8, 8, name="nw")

    def forbidden():
        raise AssertionError("the whole mesh was built")

    ctx = EmitContext(d, tmp_path, mesh=forbidden, options=STREAM)
    for fmt in ("3mf", "stl", "obj"):
        assert EMITTERS[fmt](ctx)


@pytest.mark.parametrize("palette", [False, True])
def test_streamed_whole_mesh_is_meshed_once_and_replayed(tmp_path, monkeypatch, palette):
    """Emitters sharing ctx.stats (as the pipeline's do) mesh the whole design once and
    replay the spool; the files equal those of emitters that each mesh afresh."""
    from dataclasses import replace

    import compiler.mesh.build as mesh_mod
    from compiler.mesh.stream import MeshSpool
    from compiler.model.problem import View

    d = random_design(np.random.default_rng(14), 9, 11, palette=palette, checker=True,
                      n_segments=15, name="sp")
    d = replace(d, views=(View("v", 30.0, 45.0),))  # the POV-Ray scene needs a view
    calls = []
    real = mesh_mod.iter_field_chunks

    def counting(f, dz=0.0, band_rows=None):
        calls.append(len(f.colors))
        return real(f, dz, band_rows)

    monkeypatch.setattr(mesh_mod, "iter_field_chunks", counting)
    shared, fresh = tmp_path / "shared", tmp_path / "fresh"
    shared.mkdir()
    fresh.mkdir()
    stats: dict = {}
    spool = MeshSpool(shared)
    for fmt in ("3mf", "obj", "pov"):
        EMITTERS[fmt](EmitContext(d, shared, options=STREAM, stats=stats, spool=spool))
    n_parts = len({*d.palette_index.ravel().tolist(), 0}) if palette else 0
    assert len(calls) == 1 + n_parts  # the whole mesh once, each filament solid once
    assert spool.complete
    spool.close()
    for fmt in ("3mf", "obj", "pov"):
        EMITTERS[fmt](EmitContext(d, fresh, options=STREAM))
    names = sorted(p.name for p in shared.iterdir())
    assert names == sorted(p.name for p in fresh.iterdir())
    for n in names:
        assert (shared / n).read_bytes() == (fresh / n).read_bytes(), n
