"""The spec language: valid specs load; a table of bad specs, one defect each, fails with
exit status 2 naming the file, key path and line, and writes nothing; fuzzed spec text never
gives a traceback.  No references to regenerate: the expectations are in the table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from compiler.__main__ import main
from compiler.build.pipeline import prepare
from compiler.build.problem import to_problem
from compiler.errors import SpecError
from compiler.spec import keys as spec_mod
from compiler.spec import load_spec, parse_spec
from compiler.spec.images import box_resample, load_targets

# (id, old text, new text, key path, line, message fragment); each changes TINY once
BAD = [
    ("typo-key", "    elevation: 45\n    image", "    elevaton: 45\n    image",
     "views[0].elevaton", 12, "did you mean 'elevation'"),
    ("unknown-top", "outputs: []\n", "outputs: []\ncolour: red\n", "colour", 24, "unknown key"),
    ("size-scalar", "size_mm: [8, 8]", "size_mm: 8", "surface.size_mm", 3, "must be a list"),
    ("size-three", "size_mm: [8, 8]", "size_mm: [8, 8, 8]", "surface.size_mm", 3, "list of 2"),
    ("bars-float", "bars: [8, 8]", "bars: [8.5, 8]", "surface.bars[0]", 4, "integer"),
    ("h-min-zero", "[0.2, 2.0]", "[0, 2.0]", "surface.height_mm[0]", 5, "> 0"),
    ("h-min-negative", "[0.2, 2.0]", "[-1, 2.0]", "surface.height_mm[0]", 5, "> 0"),
    ("h-min-ge-max", "[0.2, 2.0]", "[2.0, 2.0]", "surface.height_mm", 5, "h_min must be < h_max"),
    ("elevation-95", "    elevation: 45\n    image", "    elevation: 95\n    image",
     "views[0].elevation", 12, "(0, 90]"),
    ("elevation-0", "    elevation: 45\n    color", "    elevation: 0\n    color",
     "views[1].elevation", 16, "(0, 90]"),
    ("elevation-nan", "    elevation: 45\n    image", "    elevation: .nan\n    image",
     "views[0].elevation", 12, "finite"),
    ("bar-too-narrow", "dpi: 254", "dpi: 10", "printer.dpi", 8, "narrower"),
    ("image-missing", "image: img.png", "image: nope.png", "views[0].image", 13, "not found"),
    ("image-not-image", "image: img.png", "image: notimg.txt", "views[0].image", 13,
     "not a readable"),
    ("image-gif", "image: img.png", "image: img.gif", "views[0].image", 13, "expected PNG or JPEG"),
    ("image-truncated-jpeg", "image: img.png", "image: img.jpg", "views[0].image", 13, "image"),
    ("image-dir", "image: img.png", "image: .", "views[0].image", 13, "directory"),
    ("image-transparent", "image: img.png", "image: clear.png", "views[0].image", 13,
     "fully transparent"),
    ("bad-hex", '"#000000"', '"#00000g"', "views[1].color", 17, "hex colour"),
    ("unquoted-hex", '"#000000"', "#000000", "views[1].color", 17, "quote it"),
    ("dup-view-name", "name: back", "name: front", "views[1].name", 14, "duplicate view name"),
    ("no-views", None, "views: []", "views", 9, "at least one view"),
    ("repeat-not-dividing", "unit: [4, 4]", "unit: [3, 4]", "repeat.unit[0]", 19,
     "does not divide"),
    ("non-square-bars", "size_mm: [8, 8]", "size_mm: [8, 16]", "surface.bars", 4, "square"),
    ("bad-name", "name: tiny", "name: Tiny Cat", "name", 1, "[a-z0-9_-]+"),
    ("name-escapes", "name: tiny", "name: ../evil", "name", 1, "[a-z0-9_-]+"),
    ("view-name-slash", "name: front", "name: front/x", "views[0].name", 10, "[a-z0-9_-]+"),
    ("image-and-color", "image: img.png\n", 'image: img.png\n    color: "#ffffff"\n',
     "views[0]", 10, "exactly one of image: or color:"),
    ("neither", '    color: "#000000"\n', "", "views[1]", 14, "exactly one"),
    ("effort-unknown", "effort: draft", "effort: quick", "optimize.effort", 22, "draft, normal"),
    ("output-unknown", "outputs: []", "outputs: [gcode]", "outputs[0]", 23, "scad"),
    ("output-twice", "outputs: []", "outputs: [scad, scad]", "outputs[1]", 23, "twice"),
    ("weight-negative", 'color: "#000000"\n', 'color: "#000000"\n    weight: -1\n',
     "views[1].weight", 18, "> 0"),
    ("seed-negative", "seed: 0", "seed: -3", "optimize.seed", 21, "[0, "),
    ("missing-base", "  base_mm: 1.0\n", "", "surface.base_mm", 3, "missing required key"),
    ("missing-azimuth", "    azimuth: 90\n", "", "views[1].azimuth", 14, "missing required key"),
    ("palette-bad", "dpi: 254", 'dpi: 254\n  palette: ["#fff", red]', "printer.palette[1]", 9,
     "hex colour"),
    ("palette-dup", "dpi: 254", 'dpi: 254\n  palette: ["#fff", "#FFFFFF"]', "printer.palette[1]",
     9, "twice"),
    ("layer-too-tall", "dpi: 254", "dpi: 254\n  layer_mm: 5", "printer.layer_mm", 9, "taller"),
    ("solver-unknown", "effort: draft", "effort: draft\n  solver: newton", "optimize.solver", 23,
     "lbfgs"),
    ("heaviside-typo", "effort: draft", "effort: draft\n  heaviside: tahn", "optimize.heaviside",
     23, "did you mean 'tanh'"),
    ("bool-option", "effort: draft", "effort: draft\n  anneal: 3", "optimize.anneal", 23,
     "true or false"),
    ("azimuth-text", "azimuth: 270", "azimuth: west", "views[0].azimuth", 11, "number"),
    ("dup-key", "  seed: 0\n", "  seed: 0\n  seed: 1\n", "optimize.seed", 22, "duplicate key"),
    ("resolution-vs-repeat", "image: img.png\n", "image: img.png\n    resolution: [9, 8]\n",
     "views[0].resolution", 14, "divisible"),
    ("resolution-zero", "image: img.png\n", "image: img.png\n    resolution: [0, 8]\n",
     "views[0].resolution[0]", 14, "[1, "),
    ("supersample-zero", "outputs: []\n", "outputs: []\nrender: {supersample: 0}\n",
     "render.supersample", 24, "[1, 8]"),
    ("views-mapping", None, "views: {name: a}", "views", 9, "must be a list"),
    ("min-psnr-text", "outputs: []\n", "outputs: []\nquality: {min_psnr: high}\n",
     "quality.min_psnr", 24, "number"),
    ("base-color-bad", "outputs: []\n", "outputs: []\nbase_color: white\n", "base_color", 24,
     "hex colour"),
    ("tile-sweeps-negative", "effort: draft", "effort: draft\n  tile_sweeps: -1", "optimize.tile_sweeps", 23,
     "must be in [0, 100], got -1"),
    ("tile-refine-phases-text", "effort: draft", "effort: draft\n  tile_refine_phases: x",
     "optimize.tile_refine_phases", 23, "must be an integer"),
    ("tile-anneal-sweeps-float", "effort: draft", "effort: draft\n  tile_anneal_sweeps: 1.5",
     "optimize.tile_anneal_sweeps", 23, "must be an integer"),
    ("tile-sweeps-bool", "effort: draft", "effort: draft\n  tile_sweeps: true", "optimize.tile_sweeps", 23,
     "must be an integer"),
    ("cone-negative", "outputs: []\n", "outputs: []\nviewing: {cone_deg: -1}\n", "viewing.cone_deg", 24,
     "[0, 30]"),
    ("cone-too-wide", "outputs: []\n", "outputs: []\nviewing: {cone_deg: 45}\n", "viewing.cone_deg", 24,
     "got 45"),
    ("distance-zero", "outputs: []\n", "outputs: []\nviewing: {distance_mm: 0}\n", "viewing.distance_mm",
     24, "> 0"),
    ("distance-text", "outputs: []\n", "outputs: []\nviewing: {distance_mm: far}\n", "viewing.distance_mm",
     24, "number"),
    ("light-unknown", "outputs: []\n", "outputs: []\nviewing: {light: sunny}\n", "viewing.light", 24,
     "overcast"),
    ("viewing-unknown-key", "outputs: []\n", "outputs: []\nviewing: {fov: 30}\n", "viewing.fov", 24,
     "unknown key"),
    ("gate-figure-unknown", "outputs: []\n", "outputs: []\nquality: {min_psnr: 10, figure: best}\n",
     "quality.figure", 24, "lit"),
    ("below-floor-unknown", "outputs: []\n", "outputs: []\nquality: {below_floor: error}\n",
     "quality.below_floor", 24, "warn, fail"),
    # limits: one bad value per key (issue 18)
    ("limits-spec-bytes-zero", "outputs: []\n", "outputs: []\nlimits: {spec_bytes: 0}\n",
     "limits.spec_bytes", 24, "must be in [1, 16777216], got 0"),
    ("limits-image-pixels-negative", "outputs: []\n", "outputs: []\nlimits: {image_pixels: -1}\n",
     "limits.image_pixels", 24, "must be in [1, "),
    ("limits-bars-float", "outputs: []\n", "outputs: []\nlimits: {bars: 1.5}\n", "limits.bars", 24,
     "must be an integer"),
    ("limits-ray-cells-text", "outputs: []\n", "outputs: []\nlimits: {ray_cells: many}\n",
     "limits.ray_cells", 24, "must be an integer"),
    ("limits-render-rays-zero", "outputs: []\n", "outputs: []\nlimits: {render_rays: 0}\n",
     "limits.render_rays", 24, "must be in [1, "),
    ("limits-workers-negative", "outputs: []\n", "outputs: []\nlimits: {workers: -1}\n",
     "limits.workers", 24, "must be in [0, 4096]"),
    ("limits-name-chars-too-many", "outputs: []\n", "outputs: []\nlimits: {name_chars: 201}\n",
     "limits.name_chars", 24, "must be in [1, 200]"),
    ("limits-unknown", "outputs: []\n", "outputs: []\nlimits: {memory_gb: 4}\n", "limits.memory_gb",
     24, "unknown key"),
    ("limits-not-mapping", "outputs: []\n", "outputs: []\nlimits: 5\n", "limits", 24,
     "must be a mapping"),
    ("allow-outside-text", "outputs: []\n", "outputs: []\nallow_outside: sure\n", "allow_outside",
     24, "true or false"),
]


def _patch(old: str | None, new: str) -> str:
    if old is None:  # replace the whole views: block
        head, rest = TINY.split("views:\n", 1)
        return head + new + "\n" + rest[rest.index("repeat:"):]
    assert TINY.count(old) >= 1, old
    return TINY.replace(old, new, 1)


@pytest.mark.parametrize(("case", "old", "new", "key", "line", "fragment"), BAD,
                         ids=[b[0] for b in BAD])
def test_bad_spec_exit_2(spec_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture,
                         case: str, old: str | None, new: str, key: str, line: int,
                         fragment: str) -> None:
    f = spec_dir / f"{case}.yaml"
    f.write_text(_patch(old, new))
    out = tmp_path / "out"
    code = main(["build", str(f), "--out", str(out), "--depfile", str(out / ".deps/x.mk"),
                 "--stamp", str(out / ".stamps/x")])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"error: {f}:{line}:"), err
    assert f": {key}: " in err, err
    assert fragment in err, err
    assert err.endswith(")"), f"a suggestion in parentheses: {err}"
    assert "Traceback" not in err
    assert not out.exists(), "nothing may be written for bad input"


def test_table_is_large_and_distinct() -> None:
    assert len(BAD) >= 25
    assert len({b[0] for b in BAD}) == len(BAD)


def test_yaml_syntax_error_has_line_and_column(spec_dir: Path, capsys) -> None:
    f = spec_dir / "syntax.yaml"
    f.write_text(TINY.replace("bars: [8, 8]", "bars: [8, 8"))
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err
    assert "YAML syntax error" in err
    head = err.split(": ")[1]
    assert head.count(":") == 2 and all(p.isdigit() for p in head.split(":")[1:]), err


@pytest.mark.parametrize("flow", ['  - {name: back, azimuth: 90, elevation: 45, color: #000000}\n',
                                  '  - {name: back, azimuth: 90, elevation: 45, color: #000000, weight: 2}\n'])
def test_unquoted_colour_in_flow_style_hints_at_the_comment(spec_dir: Path, capsys, flow: str) -> None:
    """Issue 25 item 12: ``{..., color: #ff0000}`` (the README's flow style) is a YAML error,
    because ' #' starts a comment; the message points at the '#' and says to quote it."""
    text = TINY.replace('  - name: back\n    azimuth: 90\n    elevation: 45\n    color: "#000000"\n', flow)
    assert flow in text
    f = spec_dir / "flow.yaml"
    f.write_text(text)
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    line = text.splitlines().index(flow.rstrip("\n")) + 1
    assert err.startswith(f"error: {f}:{line}:{flow.index('#') + 1}: YAML syntax error"), err
    assert "comment" in err and 'color: "#ff0000"' in err and len(err.splitlines()) == 1, err


def test_comment_after_a_closed_flow_mapping_is_no_hint(spec_dir: Path, capsys) -> None:
    """A comment after a closed {...} is fine YAML; a later, unrelated error gets no '#' hint."""
    text = TINY.replace("  bars: [8, 8]\n", "  bars: [8, 8]  # x then y\n").replace("size_mm: [8, 8]", "size_mm: [8, 8")
    f = spec_dir / "closed.yaml"
    f.write_text(text)
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err
    assert "YAML syntax error" in err and "starts a YAML comment" not in err, err


@pytest.mark.parametrize("text", ["", "# only a comment\n", "- 1\n- 2\n", "just text\n",
                                  "a: &x [*x]\n", "[" * 2000, "surface: !!python/object:os.system x\n",
                                  "views: 2020-13-45\n"])
def test_odd_documents_are_spec_errors(text: str) -> None:
    with pytest.raises(SpecError):
        parse_spec(text, file="odd.yaml", stem="odd")


def test_missing_and_unreadable_spec_file(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match="not found"):
        load_spec(tmp_path / "none.yaml")
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe\x00bad")
    with pytest.raises(SpecError, match="UTF-8"):
        load_spec(tmp_path / "bin.yaml")
    with pytest.raises(SpecError, match="directory"):
        load_spec(tmp_path)


def test_default_name_from_stem_must_be_valid(spec_dir: Path) -> None:
    f = spec_dir / "Bad Name.yaml"
    f.write_text(TINY.replace("name: tiny\n", ""))
    with pytest.raises(SpecError, match="add name:") as e:
        load_spec(f)
    assert e.value.key_path == "name"
    g = spec_dir / "good-stem.yaml"
    g.write_text(TINY.replace("name: tiny\n", ""))
    assert load_spec(g).name == "good-stem"


def test_valid_spec_resolves_defaults(spec_dir: Path) -> None:
    s = load_spec(spec_dir / "tiny.yaml")
    assert s.name == "tiny" and s.grid.w == 1.0 and s.repeat == (4, 4)
    assert s.views[0].image == spec_dir / "img.png"
    assert s.views[1].color == "#000000"
    assert s.printer.palette is None and s.outputs == ()
    assert s.render.supersample == 2 and s.render.metrics_supersample == 8
    minimal = "surface: {size_mm: [4, 4], bars: [4, 4], height_mm: [0.1, 1], base_mm: 1}\n" \
              "views: [{azimuth: -30, elevation: 90, color: '#abc'}]\n"
    m = parse_spec(minimal, stem="m")
    assert m.views[0].name == "view-0" and m.views[0].azimuth == 330.0
    assert m.views[0].color == "#aabbcc"
    assert m.outputs == ("scad", "step", "3mf", "stl", "obj", "pov")
    assert m.optimize.seed == 0 and m.optimize.effort == "normal"
    json.dumps(m.to_dict())  # JSON-able


@pytest.mark.parametrize(("az", "want"), [(0, 0.0), (360, 0.0), (-90, 270.0), (725, 5.0),
                                          (-1e-20, 0.0), (359.5, 359.5)])
def test_azimuth_normalised(az: float, want: float) -> None:
    text = TINY.replace("azimuth: 270", f"azimuth: {az}")
    m = parse_spec(text.replace("image: img.png", 'color: "#ffffff"'), stem="t")
    assert 0.0 <= m.views[0].azimuth < 360.0
    assert m.views[0].azimuth == pytest.approx(want)


def test_options_pass_through(spec_dir: Path) -> None:
    text = TINY.replace("effort: draft", "effort: best\n  solver: adam\n  heaviside: erfc\n"
                        "  k_mm: 0.05\n  coarse_to_fine: false\n  init: criss-cross\n"
                        "  segments: true")
    text = text.replace("dpi: 254", 'dpi: 254\n  palette: ["#ffffff", "#000"]\n  layer_mm: 0.1')
    (spec_dir / "o.yaml").write_text(text)
    s, targets = prepare(spec_dir / "o.yaml", {"seed": 7, "effort": None})
    problem, cfg = to_problem(s, targets)
    assert cfg.seed == 7 and cfg.effort == "best"
    assert cfg.options["solver"] == "adam" and cfg.options["k_mm"] == 0.05
    assert cfg.options["coarse_to_fine"] is False and cfg.options["segments"] is True
    assert cfg.options["init"] == "criss-cross" and cfg.options["supersample"] == 2
    assert problem.repeat == (4, 4) and problem.layer_mm == 0.1
    np.testing.assert_array_equal(problem.palette, [[1, 1, 1], [0, 0, 0]])
    assert problem.min_feature_mm == pytest.approx(0.1)
    assert problem.views[0].rgb.shape == (8, 8, 3)


def test_tiling_tuning_keys_reach_the_tiles(spec_dir: Path) -> None:
    from compiler.optimize.tiled.solve import TILE_DEFAULTS, TileOptions, tile_options

    assert set(spec_mod.TILE_TUNING) == set(TILE_DEFAULTS)
    text = TINY.replace("repeat:\n  unit: [4, 4]\n", "").replace(
        "effort: draft", "effort: draft\n  tile: [4, 4]\n  tile_sweeps: 3\n  tile_refine_phases: 0\n"
        "  tile_anneal_sweeps: 5")
    (spec_dir / "t.yaml").write_text(text)
    s, targets = prepare(spec_dir / "t.yaml", {"seed": None, "effort": None})
    _, cfg = to_problem(s, targets)
    want = {"tile_sweeps": 3, "tile_refine_phases": 0, "tile_anneal_sweeps": 5}
    assert cfg.tiling.given() == {"tile": [4, 4], **want} and not set(want) & set(cfg.options)
    _, knobs = tile_options(cfg)  # what every tile solve and the driver read
    assert knobs == TileOptions(sweeps=3, refine_phases=0, anneal_sweeps=5)
    assert s.to_dict()["optimize"]["tile_sweeps"] == 3
    # omitted keys take the tiling defaults
    (spec_dir / "d.yaml").write_text(TINY)
    _, cfg = to_problem(*prepare(spec_dir / "d.yaml", {"seed": None, "effort": None}))
    assert not set(TILE_DEFAULTS) & set(cfg.options)
    assert tile_options(cfg)[1] == TileOptions(*TILE_DEFAULTS.values())


def test_schema_matches_the_loader() -> None:
    schema = json.loads((Path(spec_mod.__file__).parent / "schema.json").read_text())
    props = schema["properties"]
    assert set(props) == set(spec_mod.TOP_KEYS)
    assert schema["additionalProperties"] is False
    for section, keys in spec_mod.SECTIONS.items():
        if section in ("",):
            continue
        node = props["views"]["items"] if section == "views[]" else props[section]
        assert set(node["properties"]) == set(keys), section
        assert node["additionalProperties"] is False, section
    assert set(props["outputs"]["items"]["enum"]) == set(spec_mod.OUTPUTS)
    assert set(props["optimize"]["properties"]["effort"]["enum"]) == set(spec_mod.EFFORTS)
    for k in spec_mod.TILE_TUNING:
        assert props["optimize"]["properties"][k]["maximum"] == spec_mod.MAX_TILE_TUNING, k


def test_reference_documents_every_key() -> None:
    doc = (Path(spec_mod.__file__).parents[2] / "docs" / "spec-reference.md").read_text()
    for section, keys in spec_mod.SECTIONS.items():
        for k in keys:
            full = k if not section else f"{section.replace('[]', '[]')}.{k}"
            assert f"`{full}`" in doc, full


# ----------------------------------------------------------------------------- images


def test_box_resample_exact_and_alpha_weighted() -> None:
    rgba = np.zeros((4, 4, 4), np.float32)
    rgba[..., 0] = 1.0  # red, opaque left half
    rgba[:, :2, 3] = 1.0
    rgba[:, 2:, :3] = (0.0, 0.0, 1.0)  # blue but fully transparent: must not leak
    rgb, alpha = box_resample(rgba, (1, 1), 1.0)
    np.testing.assert_allclose(rgb[0, 0], [1, 0, 0])
    np.testing.assert_allclose(alpha[0, 0], 0.5)
    rgb, alpha = box_resample(rgba, (2, 2), 1.0)
    np.testing.assert_allclose(alpha, [[1, 0], [1, 0]])


def test_centre_crop_to_aspect() -> None:
    # 2:1 image, square footprint: only the middle half counts
    rgba = np.ones((10, 20, 4), np.float32)
    rgba[:, :5, :3] = 0.0
    rgba[:, 15:, :3] = 0.0
    rgb, alpha = box_resample(rgba, (3, 3), 1.0)
    np.testing.assert_allclose(rgb, 1.0)
    np.testing.assert_allclose(alpha, 1.0)
    # fractional crop edges are area-weighted exactly
    rgb, _ = box_resample(rgba, (1, 1), 1.5)  # width 15 of 20: 2.5 black px each side
    np.testing.assert_allclose(rgb[0, 0, 0], 10 / 15)


def test_targets_on_view_grid(spec_dir: Path) -> None:
    text = TINY.replace("image: img.png", "image: img.png\n    resolution: [16, 12]")
    (spec_dir / "r.yaml").write_text(text)
    s = load_spec(spec_dir / "r.yaml")
    t = load_targets(s)
    assert t[0].rgb.shape == (12, 16, 3) and t[0].alpha.shape == (12, 16)
    assert t[0].alpha[0, 0] == 0.0 and t[0].alpha[-1, -1] == 1.0  # transparent corner
    assert t[1].rgb.shape == (8, 8, 3) and np.all(t[1].rgb == 0) and np.all(t[1].alpha == 1)
    assert t[0].rgb.dtype == np.float64 and 0 <= t[0].rgb.min() <= t[0].rgb.max() <= 1


# ----------------------------------------------------------------------------- fuzzing

_LINES = TINY.splitlines(keepends=True)


@st.composite
def mutated(draw: st.DrawFn) -> str:
    text = TINY
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["char", "delete", "insert", "line-drop", "line-dup",
                                     "swap", "token"]))
        pos = draw(st.integers(0, max(len(text) - 1, 0)))
        if kind == "char" and text:
            text = text[:pos] + draw(st.characters(codec="utf-8")) + text[pos + 1:]
        elif kind == "delete":
            text = text[:pos] + text[pos + draw(st.integers(1, 12)):]
        elif kind == "insert":
            text = text[:pos] + draw(st.sampled_from(
                [":", "-", "[", "]", "{", "}", "#", "\n", "  ", "&a ", "*a", "!!", "'", '"',
                 "0", "-1", "1e999", ".inf", "null", "~", "\t", "? ", "|", ">"])) + text[pos:]
        else:
            lines = text.splitlines(keepends=True) or [""]
            i = draw(st.integers(0, len(lines) - 1))
            if kind == "line-drop":
                del lines[i]
            elif kind == "line-dup":
                lines.insert(i, lines[i])
            elif kind == "swap":
                j = draw(st.integers(0, len(lines) - 1))
                lines[i], lines[j] = lines[j], lines[i]
            else:
                lines[i] = lines[i].replace(draw(st.sampled_from(["45", "8", "[", "0.2", "img"])),
                                            draw(st.sampled_from(["", "x", "[[", "-5", "999999",
                                                                  "{}", "clear"])), 1)
            text = "".join(lines)
    return text


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                    HealthCheck.function_scoped_fixture])
@given(text=mutated())
def test_fuzzed_specs_never_traceback(spec_dir: Path, text: str) -> None:
    f = spec_dir / "fuzz.yaml"
    f.write_text(text, encoding="utf-8")
    try:
        s, targets = prepare(f)
    except SpecError as e:
        assert str(e).startswith(str(f)) and "\n" not in str(e).strip()
        return
    to_problem(s, targets)


_NUM = st.one_of(st.integers(-5, 2000), st.floats(allow_nan=True, allow_infinity=True),
                 st.sampled_from(["1e-3", ".inf", "-.nan", "0x10", "1_000", "'3'", "true",
                                  "null", "[1]", "{a: 1}"]))


@st.composite
def valued(draw: st.DrawFn) -> str:
    """Structurally valid specs with random values in every numeric slot."""
    def v() -> str:
        x = draw(_NUM)
        return x if isinstance(x, str) else repr(x).replace("inf", ".inf").replace("nan", ".nan")

    return (f"surface:\n  size_mm: [{v()}, {v()}]\n  bars: [{v()}, {v()}]\n"
            f"  height_mm: [{v()}, {v()}]\n  base_mm: {v()}\n"
            f"printer: {{dpi: {v()}, layer_mm: {v()}}}\n"
            f"views:\n  - {{azimuth: {v()}, elevation: {v()}, image: img.png, weight: {v()},"
            f" resolution: [{v()}, {v()}], min_psnr: {v()}}}\n"
            f"repeat: {{unit: [{v()}, {v()}]}}\n"
            f"optimize: {{seed: {v()}, time_limit_s: {v()}, k_mm: {v()}}}\n"
            f"render: {{supersample: {v()}, metrics_supersample: {v()}}}\n")


@settings(max_examples=300, deadline=None, suppress_health_check=[
    HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(text=valued())
def test_fuzzed_values_never_traceback(spec_dir: Path, text: str) -> None:
    f = spec_dir / "values.yaml"
    f.write_text(text, encoding="utf-8")
    try:
        s, targets = prepare(f)
    except SpecError as e:
        assert e.file == str(f) and e.key_path and e.line is not None, str(e)
        return
    problem, _ = to_problem(s, targets)
    g = problem.grid
    assert g.nx % (problem.repeat or (1, 1))[0] == 0 and 0 < problem.h_min < problem.h_max
    assert 0 < problem.views[0].elevation <= 90 and 0 <= problem.views[0].azimuth < 360


@pytest.mark.parametrize(("bars", "given", "want"), [
    (4, None, 600.0), (256, None, 600.0), (512, None, 2400.0), (1200, None, 13183.59375),
    (512, 90, 90.0), (4, 1e5, 1e5)])
def test_default_time_limit_grows_with_the_grid(bars: int, given, want: float) -> None:
    """time_limit_s is a safety cap: when the spec gives none it is 600 s per 256 x 256 bars
    (at least 600 s), so a large tiled build is not cut short by default."""
    text = (f"surface: {{size_mm: [{bars}, {bars}], bars: [{bars}, {bars}], "
            f"height_mm: [0.1, 1], base_mm: 1}}\n"
            "views: [{azimuth: 0, elevation: 45, color: '#abc'}]\n"
            "render: {metrics_supersample: 2}\n")  # 1200^2 x 4^2 rays: above limits.render_rays
    if given is not None:
        text += f"optimize: {{time_limit_s: {given}, effort: draft}}\n"
    elif bars == 512:
        text += "optimize: {effort: draft}\n"  # an optimize section without the key
    s = parse_spec(text, stem="t")
    assert s.optimize.time_limit_s == pytest.approx(want)
    _, cfg = to_problem(s, ())  # what the optimiser gets
    assert cfg.time_limit_s == pytest.approx(want)


@pytest.mark.parametrize(("text", "want"), [
    ("", (5.0, 350.0, "overcast")),
    ("viewing: {cone_deg: 0, distance_mm: inf, light: none}\n", (0.0, float("inf"), "none")),
    ("viewing: {distance_mm: .inf}\n", (5.0, float("inf"), "overcast")),
    ("viewing: {cone_deg: 2.5, distance_mm: 600}\n", (2.5, 600.0, "overcast")),
])
def test_viewing_defaults_and_values(spec_dir: Path, text: str, want: tuple) -> None:
    (spec_dir / "v.yaml").write_text(TINY + text)
    v = load_spec(spec_dir / "v.yaml").viewing
    assert (v.cone_deg, v.distance_mm, v.light) == want
    assert v.ideal == (want == (0.0, float("inf"), "none"))


# ----------------------------------------------------------------------------- trust boundary


def test_spec_cannot_raise_its_ray_limit(spec_dir: Path, capsys) -> None:
    """Issue 25 item 6: an 8 x 8 spec asking limits.ray_cells 2^40 (3.7 GB reached before)
    is refused, naming the key and --limits; the same limit from --limits FILE is accepted."""
    f = spec_dir / "raise.yaml"
    f.write_text(TINY + f"limits: {{ray_cells: {2**40}}}\n")
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {f}:24:21: limits.ray_cells: "), err
    assert "--limits FILE" in err and len(err.splitlines()) == 1, err
    lim = spec_dir / "limits.yaml"
    lim.write_text(f"ray_cells: {2**40}\n")
    assert main(["check", "--limits", str(lim), str(f)]) == 0, capsys.readouterr().err
    lim.write_text('{"ray_cells": 4096}\n')  # JSON too; now the spec asks more than the file allows
    assert main(["check", "--limits", str(lim), str(f)]) == 2
    assert "(4096)" in capsys.readouterr().err


def test_spec_cannot_allow_itself_outside(spec_dir: Path, tmp_path: Path, capsys) -> None:
    """allow_outside: true in a spec is refused without --allow-outside, accepted with it."""
    import shutil

    shutil.copy(spec_dir / "img.png", tmp_path / "far.png")
    f = spec_dir / "outside.yaml"
    f.write_text(TINY.replace("image: img.png", f"image: {tmp_path / 'far.png'}") + "allow_outside: true\n")
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {f}:24:16: allow_outside: ") and "--allow-outside" in err, err
    assert main(["check", "--allow-outside", str(f)]) == 0, capsys.readouterr().err
    # a spec's allow_outside: false lowers the flag
    f.write_text(f.read_text().replace("allow_outside: true", "allow_outside: false"))
    assert main(["check", "--allow-outside", str(f)]) == 2
    assert "outside the spec's folder" in capsys.readouterr().err


def test_a_lowered_limit_holds(spec_dir: Path, capsys) -> None:
    """A spec (or --limits FILE) may lower any limit, and the lowered one is enforced."""
    f = spec_dir / "low.yaml"
    f.write_text(TINY + "limits: {ray_cells: 10}\n")
    assert main(["check", str(f)]) == 2
    assert "more than limits.ray_cells = 10" in capsys.readouterr().err
    f.write_text(TINY + "limits: {name_chars: 3}\n")
    assert main(["check", str(f)]) == 2
    assert "more than limits.name_chars = 3" in capsys.readouterr().err
    f.write_text(TINY + "limits: {ray_cells: 2000000}\n")
    assert main(["check", str(f)]) == 0, capsys.readouterr().err
    lim = spec_dir / "limits.yaml"
    lim.write_text("ray_cells: 10\n")
    f.write_text(TINY)
    assert main(["check", "--limits", str(lim), str(f)]) == 2
    assert "more than limits.ray_cells = 10" in capsys.readouterr().err


@pytest.mark.parametrize(("text", "fragment"), [("ray_cells: [1]\n", "single value"),
                                                ("rays: 5\n", "unknown key"), ("", "empty limits file")])
def test_bad_limits_file_is_exit_2(spec_dir: Path, capsys, text: str, fragment: str) -> None:
    lim = spec_dir / "limits.yaml"
    lim.write_text(text)
    assert main(["check", "--limits", str(lim), str(spec_dir / "tiny.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {lim}:") and fragment in err and len(err.splitlines()) == 1, err
