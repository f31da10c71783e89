"""Command line and pipeline: exit statuses, the output folder, atomic publishing, depfiles.

Fast tests use ``outputs: []`` with the real optimiser on an 8 x 8 grid, or the stage TEST
DOUBLES of conftest.fake_backends (named in each test).  Tests marked slow run real builds:
a build killed with SIGKILL mid-way, and byte determinism of every output file.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, TINY, run_cli, tree_hashes

from compiler import __version__
from compiler.__main__ import main
from compiler.build import pipeline, stages
from compiler.model.design import Design


def _build(spec: Path, out: Path, *extra: str) -> int:
    return main(["build", str(spec), "--out", str(out), "-q", *extra])


def test_version_and_help() -> None:
    r = run_cli("--version")
    assert r.returncode == 0 and __version__ in r.stdout
    r = run_cli("--help")
    assert r.returncode == 0 and "build" in r.stdout and "check" in r.stdout
    r = run_cli("build", "--help")
    assert r.returncode == 0 and "--depfile" in r.stdout
    r = run_cli("frobnicate")
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_bad_input_subprocess_one_line_no_traceback(spec_dir: Path, tmp_path: Path) -> None:
    f = spec_dir / "bad.yaml"
    f.write_text(TINY.replace("elevation: 45", "elevation: 95", 1))
    r = run_cli("build", str(f), "--out", str(tmp_path / "out"))
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr
    assert f"{f}:12:" in r.stderr and "views[0].elevation" in r.stderr
    assert not (tmp_path / "out").exists()


def test_build_real_optimiser_no_outputs(spec_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert _build(spec_dir / "tiny.yaml", out) == 0
    d = out / "tiny"
    names = {p.name for p in d.iterdir()}
    assert {"design.json", "metrics.json", "timings.json", "report.html", "renders"} <= names
    assert [p.name for p in out.iterdir()] == ["tiny"], "no temporary folders left"
    design = Design.from_json((d / "design.json").read_text())
    assert design.heights.shape == (8, 8) and design.spec["name"] == "tiny"
    assert design.heights.min() >= 0.2 - 1e-9 and design.heights.max() <= 2.0 + 1e-9
    # repeat 4x4 on 8x8: the tiled design is periodic
    assert (design.heights[:4, :4] == design.heights[4:, 4:]).all()
    metrics = json.loads((d / "metrics.json").read_text())
    assert set(metrics["views"]) == {"front", "back"}
    for m in metrics["views"].values():
        assert 0 <= m["mse_ideal"] <= 1 and m["psnr_ideal"] > 0 and m["psnr_lit"] > 0
        assert {"psnr_cone", "psnr_cone_worst", "psnr_persp", "psnr_floor_ideal", "psnr_floor_lit"} <= set(m)
    for figure in ("ideal", "persp", "lit", "cone"):
        assert (d / "renders" / f"front-{figure}.png").is_file()
    timings = json.loads((d / "timings.json").read_text())
    assert "optimise" in timings["stages_s"] and timings["total_s"] > 0
    assert timings["memory"]["peak_rss_mb"] > 10  # this process, resident MB
    assert "time" not in (d / "metrics.json").read_text().replace("stopped_by_time", "")


def test_info_and_check(spec_dir: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    assert _build(spec_dir / "tiny.yaml", out) == 0
    capsys.readouterr()
    assert main(["info", str(out / "tiny")]) == 0
    text = capsys.readouterr().out
    assert "tiny: 8x8 bars of 1 mm" in text and "view front" in text and "psnr_ideal" in text
    assert main(["info", str(tmp_path)]) == 2
    assert main(["check", str(spec_dir / "tiny.yaml")]) == 0
    assert "ok" in capsys.readouterr().out


def test_check_rejects_shared_names(spec_dir: Path, capsys) -> None:
    (spec_dir / "twin.yaml").write_text(TINY)
    assert main(["check", str(spec_dir / "tiny.yaml"), str(spec_dir / "twin.yaml")]) == 2
    err = capsys.readouterr().err
    assert f"{spec_dir / 'twin.yaml'}:1:7: name: design name 'tiny' is also the name of" in err


def test_bad_input_leaves_earlier_output(spec_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert _build(spec_dir / "tiny.yaml", out) == 0
    before = tree_hashes(out)
    (spec_dir / "tiny.yaml").write_text(TINY.replace("image: img.png", "image: gone.png"))
    assert _build(spec_dir / "tiny.yaml", out) == 2
    assert tree_hashes(out) == before


def test_build_failure_exit_1_keeps_earlier(spec_dir: Path, tmp_path: Path, fake_backends,
                                            monkeypatch, capsys) -> None:
    # TEST DOUBLE: the fake optimiser, then one that raises
    out = tmp_path / "out"
    assert _build(spec_dir / "tiny.yaml", out) == 0
    before = tree_hashes(out)

    def broken(problem, cfg, progress=None):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(fake_backends.modules["compiler.optimize"], "optimize", broken)
    assert _build(spec_dir / "tiny.yaml", out) == 1
    err = capsys.readouterr().err
    assert "stage 'optimise' failed: RuntimeError: solver exploded" in err
    assert tree_hashes(out) == before
    assert sorted(p.name for p in out.iterdir()) == ["tiny"]


def test_quality_gate(spec_dir: Path, tmp_path: Path, fake_backends, capsys) -> None:
    # TEST DOUBLE optimiser: mean colour everywhere, so the checker view misses 30 dB
    text = TINY.replace('color: "#000000"', 'color: "#000000"\n    min_psnr: 0.5')
    (spec_dir / "q.yaml").write_text(text + "quality: {min_psnr: 30}\n")
    out = tmp_path / "out"
    assert _build(spec_dir / "q.yaml", out) == 1
    err = capsys.readouterr().err
    assert "quality gate failed: view 'front' lit PSNR" in err and "missed by" in err
    gate = next(line for line in err.splitlines() if "quality gate failed" in line)
    assert "'back'" not in gate, "back's own min_psnr (0.5 dB) overrides the global one"
    assert not (out / "tiny").exists()


def test_stage_wiring_with_test_doubles(spec_dir: Path, tmp_path: Path, fake_backends,
                                        monkeypatch) -> None:
    # TEST DOUBLES for optimiser, mesh, emitters (step raises Skipped) and validate
    text = TINY.replace("outputs: []", "outputs: [scad, step, 3mf, pov]")
    (spec_dir / "w.yaml").write_text(text)
    monkeypatch.chdir(tmp_path)  # a relative --out, as make uses it
    assert _build(spec_dir / "w.yaml", Path("out")) == 0
    d = tmp_path / "out" / "tiny"
    assert (d / "tiny.scad").is_file() and (d / "tiny.3mf").is_file() and (d / "tiny.pov").is_file()
    assert not (d / "tiny.step").exists()
    assert fake_backends.calls["emit"] == ["scad", "step", "3mf", "pov"]
    assert fake_backends.calls["mesh"] == ["tiny"], "mesh built once, shared by emitters"
    assert fake_backends.calls["validate"][0]["supersample"] == 8
    m = json.loads((d / "metrics.json").read_text())
    assert m["skipped"] == {"step": "too many faces for the test"}
    assert m["views"]["front"]["psnr_pov"] == 20.0
    assert "pov_seconds" not in m["views"]["front"] and "seconds" not in m.get("povray", {})
    assert m["optimizer"] == {"nfev": 1}, "wall-clock stats are kept out of metrics.json"
    assert m["mesh"]["triangles"] == 12
    t = json.loads((d / "timings.json").read_text())
    assert t["details_s"]["validate front pov_seconds"] == 1.5 and "emit" in t["stages_s"]
    cfg = fake_backends.calls["optimize"][0][1]
    assert cfg.effort == "draft" and cfg.options["supersample"] == 2


def test_overrides_seed_and_effort(spec_dir: Path, tmp_path: Path, fake_backends) -> None:
    # TEST DOUBLE optimiser records the config it is given
    assert _build(spec_dir / "tiny.yaml", tmp_path / "o", "--seed", "9", "--effort", "best") == 0
    cfg = fake_backends.calls["optimize"][0][1]
    assert cfg.seed == 9 and cfg.effort == "best"
    d = json.loads((tmp_path / "o" / "tiny" / "design.json").read_text())
    assert d["seed"] == 9 and d["spec"]["optimize"]["effort"] == "best"
    assert main(["build", str(spec_dir / "tiny.yaml"), "--out", "x", "--seed", "-1"]) == 2


def test_depfile_and_stamp(spec_dir: Path, tmp_path: Path, fake_backends, monkeypatch) -> None:
    # TEST DOUBLE optimiser
    monkeypatch.chdir(tmp_path)
    rel = os.path.relpath(spec_dir / "tiny.yaml", tmp_path)
    assert main(["build", rel, "--out", "out", "-q", "--depfile", "out/.deps/tiny.mk",
                 "--stamp", "out/.stamps/tiny"]) == 0
    assert Path("out/.stamps/tiny").is_file()
    header, dep = Path("out/.deps/tiny.mk").read_text().split("\n", 1)
    assert header.startswith("# make dependencies written by parallax")
    first, rest = dep.split("\n\n", 1)
    assert first.startswith("out/.stamps/tiny: \\\n")
    assert rel in first and os.path.relpath(spec_dir / "img.png") in first
    for t in sorted((REPO / "templates").iterdir()):
        assert str(t) in first or os.path.relpath(t) in first
    assert f"{rel}:\n" in rest, "an empty rule per prerequisite (gcc -MP)"


def test_depfile_under_a_file_is_exit_2(spec_dir: Path, tmp_path: Path, fake_backends,
                                       capsys) -> None:
    # TEST DOUBLE optimiser (never called): bad input, found before building (issue 25)
    (tmp_path / "file").write_text("x")
    code = main(["build", str(spec_dir / "tiny.yaml"), "--out", str(tmp_path / "o"), "-q",
                 "--depfile", str(tmp_path / "file" / "d.mk")])
    err = capsys.readouterr().err
    assert code == 2 and "cannot be written" in err and "not a folder" in err, err
    assert fake_backends.calls["optimize"] == [] and not (tmp_path / "o").exists()


def test_depfile_escapes(tmp_path: Path) -> None:
    dep = tmp_path / "d.mk"
    pipeline.write_depfile(dep, "out/.stamps/a", (tmp_path / "my img$#.png",))
    text = dep.read_text()
    assert "my\\ img$$\\#.png" in text


def test_depfile_needs_one_spec(spec_dir: Path, tmp_path: Path) -> None:
    f = str(spec_dir / "tiny.yaml")
    assert main(["build", f, f, "--out", str(tmp_path / "o"), "--depfile", "x.mk"]) == 2
    assert not (tmp_path / "o").exists()


def test_several_specs_worst_status(spec_dir: Path, tmp_path: Path, fake_backends, monkeypatch) -> None:
    # TEST DOUBLE optimiser
    (spec_dir / "b.yaml").write_text(TINY.replace("name: tiny", "name: other")
                                     .replace("dpi: 254", "dpi: 2"))
    (spec_dir / "c.yaml").write_text(TINY.replace("name: tiny", "name: third"))
    code = main(["build", str(spec_dir / "tiny.yaml"), str(spec_dir / "b.yaml"),
                 str(spec_dir / "c.yaml"), "--out", str(tmp_path / "o"), "-q"])
    assert code == 2 and not (tmp_path / "o").exists(), "every spec is checked before any build"
    fake_backends.calls["optimize"].clear()
    (spec_dir / "b.yaml").write_text(TINY.replace("name: tiny", "name: other")
                                     .replace("seed: 0", "seed: 1"))
    real = fake_backends.modules["compiler.optimize"].optimize

    def fails_once(problem, cfg, progress=None):
        if cfg.seed == 1:
            raise RuntimeError("the optimiser broke")
        return real(problem, cfg, progress)

    monkeypatch.setattr(fake_backends.modules["compiler.optimize"], "optimize", fails_once)
    code = main(["build", str(spec_dir / "tiny.yaml"), str(spec_dir / "b.yaml"),
                 str(spec_dir / "c.yaml"), "--out", str(tmp_path / "o"), "-q"])
    assert code == 1
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["third", "tiny"]


def test_stale_temporary_folders_removed(spec_dir: Path, tmp_path: Path, fake_backends) -> None:
    # TEST DOUBLE optimiser
    out = tmp_path / "out"
    dead = 2**22 + 12345  # above pid_max's default: no such process
    (out / f".tmp-tiny-{dead}-abcd1234").mkdir(parents=True)
    (out / f".tmp-tiny-{dead}-abcd1234" / "half.json").write_text("{")
    (out / f".tmp-tiny-x-{dead}-abcd1234").mkdir()  # the design "tiny-x": not ours
    (out / f".tmp-tiny-{os.getppid()}-live0000").mkdir()  # a live build
    assert _build(spec_dir / "tiny.yaml", out) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["tiny", f".tmp-tiny-x-{dead}-abcd1234", f".tmp-tiny-{os.getppid()}-live0000"])


def test_publish_fallback_and_recovery(tmp_path: Path, monkeypatch) -> None:
    from compiler.model import outputs

    final, new = tmp_path / "d", tmp_path / ".tmp-d-1-aa"
    for d, text in ((final, "old"), (new, "new")):
        d.mkdir()
        (d / "v").write_text(text)
        (d / outputs.BUILD_MARKER).write_text(outputs.BUILD_MARKER_TEXT)
    pipeline.publish(new, final)  # renameat2 exchange
    assert (final / "v").read_text() == "new" and not new.exists()
    # two-rename fallback, killed between the renames: recover() restores the old folder
    monkeypatch.setattr(pipeline, "_exchange", lambda a, b: False)
    old = tmp_path / f".old-d-{2**22 + 7}-bb"
    os.rename(final, old)
    assert not final.exists()
    pipeline.recover(tmp_path, "d")
    assert (final / "v").read_text() == "new" and not old.exists()
    again = tmp_path / ".tmp-d-2-cc"
    again.mkdir()
    (again / "v").write_text("newer")
    (again / outputs.BUILD_MARKER).write_text(outputs.BUILD_MARKER_TEXT)
    pipeline.publish(again, final)
    assert (final / "v").read_text() == "newer"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]


def test_out_is_a_file(spec_dir: Path, tmp_path: Path) -> None:
    (tmp_path / "f").write_text("x")
    assert _build(spec_dir / "tiny.yaml", tmp_path / "f") == 2


def test_progress_silent_without_tty(spec_dir: Path, tmp_path: Path) -> None:
    r = run_cli("build", str(spec_dir / "tiny.yaml"), "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("built ")
    # no bar; only whole warning lines (tiny's repeating 4 x 4 unit cannot show its random
    # front image, and the build may say that a view does not beat its floor)
    assert "\r" not in r.stderr and all(ln.startswith("tiny: ") for ln in r.stderr.splitlines()), r.stderr
    r = run_cli("build", str(spec_dir / "tiny.yaml"), "--out", str(tmp_path / "o"), "-q")
    assert r.returncode == 0 and r.stdout == "", r.stdout
    assert all(ln.startswith("tiny: ") and "floor" in ln for ln in r.stderr.splitlines()), r.stderr


def test_progress_bar_on_tty() -> None:
    import io

    from compiler.build.progress import Progress

    buf = io.StringIO()
    p = Progress("x", enabled=True, stream=buf)
    for k in range(3):
        p({"stage": "solve", "level": 0, "step": k + 1, "total": 3, "loss": 0.5 / (k + 1)})
    assert p._bar.n == 3 and "loss=0.1667" in p._bar.postfix
    p({"stage": "anneal", "level": 1, "step": 4, "total": 6, "exact_mse": 0.01})
    assert p._bar.total == 6 and p._bar.n == 4 and "exact_mse" in p._bar.postfix
    assert p._bar.desc == "x anneal L1"
    p.close()
    assert buf.getvalue().startswith("\rx") and p._bar is None
    q = Progress("x", enabled=False, stream=buf)
    q({"step": 1})
    assert q._bar is None


# ----------------------------------------------------------------------------- slow, real


def _slow_spec(spec_dir: Path, tmp_name: str = "slowpoke") -> Path:
    text = (TINY.replace("name: tiny", f"name: {tmp_name}")
            .replace("size_mm: [8, 8]", "size_mm: [24, 24]")
            .replace("bars: [8, 8]", "bars: [24, 24]")
            .replace("unit: [4, 4]", "unit: [24, 24]")
            .replace("effort: draft", "effort: best"))
    f = spec_dir / f"{tmp_name}.yaml"
    f.write_text(text)
    return f


@pytest.mark.slow
def test_kill_9_mid_build_keeps_previous_output(spec_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    f = _slow_spec(spec_dir)
    r = run_cli("build", str(f), "--out", str(out), "--effort", "draft", "-q")
    assert r.returncode == 0, r.stderr
    before = tree_hashes(out / "slowpoke")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    for delay in (0.5, 2.0):
        p = subprocess.Popen([sys.executable, "-m", "compiler", "build", str(f), "--out",
                              str(out), "-q", "--seed", "3"], env=env)
        deadline = time.monotonic() + 60
        while not list(out.glob(".tmp-slowpoke-*")) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert list(out.glob(".tmp-slowpoke-*")), "the build started its temporary folder"
        time.sleep(delay)
        assert p.poll() is None, "the build must still be running when killed"
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        assert tree_hashes(out / "slowpoke") == before
    # the next build cleans the killed builds' temporary folders and publishes
    r = run_cli("build", str(f), "--out", str(out), "--effort", "draft", "-q", "--seed", "4")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["slowpoke"]
    assert tree_hashes(out / "slowpoke") != before


@pytest.mark.slow
def test_sigterm_removes_temporary_folder(spec_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    f = _slow_spec(spec_dir)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    p = subprocess.Popen([sys.executable, "-m", "compiler", "build", str(f), "--out", str(out),
                          "-q"], env=env)
    deadline = time.monotonic() + 60
    while not list(out.glob(".tmp-slowpoke-*")) and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(0.3)
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=60) != 0
    assert list(out.iterdir()) == []


def _available_outputs() -> list[str]:
    try:
        from compiler.emit import EMITTERS
    except ImportError:
        return []
    return sorted(EMITTERS)


@pytest.mark.slow
def test_two_builds_identical_bytes(spec_dir: Path, tmp_path: Path) -> None:
    outputs = _available_outputs()
    text = TINY.replace("outputs: []", f"outputs: [{', '.join(outputs)}]")
    text += "validate: {photo: false, sweep: false}\n"
    (spec_dir / "det.yaml").write_text(text)
    hashes = []
    for k in range(2):
        r = run_cli("build", str(spec_dir / "det.yaml"), "--out", str(tmp_path / f"o{k}"), "-q")
        assert r.returncode == 0, r.stderr
        hashes.append(tree_hashes(tmp_path / f"o{k}" / "tiny", skip=("timings.json",)))
    assert hashes[0].keys() == hashes[1].keys()
    differ = [k for k in hashes[0] if hashes[0][k] != hashes[1][k]]
    assert not differ, f"files differ between two builds: {differ}"
    assert "design.json" in hashes[0] and "metrics.json" in hashes[0]


def test_large_design_streams_its_mesh(spec_dir: Path, tmp_path: Path, monkeypatch) -> None:
    """Above mesh_stream_bars (lowered here to 0) the build writes 3MF and STL band by band,
    never builds the whole mesh, and records the streamed check in metrics.json."""
    import compiler.mesh.build as mesh_mod
    import compiler.mesh.stream as meshio

    monkeypatch.setattr(meshio, "MESH_STREAM_BARS", 0)

    def whole(*_a, **_k):
        raise AssertionError("the whole mesh was built")

    monkeypatch.setattr(mesh_mod, "build_mesh", whole)
    passes = []
    real = mesh_mod.iter_field_chunks
    monkeypatch.setattr(mesh_mod, "iter_field_chunks",
                        lambda *a, **k: passes.append(1) or real(*a, **k))
    spec = spec_dir / "tiny.yaml"
    spec.write_text(spec.read_text().replace("outputs: []", "outputs: [3mf, obj]"))
    out = tmp_path / "out"
    assert _build(spec, out) == 0
    assert len(passes) == 1  # the OBJ replays the 3MF's spooled mesh
    d = out / "tiny"
    assert {"tiny.3mf", "tiny.stl", "tiny.obj"} <= {p.name for p in d.iterdir()}
    assert [p.name for p in d.iterdir() if p.name.startswith(".")] == [".parallax-build"], "no spool left"
    mesh = json.loads((d / "metrics.json").read_text())["mesh"]
    assert mesh["streamed"] is True
    n_stl = int(np.frombuffer((d / "tiny.stl").read_bytes()[80:84], "<u4")[0])
    assert mesh["triangles"] == n_stl > 0
    design = Design.from_json((d / "design.json").read_text())
    g = design.grid
    want = g.size_x * g.size_y * g.base + g.w ** 2 * float(design.heights.sum())
    assert mesh["volume"] == pytest.approx(want, rel=1e-9)


def test_large_grid_is_tiled_by_default(spec_dir: Path, tmp_path: Path, monkeypatch) -> None:
    """Above AUTO_TILE_BARS (lowered to 32 here) a spec without optimize.tile is optimised
    in tiles of AUTO_TILE; with optimize.tile given, that size is used."""
    import compiler.optimize.tiled.driver as tiling
    from compiler.optimize import optimize

    calls = []

    def fake_tiled(problem, cfg, tile, workers, scheduler, checkpoint_dir, progress):
        calls.append(tile)
        return optimize(problem, cfg, progress)  # the real optimiser, untiled, to finish

    monkeypatch.setattr(stages, "AUTO_TILE_BARS", 32)
    monkeypatch.setattr(tiling, "optimize_tiled", fake_tiled)
    spec = spec_dir / "tiny.yaml"
    text = spec.read_text().replace("repeat:\n  unit: [4, 4]\n", "")
    spec.write_text(text)
    assert _build(spec, tmp_path / "out") == 0
    assert calls == [tuple(stages.AUTO_TILE)]
    notes = json.loads((tmp_path / "out" / "tiny" / "metrics.json").read_text())["notes"]
    assert "optimised in tiles of 128 x 128" in notes[0]
    spec.write_text(text.replace("effort: draft", "effort: draft\n  tile: [4, 4]"))
    assert _build(spec, tmp_path / "out2") == 0
    assert calls[-1] == (4, 4)
    monkeypatch.setattr(stages, "AUTO_TILE_BARS", 10**9)
    assert _build(spec_dir / "tiny.yaml", tmp_path / "out3") == 0
    assert len(calls) == 3  # the explicit tile is used whatever the threshold


def test_large_design_leaves_out_the_sweep_unless_asked(spec_dir: Path, tmp_path: Path,
                                                         fake_backends, monkeypatch) -> None:
    # TEST DOUBLES (fake_backends); SWEEP_MAX_BARS lowered so the 8 x 8 tiny spec counts
    monkeypatch.setattr(stages, "SWEEP_MAX_BARS", 32)
    text = TINY.replace("outputs: []", "outputs: [pov]")
    (spec_dir / "s.yaml").write_text(text)
    assert _build(spec_dir / "s.yaml", tmp_path / "a") == 0
    assert fake_backends.calls["validate"][-1]["sweep"] is False
    notes = json.loads((tmp_path / "a" / "tiny" / "metrics.json").read_text())["notes"]
    assert any("no sweep GIF" in n for n in notes)
    (spec_dir / "s.yaml").write_text(text + "validate: {sweep: true}\n")
    assert _build(spec_dir / "s.yaml", tmp_path / "b") == 0
    assert fake_backends.calls["validate"][-1]["sweep"] is True
    monkeypatch.setattr(stages, "SWEEP_MAX_BARS", 10**9)
    (spec_dir / "s.yaml").write_text(text)
    assert _build(spec_dir / "s.yaml", tmp_path / "c") == 0
    assert "sweep" not in fake_backends.calls["validate"][-1]  # validate's default (on)


@pytest.mark.povray
@pytest.mark.skipif(__import__("shutil").which("povray") is None, reason="POV-Ray not installed")
def test_perfect_top_down_design_builds_with_one_psnr(tmp_path: Path) -> None:
    """Regression (issue 12): a one-view, top-down, solid-colour design is reproduced exactly
    (MSE 0).  Two PSNR definitions (a 1e-12 MSE floor in the pipeline, a 100 dB cap in
    validation) used to disagree and the build failed with exit 1 ("psnr_exact 100.0 !=
    120.0"); there is one psnr now, and both figures are its cap."""
    spec = tmp_path / "top.yaml"
    spec.write_text(TINY.replace("  - name: back\n    azimuth: 90\n    elevation: 45\n"
                                 "    color: \"#000000\"\n", "")
                    .replace("azimuth: 270\n    elevation: 45\n    image: img.png",
                             "azimuth: 0\n    elevation: 90\n    color: \"#336699\"")
                    .replace("outputs: []", "outputs: [pov]\nvalidate: {photo: false, sweep: false}\n"
                             "viewing: {cone_deg: 0, distance_mm: inf, light: none}"))
    assert _build(spec, tmp_path / "out") == 0
    views = json.loads((tmp_path / "out" / "tiny" / "metrics.json").read_text())["views"]
    assert views["front"]["psnr_ideal"] == 100.0
    assert views["front"]["psnr_pov"] >= 50.0  # 8-bit rounding of #336699 only


# ----------------------------------------------------------------------------- issue 18

# imported before any test replaces compiler.mesh with the fake_backends namespace: the
# mesh stage imports compiler.mesh.stream, which then resolves from sys.modules
import compiler.mesh.stream  # noqa: E402, F401


def test_empty_out_is_exit_2(spec_dir: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["build", str(spec_dir / "tiny.yaml"), "--out", "", "-q"]) == 2
    assert "--out is empty" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["specs"], "nothing built in the cwd"


def test_two_specs_one_name_in_one_build(spec_dir: Path, tmp_path: Path, fake_backends,
                                         capsys) -> None:
    # TEST DOUBLE optimiser (never called); check says 2 for the twin, and so does build,
    # before building either (issue 25)
    twin = spec_dir / "twin.yaml"
    twin.write_text(TINY.replace("seed: 0", "seed: 5"))
    code = main(["build", str(spec_dir / "tiny.yaml"), str(twin), "--out", str(tmp_path / "o"), "-q"])
    err = capsys.readouterr().err
    assert code == 2 and f"{twin}:1:7: name: design name 'tiny' is also the name of" in err
    assert fake_backends.calls["optimize"] == [] and not (tmp_path / "o").exists()


def test_depfile_naming_a_directory_is_exit_2_before_building(spec_dir: Path, tmp_path: Path,
                                                              fake_backends, capsys) -> None:
    # TEST DOUBLE optimiser (never called)
    (tmp_path / "deps").mkdir()
    code = main(["build", str(spec_dir / "tiny.yaml"), "--out", str(tmp_path / "o"), "-q",
                 "--depfile", str(tmp_path / "deps")])
    err = capsys.readouterr().err
    assert code == 2 and "is a directory" in err and ".tmp" not in err
    assert not (tmp_path / "o").exists() and fake_backends.calls["optimize"] == []
    assert [p.name for p in (tmp_path / "deps").iterdir()] == []


def test_symlinked_output_folder_is_refused_and_dead_symlinks_removed(
        spec_dir: Path, tmp_path: Path, fake_backends) -> None:
    # TEST DOUBLE optimiser.  out/<name> a symlink: not a previous build, exit 2 and nothing
    # touched (issue 25); a dead build's temporary symlink is removed (not its target)
    out, elsewhere = tmp_path / "out", tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "keep").write_text("x")
    out.mkdir()
    (out / "tiny").symlink_to(elsewhere, target_is_directory=True)
    assert _build(spec_dir / "tiny.yaml", out) == 2
    assert [p.name for p in out.iterdir()] == ["tiny"] and (out / "tiny").is_symlink()
    assert sorted(p.name for p in elsewhere.iterdir()) == ["keep"]
    (out / "tiny").unlink()
    dead = 2**22 + 12345
    (out / f".tmp-tiny-{dead}-abcd1234").symlink_to(elsewhere, target_is_directory=True)
    assert _build(spec_dir / "tiny.yaml", out) == 0
    assert [p.name for p in out.iterdir()] == ["tiny"] and (elsewhere / "keep").exists()


def test_interrupt_during_a_stage_is_not_a_stage_failure(spec_dir: Path, tmp_path: Path,
                                                        fake_backends, monkeypatch, capsys) -> None:
    """A signal that a library turned into another exception (Ctrl-C inside a C extension's
    import gives "ImportError: initialization failed") is still an interrupt: exit 130, the
    temporary folder removed, the earlier output left as it was.  TEST DOUBLE optimiser, which
    receives the signal itself."""
    from compiler import errors

    out = tmp_path / "out"
    assert _build(spec_dir / "tiny.yaml", out) == 0
    before = tree_hashes(out)

    def interrupted_import(problem, cfg, progress=None):
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)
        except KeyboardInterrupt:
            raise ImportError("initialization failed") from None
        raise AssertionError("the signal did not arrive")

    monkeypatch.setattr(fake_backends.modules["compiler.optimize"], "optimize", interrupted_import)
    assert _build(spec_dir / "tiny.yaml", out, "--seed", "4") == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == "interrupted"
    assert tree_hashes(out) == before and sorted(p.name for p in out.iterdir()) == ["tiny"]
    errors.reset_interrupts()


def _stage_signal(f: Path, out: Path, stage: str, delay: float, sig: int) -> tuple[int, str]:
    """Start a build, wait for its log line of ``stage`` and ``delay`` s more, stop it
    (SIGSTOP: the moment does not depend on how fast this machine reads the pipe), send
    ``sig`` and let it go on."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    p = subprocess.Popen([sys.executable, "-m", "compiler", "build", str(f), "--out", str(out),
                          "-v", "--seed", "3"], env=env, stderr=subprocess.PIPE,
                         stdout=subprocess.DEVNULL, text=True)
    assert p.stderr is not None
    seen = []
    while True:
        line = p.stderr.readline()
        assert line, f"the build ended before stage {stage!r}: {seen}"
        seen.append(line.strip())
        if line.rstrip("\n").endswith(f": {stage}"):
            break
    if delay:
        time.sleep(delay)
    p.send_signal(signal.SIGSTOP)
    assert p.poll() is None, "the build must still be running"
    p.send_signal(sig)
    p.send_signal(signal.SIGCONT)
    _, rest = p.communicate(timeout=120)
    return p.returncode, "\n".join(seen) + "\n" + rest


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signals_at_every_stage_keep_previous_output(spec_dir: Path, tmp_path: Path, sig) -> None:
    """SIGINT / SIGTERM at the start of each stage and inside the optimiser and the emitters
    (their heavy imports, issue 18: exit 1 "ImportError: initialization failed") give exit
    130 / 143 and "interrupted", remove the temporary folder and leave the earlier output
    (during publish: the earlier or the new output, whole)."""
    out = tmp_path / "out"
    f = _slow_spec(spec_dir)
    f.write_text(f.read_text().replace("outputs: []", "outputs: [scad, 3mf, stl, obj]")
                 .replace("effort: best", "effort: draft"))
    r = run_cli("build", str(f), "--out", str(out), "-q")
    assert r.returncode == 0, r.stderr
    before = tree_hashes(out / "slowpoke")
    for stage, delay in (("workspace", 0.0), ("optimise", 0.0), ("optimise", 1.0), ("design", 0.0),
                         ("exact metrics", 0.0), ("mesh", 0.0), ("emit", 0.0), ("emit", 0.05),
                         ("emit", 0.15), ("validate", 0.0), ("report", 0.0), ("publish", 0.0)):
        code, log = _stage_signal(f, out, stage, delay, sig)
        assert code == 128 + sig, (stage, delay, log)
        assert log.strip().splitlines()[-1] == "interrupted", (stage, log)
        assert "Traceback" not in log and "failed" not in log, log
        assert sorted(p.name for p in out.iterdir()) == ["slowpoke"], (stage, delay)
        now = tree_hashes(out / "slowpoke")
        if stage == "publish" and now != before:
            assert now.keys() == before.keys(), "the new output, whole"
            run_cli("build", str(f), "--out", str(out), "-q")  # the earlier output again
            before = tree_hashes(out / "slowpoke")
            continue
        assert now == before, (stage, delay)
