"""Every output draws the same surface (issue 22): a capped design (``surface.shape: ridges``)
written as OpenSCAD, STEP and the report's 3D viewer gives the capped mesh's closed solid, its
volume and its face colours.  Designs are seeded random ridges with few distinct heights, so
ties and checkerboard corners occur; nothing to regenerate."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from test_emit_scad import needs_openscad, read_stl, run_openscad, stl_volume

from compiler.emit import EmitContext
from compiler.emit.scad import emit as emit_scad
from compiler.emit.scad import render_scad
from compiler.mesh.shaped import design_mesh
from compiler.model.design import Caps, Design
from compiler.model.geometry import Grid


def capped_design(n: int = 6, seed: int = 0, axis: str = "x") -> Design:
    """n x n bars of 1 mm on a 1 mm base, heights from {0.5, 1, 1.7} (checkerboard corners
    and ties), ridge heights from {0, 0.4, 2} (flat bars among them), random face colours."""
    rng = np.random.default_rng(seed)
    grid = Grid(float(n), float(n), n, n, 1.0)
    h = rng.choice([0.5, 1.0, 1.7], (n, n))
    h[0, 0] = h[1, 1] = 1.7
    h[0, 1] = h[1, 0] = 0.5  # one checkerboard corner for sure
    caps = Caps("ridges", axis, rng.choice([0.0, 0.4, 2.0], (n, n)), rng.random((n, n, 2, 3)))
    return Design("capped", grid, h, rng.random((n, n, 3)), base_color=(1.0, 1.0, 1.0), caps=caps)


def analytic_volume(d: Design) -> float:
    g = d.grid
    return g.size_x * g.size_y * g.base + g.w ** 2 * float(np.sum(d.heights + 0.5 * d.caps.heights))


def test_capped_mesh_volume_is_the_analytic_one() -> None:
    d = capped_design()
    m = design_mesh(d)
    tris = np.asarray(m.vertices)[np.asarray(m.faces)]
    assert stl_volume(tris) == pytest.approx(analytic_volume(d), rel=1e-9)


def test_scad_of_a_capped_design_holds_its_mesh_and_colours() -> None:
    d = capped_design()
    text = render_scad(d)
    assert "CAP_PREVIEW" in text and "part = -1; // [-1:all, -2:base]" in text
    m = design_mesh(d)
    assert text.count("[-1, [") == 1, "one solid: the whole capped mesh"
    for rgb in np.unique(np.round(m.face_colors, 4), axis=0)[:5]:
        assert "[" + ", ".join(f"{x:.4f}".rstrip("0").rstrip(".") for x in rgb) + "]" in text
    flat = dataclasses.replace(d, caps=None)
    assert "CAP_PREVIEW" not in render_scad(flat), "bars designs keep their template"
    assert render_scad(d) == text


@pytest.mark.openscad
@needs_openscad
def test_scad_export_of_a_capped_design_is_its_manifold_mesh(tmp_path: Path) -> None:
    d = capped_design()
    (scad,) = emit_scad(EmitContext(design=d, out_dir=tmp_path, mesh=None, options={}))
    proc = run_openscad(tmp_path, "-o", "x.stl", str(scad))
    log = proc.stdout + proc.stderr
    assert "2-manifold" not in log and "WARNING" not in log, log[-2000:]
    tris = read_stl(tmp_path / "x.stl")
    assert stl_volume(tris) == pytest.approx(analytic_volume(d), rel=1e-5)
    top = d.grid.base + float(np.max(d.heights + d.caps.heights))
    assert tris[..., 2].max() == pytest.approx(top, abs=1e-4), "the ridges are in the export"
    run_openscad(tmp_path, "-D", "part=-2", "-o", "base.stl", str(scad))
    assert stl_volume(read_stl(tmp_path / "base.stl")) == pytest.approx(d.grid.size_x * d.grid.size_y, rel=1e-5)
    run_openscad(tmp_path, "-o", "preview.png", "--imgsize=320,240", "--autocenter", "--viewall", str(scad))
    img = np.asarray(Image.open(tmp_path / "preview.png").convert("RGB"))
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 40, "preview draws the coloured cap faces"


@pytest.mark.step
@pytest.mark.parametrize("axis", ["x", "y"])
def test_step_of_a_capped_design_is_one_valid_coloured_solid(tmp_path: Path, axis: str) -> None:
    pytest.importorskip("OCP")
    from test_emit_step import read_step, write

    d = capped_design(axis=axis, seed=1)
    path = write(d, tmp_path, step_writer="text")
    got = read_step(path)
    assert len(got["solids"]) == 1, list(got["solids"])
    (s,) = got["solids"].values()
    assert s["valid"], "BRepCheck_Analyzer: the solid is valid"
    assert s["volume"] == pytest.approx(analytic_volume(d), rel=1e-9)
    g = d.grid
    top = g.base + float(np.max(d.heights + d.caps.heights))
    np.testing.assert_allclose(got["bbox"], [[0, 0, 0], [g.size_x, g.size_y, top]], atol=1e-6)
    want = {tuple(np.round(c, 3)) for c in np.asarray(design_mesh(d).face_colors)}
    seen = {tuple(np.round(c, 3)) for _, c in s["faces"]}
    assert seen == want, "every face colour of the mesh is on a face, and no other"
    assert s["n_faces"] < len(design_mesh(d).faces) / 2, "faces are merged planar polygons, not triangles"
    assert write(d, tmp_path / "again", step_writer="xcaf").read_bytes() == path.read_bytes()


def _targets(d: Design) -> tuple:
    from compiler.model.problem import ViewTarget

    rng = np.random.default_rng(5)
    return tuple(ViewTarget.of(name, az, 40.0, rng.uniform(0, 1, (8, 8, 3)), np.ones((8, 8)))
                 for name, az in (("front", 270.0), ("back", 90.0)))


def _decoded(data: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """viewer.js's buildGeometry in NumPy: (triangles (T, 3, 3) mm, colour (T, 3), sky (T, 3))."""
    import base64

    def arr(key: str, dtype: str) -> np.ndarray:
        return np.frombuffer(base64.b64decode(data[key]), dtype)

    runs = arr("runs", "<u2").reshape(-1, 2).astype(np.int64)
    color = arr("color", "u1").reshape(-1, 3)
    pos = np.concatenate([arr("xy", "<u2").reshape(-1, 2) * data["unit"], arr("z", "<f4")[:, None]], axis=1)
    pos[:, 1] += data["dy"]
    tri = arr("tri", "<u2").reshape(-1, 3).astype(np.int64)
    first_v = np.repeat(np.cumsum(runs[:, 0]) - runs[:, 0], runs[:, 1])
    idx = tri + first_v[:, None]
    sky = arr("sky", "<u2") / 65535.0
    return pos[idx], np.repeat(color, runs[:, 1], axis=0), sky[idx]


def _area(tris: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)


def test_viewer_draws_the_capped_mesh_with_its_colours() -> None:
    import json

    from compiler.model.color import rgb8
    from compiler.report.viewer import viewer_data

    d = capped_design(8, seed=3, axis="y")
    data = viewer_data(d, _targets(d), design_mesh(d))
    json.dumps(data, allow_nan=False)
    tris, col, sky = _decoded(data)
    assert data["triangles"] == len(tris)
    assert data["plate"]["h_max"] == pytest.approx(float(np.max(d.heights + d.caps.heights)))
    assert stl_volume(tris) == pytest.approx(analytic_volume(d), rel=1e-4), "closed, outward, the mesh's solid"
    m = design_mesh(d)
    mt = np.asarray(m.vertices)[np.asarray(m.faces)]
    want = {}
    for c, a in zip(map(tuple, rgb8(m.face_colors)), _area(mt), strict=True):
        want[c] = want.get(c, 0.0) + a
    got = {}
    for c, a in zip(map(tuple, col), _area(tris), strict=True):
        got[c] = got.get(c, 0.0) + a
    assert set(got) == set(want) and all(got[c] == pytest.approx(want[c], abs=1e-3) for c in want), \
        "every colour covers the mesh's area of it"
    # 0 is right at some creases (a wall's foot in a V-groove between two steep cap faces)
    assert 0.0 <= sky.min() and sky.max() <= 1.0
    assert np.ptp(sky) > 0.2, "the sky is baked: occluded walls are darker than open cap faces"


def test_viewer_sky_of_a_lone_ridge_is_the_open_sky_of_each_face() -> None:
    from compiler.render.capsky import unoccluded_irradiance
    from compiler.report.viewer import viewer_data

    g = Grid(2.0, 2.0, 1, 1, 1.0)
    caps = Caps("ridges", "x", np.array([[1.5]]), np.array([[[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]]))
    d = Design("lone", g, np.array([[2.0]]), np.array([[[0.0, 1.0, 0.0]]]), caps=caps)
    tris, col, sky = _decoded(viewer_data(d, _targets(d), design_mesh(d)))
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    above = tris[:, :, 2].min(axis=1) >= g.base - 1e-9
    expect = unoccluded_irradiance(n)
    np.testing.assert_allclose(sky[above], np.repeat(expect[above, None], 3, axis=1), atol=1e-4)
    cap = above & (np.abs(n[:, 2]) > 0.1) & (np.abs(n[:, 2]) < 0.99)
    assert cap.sum() >= 2 and {tuple(c) for c in col[cap]} == {(255, 0, 0), (0, 0, 255)}
    tilt = math.atan2(1.5, 1.0)  # ridge 1.5 mm over a half width of 1 mm
    assert expect[cap] == pytest.approx((1 + math.cos(tilt)) / 2, abs=0.02)


@pytest.mark.slow
@pytest.mark.step
def test_ridged_build_writes_scad_step_and_viewer_of_one_surface(tmp_path: Path) -> None:
    """check accepts scad and step for ridges (spec/shapes.py) and build writes them, each the
    3MF's surface: the same volume in the STEP solid, the .scad's polyhedron and the viewer."""
    pytest.importorskip("OCP")
    import json

    from test_caps_build import _spec
    from test_emit_3mf import read_3mf
    from test_emit_step import read_step

    from compiler.build import pipeline
    from compiler.report.viewer import find_three

    metrics = pipeline.compile_spec(_spec(tmp_path, outputs="scad, step, 3mf"), tmp_path / "out").metrics
    out = tmp_path / "out" / "ridged"
    assert metrics["shape"]["kept"] == "ridges"
    verts, tris, _, _ = read_3mf(out / "ridged.3mf")
    volume = stl_volume(np.asarray(verts)[np.asarray(tris)])
    (s,) = read_step(out / "ridged.step")["solids"].values()
    assert s["valid"] and s["volume"] == pytest.approx(volume, rel=1e-6)
    assert "CAP_PREVIEW" in (out / "ridged.scad").read_text()
    if find_three() is not None:
        text = (out / "viewer" / "data.js").read_text()
        data = json.loads(text[text.index("{"):text.rindex("}") + 1])
        assert stl_volume(_decoded(data)[0]) == pytest.approx(volume, rel=1e-4)


@pytest.mark.openscad
@needs_openscad
def test_scad_customizer_scales_a_capped_design(tmp_path: Path) -> None:
    """height_scale scales bars and ridges above the base, base_thickness the base: the planar
    cap faces stay planar (Z is affine above the anchor plane), so the volume is analytic."""
    d = capped_design(4, seed=2)
    (scad,) = emit_scad(EmitContext(design=d, out_dir=tmp_path, mesh=None, options={}))
    run_openscad(tmp_path, "-D", "height_scale=2", "-D", "base_thickness=2", "-o", "s.stl", str(scad))
    tris = read_stl(tmp_path / "s.stl")
    g = d.grid
    above = float(np.sum(d.heights + 0.5 * d.caps.heights))
    assert stl_volume(tris) == pytest.approx(g.size_x * g.size_y * 2.0 + g.w ** 2 * 2.0 * above, rel=1e-5)
    assert tris[..., 2].max() == pytest.approx(2.0 + 2.0 * float(np.max(d.heights + d.caps.heights)), abs=1e-4)
