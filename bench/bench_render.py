"""Benchmark of the smooth renderer + hand-written adjoint against a JAX autograd version.

Three implementations of the same model: parallax (the NumPy reference, PARALLAX_KERNEL=numpy),
numba (the compiled kernel of compiler/render/smooth_nb.py, what render_smooth runs by
default) and jax (bench/jax_model.py).  ``make bench`` runs ``bench_render.py --out
bench/results.json``; see bench/README.md for what is measured and how.  Every measurement
runs in its own subprocess (pinned with taskset, thread counts set through the environment)
so that peak memory, thread limits and numba's cache do not leak from one configuration to
the next.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

GRIDS = (32, 64, 128, 256)
VIEWS = (2, 4)
ELEVATIONS = (30.0, 60.0)
THREADS = (1, 2)
IMPLS = ("parallax", "numba", "jax")
#: the configuration of the issue's targets (grid, views, elevation)
TARGET = (128, 4, 30.0)
#: issue 24: two-thread wall time at most this fraction of one thread's
SCALING = 0.6
S = 2
K_MM = 0.05
#: view azimuths (degrees): spread around the plate, none axis-aligned
AZIMUTHS = {2: (250.0, 70.0), 4: (250.0, 340.0, 70.0, 160.0)}
H_RANGE = (0.3, 4.0)  # bar widths


# --- worker: one configuration, one implementation ------------------------------------------


def _status_kb(key: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    raise KeyError(key)


def _reset_peak() -> bool:
    """Reset the kernel's resident-set high-water mark (VmHWM) of this process."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _peak_rss_kb(fn) -> tuple[int, bool]:
    """Resident-set growth (kB) while fn runs once, above the resident set before it.

    glibc keeps freed heap pages and raises its mmap threshold after large frees, so
    memory freed by earlier work would be silently reused and not show up.  Before
    measuring, trim the heap and pin the mmap threshold (mallopt), so that every large
    buffer of fn is a fresh mapping that is counted, the same way for NumPy and XLA.
    """
    import ctypes

    libc = ctypes.CDLL("libc.so.6")
    m_mmap_threshold = -3
    libc.mallopt(m_mmap_threshold, 128 * 1024)
    libc.malloc_trim(0)
    baseline = _status_kb("VmRSS")
    exact = _reset_peak()
    fn()
    return _status_kb("VmHWM") - baseline, exact


def _times(fn, repeats: int) -> tuple[float, float, float]:
    """(median wall, min wall, median CPU time of the whole process) of fn, s.

    On a machine shared with other jobs the wall time includes time spent preempted; the
    process CPU time does not, and for one thread on one core it is the wall time an idle
    machine would show.
    """
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), min(wall), statistics.median(cpu)


def _problem(cfg: dict):
    """(grid, heights, colors, rays per view, adjoint images) of a configuration (seeded)."""
    import numpy as np

    from compiler.model.geometry import Grid
    from compiler.render.rays import trace_view

    n, n_views, el = cfg["grid"], cfg["views"], cfg["elevation"]
    w = 1.0
    grid = Grid(n * w, n * w, n, n)
    rng = np.random.default_rng(1234 + n)
    heights = rng.uniform(*H_RANGE, grid.shape) * w
    colors = rng.uniform(0.0, 1.0, (*grid.shape, 3))
    rays = [trace_view(grid, az, el, H_RANGE[1] * w, s=S) for az in AZIMUTHS[n_views]]
    return grid, heights, colors, rays, rng.normal(size=(n_views, n, n, 3))


def _parallax_fns(cfg: dict, prob):
    """(forward, forward_adjoint, first-call seconds or None, one view's f+a) of render_smooth:
    the NumPy reference, or the numba kernel (checked against the reference up to 64 x 64).

    NumPy runs on one core whatever the thread count; a thread pool over views was measured
    slower (the GIL is held in bincount and between ufunc calls), so with two cores parallax
    simply has the second one free.  The numba kernel runs its rays on
    numba.get_num_threads() threads."""
    import numpy as np

    from compiler.render.smooth import render_smooth, render_smooth_vjp

    _, heights, colors, rays, adjoint = prob

    def forward():
        return [render_smooth(heights, colors, r, K_MM, "tanh")[0] for r in rays]

    def one(v):
        img, cache = render_smooth(heights, colors, rays[v], K_MM, "tanh")
        return img, render_smooth_vjp(cache, adjoint[v])

    def forward_adjoint():
        out = [one(v) for v in range(len(rays))]
        return sum(o[1][0] for o in out), sum(o[1][1] for o in out)

    first_call_s = None
    if cfg["impl"] == "numba":
        import numba

        numba.set_num_threads(cfg["threads"])
        t0 = time.perf_counter()
        got = forward_adjoint()  # the first call compiles or loads the cached kernels
        first_call_s = time.perf_counter() - t0
        if cfg["grid"] <= 64:  # same model: compare with the NumPy reference once
            os.environ["PARALLAX_KERNEL"] = "numpy"
            want = forward_adjoint()
            os.environ["PARALLAX_KERNEL"] = "numba"
            for g, w_ in zip(got, want, strict=True):
                np.testing.assert_allclose(g, w_, rtol=1e-9, atol=1e-9 * np.abs(w_).max())
    return forward, forward_adjoint, first_call_s, one


def _jax_fns(cfg: dict, prob, px_one):
    """(forward, forward_adjoint) of bench/jax_model.py, compiled, checked against parallax's
    one-view f+a px_one up to 64 x 64."""
    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    import jax_model

    grid, heights, colors, rays, adjoint = prob
    fwd, fwd_adj, (cell, off) = jax_model.make_model(rays, K_MM)
    h_j = jax.numpy.asarray(heights.ravel())
    c_j = jax.numpy.asarray(colors.reshape(-1, 3))
    adj_j = jax.numpy.asarray(adjoint)
    fwd_c = fwd.lower(h_j, c_j, cell, off).compile()
    fwd_adj_c = fwd_adj.lower(h_j, c_j, adj_j, cell, off).compile()
    if cfg["grid"] <= 64:  # same model: compare with parallax once
        img, d_h, d_c = fwd_adj_c(h_j, c_j, adj_j, cell, off)
        ref = [px_one(v) for v in range(len(rays))]
        np.testing.assert_allclose(np.asarray(img), np.stack([o[0] for o in ref]), atol=1e-9)
        np.testing.assert_allclose(np.asarray(d_h).reshape(grid.shape),
                                   sum(o[1][0] for o in ref), rtol=1e-7, atol=1e-7)
        del img, d_h, d_c, ref

    def forward():
        return fwd_c(h_j, c_j, cell, off).block_until_ready()

    def forward_adjoint():
        return jax.block_until_ready(fwd_adj_c(h_j, c_j, adj_j, cell, off))

    return forward, forward_adjoint


def worker(cfg: dict) -> dict:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    prob = _problem(cfg)
    n, n_views, el, threads = cfg["grid"], cfg["views"], cfg["elevation"], cfg["threads"]
    crossings = sum(r.crossings for r in prob[3])
    repeats = cfg["repeats"]
    forward, forward_adjoint, first_call_s, px_one = _parallax_fns(cfg, prob)
    if cfg["impl"] == "jax":
        forward, forward_adjoint = _jax_fns(cfg, prob, px_one)
    forward()  # warm-up (caches, page faults); JAX is already compiled
    forward_adjoint()
    t_fwd, t_fwd_min, t_fwd_cpu = _times(forward, repeats)
    t_fa, t_fa_min, t_fa_cpu = _times(forward_adjoint, repeats)
    peak_kb, exact_peak = _peak_rss_kb(forward_adjoint)
    traced_mb = None
    if cfg["impl"] == "parallax":
        import tracemalloc  # NumPy reports its buffers to tracemalloc; XLA's are invisible

        tracemalloc.start()
        forward_adjoint()
        traced_mb = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
    return {
        "impl": cfg["impl"],
        "grid": n,
        "views": n_views,
        "s": S,
        "elevation": el,
        "threads": threads,
        "forward_s": t_fwd,
        "forward_adjoint_s": t_fa,
        "forward_min_s": t_fwd_min,
        "forward_cpu_s": t_fwd_cpu,
        "forward_adjoint_cpu_s": t_fa_cpu,
        "forward_adjoint_min_s": t_fa_min,
        "peak_mb": peak_kb / 1024.0,
        "peak_tracemalloc_mb": traced_mb,
        "ns_per_crossing": t_fa / crossings * 1e9,
        "ns_per_crossing_min": t_fa_min / crossings * 1e9,
        "ns_per_crossing_cpu": t_fa_cpu / crossings * 1e9,
        "load_avg_1min": os.getloadavg()[0],
        "crossings": crossings,
        "repeats": repeats,
        "peak_exact": exact_peak,
        "first_call_s": first_call_s,
    }


def compile_probe() -> dict:
    """Times of import and first calls of the compiled kernels in a fresh process (run twice
    on one NUMBA_CACHE_DIR: the first compiles, the second loads the cache)."""
    import numpy as np

    t0 = time.perf_counter()
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from compiler.model.geometry import Grid
    from compiler.render.faces import render_faces, render_faces_vjp
    from compiler.render.rays import trace_view
    from compiler.render.smooth import render_smooth, render_smooth_vjp
    from compiler.render.smooth_nb import smooth_fwd  # noqa: F401  (imports numba)

    t_import = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    out: dict = {"impl": "numba-first-call", "import_s": t_import}
    # 8 x 8 bars run the serial drivers, 64 x 64 (180 k slots) the parallel ones
    for n, key in ((8, "serial"), (64, "parallel")):
        grid = Grid(float(n), float(n), n, n)
        heights = rng.uniform(*H_RANGE, grid.shape)
        rays = trace_view(grid, 250.0, 30.0, H_RANGE[1], s=S)
        d_img = rng.normal(size=(rays.height, rays.width, 3))
        t0 = time.perf_counter()
        render_smooth_vjp(render_smooth(heights, rng.random((n, n, 3)), rays, K_MM)[1], d_img)
        out[f"smooth_{key}_first_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        render_faces_vjp(render_faces(heights, rng.random((n, n, 5, 3)), rays, K_MM)[1], d_img)
        out[f"faces_{key}_first_s"] = time.perf_counter() - t0
    return out


# --- driver ---------------------------------------------------------------------------------


def _env(threads: int, impl: str = "parallax") -> dict:
    env = dict(os.environ)
    t = str(threads)
    env.update(OMP_NUM_THREADS=t, OPENBLAS_NUM_THREADS=t, MKL_NUM_THREADS=t, NUMBA_NUM_THREADS=t,
               JAX_PLATFORMS="cpu", TF_CPP_MIN_LOG_LEVEL="2",
               PARALLAX_KERNEL="numba" if impl == "numba" else "numpy")
    if threads == 1:
        env["XLA_FLAGS"] = ("--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1 "
                            "--xla_force_host_platform_device_count=1")
    else:
        env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={threads}"
    return env


def run_one(cfg: dict, cache_dir: str | None = None) -> dict:
    cores = ",".join(str(i) for i in range(cfg["threads"]))
    cmd = ["taskset", "-c", cores, sys.executable, __file__, "--worker", json.dumps(cfg)]
    env = _env(cfg["threads"], cfg.get("impl", "parallax"))
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run(cmd, env=env, capture_output=True, text=True,
                         check=False, cwd=Path(__file__).parent, timeout=600)
    if out.returncode != 0:
        raise RuntimeError(f"worker failed for {cfg}:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _fmt_ms(x: float) -> str:
    return f"{x * 1e3:.1f}"


def write_markdown(records: list[dict], path: Path, wall_s: float) -> None:
    runs = [r for r in records if "grid" in r]  # the first-call probes have no configuration
    by = {(r["impl"], r["grid"], r["views"], r["elevation"], r["threads"]): r for r in runs}
    loads = [r["load_avg_1min"] for r in runs]
    lines = [
        "# Smooth renderer benchmark: parallax (NumPy, hand-written adjoint), its compiled kernel "
        "(numba) and JAX (jit, autograd)",
        "",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; float64; s = {S}; heights uniform in "
        f"[{H_RANGE[0]}, {H_RANGE[1]}] bar widths; tanh, k = {K_MM} mm (bar width 1 mm). "
        f"Times are medians of >= 5 runs after warm-up; whole run {wall_s:.0f} s; "
        f"1-min load average during the run {min(loads):.1f} .. {max(loads):.1f} "
        "(on 2 cores: above ~2 means other jobs were competing and wall times are inflated).",
        "",
        "fwd / f+a: forward, forward + adjoint for all views (ms). peak: MB above the resident "
        "set after inputs were built. ns/x: forward+adjoint ns per ray-cell crossing. "
        "ratio: jax / parallax of the medians (> 1 means parallax is faster or smaller); "
        "(of mins): the same ratio of the fastest runs; (CPU, 1 thr): of the median process "
        "CPU times, which leave out time spent preempted by other jobs (1-thread runs only).",
        "",
        "| grid | views | el | thr | px fwd | jax fwd | px f+a | jax f+a | f+a ratio "
        "| (of mins) | (CPU, 1 thr) | px peak | jax peak | mem ratio | px ns/x | jax ns/x "
        "| px ns/x CPU |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for thr in THREADS:
        for views in VIEWS:
            for el in ELEVATIONS:
                for n in GRIDS:
                    p, j = by.get(("parallax", n, views, el, thr)), by.get(("jax", n, views, el, thr))
                    if p is None or j is None:
                        continue
                    cpu_ratio = (f"{j['forward_adjoint_cpu_s'] / p['forward_adjoint_cpu_s']:.2f}"
                                 if thr == 1 else "-")
                    lines.append(
                        f"| {n} | {views} | {el:g} | {thr} | {_fmt_ms(p['forward_s'])} | "
                        f"{_fmt_ms(j['forward_s'])} | {_fmt_ms(p['forward_adjoint_s'])} | "
                        f"{_fmt_ms(j['forward_adjoint_s'])} | "
                        f"{j['forward_adjoint_s'] / p['forward_adjoint_s']:.2f} | "
                        f"{j['forward_adjoint_min_s'] / p['forward_adjoint_min_s']:.2f} | "
                        f"{cpu_ratio} | {p['peak_mb']:.0f} | {j['peak_mb']:.0f} | "
                        f"{j['peak_mb'] / max(p['peak_mb'], 1e-9):.2f} | "
                        f"{p['ns_per_crossing']:.0f} | {j['ns_per_crossing']:.0f} | "
                        f"{p['ns_per_crossing_cpu']:.0f} |")
    lines += ["", "## Targets", ""]
    for thr in THREADS:
        for el in ELEVATIONS:
            p, j = by.get(("parallax", 128, 4, el, thr)), by.get(("jax", 128, 4, el, thr))
            if p and j:
                ratio = j["forward_adjoint_s"] / p["forward_adjoint_s"]
                ratio_min = j["forward_adjoint_min_s"] / p["forward_adjoint_min_s"]
                ratio_cpu = j["forward_adjoint_cpu_s"] / p["forward_adjoint_cpu_s"]
                cpu_txt = f", of CPU times {ratio_cpu:.2f}" if thr == 1 else ""
                lines.append(
                    f"- 128x128 x 4 views, el {el:g}, {thr} thread(s): f+a jax/parallax = "
                    f"{ratio:.2f} (of minima {ratio_min:.2f}{cpu_txt}; target >= 2: "
                    f"{'met' if ratio >= 2 else 'MISSED'}); peak "
                    f"{p['peak_mb']:.0f} MB vs jax {j['peak_mb']:.0f} MB "
                    f"({'met' if p['peak_mb'] <= j['peak_mb'] else 'MISSED'})")
    for thr in THREADS:
        for views in VIEWS:
            for el in ELEVATIONS:
                recs = [by[("parallax", n, views, el, thr)] for n in GRIDS
                        if ("parallax", n, views, el, thr) in by]
                if recs:
                    ns = [r["ns_per_crossing"] for r in recs]
                    ns_min = [r["ns_per_crossing_min"] for r in recs]
                    ns_cpu = [r["ns_per_crossing_cpu"] for r in recs]
                    spread, spread_min = max(ns) / min(ns), max(ns_min) / min(ns_min)
                    spread_cpu = max(ns_cpu) / min(ns_cpu)
                    lines.append(
                        f"- parallax ns/crossing 32..256, {views} views, el {el:g}, {thr} "
                        f"thread(s): {' / '.join(f'{x:.0f}' for x in ns)}, max/min {spread:.2f}"
                        f" (of fastest runs: {' / '.join(f'{x:.0f}' for x in ns_min)}, "
                        f"{spread_min:.2f}; CPU time: {' / '.join(f'{x:.0f}' for x in ns_cpu)}, "
                        f"{spread_cpu:.2f}; target <= 1.5: "
                        f"{'met' if spread <= 1.5 else 'MISSED'})")
    lines += numba_section(records, by)
    path.write_text("\n".join(lines) + "\n")


KERNEL_SECTION = "## Compiled kernel (numba, compiler/render/smooth_nb.py)"


def write_kernel_markdown(records: list[dict], path: Path, wall_s: float) -> None:
    """The compiled kernel's section alone (a run with --impls numba; NumPy / JAX columns '-'):
    replaces that section of an existing path up to the next '## ' heading, keeping the rest,
    else writes the section as the whole file."""
    runs = [r for r in records if "grid" in r]
    by = {(r["impl"], r["grid"], r["views"], r["elevation"], r["threads"]): r for r in runs}
    loads = [r["load_avg_1min"] for r in runs]
    lines = numba_section(records, by)  # starts with "", the heading, ""
    lines[3:3] = [f"Run alone (`bench_render.py --impls numba`): {platform.processor() or platform.machine()}, "
                  f"{os.cpu_count()} cores, Python {platform.python_version()}; numba {_numba_layer()}; "
                  f"whole run {wall_s:.0f} s; 1-min load average during the run {min(loads):.1f} .. "
                  f"{max(loads):.1f} (on 2 cores, above ~2 other jobs competed: wall times inflated, "
                  "2-thread ones most).", ""]
    text = path.read_text() if path.exists() else ""
    if KERNEL_SECTION in text:
        head, rest = text.split(KERNEL_SECTION, 1)
        nxt = rest.find("\n## ")
        tail = rest[nxt:] if nxt >= 0 else "\n"
        path.write_text(head.rstrip("\n") + "\n" + "\n".join(lines) + "\n" + tail)
    else:
        path.write_text("\n".join(lines).lstrip("\n") + "\n")


def _numba_layer() -> str:
    """numba's version and the threading layer a parallel kernel runs on here."""
    out = subprocess.run([sys.executable, "-c", "import numba as nb\n@nb.njit(parallel=True)\n"
                          "def f(n):\n    s = 0\n    for i in nb.prange(n):\n        s += i\n    return s\n"
                          "f(4); print(nb.__version__, nb.threading_layer())"],
                         capture_output=True, text=True, check=False, env=_env(2, "numba"))
    return " (".join(out.stdout.split()) + " threading layer)" if out.returncode == 0 else "?"


def numba_section(records: list[dict], by: dict) -> list[str]:
    """The compiled kernel's rows, first-call times and targets (markdown lines)."""
    probes = [r for r in records if r["impl"] == "numba-first-call"]
    lines = ["", KERNEL_SECTION, ""]
    if len(probes) == 2:
        cold, warm = probes

        def firsts(r: dict, fmt: str) -> str:
            return "; ".join(
                f"{name} {r[f'{key}_serial_first_s']:{fmt}} s (serial) + "
                f"{r[f'{key}_parallel_first_s']:{fmt}} s (parallel)"
                for name, key in (("render_smooth + vjp", "smooth"), ("render_faces + vjp", "faces")))

        lines += [
            "First calls in a fresh process (an 8 x 8 problem for the serial drivers, then "
            "64 x 64 for the parallel ones: nearly all compile or cache load).", "",
            f"- empty cache (NUMBA_CACHE_DIR a new temporary folder): import "
            f"{cold['import_s']:.1f} s; {firsts(cold, '.1f')}",
            f"- that cache filled: import {warm['import_s']:.1f} s; {firsts(warm, '.2f')}",
        ]
    lines += [
        "",
        "Same problems and timing as above; numba.set_num_threads(thr). ns/x: forward+adjoint ns "
        "per crossing from the median wall time; (min): from the fastest run; CPU: from the "
        "median process CPU time (all threads summed, so at 2 threads it is the total work, not "
        "a wall time). vs: f+a time of NumPy (parallax) or JAX over the kernel's, medians and "
        "(of mins).",
        "",
        "| grid | views | el | thr | fwd | f+a | ns/x | (min) | ns/x CPU | peak MB | vs NumPy "
        "| vs JAX | (of mins) |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for thr in THREADS:
        for views in VIEWS:
            for el in ELEVATIONS:
                for n in GRIDS:
                    nb_, p, j = (by.get((impl, n, views, el, thr)) for impl in ("numba", "parallax", "jax"))
                    if nb_ is None:
                        continue
                    vs_np = f"{p['forward_adjoint_s'] / nb_['forward_adjoint_s']:.1f}" if p else "-"
                    vs_j = f"{j['forward_adjoint_s'] / nb_['forward_adjoint_s']:.1f}" if j else "-"
                    vs_jm = (f"{j['forward_adjoint_min_s'] / nb_['forward_adjoint_min_s']:.1f}"
                             if j else "-")
                    lines.append(
                        f"| {n} | {views} | {el:g} | {thr} | {_fmt_ms(nb_['forward_s'])} | "
                        f"{_fmt_ms(nb_['forward_adjoint_s'])} | {nb_['ns_per_crossing']:.1f} | "
                        f"{nb_['ns_per_crossing_min']:.1f} | {nb_['ns_per_crossing_cpu']:.1f} | "
                        f"{nb_['peak_mb']:.1f} | {vs_np} | {vs_j} | {vs_jm} |")
    lines += ["", "### Targets (numba)", ""]
    n, views, el = TARGET
    for thr in THREADS:
        nb_, j = by.get(("numba", n, views, el, thr)), by.get(("jax", n, views, el, thr))
        if nb_ is None:
            continue
        ns = nb_["ns_per_crossing"]
        line = (f"- {n}x{n} x {views} views, el {el:g}, {thr} thread(s): f+a "
                f"{_fmt_ms(nb_['forward_adjoint_s'])} ms = {ns:.1f} ns/crossing wall (fastest run "
                f"{nb_['ns_per_crossing_min']:.1f}, CPU {nb_['ns_per_crossing_cpu']:.1f}); target "
                f"<= 10: {'met' if ns <= 10 else 'MISSED'}")
        if j:
            ratio = j["forward_adjoint_s"] / nb_["forward_adjoint_s"]
            ratio_min = j["forward_adjoint_min_s"] / nb_["forward_adjoint_min_s"]
            line += f"; jax/numba {ratio:.1f} (of minima {ratio_min:.1f})"
            if thr == max(THREADS):
                line += f", target >= 10 with both cores: {'met' if ratio >= 10 else 'MISSED'}"
            line += f"; peak {nb_['peak_mb']:.1f} MB vs jax {j['peak_mb']:.0f} MB"
        lines.append(line)
    lines += scaling_targets(by)
    loads = [r["load_avg_1min"] for r in records if r["impl"] == "numba"]
    if loads:
        lines.append(f"- 1-min load average during the numba runs: {min(loads):.1f} .. {max(loads):.1f}")
    return lines


def scaling_targets(by: dict) -> list[str]:
    """Issue 24's two-core target: f+a wall with 2 threads / with 1 thread <= SCALING at every
    grid size (markdown lines, one per views x elevation; medians, and of the fastest runs)."""
    lines = []
    for views in VIEWS:
        for el in ELEVATIONS:
            pairs = [(n, by.get(("numba", n, views, el, 1)), by.get(("numba", n, views, el, 2)))
                     for n in GRIDS]
            pairs = [(n, a, b) for n, a, b in pairs if a and b]
            if not pairs:
                continue
            med = [b["forward_adjoint_s"] / a["forward_adjoint_s"] for _, a, b in pairs]
            mins = [b["forward_adjoint_min_s"] / a["forward_adjoint_min_s"] for _, a, b in pairs]
            ok = all(r <= SCALING for r in med)
            lines.append(
                f"- 2 / 1 thread(s) f+a wall, {views} views, el {el:g}, grids "
                f"{' / '.join(str(n) for n, _, _ in pairs)}: {' / '.join(f'{r:.2f}' for r in med)} "
                f"(of fastest runs {' / '.join(f'{r:.2f}' for r in mins)}); target <= {SCALING} at "
                f"every grid: {'met' if ok else 'MISSED'}")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("bench/results.json"))
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--grids", type=int, nargs="*", default=list(GRIDS))
    ap.add_argument("--quick", action="store_true", help="one config per grid, 1 thread")
    ap.add_argument("--impls", nargs="*", choices=IMPLS, default=list(IMPLS),
                    help="a subset; numba alone writes only the kernel's section")
    ap.add_argument("--views", type=int, nargs="*", default=list(VIEWS))
    ap.add_argument("--elevations", type=float, nargs="*", default=list(ELEVATIONS))
    ap.add_argument("--threads", type=int, nargs="*", default=list(THREADS))
    ap.add_argument("--kernel-section", type=Path,
                    help="with --impls numba: replace the kernel's section of this markdown file "
                         "(bench/results.md) instead of writing --out's .md")
    ap.add_argument("--no-probe", action="store_true",
                    help="skip the first-call probes; the numba runs use the user's kernel cache")
    args = ap.parse_args(argv)
    if args.worker:
        cfg = json.loads(args.worker)
        print(json.dumps(compile_probe() if cfg.get("probe") else worker(cfg)))
        return 0
    t0 = time.perf_counter()
    cache_dir = tempfile.mkdtemp(prefix="parallax-numba-")  # empty: the first probe compiles
    probe = {"probe": "compile", "impl": "numba", "threads": max(THREADS)}
    records = [] if args.no_probe else [run_one(probe, cache_dir) for _ in range(2)]
    if args.no_probe:
        shutil.rmtree(cache_dir, ignore_errors=True)
        cache_dir = None
    for label, r in zip(("compile", "cached"), records, strict=False):
        print(f"numba first calls ({label}): " + ", ".join(
            f"{k[:-8]} {v:.2f} s" for k, v in r.items() if k.endswith("_first_s")), flush=True)
    threads = (1,) if args.quick else tuple(args.threads)
    views_list = (4,) if args.quick else tuple(args.views)
    els = (30.0,) if args.quick else tuple(args.elevations)
    # one configuration's thread counts back to back, so that a change of the machine's load
    # between them shows in both
    for views in views_list:
        for el in els:
            for n in args.grids:
                for thr in threads:
                    for impl in args.impls:
                        cfg = {"impl": impl, "grid": n, "views": views, "elevation": el,
                               "threads": thr, "repeats": 7 if n <= 64 else 5}
                        rec = run_one(cfg, cache_dir if impl == "numba" else None)
                        records.append(rec)
                        print(f"{impl:8s} n={n:3d} v={views} el={el:g} thr={thr}: "
                              f"fwd {rec['forward_s'] * 1e3:8.1f} ms  f+a "
                              f"{rec['forward_adjoint_s'] * 1e3:8.1f} ms  peak "
                              f"{rec['peak_mb']:7.1f} MB  {rec['ns_per_crossing']:6.0f} ns/x",
                              flush=True)
    wall = time.perf_counter() - t0
    if cache_dir is not None:
        shutil.rmtree(cache_dir, ignore_errors=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(records, indent=1) + "\n")
    if set(args.impls) == {"numba"}:
        write_kernel_markdown(records, args.kernel_section or args.out.with_suffix(".md"), wall)
    else:
        write_markdown(records, args.out.with_suffix(".md"), wall)
    print(f"wrote {args.out} and {args.out.with_suffix('.md')} in {wall:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
