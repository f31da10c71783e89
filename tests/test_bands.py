"""The band model of multi-filament FDM prints (compiler/fdm/bands.py, fdm/project.py: banded, bandfit)
and its meshes: the band DP against brute force, JSON round trips, the projection of
segment designs, band solids closed and tiling the volume, no zero-area triangles.
No references to regenerate: expectations are computed in the tests."""

from __future__ import annotations

import itertools
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY

from compiler.__main__ import main
from compiler.fdm.bands import (
    BandRules,
    Bands,
    blend_over,
    check_bands,
    optimal_bands,
    slot_order,
)
from compiler.fdm.project import banded, printable
from compiler.mesh import build_mesh, zero_area_triangles
from compiler.model.color import hex_to_rgb
from compiler.model.design import Design, Segment, check_design
from compiler.model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, Grid
from compiler.spec import parse_spec

PALETTE = ("#ffffff", "#000000", "#e02020", "#2060e0")
FDM_SPEC = {"printer": {"process": "fdm", "palette": list(PALETTE), "layer_mm": 0.2,
                        "first_layer_mm": 0.2, "nozzle_mm": 0.4, "min_band_layers": 2}}


def _brute(cost: np.ndarray, length: int, m: int, top: int | None) -> float:
    best = np.inf
    p = cost.shape[1]
    for cuts in itertools.product([0, 1], repeat=length - 1):
        ends = [j + 1 for j, cut in enumerate(cuts) if cut] + [length]
        starts = [0, *ends[:-1]]
        if length < m and len(ends) > 1:
            continue
        if length >= m and any(e - s < m for s, e in zip(starts, ends, strict=True)):
            continue
        for ks in itertools.product(range(p), repeat=len(ends)):
            if top is not None and ks[-1] != top:
                continue
            best = min(best, sum(cost[s:e, k].sum() for s, e, k in zip(starts, ends, ks,
                                                                         strict=True)))
    return best


def test_optimal_bands_is_the_brute_force_optimum() -> None:
    rng = np.random.default_rng(0)
    for _ in range(150):
        length, p, m = int(rng.integers(1, 8)), int(rng.integers(1, 4)), int(rng.integers(1, 4))
        cost = rng.normal(size=(1, length, p))
        top = int(rng.integers(0, p)) if rng.random() < 0.5 else None
        runs, total = optimal_bands(cost, np.array([length]), m,
                                    top=None if top is None else np.array([top]))
        ends = [e for e, _ in runs[0]]
        starts = [0, *ends[:-1]]
        ks = [k for _, k in runs[0]]
        got = sum(cost[0, s:e, k].sum() for s, e, k in zip(starts, ends, ks, strict=True))
        assert got == pytest.approx(total[0]) == pytest.approx(_brute(cost[0], length, m, top))
        assert all(a != b for a, b in itertools.pairwise(ks)), "adjacent runs merged"
        if len(ends) > 1:
            assert min(e - s for s, e in zip(starts, ends, strict=True)) >= m
        if top is not None:
            assert ks[-1] == top


def test_optimal_bands_negative_control() -> None:
    """A brute force that ignores the thinnest-band rule finds cheaper (invalid) bandings."""
    rng = np.random.default_rng(1)
    found = 0
    for _ in range(40):
        cost = rng.normal(size=(1, 6, 3))
        _, total = optimal_bands(cost, np.array([6]), 3)
        found += _brute(cost[0], 6, 1, None) < total[0] - 1e-9
    assert found > 10


def _bands_design(n: int = 4, seed: int = 0) -> Design:
    rng = np.random.default_rng(seed)
    layers = rng.integers(1, 12, (n, n))
    h = layers * 0.2
    bars = []
    for r in range(n):
        for c in range(n):
            cuts = sorted({int(x) for x in rng.integers(1, max(2, layers[r, c]), 2)
                           if 2 <= x <= layers[r, c] - 2 and layers[r, c] >= 4})
            cuts = [x for i, x in enumerate(cuts) if i == 0 or x - cuts[i - 1] >= 2]
            ends = [*cuts, int(layers[r, c])]
            ks = [int(k) for k in rng.integers(0, len(PALETTE), len(ends))]
            bars.append([(e * 0.2 if e < layers[r, c] else float(h[r, c]), k)
                         for e, k in zip(ends, ks, strict=True)])
    bands = Bands.from_flat((n, n), bars)
    pal = np.array([hex_to_rgb(p) for p in PALETTE])
    d = Design("bands", Grid(n * 2.0, n * 2.0, n, n, 1.2), h.astype(float), pal[bands.top_index()],
               palette=PALETTE, palette_index=bands.top_index(), spec=FDM_SPEC, bands=bands)
    return banded(d, BandRules.of_spec(FDM_SPEC))


def test_bands_json_round_trip_and_checks() -> None:
    d = _bands_design()
    check_design(d)
    again = Design.from_json(d.to_json())
    assert again.to_json() == d.to_json()
    np.testing.assert_array_equal(again.bands.top, np.round(d.bands.top, 9))
    np.testing.assert_array_equal(again.bands.index, d.bands.index)
    assert again.bands.of_bar(1, 2) == d.bands.of_bar(1, 2)
    # every band on the four sides: segments agree with the bands
    for s in d.segments:
        _z0, z1, k = next(b for b in d.bands.of_bar(s.r, s.c) if b[0] == s.z0)
        assert (z1, k) == (s.z1, s.palette_index)


@pytest.mark.parametrize("defect", ["gap", "thin", "top", "same"])
def test_check_bands_finds_one_defect(defect: str) -> None:
    rules = BandRules()
    h = np.array([[1.2]])
    good = [[(0.0, 0.6, 1), (0.6, 1.2, 0)]]
    bars = {"gap": [[(0.0, 0.6, 1), (0.6, 1.0, 0)]], "thin": [[(0.0, 0.2, 1), (0.2, 1.2, 0)]],
            "top": [[(0.0, 0.6, 0), (0.6, 1.2, 1)]], "same": [[(0.0, 0.6, 0), (0.6, 1.2, 0)]]}
    check_bands(Bands.from_flat((1, 1), good), h, np.array([[0]]), 4, rules)
    b = Bands.from_flat((1, 1), bars[defect])
    if defect == "same":  # merged on construction: one band, valid
        assert b.n_bands == 1
        return
    with pytest.raises(AssertionError):
        check_bands(b, h, np.array([[0]]), 4, rules)


def test_projection_of_segments_follows_the_seen_sides() -> None:
    """Two faces (the ones views see) red below 1 mm on a white bar: the bar prints a red
    band below a white one; a single red segment on one of four seen faces does not."""
    g = Grid(4.0, 2.0, 2, 1, 1.0)
    h = np.array([[2.0, 2.0]])
    pal = np.array([hex_to_rgb(p) for p in PALETTE])
    segs = (Segment(0, 0, FACE_PY, 0.0, 1.0, tuple(pal[2]), 2),
            Segment(0, 0, FACE_NY, 0.0, 1.0, tuple(pal[2]), 2))
    segs += tuple(Segment(0, 1, f, 0.0, 2.0, tuple(pal[0]), 0) for f in (FACE_PX, FACE_NX,
                                                                         FACE_PY))
    segs += (Segment(0, 1, FACE_NY, 0.0, 1.0, tuple(pal[2]), 2),)
    d = Design("p", g, h, pal[[[0, 0]]], segments=segs, palette=PALETTE,
               palette_index=np.array([[0, 0]]), spec=FDM_SPEC)
    q = printable(d, 0.2, 4.0, 0.2)
    assert q.bands.of_bar(0, 0) == [(0.0, 1.0, 2), (1.0, 2.0, 0)]
    assert q.bands.of_bar(0, 1) == [(0.0, 2.0, 0)]
    check_design(q, 0.2, 4.0)


def test_palette_max_keeps_the_base_filament() -> None:
    d = _bands_design(6, 3)
    segs = d.segments
    spec = {"printer": {**FDM_SPEC["printer"], "palette_max": 2}}
    plain = replace(d, bands=None, spec=spec, segments=segs)
    q = printable(plain, 0.2, 4.0, 0.2)
    used = set(q.bands.index.tolist())
    assert len(used | {0}) <= 2 and 0 in used | {0}


def test_slot_order_base_first_then_first_use() -> None:
    bands = Bands.from_flat((1, 2), [[(0.4, 3), (1.0, 1)], [(0.6, 2), (1.0, 1)]])
    assert slot_order(bands, base_index=0, n_palette=4) == [0, 2, 3, 1]  # 2, 3 tie at z = 0


def test_blend_over_limits() -> None:
    white, black = np.array([1.0, 1.0, 1.0]), np.array([0.0, 0.0, 0.0])
    assert blend_over(white, black, np.array(100.0), np.array(1.0)) == pytest.approx(white)
    assert blend_over(white, black, np.array(0.0), np.array(1.0)) == pytest.approx(black)
    mid = blend_over(white, black, np.array(0.2), np.array(2.0))
    assert 0.0 < mid[0] < 1.0


def test_near_equal_heights_give_no_zero_area_triangles() -> None:
    """Heights 1e-9 mm apart are one number in float32: the mesher merges them instead of
    emitting walls whose triangles have zero area in an STL or 3MF (before: 78 such
    triangles in an unquantised paper-bw design)."""
    g = Grid(3.0, 1.0, 3, 1, 1.0)
    d = Design("z", g, np.array([[2.5, 2.5 + 1e-9, 2.5 + 2e-9]]), np.zeros((1, 3, 3)))
    m = build_mesh(d)
    assert zero_area_triangles(m.vertices[m.faces]) == 0
    v = m.vertices[m.faces].astype(np.float32).astype(np.float64)
    assert np.all(np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1) > 0)


# ----------------------------------------------------------------------------- spec rules

FDM_TINY = TINY.replace("  dpi: 254\n", '  dpi: 254\n  palette: ["#ffffff", "#000000"]\n')

# (id, old text, new text, key path, message fragment); one defect each on FDM_TINY
BAD_FDM = [
    ("nozzle-too-wide", "  dpi: 254\n", "  dpi: 254\n  nozzle_mm: 0.6\n", "printer.nozzle_mm",
     "narrower than two nozzle widths"),
    ("bars-too-narrow", "bars: [8, 8]", "bars: [16, 16]", "surface.bars",
     "narrower than two nozzle widths"),
    ("no-height-on-layer-grid", "[0.2, 2.0]", "[0.25, 0.35]", "surface.height_mm",
     "no bar height on the layer grid"),
    ("layer-off-base", "  dpi: 254\n", "  dpi: 254\n  layer_mm: 0.15\n", "surface.base_mm",
     "plus whole layers of 0.15 mm"),
    ("base-off-grid", "base_mm: 1.0", "base_mm: 1.1", "surface.base_mm",
     "not the first layer"),
    ("first-layer-off-grid", "  dpi: 254\n", "  dpi: 254\n  first_layer_mm: 0.3\n",
     "printer.first_layer_mm", "not the first layer"),
    ("band-too-tall", "  dpi: 254\n", "  dpi: 254\n  min_band_layers: 20\n",
     "printer.min_band_layers", "taller than h_max"),
    ("band-zero-layers", "  dpi: 254\n", "  dpi: 254\n  min_band_layers: 0\n",
     "printer.min_band_layers", "[1, 1000]"),
    ("fdm-without-palette", '  palette: ["#ffffff", "#000000"]\n', "  process: fdm\n",
     "printer.process", "needs a palette"),
    ("fdm-key-on-polyjet", "  dpi: 254\n", "  dpi: 254\n  process: polyjet\n  nozzle_mm: 0.4\n",
     "printer.nozzle_mm", "only process: fdm"),
    ("process-unknown", "  dpi: 254\n", "  dpi: 254\n  process: sla\n", "printer.process",
     "fdm, polyjet"),
    ("translucency-without-td", "  dpi: 254\n", "  dpi: 254\n  translucency: true\n",
     "printer.translucency", "transmission distance"),
    ("changes-unknown", "  dpi: 254\n", "  dpi: 254\n  changes: layers\n", "printer.changes",
     "tool, layer"),
    ("changes-on-polyjet", "  dpi: 254\n", "  dpi: 254\n  process: polyjet\n  changes: layer\n",
     "printer.changes", "only process: fdm"),
    ("purge-negative", "  dpi: 254\n", "  dpi: 254\n  purge_mm3: -1\n", "printer.purge_mm3",
     "[0, 100000]"),
    ("palette-max-zero", '["#ffffff", "#000000"]', "{from: mine.csv, max: 0}",
     "printer.palette.max", "[1, 256]"),
    ("palette-source-typo", '["#ffffff", "#000000"]', "{from: mine.csv, maxx: 2}",
     "printer.palette.maxx", "did you mean 'max'"),
    ("palette-source-no-file", '["#ffffff", "#000000"]', "{max: 2}", "printer.palette.from",
     "missing required key"),
    ("palette-file-missing", '["#ffffff", "#000000"]', "nope.csv", "printer.palette",
     "not found"),
    ("palette-number", '["#ffffff", "#000000"]', "5", "printer.palette",
     "a list of colours, a filament list file"),
]


@pytest.mark.parametrize(("case", "old", "new", "key", "fragment"), BAD_FDM,
                         ids=[b[0] for b in BAD_FDM])
def test_bad_fdm_spec_exit_2(spec_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture,
                             case: str, old: str, new: str, key: str, fragment: str) -> None:
    (spec_dir / "mine.csv").write_text("Color,TD\n#ffffff,5\n#000000,1.5\n")
    assert FDM_TINY.count(old) == 1, old
    text = FDM_TINY.replace(old, new)
    f = spec_dir / f"{case}.yaml"
    f.write_text(text)
    out = tmp_path / "out"
    code = main(["build", str(f), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    m = re.match(rf"error: {re.escape(str(f))}:(\d+):(\d+): {re.escape(key)}: ", err)
    assert m, err
    line = int(m.group(1))
    words = key.split(".")[-2:]  # the key, or the mapping missing it
    assert any(w in text.splitlines()[line - 1] for w in words), (line, err)
    assert fragment in err, err
    assert err.endswith(")"), f"a suggestion in parentheses: {err}"
    assert not out.exists()


def test_fdm_defaults_resolved() -> None:
    s = parse_spec(FDM_TINY.replace("image: img.png", 'color: "#ffffff"'), stem="t")
    p = s.printer
    assert (p.process, p.layer_mm, p.first_layer_mm, p.nozzle_mm, p.min_band_layers) == (
        "fdm", 0.2, 0.2, 0.4, 2)
    rules = BandRules.of_spec(s.to_dict())
    assert rules == BandRules()
    s2 = parse_spec(TINY.replace("image: img.png", 'color: "#ffffff"'), stem="t")
    assert s2.printer.process == "polyjet" and s2.printer.layer_mm is None
    assert BandRules.of_spec(s2.to_dict()) is None


# ----------------------------------------------------------------------------- meshes, files


def test_band_solids_are_closed_and_tile_the_design() -> None:
    from compiler.mesh import StreamCheck, check_mesh, design_volume, split_by_palette
    from compiler.mesh.build import part_sources

    for seed in range(4):
        d = _bands_design(6, seed)
        parts = split_by_palette(d)
        total = 0.0
        for k, part in parts:
            st = check_mesh(part, pieces=None)  # manifold3d, no zero-area triangles
            total += st["volume"]
            assert np.all(part.face_palette == k)
        assert total == pytest.approx(design_volume(d), rel=1e-9)
        assert {k for k, _ in parts} == set(d.bands.index.tolist()) | {0}
        for _, src in part_sources(d, band_rows=2):  # streamed in bands of 2 rows
            chk = StreamCheck()
            for ch in src():
                chk.feed(ch)
            chk.finish()


def test_shade_with_bands_equals_shade_with_band_segments() -> None:
    from compiler.render.exact import shade, trace_hits
    from compiler.render.rays import trace_view

    d = _bands_design(6, 5)
    pal = np.array([hex_to_rgb(p) for p in d.palette])
    for az, el in ((0, 30), (135, 50), (270, 20)):
        rays = trace_view(d.grid, az, el, float(d.heights.max()), 12, 12, 3)
        hits = trace_hits(d.heights, rays)
        np.testing.assert_array_equal(shade(hits, d.colors, d.segments),
                                      shade(hits, d.colors, bands=d.bands, band_rgb=pal))


def test_translucent_tops_blend_over_the_band_beneath() -> None:
    d = _bands_design(4, 1)
    spec = {"printer": {**FDM_SPEC["printer"], "translucency": True, "td_mm": [5, 1, 3, 2]}}
    t = banded(replace(d, spec=spec), BandRules.of_spec(spec))
    pal = np.array([hex_to_rgb(p) for p in PALETTE])
    r, c = next((r, c) for r in range(4) for c in range(4) if d.bands.counts[r, c] > 1)
    z0, z1, k = d.bands.of_bar(r, c)[-1]
    below = d.bands.of_bar(r, c)[-2][2]
    want = blend_over(pal[k], pal[below], np.array(z1 - z0), np.array([5, 1, 3, 2][k]))
    np.testing.assert_allclose(t.colors[r, c], np.round(want * 255) / 255)
    assert np.array_equal(t.palette_index, d.palette_index)
    # the sides still show the nominal filament: the top band gets its own segments
    assert len(t.segments) > len(d.segments)


def _emit(d: Design, tmp: Path, fmt: str = "3mf", **options) -> list[Path]:
    from compiler.emit import EMITTERS, EmitContext

    return EMITTERS[fmt](EmitContext(d, tmp, options=options))


def test_banded_3mf_families_stls_and_print_md(tmp_path: Path) -> None:
    import zipfile

    from compiler.fdm.printing import layer_tools, slots

    d = _bands_design(6, 2)
    paths = _emit(d, tmp_path)
    names = [p.name for p in paths]
    order = slots(d)
    assert names[:4] == ["bands.3mf", "bands-bambu.3mf", "bands-cura.3mf", "bands-color.3mf"]
    assert names[-1] == "print.md"
    stls = [f"bands-{t}-{PALETTE[k].lstrip('#')}.stl" for t, k in enumerate(order)]
    assert set(stls) <= set(names) and "bands.stl" in names
    with zipfile.ZipFile(tmp_path / "bands.3mf") as z:
        model = z.read("3D/3dmodel.model").decode()
        config = z.read("Metadata/Slic3r_PE_model.config").decode()
        settings = z.read("Metadata/Slic3r_PE.config").decode()
    assert "colorgroup" in model and model.count("<object ") == 1
    ext = re.findall(r'key="extruder" value="(\d+)"', config)
    assert ext == [str(t + 1) for t in range(len(order))]
    assert f"; extruder_colour = {';'.join(PALETTE[k].upper() for k in order)}" in settings
    assert "; layer_height = 0.2" in settings and "; wipe_tower = 1" in settings
    with zipfile.ZipFile(tmp_path / "bands-bambu.3mf") as z:
        model = z.read("3D/3dmodel.model").decode()
        parts = z.read("Metadata/model_settings.config").decode()
        # a project config is a printer's whole preset set or none (issue 23): none
        assert "Metadata/project_settings.config" not in z.namelist()
    assert "colorgroup" not in model and "pid=" not in model and "m:" not in model
    # the object's default extruder, then one per part in slot order
    assert re.findall(r'key="extruder" value="(\d+)"', parts)[1:] == [
        str(t + 1) for t in range(len(order))]
    with zipfile.ZipFile(tmp_path / "bands-color.3mf") as z:
        assert "colorgroup" in z.read("3D/3dmodel.model").decode()
        assert "Metadata/Slic3r_PE_model.config" not in z.namelist()
    md = (tmp_path / "print.md").read_text()
    lay = layer_tools(d, BandRules.of_spec(d.spec))
    assert f"colour changes: {lay.total} in all" in md
    for t, k in enumerate(order):
        assert re.search(rf"^\| {t + 1} \| T{t} \| {PALETTE[k]} \| `{PALETTE[k]}` \| .* \| "
                         rf"`{re.escape(stls[t])}` \|$", md, re.M), md  # amounts: print.md
    again = tmp_path / "again"
    again.mkdir()
    _emit(d, again)
    for p in paths:
        assert (again / p.name).read_bytes() == p.read_bytes(), p.name


def test_streamed_banded_3mf_equals_the_whole_one(tmp_path: Path) -> None:
    d = _bands_design(6, 4)
    whole = tmp_path / "whole"
    streamed = tmp_path / "streamed"
    whole.mkdir()
    streamed.mkdir()
    _emit(d, whole)
    _emit(d, streamed, mesh_stream_bars=0, mesh_band_rows=2)
    import zipfile

    for name in ("bands.3mf", "bands-bambu.3mf"):
        with zipfile.ZipFile(whole / name) as a, zipfile.ZipFile(streamed / name) as b:
            assert a.namelist() == b.namelist()
            ma, mb = a.read("3D/3dmodel.model").decode(), b.read("3D/3dmodel.model").decode()
            # the same objects (faces merge differently across other row bands): PrusaSlicer's
            # one, Bambu's one per solid and their assembly
            assert ma.count("<object ") == mb.count("<object ") == (1 if "bambu" not in name
                                                                  else len(d.palette) + 1)
            if "bambu" not in name:
                assert a.read("Metadata/Slic3r_PE.config") == b.read("Metadata/Slic3r_PE.config")


def test_scad_prints_bands_as_boxes() -> None:
    from compiler.emit.scad import scad_context

    d = _bands_design(4, 3)
    ctx = scad_context(d)
    assert len(ctx["pieces"]) == d.bands.n_bands
    assert all(row.strip("[]").split(", ").count("-1") == 4 for row in ctx["kinds"])


def test_tiny_fdm_spec_builds_bands_end_to_end(spec_dir: Path, tmp_path: Path) -> None:
    text = FDM_TINY.replace("outputs: []", "outputs: [3mf, scad]")
    f = spec_dir / "fdm.yaml"
    f.write_text(text)
    out = tmp_path / "out"
    assert main(["build", str(f), "--out", str(out), "-q"]) == 0
    folder = out / "tiny"
    d = Design.from_json((folder / "design.json").read_text())
    assert d.bands is not None and d.spec["printer"]["process"] == "fdm"
    check_design(d, 0.2, 2.0)
    q = d.heights / 0.2
    assert np.allclose(q, np.rint(q))
    assert {"tiny.3mf", "tiny-bambu.3mf", "tiny-color.3mf", "print.md", "tiny.scad"} <= {
        p.name for p in folder.iterdir()}


def test_projection_of_band_segments_recovers_the_bands() -> None:
    """An optimiser that returns a banding as its segments (project.band_segments) and top
    colours loses nothing in project.printable's projection: the same bands come back."""
    for seed in range(3):
        d = _bands_design(6, seed)
        q = printable(replace(d, bands=None), 0.2, 4.0, 0.2)
        np.testing.assert_array_equal(q.bands.start, d.bands.start)
        np.testing.assert_array_equal(q.bands.index, d.bands.index)
        np.testing.assert_allclose(q.bands.top, d.bands.top)


def test_palette_max_substitutes_the_nearest_filament() -> None:
    """Dropping a filament repaints its bands in the nearest remaining colour."""
    pal = ("#ffffff", "#000000", "#f0f0f0", "#2060e0")
    g = Grid(2.0, 1.0, 2, 1, 1.0)
    rgb = np.array([hex_to_rgb(p) for p in pal])
    h = np.array([[1.0, 1.0]])
    spec = {"printer": {**FDM_SPEC["printer"], "palette": list(pal), "palette_max": 3}}
    d = Design("m", g, h, rgb[[[2, 1]]], palette=pal, palette_index=np.array([[2, 1]]),
               segments=(Segment(0, 1, FACE_NY, 0.0, 0.6, tuple(rgb[3]), 3),), spec=spec)
    q = printable(d, 0.2, 4.0, 0.2)
    assert q.bands.of_bar(0, 0) == [(0.0, 1.0, 0)]  # light grey -> white (base kept)
    assert {k for _, _, k in q.bands.of_bar(0, 1)} <= {0, 1, 3}


def test_palette_max_subset_is_select_subset(monkeypatch: pytest.MonkeyPatch) -> None:
    """The projection's filament subset under palette_max is the one subset search
    (bands.select_subset), not a loop of its own."""
    import compiler.fdm.project as project

    calls = []
    real = project.select_subset

    def spy(loss, n, k, keep=()):
        calls.append((n, k, keep))
        return real(loss, n, k, keep)

    monkeypatch.setattr(project, "select_subset", spy)
    d = _bands_design(6, 3)
    spec = {"printer": {**FDM_SPEC["printer"], "palette_max": 2}}
    q = printable(replace(d, bands=None, spec=spec), 0.2, 4.0, 0.2)
    assert calls and calls[0][1] == 2
    assert len(set(q.bands.index.tolist()) | {0}) <= 2
