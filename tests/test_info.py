"""``compiler info``: a design.json that parses but is wrong is exit status 2 naming the key
path, never a traceback (issue 18, finding 1); the schema it is checked against ships as
compiler/spec/design_schema.json.  A table of broken files, one defect each, and hypothesis
mutations of a real design.json.  No references to regenerate: the good design is built by
the fixture (TEST DOUBLE optimiser, see conftest.fake_backends).
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from compiler.__main__ import main
from compiler.errors import SpecError
from compiler.model.design import Design
from compiler.spec.designcheck import read_design, schema


@pytest.fixture(scope="module")
def good() -> dict:
    """A real design.json (``good_design``)."""
    return good_design()


def good_design() -> dict:
    """A real design.json (8 x 8 bars, two views, segments, full colour)."""
    import numpy as np

    from compiler.model.design import Segment
    from compiler.model.geometry import FACE_PX, Grid
    from compiler.model.problem import View

    g = Grid(8, 8, 8, 8, 1.0)
    rng = np.random.default_rng(0)
    d = Design("tiny", g, rng.uniform(0.2, 2.0, g.shape), rng.random((*g.shape, 3)),
               views=(View("front", 270.0, 45.0, 1.0), View("back", 90.0, 45.0, 1.0)),
               segments=(Segment(1, 2, FACE_PX, 0.0, 0.1, (1.0, 0.0, 0.0)),),
               metrics={"views": {"front": {"psnr_exact": 20.5}, "back": {"psnr_exact": 18.0}}})
    return json.loads(d.quantized(0.2, 2.0).to_json())


def _folder(tmp_path: Path, data) -> Path:
    d = tmp_path / "design"
    d.mkdir(exist_ok=True)
    text = data if isinstance(data, str) else json.dumps(data)
    (d / "design.json").write_text(text, encoding="utf-8")
    return d


def _set(data: dict, path: str, value) -> dict:
    """A copy of data with the value at a dotted path (with [i]) replaced; value DELETE removes."""
    out = copy.deepcopy(data)
    parts = path.replace("]", "").replace("[", ".").split(".")
    node = out
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node[p]
    last = parts[-1]
    key = int(last) if isinstance(node, list) else last
    if value is DELETE:
        del node[key]
    else:
        node[key] = value
    return out


DELETE = object()

# (id, path, new value, key path in the message, fragment)
BROKEN = [
    ("views-number", "views", 5, "views", "must be an array"),
    ("no-name", "name", DELETE, "name", "missing"),
    ("string-heights", "heights_mm[0][3]", "1.5", "heights_mm[0][3]", "must be a number"),
    ("bars-one", "bars", [8], "bars", "must have 2 items"),
    ("name-escapes", "name", "../x", "name", "must match"),
    ("name-control", "name", "a\x1b[2Jb", "name", "must match"),
    ("ragged-heights", "heights_mm[2]", [1.0, 1.0], "heights_mm[2]", "expected 8"),
    ("rows-missing", "heights_mm", [[1.0] * 8] * 7, "heights_mm", "expected 8"),
    ("negative-height", "heights_mm[1][1]", -1.0, "heights_mm[1][1]", "> 0"),
    ("colour-range", "colors[0][0]", [2.0, 0.0, 0.0], "colors[0][0][0]", "must be in [0, 1]"),
    ("colour-short", "colors[0][1]", [0.5], "colors[0][1]", "must have 3 items"),
    ("view-name-int", "views[0].name", 7, "views[0].name", "must be a string"),
    ("elevation-text", "views[1].elevation", "high", "views[1].elevation", "must be a number"),
    ("segment-outside", "segments[0].bar", [99, 0], "segments[0].bar", "outside the 8 x 8 grid"),
    ("segment-face", "segments[0].face", "top", "segments[0].face", "must be one of"),
    ("segment-z", "segments[0].z_mm", [0.5, 0.1], "segments[0].z_mm", "z0 < z1"),
    ("metrics-views-list", "metrics.views", [1], "metrics.views", "must be an object"),
    ("psnr-text", "metrics.views.front.psnr_exact", "x", "metrics.views.front.psnr_exact", "number"),
    ("palette-bad", "palette", ["red"], "palette", "must match"),
    ("palette-index-range", "palette_index", [[3] * 8] * 8, "palette_index", "palette has 0"),
    ("format", "format", "other/2", "format", "parallax-design/1"),
    ("seed-float", "seed", 1.5, "seed", "must be an integer"),
    ("huge-int", "base_mm", 10**400, "base_mm", "finite"),
    ("bool-number", "bar_width_mm", True, "bar_width_mm", "must be a number"),
    ("dup-view", "views[1].name", "front", "views[1].name", "duplicate"),
    ("versions-nested", "versions", {"numpy": {"x": 1}}, "versions.numpy", "must be a string"),
]


@pytest.mark.parametrize(("case", "path", "value", "key", "fragment"), BROKEN,
                         ids=[b[0] for b in BROKEN])
def test_broken_design_json_exit_2(tmp_path: Path, capsys, good: dict, case: str, path: str,
                                   value, key: str, fragment: str) -> None:
    d = _folder(tmp_path, _set(good, path, value))
    assert main(["info", str(d)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert f"design.json: {key}: " in err, err
    assert fragment in err and err.endswith("(design.json is written by build; rebuild it)"), err
    assert "\x1b" not in err


@pytest.mark.parametrize(("case", "text", "fragment"), [
    ("deep", "[" * 100_000 + "]" * 100_000, "nested too deeply"),
    ("not-json", "{\"a\": ", "not JSON"),
    ("nan", '{"a": NaN}', "not a JSON number"),
    ("list", "[]", "must be an object"),
    ("empty", "", "not JSON"),
    ("latin1", "\udcff", "not"),
])
def test_unreadable_design_json_exit_2(tmp_path: Path, capsys, case: str, text: str,
                                       fragment: str) -> None:
    d = tmp_path / "design"
    d.mkdir()
    raw = b"\xff{" if case == "latin1" else text.encode()
    (d / "design.json").write_bytes(raw)
    assert main(["info", str(d)]) == 2
    err = capsys.readouterr().err.strip()
    assert fragment in err and len(err.splitlines()) == 1 and "Traceback" not in err, err


def test_not_a_design_folder(tmp_path: Path, capsys) -> None:
    assert main(["info", str(tmp_path)]) == 2
    assert "no design.json" in capsys.readouterr().err
    assert main(["info", str(tmp_path / "missing")]) == 2
    assert "not a folder" in capsys.readouterr().err
    (tmp_path / "design.json").mkdir()
    assert main(["info", str(tmp_path)]) == 2


def test_size_cap(tmp_path: Path, capsys, good: dict) -> None:
    d = _folder(tmp_path, json.dumps(good) + " " * (1 << 20))
    assert main(["info", str(d), "--max-mb", "1"]) == 2
    assert "larger than 1048576 bytes" in capsys.readouterr().err
    assert main(["info", str(d), "--max-mb", "2"]) == 0


def test_good_design_summary(tmp_path: Path, capsys, good: dict) -> None:
    d = _folder(tmp_path, good)
    (d / "renders").mkdir()
    (d / "renders" / "front\x1b[2J.png").write_text("x")
    assert main(["info", str(d)]) == 0
    out = capsys.readouterr().out
    assert "tiny: 8x8 bars of 1 mm on a 8 x 8 mm plate" in out and "psnr_exact 20.50 dB" in out
    assert "\x1b" not in out and "front\\x1b[2J.png" in out
    data = read_design(d)
    assert data["name"] == "tiny"


def test_schema_knows_every_field_design_writes(good: dict) -> None:
    props = schema()["properties"]
    assert set(good) <= set(props), set(good) - set(props)
    assert set(schema()["required"]) <= set(good)


# ----------------------------------------------------------------------------- fuzzing

_JSON = st.recursive(st.none() | st.booleans() | st.integers(-10**20, 10**20)
                     | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=8),
                     lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=6),
                                                                              kids, max_size=4),
                     max_leaves=12)


def _paths(data, prefix: str = "") -> list[str]:
    out = []
    if isinstance(data, dict):
        for k, v in data.items():
            p = f"{prefix}.{k}" if prefix else k
            out.append(p)
            out += _paths(v, p)[:20]
    elif isinstance(data, list):
        for i, v in enumerate(data[:3]):
            p = f"{prefix}[{i}]"
            out.append(p)
            out += _paths(v, p)[:20]
    return out


@st.composite
def mutated_design(draw: st.DrawFn, good: dict) -> str:
    data = copy.deepcopy(good)
    paths = _paths(data)
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["replace", "delete", "text"]))
        path = draw(st.sampled_from(paths))
        try:
            data = _set(data, path, DELETE if kind == "delete" else draw(_JSON))
        except (KeyError, IndexError, TypeError, ValueError):  # an earlier mutation moved it
            continue
    text = json.dumps(data)
    if draw(st.booleans()):
        pos = draw(st.integers(0, len(text)))
        text = text[:pos] + draw(st.sampled_from(["[", "{", "]", ",", "\"", "1e999", "-", "\\u"]))\
            + text[pos:]
    return text


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                    HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzzed_design_json_never_traceback(tmp_path: Path, good: dict, data: st.DataObject) -> None:
    text = data.draw(mutated_design(good))
    d = _folder(tmp_path, text)
    try:
        got = read_design(d)
    except SpecError as e:
        assert e.file is not None and "\n" not in str(e)
        return
    from compiler.spec.designcheck import summary

    assert summary(got, d)[0].startswith(got["name"])


@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_design_json_not_a_regular_file_does_not_block(tmp_path: Path, kind: str) -> None:
    """Issue 25, item 8: a FIFO (open would wait for a writer forever) or a device as
    design.json is exit 2 at once, one line; run in a subprocess so that a hang fails the
    test (timeout) instead of stopping the suite."""
    import os
    import subprocess

    from conftest import run_cli

    d = tmp_path / "design"
    d.mkdir()
    if kind == "fifo":
        os.mkfifo(d / "design.json")
    else:
        (d / "design.json").symlink_to("/dev/zero")
    try:
        r = run_cli("info", str(d), timeout=30)
    except subprocess.TimeoutExpired:
        pytest.fail(f"info blocked on a {kind} design.json")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "design.json" in r.stderr and "not a regular file" in r.stderr and "Traceback" not in r.stderr
