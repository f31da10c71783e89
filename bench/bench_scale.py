"""Scale benchmark of tiled optimisation (compiler/optimize/tiled/driver.py on compiler/optimize/tiled/cluster.py).

Measures wall time and peak memory of ``optimize_tiled`` against grid size (square grids,
2 views) with 2 local Dask worker processes, and the speed-up of 2 workers over 1 on one
grid.  Every measurement runs in a fresh subprocess (so peak RSS figures are its own) that
starts a ``LocalCluster`` on 127.0.0.1, waits for its workers, and then times only the
optimisation; the workers' peak RSS is read from each worker process at the end.

Writes ``--out`` (JSON list, one record per measurement) and the table between the
``<!-- bench:begin -->`` / ``<!-- bench:end -->`` markers of ``--md``.

Usage::

    .venv/bin/python bench/bench_scale.py --out bench/scale.json --md docs/scale.md
    .venv/bin/python bench/bench_scale.py --grids 128 256 --budget-s 120   # quicker
    .venv/bin/python bench/bench_scale.py --grids 512 --append --budget-s 3000   # one more grid

A grid whose predicted time (linear in bars from the previous grid) exceeds what is left of
``--budget-s`` is skipped and recorded as such.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

#: per-tile work of the sweep: effort draft trimmed (one descent, 2 x 10 iterations, one
#: pinned annealing sweep) so that 128..1024 fit in about ten minutes on 2 shared cores
LIGHT = {"segments": False, "portfolio": False, "iters": 10, "phases": 2, "tile_anneal_sweeps": 1, "tile_sweeps": 1}
BAR_MM, H_MIN, H_MAX, ELEVATION = 0.25, 0.2, 1.0, 45.0


def make_problem(n: int):
    """n x n bars of 0.25 mm, heights 0.2..1 mm, the two procedural photos of specs/images
    from the front and from behind at 45 degrees (one pixel per bar)."""
    from PIL import Image

    from compiler.model.geometry import Grid
    from compiler.model.problem import Problem, ViewTarget

    def img(name: str) -> np.ndarray:
        im = Image.open(REPO / "specs" / "images" / name).convert("RGB")
        w, h = im.size
        s = min(w, h)
        im = im.crop(((w - s) // 2, (h - s) // 2, (w - s) // 2 + s, (h - s) // 2 + s))
        return np.asarray(im.resize((n, n), Image.Resampling.BOX), np.float64) / 255.0

    views = (ViewTarget.of("landscape", 270.0, ELEVATION, img("landscape.jpg"), np.ones((n, n))),
             ViewTarget.of("fruit", 90.0, ELEVATION, img("fruit.jpg"), np.ones((n, n))))
    return Problem(Grid(n * BAR_MM, n * BAR_MM, n, n, 1.0), H_MIN, H_MAX, views)


def one(n: int, workers: int, tile: int, effort: str, options: dict) -> dict:
    """One measurement (run in its own process)."""
    import dask
    from dask.distributed import Client, LocalCluster

    from compiler.model.problem import OptimizeConfig, Tiling
    from compiler.optimize.tiled.cluster import DASK_CONFIG, SINGLE_THREAD_ENV
    from compiler.optimize.tiled.driver import optimize_tiled

    problem = make_problem(n)
    knobs = {k: v for k, v in options.items() if k not in Tiling.KEYS.values()}
    cfg = OptimizeConfig(0, effort, 3600.0, knobs, tiling=Tiling.of_keys(options))
    with tempfile.TemporaryDirectory(prefix="bench-scale-") as tmp, \
            dask.config.set({"temporary-directory": tmp, **DASK_CONFIG}):
        t0 = time.monotonic()
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=None, env=dict(SINGLE_THREAD_ENV), local_directory=tmp) as cluster, \
                Client(cluster) as client:
            client.wait_for_workers(workers)
            startup = time.monotonic() - t0
            t0 = time.monotonic()
            out = optimize_tiled(problem, cfg, tile=tile, scheduler=cluster.scheduler_address, scratch_dir=tmp)
            wall = time.monotonic() - t0
            peaks = sorted(client.run(lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0).values())
            cpu = sum(client.run(lambda: sum(resource.getrusage(resource.RUSAGE_SELF)[:2])).values())
    st = out.stats
    return {"grid": n, "bars": n * n, "views": 2, "workers": workers, "tile": tile, "halo": st["halo"],
            "tiles": st["tiles"], "effort": effort, "options": options, "wall_s": wall, "startup_s": startup,
            "free_s": out.timings["free_s"], "refine_s": out.timings["refine_s"], "measure_s": out.timings["measure_s"],
            "us_per_bar": 1e6 * wall / (n * n), "exact_mse": st["exact_mse"],
            "peak_driver_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            "peak_worker_mb": max(peaks), "worker_cpu_s": cpu, "tile_s": out.timings["tile_seconds"],
            "concurrency": out.timings["tile_seconds"] / wall, "skipped": False}


def run_child(n: int, workers: int, args) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--one", str(n), str(workers), "--tile", str(args.tile),
           "--effort", args.effort]
    env = {**os.environ, **{k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}}
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True, cwd=REPO)
    return json.loads(res.stdout.strip().splitlines()[-1])


def table(records: list[dict]) -> str:
    """Markdown tables: scaling, and speed-up (ratios within this one run)."""
    scal = [r for r in records if r["kind"] == "scale"]
    lines = ["| grid | bars | tiles | workers | wall s | us / bar | vs previous (bars x) | peak driver MB | "
             "peak worker MB | exact MSE |", "|---|---|---|---|---|---|---|---|---|---|"]
    prev = None
    for r in scal:
        if r["skipped"]:
            lines.append(f"| {r['grid']} | {r['grid'] ** 2} | | {r['workers']} | skipped: {r['reason']} | | | | | |")
            continue
        ratio = ""
        if prev is not None:
            ratio = f"{r['wall_s'] / prev['wall_s']:.2f} ({r['bars'] / prev['bars']:.0f}x)"
        lines.append(f"| {r['grid']} | {r['bars']} | {r['tiles']} | {r['workers']} | {r['wall_s']:.1f} | "
                     f"{r['us_per_bar']:.0f} | {ratio} | {r['peak_driver_mb']:.0f} | {r['peak_worker_mb']:.0f} | "
                     f"{r['exact_mse']:.5f} |")
        prev = r
    sp = [r for r in records if r["kind"] == "speedup" and not r["skipped"]]
    if sp:
        lines += ["", "| grid | workers | wall s | speed-up vs 1 worker | worker CPU s | tiles in flight "
                  "(tile s / wall s) |", "|---|---|---|---|---|---|"]
        base = next((r for r in sp if r["workers"] == 1), None)
        for r in sp:
            s = f"{base['wall_s'] / r['wall_s']:.2f}" if base else ""
            cpu = f"{r['worker_cpu_s']:.0f}" if "worker_cpu_s" in r else ""
            conc = f"{r['concurrency']:.2f}" if "concurrency" in r else ""
            lines.append(f"| {r['grid']} | {r['workers']} | {r['wall_s']:.1f} | {s} | {cpu} | {conc} |")
    return "\n".join(lines)


def write_md(path: Path, records: list[dict], meta: dict) -> None:
    text = path.read_text() if path.exists() else "<!-- bench:begin -->\n<!-- bench:end -->\n"
    head, rest = text.split("<!-- bench:begin -->", 1)
    _, tail = rest.split("<!-- bench:end -->", 1)
    body = (f"\n_Measured {meta['date']} on {meta['machine']}, {meta['cpus']} CPUs (shared, load "
            f"{meta['load']}); effort {meta['effort']}, options {json.dumps(meta['options'])}, "
            f"tile {meta['tile']} bars._\n\n" + table(records) + "\n")
    path.write_text(head + "<!-- bench:begin -->" + body + "<!-- bench:end -->" + tail)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=REPO / "bench" / "scale.json")
    ap.add_argument("--md", type=Path, default=None)
    ap.add_argument("--grids", type=int, nargs="+", default=[128, 256, 512, 1024])
    ap.add_argument("--speedup-grid", type=int, default=256)
    ap.add_argument("--tile", type=int, default=64)
    ap.add_argument("--effort", default="draft")
    ap.add_argument("--budget-s", type=float, default=600.0)
    ap.add_argument("--append", action="store_true",
                    help="keep the records of other grids already in --out (this run's grids are replaced)")
    ap.add_argument("--one", type=int, nargs=2, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one is not None:
        sys.stdout.write(json.dumps(one(args.one[0], args.one[1], args.tile, args.effort, LIGHT)) + "\n")
        return
    t_start = time.monotonic()
    records: list[dict] = []
    if args.append and args.out.exists():
        records = [r for r in json.loads(args.out.read_text())["records"] if r["grid"] not in args.grids]
    prev = next((r for r in reversed(records) if r["kind"] == "scale" and not r["skipped"]), None)
    for n in args.grids:
        left = args.budget_s - (time.monotonic() - t_start)
        guess = prev["wall_s"] * (n * n) / prev["bars"] if prev else 0.0
        if prev and guess > left:
            records.append({"kind": "scale", "grid": n, "workers": 2, "skipped": True,
                            "reason": f"predicted {guess:.0f} s > {left:.0f} s left of the budget"})
            continue
        r = {"kind": "scale", **run_child(n, 2, args)}
        records.append(r)
        prev = r
        sys.stderr.write(f"grid {n}: {r['wall_s']:.1f} s\n")
        if n == args.speedup_grid:
            # right after its 2-worker run, so both see about the same machine load
            one_w = {"kind": "speedup", **run_child(n, 1, args)}
            records += [one_w, {**r, "kind": "speedup"}]
            sys.stderr.write(f"grid {n}, 1 worker: {one_w['wall_s']:.1f} s\n")
    records.sort(key=lambda r: (r["kind"] != "scale", r["grid"], r["workers"]))
    meta = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "machine": platform.machine(),
            "cpus": os.cpu_count(), "load": ", ".join(f"{x:.1f}" for x in os.getloadavg()),
            "effort": args.effort, "options": LIGHT, "tile": args.tile, "total_s": time.monotonic() - t_start}
    args.out.write_text(json.dumps({"meta": meta, "records": records}, indent=1, sort_keys=True) + "\n")
    if args.md is not None:
        write_md(args.md, records, meta)


if __name__ == "__main__":
    main()
