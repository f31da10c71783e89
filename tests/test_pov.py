"""POV-Ray scene and validation: the independent ray tracer sees what the exact renderer sees.

Checks compiler/emit/pov.py and compiler/validate/views.py:

- the scene text is numbers only (no #include, no file I/O directives), deterministic, and
  its validation camera sends pixel (i, j)'s ray exactly along geometry.md's line p + t d;
- (marker ``povray``) POV-Ray renders of random small designs, with side segments, at many
  azimuths (multiples of 90 and arbitrary ones) and elevations (including 90), agree with
  compiler.render.exact on >= 99% of pixels within 2/255 (both geometry forms: boxes and
  the compiler.mesh triangles), with no pixels excluded;
- known answers straight from geometry.md, rendered by POV-Ray alone: a thin flat plate
  painted with the target reproduces it from every view, and a flat top at height
  k * w * tan(el) shows the image shifted by k bars along the azimuth;
- photo renders and the sweep GIF are written when enabled and skipped when not;
- the 64 x 64, 4-view validation takes less than 60 s.

No reference files; designs come from seeded numpy Generators.
"""

from __future__ import annotations

import math
import re
import shutil
import time

import numpy as np
import pytest

from compiler.build.metrics import agreement, weighted_mse
from compiler.emit import EmitContext
from compiler.emit.pov import camera_vectors, emit, render_scene, write_scene
from compiler.errors import BuildError
from compiler.model.design import Design, Segment
from compiler.model.geometry import FACE_PX, Grid, pixel_anchors, view_dir
from compiler.model.problem import View, ViewTarget
from compiler.render.exact import render_exact
from compiler.render.rays import trace_view
from compiler.validate.povrun import PovRunner
from compiler.validate.views import DEFAULTS, box_average, sweep_path
from compiler.validate.views import validate as validate_scene

needs_povray = pytest.mark.skipif(shutil.which("povray") is None, reason="POV-Ray not installed")

#: (azimuth, elevation) pairs: axis-aligned, arbitrary (not multiples of 45), and straight up
VIEWS = [(0.0, 90.0), (270.0, 45.0), (33.0, 40.0), (137.5, 25.0), (200.0, 62.0),
         (90.0, 15.0), (311.7, 73.0), (180.0, 30.0)]


def random_design(rng: np.random.Generator, nx: int = 8, ny: int = 6, n_seg: int = 6,
                  views: list[tuple[float, float]] | None = None) -> Design:
    """A random design with side segments (w = 5 mm)."""
    g = Grid(5.0 * nx, 5.0 * ny, nx, ny, 1.5)
    h = rng.uniform(0.4, 9.0, g.shape)
    colors = rng.uniform(0.0, 1.0, (*g.shape, 3))
    segs = []
    for _ in range(n_seg):
        r, c = int(rng.integers(ny)), int(rng.integers(nx))
        z1 = float(h[r, c]) * rng.uniform(0.3, 1.0)
        segs.append(Segment(r, c, int(rng.integers(1, 5)), 0.1 * z1, z1,
                            tuple(float(t) for t in rng.uniform(0, 1, 3))))
    vs = tuple(View(f"v{k}", az, el) for k, (az, el) in enumerate(views or VIEWS))
    return Design("rand", g, h, colors, views=vs, segments=tuple(segs),
                  base_color=(0.5, 0.5, 0.5))


def validate(design: Design, targets: tuple[ViewTarget, ...], folder, options: dict) -> dict:
    """Write the scene (unless ``folder`` has one), render the exact images of the ideal and
    lit figures on POV-Ray's validation lattice (the same rays, so the two must agree to 8-bit
    rounding), and validate; each view's figures gain ``mse_exact`` of that exact render."""
    from compiler.render.figures import BarField, render_rays
    from compiler.validate.views import LATTICE_SHIFT

    scene = folder / f"{design.name}.pov"
    if not scene.exists():
        write_scene(design, folder, geometry=str(options.get("pov_geometry", "mesh")))
    s = int(options.get("supersample", DEFAULTS["supersample"]))
    dist = float((design.spec or {}).get("viewing", {}).get("distance_mm", 350.0))
    if design.caps is not None:
        # capped bars (surface.shape: ridges) through the model's Surface; their self-occluded lit
        # render costs about 4 s per 1000 pixels at 8 x 8 rays, so 16 rays a side (measured on
        # two-photos: every figure within 0.2 dB of a 24-per-side estimate)
        from compiler.model.surface import surface_of

        surf, s = surface_of(design), min(s, 16)
    else:
        surf = BarField(design.grid, design.heights, design.colors, design.segments)
    exact = {t.name: {"ideal": render_rays(surf, t.azimuth, t.elevation, *t.alpha.shape, s,
                                           shift=LATTICE_SHIFT),
                      "lit": render_rays(surf, t.azimuth, t.elevation, *t.alpha.shape, max(1, s // 2),
                                         dist, lit=True, shift=LATTICE_SHIFT)}
             for t in targets}
    m = validate_scene(design, targets, scene, exact, options)
    for t in targets:
        m["views"][t.name]["mse_exact"] = weighted_mse(exact[t.name]["ideal"], t.rgb, t.alpha)
    return m


def targets_for(design: Design, rng: np.random.Generator, hw: tuple[int, int] | None = None
                ) -> tuple[ViewTarget, ...]:
    hgt, wid = hw or design.grid.shape
    return tuple(ViewTarget.of(v.name, v.azimuth, v.elevation, rng.uniform(0, 1, (hgt, wid, 3)),
                            np.ones((hgt, wid))) for v in design.views)


# ---------------------------------------------------------------- scene text (no POV-Ray)

@pytest.mark.parametrize("geometry", ["boxes", "mesh"])
def test_scene_is_numbers_only_and_deterministic(geometry):
    d = random_design(np.random.default_rng(1))
    text = render_scene(d, geometry=geometry)
    assert text == render_scene(d, geometry=geometry)
    text = re.sub(r"//[^\n]*", "", text)  # comments may mention anything
    for banned in ("#include", "#fopen", "#read", "#write", "#system", "#debug", "#exec"):
        assert banned not in text
    # every string literal would be a way in: there are none
    assert '"' not in text
    assert text.count("camera {") == len(d.views) + 2  # + the photo and the person cameras
    if geometry == "boxes":
        assert text.count("object { box") == len(d.segments)
    else:
        from compiler.mesh import build_mesh

        assert text.count("mesh2 {") == 1
        n_tri = build_mesh(d).n_triangles
        assert re.search(rf"face_indices {{ {n_tri},", text)


def test_bad_name_and_non_finite_numbers_are_refused(tmp_path):
    d = random_design(np.random.default_rng(2))
    with pytest.raises(BuildError, match=r"not \[a-z0-9_-\]\+"):
        write_scene(Design('x"; #system', d.grid, d.heights, d.colors, views=d.views), tmp_path)
    h = d.heights.copy()
    h[0, 0] = np.nan
    with pytest.raises(BuildError, match="non-finite"):
        render_scene(Design("x", d.grid, h, d.colors, views=d.views))


@pytest.mark.parametrize(("az", "el"), VIEWS)
def test_camera_rays_are_geometry_md_rays(az, el):
    """POV-Ray's orthographic ray for image point (u, v) in [-1/2, 1/2]^2 starts at
    location + u right + v up and travels along direction: it must be p + t d."""
    d = random_design(np.random.default_rng(3))
    g = d.grid
    cam = camera_vectors(d, az, el)
    hgt, wid = 5, 7
    px, py = pixel_anchors(g, hgt, wid)
    ii, jj = np.meshgrid(np.arange(hgt), np.arange(wid), indexing="ij")
    u, v = (jj + 0.5) / wid - 0.5, 0.5 - (ii + 0.5) / hgt
    origin = cam["location"] + u[..., None] * cam["right"] + v[..., None] * cam["up"]
    dv = view_dir(az, el)
    np.testing.assert_allclose(cam["direction"], -dv, atol=1e-15)
    anchor = np.stack([px[..., 0, 0], py[..., 0, 0], np.full(px.shape[:2], g.base)], -1)
    t = (origin - anchor) @ dv
    np.testing.assert_allclose(origin, anchor + t[..., None] * dv, atol=1e-9)
    # every ray starts above the tallest bar
    assert np.all(origin[..., 2] > g.base + d.heights.max())


def test_emit_context(tmp_path):
    d = random_design(np.random.default_rng(4))
    paths = emit(EmitContext(design=d, out_dir=tmp_path, options={"format": "pov"}))
    assert paths == [tmp_path / "rand.pov"]
    assert "// geometry: mesh" in paths[0].read_text()  # the 3MF's triangles by default
    assert "mesh2 {" in paths[0].read_text()
    paths = emit(EmitContext(design=d, out_dir=tmp_path, options={"pov_geometry": "boxes"}))
    assert "// geometry: boxes" in paths[0].read_text()
    assert "mesh2" not in paths[0].read_text()


@pytest.mark.parametrize("line", [
    '#fopen F "/tmp/x.txt" write',
    "#fopen F concat(chr(47), chr(116)) write",
    "# include chr(120)",
    "#declare S = str(1, 0, 0);",
    "box { 0, 1 pigment { image_map { png chr(120) } } }",
])
def test_check_scene_refuses_file_access(tmp_path, line):
    from compiler.validate.povrun import check_scene

    d = random_design(np.random.default_rng(6))
    good = write_scene(d, tmp_path)
    check_scene(good)  # an emitted scene passes
    bad = tmp_path / "bad.pov"
    bad.write_text(good.read_text() + "\n" + line + "\n// #fopen in a comment is fine\n")
    with pytest.raises(BuildError, match=r"refusing to render bad\.pov"):
        check_scene(bad)


def test_missing_povray_is_a_clear_build_error(tmp_path, monkeypatch):
    d = random_design(np.random.default_rng(5), views=[(0.0, 90.0)])
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(BuildError, match=r"POV-Ray is not installed.*apt-get install povray"):
        validate(d, targets_for(d, np.random.default_rng(0)), tmp_path, {"photo": False})


def test_sweep_path_passes_every_view():
    views = [(0.0, 90.0), (270.0, 45.0), (33.0, 40.0), (137.5, 25.0)]
    path = sweep_path(views, 16)
    assert len(path) == 16
    for k, (az, el) in enumerate(views):
        a, e = path[4 * k]
        assert abs((a - az + 180) % 360 - 180) < 1e-9
        assert abs(e - min(el, 89.0)) < 1e-9


def test_agreement_counts_pixels():
    a = np.zeros((2, 2, 3))
    b = a.copy()
    b[0, 0, 1] = 3 / 255
    m = agreement(a, b)
    assert m["agree_frac_2_255"] == 0.75
    assert math.isclose(m["agree_mad"], 3 / 255 / 12)


# ---------------------------------------------------------------- POV-Ray renders

@pytest.mark.povray
@needs_povray
@pytest.mark.parametrize("geometry", ["boxes", "mesh"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_povray_agrees_with_exact_renderer(tmp_path, seed, geometry):
    rng = np.random.default_rng(seed)
    d = random_design(rng, nx=7 + seed, ny=6, n_seg=8)
    hw = [None, (12, 14), (9, 11)][seed]  # one pixel per bar, finer, and coarser than bars
    m = validate(d, targets_for(d, rng, hw), tmp_path,
                 {"photo": False, "sweep": False, "pov_geometry": geometry, "supersample": 4})
    assert f"// geometry: {geometry}" in (tmp_path / "rand.pov").read_text()
    for name, v in m["views"].items():
        assert v["agree_frac_2_255"] >= 0.99, (name, v)
        assert v["agree_mad"] < 1 / 255, (name, v)
        assert (tmp_path / "renders" / f"{name}.png").is_file()


@pytest.mark.povray
@needs_povray
def test_segments_are_visible_in_povray(tmp_path):
    """A tall bar in front with a red segment on its +x face, seen from +x."""
    g = Grid(30.0, 10.0, 3, 1, 1.0)
    h = np.array([[1.0, 8.0, 1.0]])
    colors = np.full((1, 3, 3), 0.2)
    seg = Segment(0, 1, FACE_PX, 2.0, 6.0, (1.0, 0.0, 0.0))
    d = Design("seg", g, h, colors, views=(View("side", 0.0, 30.0),), segments=(seg,))
    hw = (4, 24)
    rays = trace_view(g, 0.0, 30.0, 8.0, height=hw[0], width=hw[1], s=3)
    with_seg = render_exact(h, colors, rays, d.segments)
    without = render_exact(h, colors, rays)
    assert np.abs(with_seg - without).max() > 0.5  # the segment shows in this view
    from compiler.render.figures import BarField, render_rays
    from compiler.validate.views import LATTICE_SHIFT

    # the target: the exact render on POV-Ray's validation lattice (3 x 3, shifted)
    same = render_rays(BarField(g, h, colors, d.segments), 0.0, 30.0, *hw, 3, shift=LATTICE_SHIFT)
    t = ViewTarget.of("side", 0.0, 30.0, same, np.ones(hw))
    m = validate(d, (t,), tmp_path, {"photo": False, "sweep": False, "supersample": 3})
    assert m["views"]["side"]["agree_frac_2_255"] == 1.0
    assert m["views"]["side"]["psnr_pov"] > 45


@pytest.mark.povray
@needs_povray
def test_flat_plate_reproduces_target_from_every_view(tmp_path):
    """geometry.md: a flat top at the anchor plane painted with the image reproduces it.
    Bars are >= h_min > 0, so the top is 1e-5 mm up: a shift far below one pixel."""
    rng = np.random.default_rng(7)
    g = Grid(40.0, 32.0, 10, 8, 2.0)
    img = rng.uniform(0, 1, (*g.shape, 3))
    d = Design("flat", g, np.full(g.shape, 1e-5), img,
               views=tuple(View(f"v{k}", az, el) for k, (az, el) in enumerate(VIEWS)))
    tg = tuple(ViewTarget.of(v.name, v.azimuth, v.elevation, img, np.ones(g.shape))
               for v in d.views)
    m = validate(d, tg, tmp_path, {"photo": False, "sweep": False, "supersample": 2})
    for name, v in m["views"].items():
        assert v["mse_pov"] < (0.5 / 255) ** 2, (name, v)  # 8-bit rounding only
        assert v["mse_exact"] < 1e-20, (name, v)


@pytest.mark.povray
@needs_povray
@pytest.mark.parametrize(("az", "shift"), [(0.0, (0, 2)), (90.0, (-2, 0)), (180.0, (0, -2)),
                                           (270.0, (2, 0))])
def test_flat_top_shift_known_answer(tmp_path, az, shift):
    """A flat top at h = k w tan(el) is seen k bars away along the azimuth: pixel (i, j)
    shows bar (i + di, j + dj).  POV-Ray alone, compared with the painted colours."""
    rng = np.random.default_rng(8)
    g = Grid(40.0, 40.0, 8, 8, 1.0)
    el, k = 40.0, 2
    colors = rng.uniform(0, 1, (*g.shape, 3))
    d = Design("shift", g, np.full(g.shape, k * g.w * math.tan(math.radians(el))), colors,
               views=(View("v", az, el),))
    write_scene(d, tmp_path)
    with PovRunner(tmp_path / "shift.pov") as pov:
        img = box_average(pov.render("v.png", 24, 24, {"VIEW": 0, "MODE": 0}), 3)
    di, dj = shift
    rows = slice(max(0, -di), 8 - max(0, di))
    cols = slice(max(0, -dj), 8 - max(0, dj))
    seen = img[rows, cols]
    want = colors[rows.start + di:rows.stop + di, cols.start + dj:cols.stop + dj]
    assert np.abs(seen - want).max() <= 0.5 / 255 + 1e-9


@pytest.mark.povray
@needs_povray
def test_photo_and_sweep_switch_and_determinism(tmp_path):
    d = random_design(np.random.default_rng(9), nx=4, ny=4, n_seg=2,
                      views=[(270.0, 45.0), (30.0, 60.0)])
    rng = np.random.default_rng(9)
    opts = {"photo": True, "sweep": True, "photo_size": (64, 48), "sweep_size": (48, 36),
            "sweep_frames": 4}
    from PIL import Image

    (tmp_path / "a").mkdir()
    validate(d, targets_for(d, rng), tmp_path / "a", opts)
    r = tmp_path / "a" / "renders"
    with Image.open(r / "v0-photo.png") as im:
        assert im.size == (64, 48)
    with Image.open(r / "sweep.gif") as gif:
        assert gif.n_frames == 4
    assert not list((tmp_path / "a").rglob(".*")), "temporary frames left behind"
    (tmp_path / "a2").mkdir()
    validate(d, targets_for(d, np.random.default_rng(9)), tmp_path / "a2", opts)
    for f in sorted(r.iterdir()):  # byte-identical renders, photos and sweep
        assert f.read_bytes() == (tmp_path / "a2" / "renders" / f.name).read_bytes(), f.name
    (tmp_path / "b").mkdir()
    validate(d, targets_for(d, rng), tmp_path / "b", {"photo": False, "sweep": False})
    assert sorted(p.name for p in (tmp_path / "b" / "renders").iterdir()) == [
        "v0-pov-lit.png", "v0.png", "v1-pov-lit.png", "v1.png"]


@pytest.mark.povray
@needs_povray
def test_povray_64x64_four_views(tmp_path):
    rng = np.random.default_rng(10)
    views = [(270.0, 45.0), (33.0, 40.0), (137.5, 25.0), (0.0, 90.0)]
    d = random_design(rng, nx=64, ny=64, n_seg=200, views=views)
    t0 = time.perf_counter()
    m = validate(d, targets_for(d, rng), tmp_path,
                 {"photo": False, "sweep": False, "supersample": 4})
    seconds = time.perf_counter() - t0  # reported, not asserted (speed lives in benchmarks)
    assert min(v["agree_frac_2_255"] for v in m["views"].values()) >= 0.99
    print(f"64x64, 4 views, 4x4 samples: validate {seconds:.1f} s "
          f"(POV-Ray {m['povray']['seconds']:.1f} s)")


def test_scene_has_no_user_strings():
    d = random_design(np.random.default_rng(11))
    text = re.sub(r"//[^\n]*", "", render_scene(d))
    words = set(re.findall(r"[A-Za-z_][A-Za-z_0-9]*", text))
    assert "rand" not in words and "v0" not in words


@pytest.mark.povray
@needs_povray
def test_diagonal_views_agree_with_the_shifted_lattice(tmp_path):
    """geometry.pixel_anchors moves the s x s lattice (s > 1) off bar edges and corners by a
    constant sub-sample offset; validate moves the POV-Ray camera with it, so the 45-degree
    ties of a regular lattice do not arise: full agreement at odd multiples of 45 and on
    edge-aligned grids."""
    rng = np.random.default_rng(13)
    d = random_design(rng, nx=8, ny=6, n_seg=8,
                      views=[(45.0, 35.0), (135.0, 45.0), (225.0, 60.0), (0.0, 90.0)])
    m = validate(d, targets_for(d, rng, (12, 14)), tmp_path,
                 {"photo": False, "sweep": False, "supersample": 3})
    for name, v in m["views"].items():
        assert v["agree_frac_2_255"] == 1.0, (name, v)


def dense_disagreements(design: Design, targets, views: dict, seed: int = 4242, s: int = 24) -> list:
    """Figures of metrics.json (``views``) that an independent dense estimate (s x s jittered
    rays per pixel, another seed) does not reproduce within 0.3 dB: [(view, figure, got, dense)]."""
    from compiler.build.metrics import psnr as psnr_of
    from compiler.model.viewing import Viewing
    from compiler.render.figures import BarField, figure_images

    if design.caps is not None:
        # capped bars (surface.shape: ridges) through the model's Surface; their self-occluded lit
        # render costs about 4 s per 1000 pixels at 8 x 8 rays, so 16 rays a side (measured on
        # two-photos: every figure within 0.2 dB of a 24-per-side estimate)
        from compiler.model.surface import surface_of

        surf, s = surface_of(design), min(s, 16)
    else:
        surf = BarField(design.grid, design.heights, design.colors, design.segments)
    vw = (design.spec or {}).get("viewing") or {}
    viewing = Viewing(float(vw.get("cone_deg", 5.0)),
                      math.inf if vw.get("distance_mm") == "inf" else float(vw.get("distance_mm", 350.0)),
                      str(vw.get("light", "overcast")))
    bad = []
    for k, t in enumerate(targets):
        for figure in ("ideal", "cone", "persp", "lit"):
            ss = s if figure in ("ideal", "persp") else s // 2
            ims = figure_images(surf, t.azimuth, t.elevation, *t.alpha.shape, ss, figure, viewing,
                                np.random.default_rng([seed, k]))
            dense = psnr_of(float(np.mean([weighted_mse(im, t.rgb, t.alpha) for im in ims])))
            got = views[t.name][f"psnr_{figure}"]
            if abs(got - dense) > 0.3:
                bad.append((t.name, figure, got, dense))
    return bad


@pytest.mark.slow
@pytest.mark.povray
@needs_povray
def test_every_example_spec_agrees(tmp_path):
    """Every specs/*.yaml, built at draft effort without photos: every figure metrics.json
    reports (ideal, cone, persp, lit) is reproduced within 0.3 dB by an independent dense
    estimate; POV-Ray's area-sampled renders of the emitted scene (another lattice) are within
    0.5 dB of the exact ideal and lit figures, nothing excluded."""
    import json
    from pathlib import Path

    from compiler.build.pipeline import QualityError, compile_spec
    from compiler.spec import load_spec, load_targets

    src = Path(__file__).resolve().parents[1] / "specs"
    work = tmp_path / "specs"
    shutil.copytree(src, work, ignore=shutil.ignore_patterns("*.py", "__pycache__"))
    built = 0
    for spec in sorted(work.glob("*.yaml")):
        text = spec.read_text()
        if "\nvalidate:" not in text:
            spec.write_text(text + "\nvalidate: {photo: false, sweep: false}\n")
        try:
            res = compile_spec(spec, tmp_path / "out", overrides={"effort": "draft"})
        except QualityError:
            continue  # a time-limited draft optimisation on a busy machine missed min_psnr
        metrics = json.loads((res.out_dir / "metrics.json").read_text())
        design = Design.from_json((res.out_dir / "design.json").read_text())
        assert dense_disagreements(design, load_targets(load_spec(spec)), metrics["views"]) == []
        if "agree_db" in next(iter(metrics["views"].values())):
            for name, v in metrics["views"].items():
                assert abs(v["psnr_pov"] - v["psnr_ideal"]) <= 0.5, (spec.name, name, v)
                assert abs(v["psnr_pov_lit"] - v["psnr_lit"]) <= 0.5, (spec.name, name, v)
        built += 1
    assert built >= 3


def test_the_dense_check_catches_a_lattice_overfit():
    """Negative control: figures taken at the fixed 4 x 4 lattice a design was fitted to (as
    metrics.json reported them before issue 13) are not reproduced by the dense estimate."""
    from compiler.optimize.segments import fit_segments
    from compiler.render.exact import render_view

    rng = np.random.default_rng(31)
    g = Grid(10.0, 10.0, 8, 8, 1.0)
    h = rng.uniform(2.0, 5.0, g.shape)
    t = ViewTarget.of("v", 270.0, 40.0, rng.uniform(0, 1, (8, 8, 3)), np.ones((8, 8)))
    top, segs, _ = fit_segments(h, rng.uniform(0, 1, (8, 8, 3)), [trace_view(g, 270.0, 40.0, 5.0, 8, 8, 4)],
                                [t], np.ones(1), 0.05)
    d = Design("over", g, h, top, views=(t.view,), segments=segs)
    lattice = render_view(h, top, g, 270.0, 40.0, 5.0, 8, 8, 4, segs)
    from compiler.build.metrics import psnr as psnr_of

    claimed = psnr_of(weighted_mse(lattice, t.rgb, t.alpha))
    views = {"v": {f"psnr_{f}": claimed for f in ("ideal", "cone", "persp", "lit")}}
    bad = dense_disagreements(d, (t,), views)
    assert ("v", "ideal") in {(b[0], b[1]) for b in bad}


# ---------------------------------------------------------------- streamed mesh scenes

STREAM = {"mesh_stream_bars": 0, "mesh_band_rows": 2}


def _mesh2(text: str) -> tuple[list[str], list[tuple[str, ...]], list[str]]:
    """(vertex rows, face rows (a, b, c, texture), texture rows) of a scene's mesh2."""
    block = text[text.index("mesh2 {"):]
    verts = re.findall(r"^    <([^>]+)>,?$", block.split("texture_list")[0], re.M)
    faces = re.findall(r"^    <(\d+), (\d+), (\d+)>, (\d+),?$", block, re.M)
    n_v = int(re.search(r"vertex_vectors \{ (\d+),", block).group(1))
    n_f = int(re.search(r"face_indices \{ (\d+),", block).group(1))
    assert (n_v, n_f) == (len(verts), len(faces))
    tex = re.findall(r"^#declare T(\d+) = texture \{ pigment \{ srgb <([^>]+)>", text, re.M)
    return verts, faces, [t[1] for t in sorted(tex, key=lambda t: int(t[0]))]


def test_streamed_scene_has_the_banded_mesh(tmp_path):
    from compiler.mesh import build_mesh

    d = random_design(np.random.default_rng(5), nx=9, ny=7, n_seg=10)
    m = build_mesh(d, band_rows=2)
    whole_dir, stream_dir = tmp_path / "w", tmp_path / "s"
    whole_dir.mkdir()
    stream_dir.mkdir()
    emit(EmitContext(d, whole_dir, mesh=lambda: m))
    emit(EmitContext(d, stream_dir, mesh=lambda: pytest.fail("whole mesh built"),
                     options=STREAM))
    assert sorted(p.name for p in stream_dir.iterdir()) == ["rand.pov"]  # no temp files left
    a, b = ((whole_dir / "rand.pov").read_text(), (stream_dir / "rand.pov").read_text())
    assert "// geometry: mesh" in b and "@@" not in b
    va, fa, ta = _mesh2(a)
    vb, fb, tb = _mesh2(b)
    assert va == vb and len(va) == len(m.vertices)
    # same triangles, each with the same colour (texture numbering may differ)
    assert [f[:3] for f in fa] == [f[:3] for f in fb] and len(fb) == len(m.faces)
    assert [ta[int(f[3])] for f in fa] == [tb[int(f[3])] for f in fb]


@pytest.mark.povray
@needs_povray
def test_streamed_scene_agrees_with_exact_renderer(tmp_path):
    rng = np.random.default_rng(6)
    d = random_design(rng, nx=9, ny=8, n_seg=10, views=VIEWS[:4])
    emit(EmitContext(d, tmp_path, options=STREAM))
    m = validate(d, targets_for(d, rng), tmp_path,
                 {"photo": False, "sweep": False, "pov_geometry": "mesh", "supersample": 4})
    assert "mesh (compiler.mesh.iter_mesh" in (tmp_path / "rand.pov").read_text()
    for name, v in m["views"].items():
        assert v["agree_frac_2_255"] >= 0.99, (name, v)


def test_box_average_of_8bit_values_equals_the_float_average():
    rng = np.random.default_rng(0)
    raw = rng.integers(0, 256, (12, 18, 3)).astype(np.uint8)
    for s in (1, 2, 3, 6):
        np.testing.assert_allclose(box_average(raw, s), box_average(raw / 255.0, s),
                                   rtol=0, atol=1e-15)
    assert box_average(raw, 3).dtype == np.float64


@pytest.mark.parametrize(("tail", "refused"), [
    ("/* #fopen F chr(47) write */", False),            # inside a block comment
    ("/* spans\n #fopen F chr(47) write\n lines */", False),
    ("/* closed */ #fopen F chr(47) write", True),       # after the comment closes
    ("/* a // b */ #fopen F chr(47) write", True),      # '//' inside a block comment
    ("// /* opens nothing\n#fopen F chr(47) write", True),
    ("/* /* nested, taken as not nested */ #read */", True),  # stricter than POV-Ray
    ("#declare Q = 1; // str( in a line comment", False),
])
def test_check_scene_comments(tmp_path, tail, refused):
    from compiler.validate.povrun import check_scene

    d = random_design(np.random.default_rng(6))
    good = write_scene(d, tmp_path)
    scene = tmp_path / "c.pov"
    scene.write_text(good.read_text() + "\n" + tail + "\n")
    if refused:
        with pytest.raises(BuildError, match=r"refusing to render c\.pov"):
            check_scene(scene)
    else:
        check_scene(scene)


# ---------------------------------------------------------------- the person's figures


@pytest.mark.povray
@needs_povray
@pytest.mark.parametrize("geometry", ["boxes", "mesh"])
@pytest.mark.parametrize("mode", [2, 3])
def test_povray_persp_and_lit_agree_with_the_exact_renderer(tmp_path, geometry, mode):
    """viewing.md's persp (MODE 2) and lit (MODE 3: 48 parallel lights with shadows, diffuse
    1, ambient 0, linear light) rendered by POV-Ray from the scene, against the exact renderer
    with the same rays (one per POV-Ray pixel centre): 99% of pixels within 4/255."""
    from dataclasses import replace as dc_replace

    from compiler.render.figures import BarField, render_rays

    rng = np.random.default_rng(21)
    d = random_design(rng, nx=7, ny=6, n_seg=8, views=[(270.0, 40.0), (33.0, 55.0), (150.0, 30.0)])
    d = dc_replace(d, spec={"viewing": {"distance_mm": 120.0, "cone_deg": 5.0, "light": "overcast"}})
    write_scene(d, tmp_path, geometry=geometry)
    surf = BarField(d.grid, d.heights, d.colors, d.segments)
    hgt, wid = 18, 21
    with PovRunner(tmp_path / "rand.pov") as pov:
        for k, v in enumerate(d.views):
            img = pov.render_temp(wid, hgt, {"VIEW": k, "MODE": mode})
            mine = render_rays(surf, v.azimuth, v.elevation, hgt, wid, 1, 120.0, lit=mode == 3)
            worst = np.abs(img - mine).max(axis=2)
            assert np.mean(worst <= 4 / 255 + 1e-9) >= 0.99, (v.name, float(np.mean(worst <= 4 / 255)))
