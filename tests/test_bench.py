"""bench/bench_build.py, the end-to-end build benchmark: its per-stage driver, its section of
bench/results.md and its specs.

- the ``--child`` driver builds a tiny spec through the CLI's entry point and records every
  stage of ``compiler.build.pipeline.STAGES`` (wall, CPU, peak resident set) and timings.json;
- the markdown section replaces an earlier one and keeps the renderer tables before it, and
  marks the issue's targets met / MISSED;
- the four-view photo specs of bench/specs/ load (images, views, default outputs).
No reference files.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import bench_build  # noqa: E402

TINY = """\
name: benchtiny
surface: {size_mm: [8, 8], bars: [4, 4], height_mm: [0.3, 2.0], base_mm: 1.0}
views:
  - {name: a, azimuth: 0, elevation: 45, image: IMAGE}
optimize: {seed: 0, effort: draft}
outputs: [scad]
allow_outside: true
"""


def test_child_records_every_stage(tmp_path: Path) -> None:
    from compiler.build import pipeline
    spec = tmp_path / "benchtiny.yaml"
    spec.write_text(TINY.replace("IMAGE", str(ROOT / "specs/images/sun.png")))
    result = tmp_path / "result.json"
    assert bench_build.child(str(spec), str(tmp_path / "out"), str(result)) == 0
    rec = json.loads(result.read_text())
    assert rec["rc"] == 0
    assert list(rec["stages"]) == [s.name for s in pipeline.STAGES]
    for name, st in rec["stages"].items():
        assert st["wall_s"] >= 0 and st["cpu_s"] >= 0, name
        assert st["peak_rss_mb"] > 10, name
    assert set(rec["timings_json"]["stages_s"]) <= {s.name for s in pipeline.STAGES}
    assert rec["timings_json"]["memory"]["peak_rss_mb"] > 0


def _record(name: str, wall: float, peak: float) -> dict:
    stages = {s: {"wall_s": wall / 10, "cpu_s": wall / 10, "children_cpu_s": 0.0,
                  "peak_rss_mb": peak, "povray_peak_rss_mb": 0.0}
              for s in ("load spec", *bench_build.COLUMNS, "publish")}
    return {"impl": "build", "name": name, "rc": 0, "bars": "64 x 64", "views": 4,
            "wall_s": wall, "stages": stages, "peak_rss_mb": peak, "povray_peak_rss_mb": 50.0,
            "peak_with_povray_mb": peak + 100, "load_start": 1.0, "load_end": 2.0,
            "out_bytes": 2**20}


def test_section_replaces_the_last_one_and_keeps_the_renderer_tables(tmp_path: Path) -> None:
    meta = {"machine": "x86_64", "cores": 2, "python": "3.11", "wall_s": 100.0,
            "warmup_s": 3.0, "load_start": 1.5, "load_end": 2.5}
    md = tmp_path / "results.md"
    md.write_text("# Smooth renderer benchmark\n\n| grid |\n|---|\n| 32 |\n")
    bench_build.write_section(md, bench_build.markdown([_record("photo4-64", 50.0, 800.0)], meta))
    bench_build.write_section(md, bench_build.markdown(
        [_record("photo4-64", 70.0, 600.0), _record("photo4-128", 200.0, 2500.0)], meta))
    text = md.read_text()
    assert text.startswith("# Smooth renderer benchmark\n\n| grid |\n|---|\n| 32 |\n\n## End")
    assert text.count(bench_build.SECTION) == 1
    assert "load average 1.50 at the start and 2.50 at the end" in text
    assert "- photo4-64 (64 x 64 bars" in text and "70.0 s wall (target < 60 s: MISSED" in text
    # issue 24's targets: photo4-64 < 800 MB, photo4-128 < 1.5 GB (bench_build.TARGETS)
    assert "700 MB with POV-Ray (target < 800 MB: met)" in text
    assert "2600 MB with POV-Ray (target < 1500 MB: MISSED)" in text


@pytest.mark.parametrize("n", [64, 128])
def test_bench_specs_load(n: int) -> None:
    from compiler.build.pipeline import prepare
    from compiler.spec.trust import granted

    with granted(allow_outside=True):  # as bench_build.py runs them (--allow-outside)
        spec, targets = prepare(ROOT / f"bench/specs/photo4-{n}.yaml")
    assert spec.name == f"photo4-{n}" and (spec.grid.nx, spec.grid.ny) == (n, n)
    assert [v.azimuth for v in spec.views] == [0, 90, 180, 270]
    assert {v.elevation for v in spec.views} == {40}
    assert "step" in spec.outputs and "pov" in spec.outputs
    assert len(targets) == 4
