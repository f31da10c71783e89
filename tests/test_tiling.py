"""Tiled optimisation (compiler/optimize/tiled/) and its execution (tiled/cluster.py).

Checks: the halo formula; tile plans partition the grid, are pixel-aligned, and their
colouring never puts two tiles that share a bar or a pixel in one round; a tile's box
renders every kept pixel exactly as the whole plate does (the locality argument the
tiling rests on); the pinned objective fixes the halo; refine steps never worsen a tile;
the tiled exact MSE equals the full-grid one; checkpoints are reused after an interrupted
run and give the same design; failed tiles are retried.  Tests marked ``slow`` run real
multi-process Dask clusters on 127.0.0.1 (a LocalCluster, and a ``dask scheduler`` plus
``dask worker`` started as subprocesses).  No reference files.
"""

from __future__ import annotations

import itertools
import os
import shutil
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from compiler.model.geometry import Grid
from compiler.model.problem import OptimizeConfig, Problem, Tiling, ViewTarget
from compiler.optimize.colors import exact_mse
from compiler.optimize.schedule import trace_all
from compiler.optimize.tiled.cluster import Checkpoints, FailFirst, TileFailed, TileRunner
from compiler.optimize.tiled.driver import optimize_tiled
from compiler.optimize.tiled.plan import core_mask, halo_bars, pixel_rows, plan_tiles, tile_problem, trace_tile
from compiler.optimize.tiled.solve import PinnedObjective, run_task
from compiler.render.exact import render_exact

REPO = Path(__file__).resolve().parent.parent
#: cheap optimiser settings: the tests check wiring and invariants, not quality
FAST = {"portfolio": False, "anneal": False, "iters": 4, "phases": 2, "coarse_to_fine": False}
#: the tiling knobs of the fast runs
FAST_TILING = Tiling(refine_phases=1)


def blobs(n: int, rng: np.random.Generator) -> np.ndarray:
    """A smooth random picture (n, n, 3) in [0, 1]."""
    yy, xx = np.mgrid[0:n, 0:n] / n
    img = np.zeros((n, n, 3))
    for _ in range(4):
        cy, cx, r = rng.random(3)
        img += rng.random(3) * np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (0.05 + 0.1 * r))[..., None]
    return np.clip(img / img.max(), 0, 1)


def make_problem(n: int = 24, res: tuple[int, int] | None = None, az=(250.0, 70.0), el=45.0, palette=None,
                 opaque: bool = False) -> Problem:
    """n x n bars of 0.25 mm, heights 0.2..0.6 mm, two views at elevation el (a transparent
    corner unless opaque)."""
    rng = np.random.default_rng(7)
    views = []
    for i, a in enumerate(az):
        h = n if res is None else res[i]
        rgb = blobs(h, rng)
        alpha = np.ones((h, h))
        if not opaque:
            alpha[: h // 6, : h // 6] = 0.0
        views.append(ViewTarget.of(f"v{i}", a, el, rgb, alpha, 1.0 + i))
    return Problem(Grid(0.25 * n, 0.25 * n, n, n, 1.0), 0.2, 0.6, tuple(views), palette)


def test_halo_formula():
    p = make_problem(el=45.0)  # reach 0.6 mm = 2.4 bars
    assert halo_bars(p) == 4
    assert halo_bars(make_problem(el=90.0)) == 1
    assert halo_bars(make_problem(res=(24, 6))) == 7  # pixels 4 bars wide: ceil(2.4 + 4)
    # 1 mm at 45 deg over 0.25 mm bars: exactly 4 bars of reach, plus one
    q = Problem(p.grid, 0.2, 1.0, p.views)
    assert halo_bars(q) == 5


@pytest.mark.parametrize(("n", "tile"), [(24, 12), (24, 7), (30, 8), (24, 3), (24, 24)])
def test_plan_partitions_and_colours(n, tile):
    p = make_problem(n)
    plan = plan_tiles(p, tile)
    owner = np.zeros((n, n), int)
    for t in plan.tiles:
        r0, r1, c0, c1 = t.core
        owner[r0:r1, c0:c1] += 1
        R0, R1, C0, C1 = t.box
        assert (R0, R1, C0, C1) == (max(0, r0 - plan.halo), min(n, r1 + plan.halo),
                                    max(0, c0 - plan.halo), min(n, c1 + plan.halo))
    assert np.all(owner == 1)
    for rnd in plan.rounds():
        for a, b in itertools.combinations(rnd, 2):
            # b's core is farther than a halo from a's core (in at least one axis)
            gap_r = max(b.core[0] - a.core[1], a.core[0] - b.core[1])
            gap_c = max(b.core[2] - a.core[3], a.core[2] - b.core[3])
            assert max(gap_r, gap_c) >= plan.halo, (a, b)


def test_plan_is_pixel_aligned():
    p = make_problem(24, res=(48, 12))  # 2 pixels per bar, and 1 pixel per 2 bars
    plan = plan_tiles(p, 7)
    assert plan.halo % 2 == 0
    for t in plan.tiles:
        assert all(e % 2 == 0 for e in (*t.core, *t.box))
        sub = tile_problem(p, t)
        nby, nbx = sub.grid.shape
        assert sub.views[0].alpha.shape == (2 * nby, 2 * nbx)
        assert sub.views[1].alpha.shape == (nby // 2, nbx // 2)


@pytest.mark.parametrize(("az", "res"), [((250.0, 70.0), None), ((270.0, 0.0), None), ((135.0, 315.0), None),
                                         ((250.0, 70.0), (48, 12))])
def test_box_renders_kept_pixels_like_the_plate(az, res):
    """The locality lemma: a pixel whose rays cross the core sees the same in the box."""
    p = make_problem(24, res=res, az=az, el=35.0)
    rng = np.random.default_rng(1)
    h = rng.uniform(p.h_min, p.h_max, p.grid.shape)
    c = rng.random((*p.grid.shape, 3))
    full = [render_exact(h, c, r) for r in trace_all(p, p.grid, 3, False)]
    plan = plan_tiles(p, 8)
    for t in plan.tiles:
        sub = tile_problem(p, t)
        R0, R1, C0, C1 = t.box
        rays = trace_tile(sub, 3)
        for img_full, ry, m in zip(full, rays, core_mask(sub, t.local_core(), rays), strict=True):
            img = render_exact(h[R0:R1, C0:C1], c[R0:R1, C0:C1], ry)
            rs = pixel_rows(24, img_full.shape[0], R0, R1)
            cs = pixel_rows(24, img_full.shape[1], C0, C1)
            np.testing.assert_array_equal(img[m], img_full[rs, cs][m])
            assert m.any()


def test_pinned_objective_bounds():
    p = make_problem(8)
    rays = trace_all(p, p.grid, 1, False)
    pinned = np.zeros(p.grid.shape, bool)
    pinned[0, :] = True
    h = np.full(p.grid.shape, 0.3)
    c = np.full((*p.grid.shape, 3), 0.25)
    obj = PinnedObjective(p.grid, rays, list(p.views), np.array([0.5, 0.5]), p.h_min, p.h_max, 0.05,
                          pinned=pinned, pin_h=h, pin_c=c)
    b = obj.bounds()
    assert b[0] == (0.3, 0.3) and b[8] == (p.h_min, p.h_max)
    assert b[64] == (0.25, 0.25) and b[64 + 3 * 8] == (0.0, 1.0)
    obj.free = "colors"
    assert obj.bounds()[0] == (0.25, 0.25)


@pytest.fixture(scope="module")
def tiled_inline(tmp_path_factory):
    """One inline tiled run of the small problem, with checkpoints."""
    p = make_problem(24)
    cfg = OptimizeConfig(3, "draft", 600.0, dict(FAST), tiling=FAST_TILING)
    ck = tmp_path_factory.mktemp("ck")
    records = []
    out = optimize_tiled(p, cfg, tile=12, workers=0, checkpoint_dir=ck, progress=records.append)
    return p, cfg, out, records, ck


def test_tiled_outcome_and_progress(tiled_inline):
    p, _, out, records, _ = tiled_inline
    assert out.heights.shape == (24, 24) and out.colors.shape == (24, 24, 3)
    assert np.all((out.heights >= p.h_min) & (out.heights <= p.h_max))
    assert out.stats["tiles"] == 4 and out.stats["colouring"] == 2
    assert [r["done"] for r in records] == list(range(1, 9))
    assert {r["pass"] for r in records} == {"free", "refine"}
    assert all(r["stage"] == "tile" and r["total"] == 8 and not r["cached"] for r in records)
    # a refine step keeps its result only if its tile got better
    for r in records:
        if r["pass"] == "refine":
            assert np.isfinite(r["exact_mse"])
    fine = trace_all(p, p.grid, 4, False)
    w = np.array([v.weight for v in p.views]) / sum(v.weight for v in p.views)
    total, per = exact_mse(out.heights, out.colors, fine, list(p.views), w, out.segments)
    assert out.stats["segments"] == len(out.segments) > 0
    assert out.stats["exact_mse"] == pytest.approx(total, rel=1e-9)
    assert out.stats["exact_mse_views"] == pytest.approx(per, rel=1e-9)


def test_refine_never_worsens_the_plate():
    p = make_problem(24)
    cfg0 = OptimizeConfig(3, "draft", 600.0, FAST, tiling=replace(FAST_TILING, sweeps=0))
    cfg2 = OptimizeConfig(3, "draft", 600.0, FAST, tiling=replace(FAST_TILING, sweeps=2))
    a = optimize_tiled(p, cfg0, tile=12, workers=0)
    b = optimize_tiled(p, cfg2, tile=12, workers=0)
    assert b.stats["exact_mse"] <= a.stats["exact_mse"] + 1e-12
    assert b.stats["sweeps"] == 2 and a.stats["sweeps"] == 0


def test_zero_refine_phases_and_anneal_sweeps_mean_none():
    """tile_refine_phases: 0 runs no L-BFGS-B phase and tile_anneal_sweeps: 0 no annealing, so a
    refine step only refits the core's colours (no objective evaluations, no proposals)."""
    p = make_problem(24)
    out = optimize_tiled(p, OptimizeConfig(3, "draft", 600.0, {**FAST, "segments": False},
                                           tiling=Tiling(refine_phases=0, anneal_sweeps=0)), tile=12, workers=0)
    refine = [r for r in out.history if r["pass"] == "refine"]
    assert len(refine) == 4 and all(r["nfev"] == 0 for r in refine)
    one = optimize_tiled(p, OptimizeConfig(3, "draft", 600.0, {**FAST, "segments": False},
                                           tiling=Tiling(refine_phases=1, anneal_sweeps=0)), tile=12, workers=0)
    assert all(r["nfev"] > 0 for r in one.history if r["pass"] == "refine")


def test_resume_reuses_checkpoints(tiled_inline, tmp_path):
    p, cfg, ref, _, _ = tiled_inline
    seen = []

    def crash(rec):
        seen.append(rec)
        if len(seen) == 5:
            raise KeyboardInterrupt  # the build dies after 5 finished tiles

    with pytest.raises(KeyboardInterrupt):
        optimize_tiled(p, cfg, tile=12, workers=0, checkpoint_dir=tmp_path, progress=crash)
    (saved,) = [d for d in tmp_path.iterdir() if d.is_dir()]
    assert len(list(saved.glob("*.npz"))) == 5
    again = []
    out = optimize_tiled(p, cfg, tile=12, workers=0, checkpoint_dir=tmp_path, progress=again.append)
    assert [r["cached"] for r in again] == [True] * 5 + [False] * 3
    assert out.timings["cached_tiles"] == 5 and "cached" not in out.stats
    np.testing.assert_array_equal(out.heights, ref.heights)
    np.testing.assert_array_equal(out.colors, ref.colors)
    # another seed is another fingerprint: nothing reused
    other = replace(cfg, seed=4)
    recs = []
    optimize_tiled(p, other, tile=12, workers=0, checkpoint_dir=tmp_path, progress=recs.append)
    assert not any(r["cached"] for r in recs)


def test_corrupt_checkpoint_is_recomputed(tmp_path):
    store = Checkpoints(tmp_path, "ab" * 32)
    res = {"key": "s0-r0-t0_0", "h": np.ones((2, 2)), "c": np.zeros((2, 2, 3)), "pidx": None, "stats": {"a": 1}}
    store.save(res)
    back = store.load("s0-r0-t0_0")
    assert back is not None and back["pidx"] is None and back["stats"] == {"a": 1}
    store.path("s0-r0-t0_0").write_bytes(b"PK\x03\x04 truncated")
    assert store.load("s0-r0-t0_0") is None
    assert store.keys() == []


def _double(task: dict) -> dict:
    return {"key": task["key"], "x": 2 * task["x"]}


def test_inline_retries(tmp_path):
    tasks = [{"key": f"k{i}", "x": i} for i in range(3)]
    flaky = FailFirst(_double, tmp_path, {"k1"})
    with TileRunner(workers=0, retries=1) as run:
        assert sorted(r["x"] for r in run.run(flaky, tasks)) == [0, 2, 4]
    with TileRunner(workers=0, retries=0) as run, pytest.raises(TileFailed, match="k2"):
        list(run.run(FailFirst(_double, tmp_path, {"k2"}), tasks))


def test_repeat_problems_are_not_tiled():
    p = make_problem(8)
    import dataclasses

    rp = dataclasses.replace(p, views=tuple(dataclasses.replace(v, rgb=np.tile(v.rgb[:4, :4], (2, 2, 1)),
                                                                alpha=np.ones((8, 8))) for v in p.views),
                             repeat=(4, 4))
    out = optimize_tiled(rp, OptimizeConfig(0, "draft", 600.0, dict(FAST), tiling=FAST_TILING), tile=2, workers=0)
    assert "tiled" not in out.stats


# ----------------------------------------------------------------------------- real clusters


@pytest.mark.slow
def test_local_dask_cluster_with_failures(tiled_inline, tmp_path):
    """Two worker processes; one tile kills its worker, another raises, both once."""
    pytest.importorskip("distributed")
    p, cfg, ref, _, _ = tiled_inline
    flaky = FailFirst(FailFirst(run_task, tmp_path, {"s0-r0-t0_1"}, how="exit"), tmp_path, {"s1-r2-t1_0"})
    recs = []
    out = optimize_tiled(p, cfg, tile=12, workers=2, checkpoint_dir=tmp_path / "ck", progress=recs.append,
                         retries=2, task_fn=flaky)
    assert out.stats["workers"] == 2
    assert (tmp_path / "s0-r0-t0_1.failed").exists() and (tmp_path / "s1-r2-t1_0.failed").exists()
    assert len(recs) == 8 and not any(r["cached"] for r in recs)
    assert (tmp_path / "ck" / "dask-scratch").is_dir()
    np.testing.assert_allclose(out.heights, ref.heights, atol=1e-9)
    np.testing.assert_allclose(out.colors, ref.colors, atol=1e-9)


@pytest.mark.slow
def test_external_scheduler_subprocesses(tiled_inline, tmp_path):
    """``dask scheduler`` and ``dask worker`` as separate processes on 127.0.0.1."""
    pytest.importorskip("distributed")
    p, cfg, ref, _, _ = tiled_inline
    bindir = Path(sys.executable).parent
    env = {**os.environ, "PYTHONPATH": str(REPO), "DASK_TEMPORARY_DIRECTORY": str(tmp_path / "scratch")}
    sf = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([str(bindir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(sf)], env=env, cwd=tmp_path,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(300):
            if sf.exists() and sf.stat().st_size > 0:
                break
            time.sleep(0.1)
        import json

        addr = json.loads(sf.read_text())["address"]
        assert addr.startswith("tcp://127.0.0.1:")
        procs.append(subprocess.Popen([str(bindir / "dask"), "worker", addr, "--host", "127.0.0.1",
                                       "--nthreads", "1", "--nworkers", "2", "--no-dashboard"], env=env,
                                      cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from dask.distributed import Client

        with Client(addr, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        out = optimize_tiled(p, cfg, tile=12, scheduler=addr, scratch_dir=tmp_path / "scratch")
        assert out.stats["workers"] == 2
        np.testing.assert_allclose(out.heights, ref.heights, atol=1e-9)
    finally:
        for pr in reversed(procs):
            pr.terminate()
        for pr in reversed(procs):
            try:
                pr.wait(timeout=20)
            except subprocess.TimeoutExpired:
                pr.kill()
        shutil.rmtree(tmp_path / "scratch", ignore_errors=True)


@pytest.mark.slow
def test_killed_build_resumes(tmp_path):
    """kill -9 of a whole build (driver and its local cluster) midway; the rerun resumes."""
    script = tmp_path / "build.py"
    script.write_text(
        "import sys\n"
        f"sys.path.insert(0, {str(REPO)!r}); sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "from test_tiling import make_problem, FAST, FAST_TILING\n"
        "from compiler.model.problem import OptimizeConfig\n"
        "from compiler.optimize.tiled.driver import optimize_tiled\n"
        "if __name__ == '__main__':\n"
        "    cfg = OptimizeConfig(3, 'draft', 600.0, dict(FAST), tiling=FAST_TILING)\n"
        "    out = optimize_tiled(make_problem(24), cfg, tile=12,\n"
        f"                         workers=int(sys.argv[1]), checkpoint_dir={str(tmp_path / 'ck')!r})\n"
        "    print(out.timings['cached_tiles'])\n"
    )
    proc = subprocess.Popen([sys.executable, str(script), "0"], cwd=tmp_path, start_new_session=True)
    try:
        for _ in range(600):
            if len(list((tmp_path / "ck").glob("*/*.npz"))) >= 3 or proc.poll() is not None:
                break
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, 9)
        proc.wait()
    done = len(list((tmp_path / "ck").glob("*/*.npz")))
    assert 3 <= done < 8, "the build should have been killed midway"
    run = subprocess.run([sys.executable, str(script), "0"], cwd=tmp_path, capture_output=True, text=True,
                         timeout=600, check=True)
    assert int(run.stdout.split()[-1]) >= done


def test_tiled_segments_match_whole_plate_fit():
    """Per-tile segment fitting gives the whole plate's segments, and about its colours.

    Not exactly its colours: fit_segments refines them by pixel-level least squares (a fixed
    number of FISTA steps, whose progress depends on the system's size), which also couples
    the faces one pixel's rays see, and a tile sees only part of a halo face's pixels.
    """
    from compiler.optimize.schedule import segment_length, segment_phase
    from compiler.optimize.segments import fit_segments
    from compiler.optimize.tiled.driver import PlateState, segment_task, tile_task
    from compiler.optimize.tiled.solve import solve_measure, solve_segments

    p = make_problem(24, opaque=True)
    rng = np.random.default_rng(5)
    h = rng.uniform(p.h_min, p.h_max, p.grid.shape)
    c = rng.random((*p.grid.shape, 3))
    w = np.array([v.weight for v in p.views]) / sum(v.weight for v in p.views)
    dense = trace_all(p, p.grid, 4, False)
    seg = segment_length(p)
    c_ref, segs_ref, _ = fit_segments(h, c, dense, list(p.views), w, seg, seg_phase=segment_phase(p, seg))
    plan = plan_tiles(p, 10)
    state = PlateState(h.copy(), c.copy(), None)
    totals = [float(v.alpha.sum()) for v in p.views]
    cfg = OptimizeConfig(0, "draft", 600.0, {})
    got = []
    tasks = [segment_task(p, plan, t, state, cfg, totals) for t in plan.tiles]
    for t, task in zip(plan.tiles, tasks, strict=True):
        res = solve_segments(task)
        state.put(t, res)
        got += res["segments"]
    key = lambda sg: (sg.r, sg.c, sg.face, round(sg.z0, 9))  # noqa: E731
    assert sorted(map(key, got)) == sorted(map(key, segs_ref))
    ref = {key(sg): sg.color for sg in segs_ref}
    err = np.array([np.abs(np.subtract(sg.color, ref[key(sg)])).max() for sg in got])
    assert np.median(err) < 0.05  # FISTA's 200 iterations converge differently on a box and the plate
    # the tiled exact measure with segments equals the whole-plate exact MSE of that design
    sq = np.zeros(2)
    ws = np.zeros(2)
    for t in plan.tiles:
        R0, R1, C0, C1 = t.box
        inside = [sg for sg in got if R0 <= sg.r < R1 and C0 <= sg.c < C1]
        r = solve_measure({**tile_task(p, t, state, "measure", t.key, cfg, 0, totals), "s": 4, "segments": inside})
        sq += r["sq"]
        ws += r["wsum"]
    total, per = exact_mse(state.h, state.c, dense, list(p.views), w, tuple(got))
    np.testing.assert_allclose(sq / (3 * ws), per, rtol=1e-9)
    ref_total, _ = exact_mse(h, c_ref, dense, list(p.views), w, segs_ref)
    assert total <= ref_total * 1.02


def _echo(task: dict) -> dict:
    return {"key": task["key"]}


def _n_tasks(dask_scheduler) -> int:
    return len(dask_scheduler.tasks)


def _probes_alive() -> int:
    import gc

    gc.collect()
    return sum(1 for o in gc.get_objects() if isinstance(o, dict) and "probe_payload" in o)


@pytest.mark.slow
@pytest.mark.parametrize("fixed", [True, False])
def test_local_cluster_keeps_no_finished_tasks(monkeypatch, fixed):
    """Dask keeps the last 1000 messages of every connection for debugging, tile tasks
    included, in the driver that hosts the LocalCluster's scheduler (docs/scale.md, Memory);
    the runner turns that log off, so finished tasks are freed.  Without it (the negative
    control) every task stays alive.

    The scheduler drops its copy of a task (deserialized from the graph the client sent)
    asynchronously: after it has forgotten every task, one copy was sometimes still alive
    for a moment (about 0.1 s, under load), referenced from no Python object of the runner
    or of this test, so the count is polled too before it is compared."""
    pytest.importorskip("distributed")

    if not fixed:
        monkeypatch.setattr("compiler.optimize.tiled.cluster.DASK_CONFIG", {})
    # (a list value keeps the dict tracked by the garbage collector, as a tile task is)
    tasks = ({"key": f"k{i}", "probe_payload": [np.full(20000, float(i))]} for i in range(12))
    with TileRunner(workers=1) as run:
        assert len(list(run.run(_echo, tasks))) == 12
        for _ in range(100):  # the scheduler forgets released tasks asynchronously
            if run.client.run_on_scheduler(_n_tasks) == 0:
                break
            time.sleep(0.05)
        want = 0 if fixed else 12
        alive = _probes_alive()
        for _ in range(50):  # up to 5 s
            if alive == want:
                break
            time.sleep(0.1)
            alive = _probes_alive()
    assert alive == want


def test_runner_modes():
    assert TileRunner(workers=0).inline
    assert TileRunner(workers=None).workers == (os.cpu_count() or 1)
    assert not TileRunner(workers=3).inline and TileRunner(workers=3).workers == 3
    assert not TileRunner(workers=0, scheduler="tcp://127.0.0.1:1").inline
    with pytest.raises(ValueError, match="workers"):
        TileRunner(workers=-1)


def test_tiled_palette():
    pal = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.9, 0.2, 0.1], [0.1, 0.3, 0.9]])
    p = make_problem(24, palette=pal)
    cfg = OptimizeConfig(1, "draft", 600.0, {**FAST, "segments": False}, tiling=FAST_TILING)
    out = optimize_tiled(p, cfg, tile=12, workers=0)
    assert out.palette_index is not None and out.palette_index.shape == (24, 24)
    assert out.palette_index.min() >= 0 and out.palette_index.max() < 4
    np.testing.assert_array_equal(out.colors, pal[out.palette_index])


# ----------------------------------------------------------------------------- time limit


def _complete(p: Problem, out) -> None:
    """Every bar has finite heights within bounds and finite colours in [0, 1]; the tiled
    measure agrees with the whole plate's exact MSE (the design is consistent)."""
    assert out.heights.shape == p.grid.shape and out.colors.shape == (*p.grid.shape, 3)
    assert np.all(np.isfinite(out.heights)) and np.all(np.isfinite(out.colors))
    assert np.all((out.heights >= p.h_min) & (out.heights <= p.h_max))
    assert np.all((out.colors >= 0.0) & (out.colors <= 1.0))
    fine = trace_all(p, p.grid, 4, False)
    w = np.array([v.weight for v in p.views]) / sum(v.weight for v in p.views)
    total, _ = exact_mse(out.heights, out.colors, fine, list(p.views), w, out.segments)
    assert out.stats["exact_mse"] == pytest.approx(total, rel=1e-9)


def test_time_limit_bounds_the_whole_run(tmp_path, monkeypatch):
    """On a fake clock (time.monotonic() in compiler.optimize reads it; every objective
    evaluation advances it by 1 ms, so time passes with the work done, the same on every
    machine): a limit of a quarter of the
    unlimited run's time makes the free pass share it, skips refine rounds and segments, does
    less work, ends within one tile's solve plus the measure pass of the limit, and does not
    checkpoint the cut tiles (a rerun recomputes them).  The real seconds are bench/'s
    (bench/bench_time_limit.py)."""
    import sys

    from compiler.optimize.objective import Objective

    class FakeTime:
        def __init__(self):
            self.now = 0.0

        def monotonic(self) -> float:
            return self.now

        def __getattr__(self, name):
            return getattr(time, name)

    def run(limit, ckpt):
        clock = FakeTime()
        for name, mod in list(sys.modules.items()):
            if name.startswith("compiler.optimize") and getattr(mod, "time", None) is time:
                monkeypatch.setattr(mod, "time", clock)
        evaluate = Objective.__call__

        def costly(self, x):
            clock.now += 1e-3
            return evaluate(self, x)

        monkeypatch.setattr(Objective, "__call__", costly)
        out = optimize_tiled(p, OptimizeConfig(3, "draft", limit, {}), tile=12, workers=0, checkpoint_dir=ckpt)
        monkeypatch.undo()
        return out, clock.now

    p = make_problem(48)
    free_run, free_wall = run(1e9, None)  # negative control: no limit, nothing is cut
    assert not free_run.stopped_by_time and free_run.stats["rounds_skipped"] == 0
    limit = free_wall / 4
    out, wall = run(limit, tmp_path)
    st = out.stats
    assert out.stopped_by_time and st["stopped_by_time"] and st["time_limit_s"] == limit
    assert st["rounds_skipped"] >= 1 and "refine" in st["cut_passes"]
    free = [r for r in out.history if r["pass"] == "free"]
    refine = [r for r in out.history if r["pass"] == "refine"]
    assert len(free) == 16 and len(refine) < 16
    assert st["tiles_stopped_by_time"].get("free", 0) == sum(r["stopped_by_time"] for r in free) > 0
    assert st["segments_skipped"] and st["segments"] == 0 and out.segments == ()
    assert sum(r["nfev"] for r in out.history) < sum(r["nfev"] for r in free_run.history)
    _complete(p, out)
    # over the limit by at most the solves running when time ran out and the measure pass,
    # which always runs (a per-tile limit took the whole unlimited time)
    slowest = max(r["seconds"] for r in out.history)
    assert wall < limit + 2 * slowest + out.timings["measure_s"], (wall, limit, slowest, out.timings["measure_s"])
    assert wall < free_wall / 2
    # results are saved until the first tile stopped by time, none after it
    first_cut = next(i for i, r in enumerate(out.history) if r["stopped_by_time"])
    (saved,) = [d for d in tmp_path.iterdir() if d.is_dir()]
    keys = {f"s0-r0-{r['tile']}" for r in out.history[:first_cut]}
    assert {f.stem for f in saved.glob("*.npz")} == keys


class _SlowRefine:
    """run_task, then a pause after the second refine tile, so the deadline falls inside the
    first refine round whatever the machine's speed (inline runs only: it counts calls)."""

    def __init__(self, seconds: float):
        self.seconds = seconds
        self.refines = 0

    def __call__(self, task: dict) -> dict:
        res = run_task(task)
        if task["mode"] == "refine":
            self.refines += 1
            if self.refines == 2:
                time.sleep(self.seconds)
        return res


def test_time_limit_skips_whole_refine_rounds():
    """The deadline passes during the first refine round of 4 tiles: that round still runs
    all its tiles (on no time: each keeps its result only if better), the 7 later rounds of
    the 2 sweeps none, and the design stays complete."""
    p = make_problem(48)
    limit = 16.0  # the free pass takes about 3 s on a loaded 2-core machine; each tile gets 1/16
    cfg = OptimizeConfig(3, "draft", limit, FAST, tiling=replace(FAST_TILING, sweeps=2))
    out = optimize_tiled(p, cfg, tile=12, workers=0, task_fn=_SlowRefine(limit))
    st = out.stats
    assert st["rounds"] == 4 and st["sweeps"] == 2
    ran: dict = {}
    for r in out.history:
        if r["pass"] == "refine":
            ran.setdefault((r["sweep"], r["round"]), []).append(r["tile"])
    assert not st["tiles_stopped_by_time"].get("free"), "the free pass should finish well within 16 s"
    assert list(ran) == [(1, 0)] and len(ran[(1, 0)]) == 4, ran
    assert st["rounds_skipped"] == 7
    assert out.stopped_by_time and st["cut_passes"] == ["refine", "segments"] and st["segments_skipped"]
    _complete(p, out)


# ----------------------------------------------------------------------------- the viewing model on tiles

def _person(distance_mm: float = 40.0, cone_deg: float = 5.0):
    """The person of ../shared/viewing.md, the eye near enough that its parallax matters here."""
    from compiler.model.viewing import Viewing

    return Viewing.from_dict({"cone_deg": cone_deg, "distance_mm": distance_mm, "light": "overcast"})


def test_halo_grows_with_the_cone_and_the_near_eye():
    from compiler.model.viewing import IDEAL

    p = make_problem(24, el=20.0)
    ideal = halo_bars(replace(p, viewing=IDEAL))
    cone = halo_bars(replace(p, viewing=_person(float("inf"))))  # lowest ray at 15 degrees
    near = halo_bars(replace(p, viewing=_person(40.0, 0.0)))  # the far corner sees the eye at 18.1
    both = halo_bars(replace(p, viewing=_person(40.0)))
    assert ideal == halo_bars(p) == 8  # a problem's default viewing is the ideal viewer
    assert (cone, near, both) == (10, 9, 10)


def test_tile_keeps_the_plates_eye():
    """A tile's persp rays at the anchors of its box are the plate's rays at the same anchors
    (negative control: an eye recentred on the box differs)."""
    from compiler.render.sampling import sample_rays

    p = replace(make_problem(24), viewing=_person())
    t = plan_tiles(p, 8).tiles[0]
    sub = tile_problem(p, t)
    v = p.views[0]
    full = sample_rays(p.grid, v.azimuth, v.elevation, 24, 24, 1, 40.0)
    R0, R1, C0, C1 = t.box
    idx = (np.arange(24)[:, None] * 24 + np.arange(24)[None, :])[R0:R1, C0:C1].ravel()
    for centre, same in ((sub.centre, True), (None, False)):
        box = sample_rays(sub.grid, v.azimuth, v.elevation, R1 - R0, C1 - C0, 1, 40.0, centre=centre)
        np.testing.assert_allclose(box.px + C0 * p.grid.w, full.px[idx], atol=1e-12)
        got = np.stack([box.ux, box.uy, box.tan_el])
        want = np.stack([full.ux[idx], full.uy[idx], full.tan_el[idx]])
        assert np.allclose(got, want, atol=1e-12) == same


def test_box_renders_every_terms_kept_pixels_like_the_plate():
    """The locality lemma for every term of the viewing model (ideal, the cone's four
    directions, the near eye): each kept pixel renders in the box as on the plate."""
    from compiler.optimize.terms import make_terms
    from compiler.optimize.tiled.plan import kept_pixels

    n = 48
    p = replace(make_problem(n, el=20.0), viewing=_person(), h_max=1.2)
    rng = np.random.default_rng(1)
    # sparse tall bars on a low field: rays travel their whole reach before they meet one
    h = np.where(rng.random(p.grid.shape) < 0.05, p.h_max, p.h_min)
    c = rng.random((*p.grid.shape, 3))
    w = np.full(2, 0.5)
    full = [render_exact(h, c, t.rays) for t in make_terms(p, p.grid, p.viewing, w, 2, None, False)]
    for t in plan_tiles(p, 8).tiles:
        sub = tile_problem(p, t)
        R0, R1, C0, C1 = t.box
        kept = kept_pixels(sub, t.local_core(), trace_tile(sub, 2), 2)
        terms = make_terms(sub, sub.grid, sub.viewing, w, 2, None, False)
        assert {tm.kind for tm in terms} == {"ideal", "cone", "lit"}
        for tm, img_full in zip(terms, full, strict=True):
            img = render_exact(h[R0:R1, C0:C1], c[R0:R1, C0:C1], tm.rays).reshape(*tm.target.alpha.shape, 3)
            img_full = img_full.reshape(n, n, 3)[R0:R1, C0:C1]
            m = kept[tm.view]
            np.testing.assert_array_equal(img[m], img_full[m])


#: how far a core bar's sky irradiance computed in its box may be from the plate's: the sky's
#: shadow rays reach to the horizon, past any halo (measured 0.0043 here, of E in [0, 1])
SKY_TOL = 0.01


def test_tile_sky_near_the_plate_sky():
    """The lit term's sky is computed on the box: occluders in the halo are seen, farther ones
    (only shadow rays a few degrees above the horizon reach them) are not.  The core bars' top
    and side irradiance in the box is within SKY_TOL of the plate's."""
    from compiler.optimize.lighting import LightTable

    p = replace(make_problem(24, el=35.0), viewing=_person())
    rng = np.random.default_rng(2)
    h = rng.uniform(p.h_min, p.h_max, p.grid.shape)
    plate = LightTable.build(h, p.grid)
    worst = 0.0
    for t in plan_tiles(p, 8).tiles:
        sub = tile_problem(p, t)
        R0, R1, C0, C1 = t.box
        box = LightTable.build(h[R0:R1, C0:C1], sub.grid)
        r0, r1, c0, c1 = t.core
        cells = (np.arange(r0, r1)[:, None] * 24 + np.arange(c0, c1)[None, :]).ravel()
        lr0, lr1, lc0, lc1 = t.local_core()
        local = (np.arange(lr0, lr1)[:, None] * (C1 - C0) + np.arange(lc0, lc1)[None, :]).ravel()
        nb = min(plate.side.shape[2], box.side.shape[2])
        worst = max(worst, float(np.abs(box.top[local] - plate.top[cells]).max()),
                    float(np.abs(box.side[local, :, :nb] - plate.side[cells, :, :nb]).max()))
    assert 0 < worst <= SKY_TOL, worst
