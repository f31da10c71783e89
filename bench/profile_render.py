"""Where the compiled smooth renderer's forward + adjoint time goes (issue 24's profile).

Runs bench_render.py's problem (random heights, tanh, k = 0.05, s = 2, the same azimuths) and
splits one forward + adjoint of every view into the compiled calls smooth_nb.smooth_fwd /
smooth_vjp make (forward, chunk plan, adjoint, reduction) and what is left between them
(Python and NumPy: sentinel copies, dtype checks, reshapes).  Per part: process CPU time (all
threads) and wall time, per call of all views, medians over --repeats.

    .venv/bin/python bench/profile_render.py --grid 128 --views 4 --el 30 --threads 1 2

Wall times need a quiet machine (the 1-minute load average is printed); CPU times of one
thread do not.  "busiest thread" is the largest CPU time of one thread of the process over
the call (Linux per-thread CPU clocks): with the work split evenly it is about half the total,
and about the wall time an idle machine would show (a spinning idle thread adds to it, so
it is an upper bound where the other thread was preempted).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numba
import numpy as np
from bench_render import AZIMUTHS, H_RANGE, K_MM, S

from compiler.model.geometry import Grid
from compiler.render import smooth_nb
from compiler.render.rays import trace_view

PARTS = ("forward", "plan", "adjoint", "reduce")


def thread_cpu() -> dict[int, float]:
    """CPU seconds of every thread of this process (CLOCK_THREAD_CPUTIME of each task id)."""
    out = {}
    for tid in map(int, os.listdir("/proc/self/task")):
        try:
            out[tid] = time.clock_gettime(((~tid) << 3) | 6)  # the kernel's per-thread clock id
        except OSError:  # the thread ended
            pass
    return out


class Clock:
    """Sums of CPU and wall time per part."""

    def __init__(self) -> None:
        self.cpu = dict.fromkeys(PARTS, 0.0)
        self.wall = dict.fromkeys(PARTS, 0.0)

    def wrap(self, part: str, fn):
        def timed(*args):
            c0, t0 = time.process_time(), time.perf_counter()
            out = fn(*args)
            self.cpu[part] += time.process_time() - c0
            self.wall[part] += time.perf_counter() - t0
            return out
        return timed


def instrument(clock: Clock) -> None:
    """Route smooth_nb's compiled calls through the clock (module attributes, as dispatched)."""
    for name, part in (("smooth_forward", "forward"), ("smooth_forward_serial", "forward"),
                       ("plan_chunks", "plan"), ("smooth_adjoint", "adjoint"),
                       ("smooth_adjoint_serial", "adjoint"), ("reduce_bands", "reduce"),
                       ("reduce_bands_serial", "reduce")):
        setattr(smooth_nb, name, clock.wrap(part, getattr(smooth_nb, name)))


def profile(n: int, views: int, el: float, threads: int, repeats: int) -> dict:
    numba.set_num_threads(threads)
    grid = Grid(float(n), float(n), n, n)
    rng = np.random.default_rng(1234 + n)
    heights = rng.uniform(*H_RANGE, grid.shape)
    colors = rng.uniform(0.0, 1.0, (*grid.shape, 3))
    rays = [trace_view(grid, az, el, H_RANGE[1], s=S) for az in AZIMUTHS[views]]
    adjoint = rng.normal(size=(views, n, n, 3))

    def call() -> None:
        for v, r in enumerate(rays):
            _, cache = smooth_nb.smooth_fwd(heights, colors, r, K_MM, "tanh")
            smooth_nb.smooth_vjp(cache, adjoint[v])

    call()
    runs = []
    for _ in range(repeats):
        clock = Clock()
        saved = {k: getattr(smooth_nb, k) for k in vars(smooth_nb)}
        instrument(clock)
        try:
            before = thread_cpu()
            c0, t0 = time.process_time(), time.perf_counter()
            call()
            cpu, wall = time.process_time() - c0, time.perf_counter() - t0
            after = thread_cpu()
        finally:
            for k, v in saved.items():
                setattr(smooth_nb, k, v)
        clock.cpu["between"], clock.wall["between"] = (cpu - sum(clock.cpu.values()),
                                                       wall - sum(clock.wall.values()))
        clock.cpu["total"], clock.wall["total"] = cpu, wall
        clock.cpu["busiest"] = max(t - before.get(k, 0.0) for k, t in after.items())
        runs.append(clock)
    keys = (*PARTS, "between", "total")
    return {"crossings": sum(r.crossings for r in rays),
            "cpu": {k: statistics.median(c.cpu[k] for c in runs) for k in (*keys, "busiest")},
            "wall": {k: statistics.median(c.wall[k] for c in runs) for k in keys}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grid", type=int, default=128)
    ap.add_argument("--views", type=int, default=4, choices=sorted(AZIMUTHS))
    ap.add_argument("--el", type=float, default=30.0)
    ap.add_argument("--threads", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args(argv)
    print(f"{args.grid} x {args.grid} x {args.views} views, el {args.el:g}; numba "
          f"{numba.__version__}, load {os.getloadavg()[0]:.2f}; ms per call (all views)")
    print("| thr | " + " | ".join(f"{k} CPU / wall" for k in (*PARTS, "between", "total"))
          + " | busiest thread CPU | ns/x wall | ns/x busiest |")
    print("|---:|" + "---:|" * (len(PARTS) + 5))
    for thr in args.threads:
        r = profile(args.grid, args.views, args.el, thr, args.repeats)
        cells = [f"{r['cpu'][k] * 1e3:.2f} / {r['wall'][k] * 1e3:.2f}" for k in (*PARTS, "between", "total")]
        ns = r["wall"]["total"] / r["crossings"] * 1e9
        busy = r["cpu"]["busiest"]
        print(f"| {thr} | " + " | ".join(cells) + f" | {busy * 1e3:.2f} | {ns:.1f} | "
              f"{busy / r['crossings'] * 1e9:.1f} |")
    print(f"threading layer {numba.threading_layer()}, load {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
