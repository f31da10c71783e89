"""The generated tables (tools/docs_tables.py, ``make docs``) are what is committed.

README.md's "Measured" table and docs/viewing.md's example table are generated from the
committed summary docs/data/examples.json (which ``make docs`` writes from out/*/metrics.json);
these tests regenerate them from that file, never from out/, and compare with the text between
the marker comments.  Negative controls: a changed figure in the summary, or a hand edit of
the table, is caught; collecting from a build folder replaces only the examples built there.
"""

from __future__ import annotations

import copy
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

import docs_tables as dt  # noqa: E402


@pytest.fixture(scope="module")
def data() -> dict:
    return json.loads(dt.DATA.read_text())


@pytest.mark.parametrize("name", sorted(dt.TARGETS))
def test_committed_table_is_the_generated_one(name: str, data: dict) -> None:
    committed = dt.committed_block(dt.TARGETS[name].read_text(), name)
    assert committed == dt.TABLES[name](data), f"run `make docs`: {dt.TARGETS[name].name}'s {name} table"


def test_every_example_spec_is_in_the_summary(data: dict) -> None:
    assert set(data["examples"]) == set(dt.example_names())


def test_a_change_is_caught(data: dict) -> None:
    changed = copy.deepcopy(data)
    first = next(iter(changed["examples"].values()))
    next(iter(first["views"].values()))["ideal"] += 0.5
    for name in dt.TARGETS:
        assert dt.committed_block(dt.TARGETS[name].read_text(), name) != dt.TABLES[name](changed)
    text = dt.TARGETS["measured"].read_text()
    edited = text.replace(" s |", " s (typed) |", 1)
    assert dt.committed_block(edited, "measured") != dt.measured_table(data)
    # and writing the block back restores the generated table
    assert dt.committed_block(dt.replace_block(edited, "measured", dt.measured_table(data)), "measured") \
        == dt.measured_table(data)


def test_collect_reads_metrics_and_keeps_the_rest(tmp_path: Path, data: dict) -> None:
    """A build folder's metrics.json / timings.json replace that example's entry (viewcheck kept
    when the folder has none); examples not built stay as they were."""
    name = "paper-bw"
    folder = tmp_path / name
    folder.mkdir()
    views = {"sun": {"psnr_ideal": 21.234, "psnr_cone": 19.0, "psnr_cone_worst": 17.0, "psnr_persp": 21.0,
                     "psnr_lit": 18.0, "psnr_floor_ideal": 11.3, "psnr_floor_lit": 11.31}}
    (folder / "metrics.json").write_text(json.dumps({"views": views}))
    (folder / "timings.json").write_text(json.dumps({"total_s": 12.345}))
    got = dt.collect(tmp_path, data, dt.example_names())
    entry = got["examples"][name]
    assert entry["build_s"] == 12.35 and entry["views"]["sun"]["ideal"] == 21.23
    assert entry["viewcheck"] == data["examples"][name]["viewcheck"]
    others = {k: v for k, v in got["examples"].items() if k != name}
    assert others == {k: v for k, v in data["examples"].items() if k != name}
    assert "| paper-bw | sun | 21.2 | 19.0 (17.0) | 21.0 | 18.0 | 11.3 / 11.3 | 12 s |" in dt.measured_table(got)


def test_distinct_is_collected_and_noted(tmp_path: Path, data: dict) -> None:
    """viewing.md section 5: a metrics.json with "distinct" (and a viewcheck.json with its
    "looks like") gives each view's looks_like and a note under both tables; entries without it
    (the committed data, older builds) give no note, so their tables are unchanged."""
    import copy

    data = copy.deepcopy(data)  # the committed data as older builds wrote it: no looks_like
    for entry in data["examples"].values():
        for part in (entry.get("views") or {}, entry.get("viewcheck") or {}):
            for v in part.values():
                if isinstance(v, dict):
                    v.pop("looks_like", None)
    assert "distinct" not in dt.measured_table(data).lower()  # negative control: no field, no note
    name = "two-photos"
    folder = tmp_path / name
    folder.mkdir()
    figs = {"psnr_ideal": 21.0, "psnr_cone": 19.0, "psnr_cone_worst": 17.0, "psnr_persp": 21.0,
            "psnr_lit": 18.0, "psnr_floor_ideal": 11.3, "psnr_floor_lit": 11.3}

    def like(ideal: str, lit: str) -> dict:
        return {f: {"looks_like": o, "distinct": False, "by": "correlation", "scores": {}}
                for f, o in (("ideal", ideal), ("lit", lit))}
    views = {"a": {**figs, "distinct": like("a", "b")}, "b": {**figs, "distinct": like("b", "b")}}
    (folder / "metrics.json").write_text(json.dumps({"views": views}))
    rows = [{"view": v, **{f"{f}_psnr": 20.0 for f in dt.FIGURES}, "distinct_ideal": v, "distinct_lit": v}
            for v in ("a", "b")]
    (folder / "viewcheck.json").write_text(json.dumps(rows))
    got = dt.collect(tmp_path, data, dt.example_names())
    assert got["examples"][name]["views"]["a"]["looks_like"] == {"ideal": "a", "lit": "b"}
    assert got["examples"][name]["viewcheck"]["a"]["looks_like"] == {"ideal": "a", "lit": "a"}
    assert dt.measured_table(got).endswith(
        "Not distinct (viewing.md section 5; 1 of 4 ideal and lit renders look more like another view's target "
        "than their own): two-photos a lit looks like b.")
    assert dt.viewcheck_table(got).endswith(
        "ours and viewcheck's: the same in 3 of 4 renders; differ (ours / viewcheck): two-photos a lit: b / a.")
    got["examples"][name]["views"]["a"]["looks_like"]["lit"] = "a"
    assert dt.measured_table(got).endswith("all 4 ideal and lit renders measured look most like their own view.")
