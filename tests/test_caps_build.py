"""surface.shape: ridges end to end (issue 22): check refuses what a ridged build cannot give,
a small two-view ridged spec builds at effort draft into 3MF / STL / OBJ / POV-Ray, the 3MF's
mesh (read back with lib3mf) is a closed, oriented 2-manifold coloured per face (each bar's two
cap faces carry their own colours), its ideal figure is far above the bars build of the same
spec, and POV-Ray's render of the emitted mesh agrees with the exact capped renders.  The
targets are seeded random PNGs written by the test; nothing to regenerate.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from test_emit_3mf import read_3mf

from compiler.build import pipeline
from compiler.errors import SpecError
from compiler.model.pngio import save_png
from compiler.spec import load_spec

SPEC = """\
name: ridged
surface: {{size_mm: [16, 16], bars: [8, 8], height_mm: [0.3, 4.0], base_mm: 1.0{shape}}}
views:
  - {{name: front, azimuth: 270, elevation: 40, image: a.png}}
  - {{name: back, azimuth: 90, elevation: 40, image: b.png}}
optimize: {{seed: 3, effort: draft}}
outputs: [{outputs}]
"""


def _spec(tmp_path: Path, shape: str = "ridges", outputs: str = "3mf, stl, obj, pov",
          name: str = "s.yaml") -> Path:
    rng = np.random.default_rng(22)
    for png in ("a.png", "b.png"):
        if not (tmp_path / png).exists():
            save_png(tmp_path / png, rng.random((8, 8, 3)))
    text = SPEC.format(shape=f", shape: {shape}" if shape else "", outputs=outputs)
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("edit, needle", [
    (lambda t: t.replace("azimuth: 90", "azimuth: 0"), "two opposite azimuth groups"),
    (lambda t: t.replace("shape: ridges", "shape: pyramids"), "must be one of bars, ridges"),
    (lambda t: t + "printer: {palette: ['#ffffff', '#000000']}\n", "printer.palette"),
    (lambda t: t + "validate: {pov_geometry: boxes}\n", "pov_geometry"),
])
def test_check_refuses_what_ridges_cannot_build(tmp_path, edit, needle):
    p = _spec(tmp_path)
    load_spec(p)  # the unedited spec is accepted (negative control)
    p.write_text(edit(p.read_text()))
    with pytest.raises(SpecError) as e:
        load_spec(p)
    assert "surface.shape" in str(e.value) and needle in str(e.value), str(e.value)
    assert "\n" not in str(e.value)


def test_check_accepts_every_output_for_ridges(tmp_path):
    """Every output format draws capped bars (issue 22): check accepts them all, as build builds them."""
    p = _spec(tmp_path, outputs="scad, step, 3mf, stl, obj, pov")
    assert set(load_spec(p).outputs) == {"scad", "step", "3mf", "stl", "obj", "pov"}


def test_default_shape_leaves_the_resolved_spec_as_it_was(tmp_path):
    bars = load_spec(_spec(tmp_path, shape="")).to_dict()
    assert "shape" not in bars["surface"]  # design.json of a bars spec keeps its bytes
    assert load_spec(_spec(tmp_path, shape="bars", name="b.yaml")).to_dict()["surface"] == bars["surface"]
    assert load_spec(_spec(tmp_path, name="r.yaml")).to_dict()["surface"]["shape"] == "ridges"


@pytest.mark.povray
@pytest.mark.skipif(shutil.which("povray") is None, reason="POV-Ray not installed")
def test_ridged_build_end_to_end(tmp_path):
    ridged = pipeline.compile_spec(_spec(tmp_path), tmp_path / "r").metrics
    bars = pipeline.compile_spec(_spec(tmp_path, shape="", name="b.yaml"), tmp_path / "b").metrics
    out = tmp_path / "r" / "ridged"
    assert ridged["shape"]["kept"] == "ridges" and "shape" not in bars
    design = json.loads((out / "design.json").read_text())
    assert design["caps"]["axis"] == "x" and design["spec"]["surface"]["shape"] == "ridges"
    verts, tris, rgb, _ = read_3mf(out / "ridged.3mf")  # lib3mf: manifold and oriented
    edges = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2), "every edge shared by exactly two triangles"
    top = verts[tris].mean(axis=1)[:, 2] > 1.0 + float(np.max(design["heights_mm"])) + 1e-6
    cap_rgb = {tuple(c) for c in rgb[top]}
    assert len(cap_rgb) > 64, f"cap faces carry their own colours, got {len(cap_rgb)} colours"
    cc = np.rint(np.asarray(design["caps"]["colors"]) * 255).astype(int).reshape(-1, 3)
    assert cap_rgb <= {tuple(c) for c in cc}, "every cap triangle has one of the cap faces' colours"
    for view in ("front", "back"):
        r, b = ridged["views"][view], bars["views"][view]
        # the colours serve the lit term too (optimize/capfit.py), so ideal gives some way to lit
        assert r["psnr_ideal"] > b["psnr_ideal"] + 10, (r["psnr_ideal"], b["psnr_ideal"])
        assert r["psnr_ideal"] > 30 and r["psnr_lit"] > b["psnr_lit"] + 3, (r, b)
        assert r["agree_db"] > 40, f"POV-Ray vs the exact capped render: {r['agree_db']} dB"
    for f in ("r/ridged/ridged.stl", "r/ridged/ridged.obj", "r/ridged/ridged.pov"):
        assert (tmp_path / f).stat().st_size > 0
