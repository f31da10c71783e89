"""Tiled optimisation wired through the spec and the command line: `optimize.tile` builds a
design through compiler.optimize.tiled.driver (in-process with `workers: 0`), checkpoints are removed after
publishing, and tiling keys are validated like every other key.  No references."""

from __future__ import annotations

import json
import types
from pathlib import Path

import pytest
from conftest import TINY, run_cli, write_images

TILED = (TINY.replace("size_mm: [8, 8]", "size_mm: [16, 16]")
         .replace("bars: [8, 8]", "bars: [16, 16]")
         .replace("repeat:\n  unit: [4, 4]\n", "")
         .replace("effort: draft", "effort: draft\n  tile: [8, 8]\n  workers: 0"))


def _spec(tmp_path: Path, text: str) -> Path:
    write_images(tmp_path)
    f = tmp_path / "tiled.yaml"
    f.write_text(text)
    return f


def test_tiled_spec_builds_and_cleans_its_checkpoints(tmp_path):
    spec = _spec(tmp_path, TILED)
    out = tmp_path / "out"
    r = run_cli("build", str(spec), "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    design = json.loads((out / "tiny" / "design.json").read_text())
    assert len(design["heights_mm"]) == 16 and len(design["heights_mm"][0]) == 16
    assert design["spec"]["optimize"]["tile"] == [8, 8]
    assert not (out / ".ckpt-tiny").exists()
    metrics = json.loads((out / "tiny" / "metrics.json").read_text())
    assert all(v["mse_ideal"] < 0.25 for v in metrics["views"].values())


@pytest.mark.parametrize(("patch", "key", "needle"), [
    ("tile: [8, 8]", "optimize.tile", "tile: [2, 8]"),
    ("workers: 0", "optimize.workers", "workers: -1"),
    ("workers: 0", "optimize.scheduler", "scheduler: \"http://x\""),
])
def test_bad_tiling_keys_are_spec_errors(tmp_path, patch, key, needle):
    spec = _spec(tmp_path, TILED.replace(patch, needle))
    r = run_cli("build", str(spec), "--out", str(tmp_path / "out"))
    assert r.returncode == 2
    assert key in r.stderr and "tiled.yaml:" in r.stderr
    assert not (tmp_path / "out").exists()


def test_bad_scheduler_flag_exits_2(tmp_path):
    spec = _spec(tmp_path, TILED)
    r = run_cli("build", str(spec), "--out", str(tmp_path / "out"), "--scheduler", "localhost")
    assert r.returncode == 2 and "scheduler" in r.stderr


def test_tiled_builds_are_byte_reproducible_and_resume_from_checkpoints(tmp_path, monkeypatch):
    """Issue 25 item 5: a tiled spec built twice, and once resumed from its first build's tile
    checkpoints, gives the same bytes in every output but timings.json (wall times and cache
    state go there, not into design.json, metrics.json or report.html)."""
    import shutil

    from conftest import tree_hashes

    from compiler.build import pipeline, stages

    spec = _spec(tmp_path, TILED)
    kept = types.SimpleNamespace(rmtree=lambda p, **kw: None if ".ckpt-" in str(p) else shutil.rmtree(p, **kw))
    monkeypatch.setattr(stages, "shutil", kept)  # the first build leaves its checkpoints behind
    pipeline.compile_spec(spec, tmp_path / "a")
    first = tree_hashes(tmp_path / "a" / "tiny", skip=("timings.json",))
    assert (tmp_path / "a" / ".ckpt-tiny").is_dir() and any((tmp_path / "a" / ".ckpt-tiny").rglob("*.npz"))
    monkeypatch.setattr(stages, "shutil", shutil)
    resumed = pipeline.compile_spec(spec, tmp_path / "a")  # every free tile comes from a checkpoint
    timings = json.loads((tmp_path / "a" / "tiny" / "timings.json").read_text())
    pipeline.compile_spec(spec, tmp_path / "b")
    assert first == tree_hashes(tmp_path / "b" / "tiny", skip=("timings.json",))
    assert first == tree_hashes(tmp_path / "a" / "tiny", skip=("timings.json",))
    assert not {"cached", "free_s", "wall_s"} & set(resumed.metrics["optimizer"])
    assert timings["details_s"]["optimizer cached_tiles"] > 0  # the resumed build's cache state is kept here


#: 32 x 32 bars, the spec's default viewing model (the person of ../shared/viewing.md)
AGREE = (TINY.replace("size_mm: [8, 8]", "size_mm: [16, 16]")
         .replace("bars: [8, 8]", "bars: [32, 32]")
         .replace("repeat:\n  unit: [4, 4]\n", ""))
#: how far (dB) a tiled build's figure may fall below the untiled build's, per figure: a tile
#: sees its halo pinned or free, not the whole plate, and is optimised from its own seed
AGREE_DB = {"ideal": 1.0, "cone": 1.0, "persp": 1.0, "lit": 1.0}


def test_tiled_build_agrees_with_untiled_in_every_figure(tmp_path):
    """A 32 x 32 spec built in 16 x 16 tiles is within AGREE_DB of its untiled build in each
    figure of viewing.md (ideal, cone, persp, lit), and its metrics.json says that the tiles
    were optimised for the viewing model.  Measured (PSNR dB, ideal / cone / persp / lit):
    untiled 19.12 / 16.76 / 19.30 / 16.56, tiled 20.49 / 17.62 / 20.63 / 16.78 (15.71 in lit
    with side segments fitted for the ideal viewer); tiles designed for the ideal viewer
    (before issue 24) gave lit 15.20, 1.36 dB below: this test fails."""
    from compiler.build import pipeline
    from compiler.build.metrics import psnr

    untiled = pipeline.compile_spec(_spec(tmp_path, AGREE), tmp_path / "u").metrics
    tiled_text = AGREE.replace("effort: draft", "effort: draft\n  tile: [16, 16]\n  workers: 0")
    tiled = pipeline.compile_spec(_spec(tmp_path, tiled_text), tmp_path / "t").metrics
    assert tiled["optimizer"]["tiled"] and "tiled" not in untiled["optimizer"]
    assert tiled["optimizer"]["viewing"] == {k: v for k, v in tiled["viewing"].items()
                                             if k in tiled["optimizer"]["viewing"]}
    assert tiled["optimizer"]["viewing"]["cone_deg"] > 0 and tiled["optimizer"]["viewing"]["light"] == "overcast"
    assert not any("ideal viewer" in n for n in tiled.get("notes", []))
    got = {f: (psnr(tiled["mse"][f]), psnr(untiled["mse"][f])) for f in AGREE_DB}
    for f, (t, u) in got.items():
        assert t >= u - AGREE_DB[f], (f, got)
