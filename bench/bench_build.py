"""End-to-end build benchmark: wall time, CPU time and peak memory per stage of whole builds.

``make bench-build`` (part of ``make bench``, after the renderer benchmark) runs
``bench_build.py --out bench/results.json``: it builds every example spec (``specs/*.yaml``)
and the four-view photo specs of ``bench/specs/`` (64 x 64 and 128 x 128 bars, default
effort, every default output including STEP and the POV-Ray validation), and issue 24's
256 x 256 two-view plate with the viewing model (``two-photos-256``, tiled) and its untiled
128 x 128 reference (``two-photos-256-ref128``), one after another,
each in a fresh process, and writes

- ``bench/results.json``: the renderer benchmark's records, plus one ``{"impl": "build", ...}``
  record per build (earlier build records are replaced);
- ``bench/results.md``: the section "End-to-end builds" after the renderer tables (an
  earlier such section is replaced), with the issue's targets marked met / MISSED.

Each build runs in ``bench_build.py --child SPEC OUT RESULT``, which wraps
``compiler.build.pipeline.run_stage`` (behaviour unchanged) to record per stage the wall time,
the process CPU time (own and of finished children), the peak resident set of the build
process during the stage (VmHWM, reset through ``/proc/self/clear_refs`` before each stage)
and the largest POV-Ray process (``compiler.validate.povrun.PovRunner.max_rss_mb``, sampled from
/proc: ``getrusage`` of a child exec'd from a large parent reports the parent's peak, which
is what ``timings.json``'s ``children_peak_rss_mb`` shows), then runs ``python -m compiler
build``'s own entry point.  Before the builds a small warm-up build fills numba's on-disk
cache if it is empty (its time is reported, not counted in any build).  See bench/README.md.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
#: the stages reported in columns (the others are summed into "other")
COLUMNS = ("optimise", "exact metrics", "mesh", "emit", "validate", "report")
#: issue 24's targets: spec name -> (wall s, peak MB)
TARGETS = {"photo4-64": (60.0, 800.0), "photo4-128": (180.0, 1500.0), "two-photos-256": (900.0, 2000.0)}
#: issue 24's quality target: spec name -> (reference spec name, dB): every figure of viewing.md
#: within this of the reference's (the 256 x 256 tiled plate against the untiled 128 x 128 one)
FIGURE_TARGETS = {"two-photos-256": ("two-photos-256-ref128", 1.0)}
FIGURES = ("ideal", "cone", "persp", "lit")
SECTION = "## End-to-end builds (bench/bench_build.py)"

WARMUP_SPEC = """\
# bench_build.py warm-up: every kernel a build uses, on a tiny design (fills numba's cache)
name: bench-warmup
surface: {size_mm: [16, 16], bars: [8, 8], height_mm: [0.3, 3.0], base_mm: 1.0}
views:
  - {name: a, azimuth: 0, elevation: 40, image: IMAGE}
  - {name: b, azimuth: 180, elevation: 40, image: IMAGE}
optimize: {seed: 0, effort: draft}
outputs: [scad]
allow_outside: true
"""


# --- child: one build, measured per stage ----------------------------------------------------



def _stage_cells(stages: dict, key: str, fmt: str) -> list[str]:
    """One table row's cells: each of COLUMNS' stage figure ``key`` formatted, "-" if absent."""
    return [fmt.format(stages[c][key]) if c in stages else "-" for c in COLUMNS]

def _hwm_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def _reset_hwm() -> None:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def _cpu() -> tuple[float, float]:
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime, kids.ru_utime + kids.ru_stime


def child(spec: str, out_root: str, result: str) -> int:
    """Build ``spec`` into ``out_root`` with the CLI's entry point, measuring every stage."""
    t_start = time.perf_counter()
    load_start = os.getloadavg()
    import compiler.build.pipeline as pipeline
    from compiler.__main__ import main
    from compiler.validate import povrun

    stages: dict[str, dict[str, float]] = {}
    run_stage = pipeline.run_stage

    def measured(b: Any, stage: Any) -> Any:
        _reset_hwm()
        povrun.PovRunner.max_rss_mb = 0.0
        cpu0, kids0 = _cpu()
        t0 = time.perf_counter()
        try:
            return run_stage(b, stage)
        finally:
            cpu1, kids1 = _cpu()
            stages[stage.name] = {"wall_s": time.perf_counter() - t0, "cpu_s": cpu1 - cpu0,
                                  "children_cpu_s": kids1 - kids0, "peak_rss_mb": _hwm_mb(),
                                  "povray_peak_rss_mb": povrun.PovRunner.max_rss_mb}

    pipeline.run_stage = measured
    t_build = time.perf_counter()
    try:
        rc = main(["build", spec, "--out", out_root, "--quiet", "--allow-outside"])  # bench specs read specs/images
    finally:
        pipeline.run_stage = run_stage
    t_end = time.perf_counter()
    name = _spec_name(spec)
    timings_path = Path(out_root) / name / "timings.json"
    timings = json.loads(timings_path.read_text()) if rc == 0 and timings_path.is_file() else None
    Path(result).write_text(json.dumps({
        "rc": rc, "stages": stages, "timings_json": timings,
        "import_s": t_build - t_start, "build_s": t_end - t_build,
        "process_peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "load_start": load_start[0], "load_end": os.getloadavg()[0],
    }))
    return rc


def _spec_name(spec: str) -> str:
    for line in Path(spec).read_text().splitlines():
        if line.startswith("name:"):
            return line.split(":", 1)[1].split("#")[0].strip().strip("'\"")
    return Path(spec).stem


# --- parent: every spec, one fresh process each ----------------------------------------------


def run_build(spec: Path, out_root: Path) -> dict[str, Any]:
    """Build one spec in a fresh process; its record."""
    with tempfile.NamedTemporaryFile(prefix="parallax-bench-", suffix=".json", delete=False) as f:
        result = Path(f.name)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, __file__, "--child", str(spec), str(out_root),
                           str(result)], cwd=ROOT, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    try:
        rec = json.loads(result.read_text()) if result.stat().st_size else {"rc": proc.returncode}
    finally:
        result.unlink(missing_ok=True)
    name = _spec_name(str(spec))
    out = out_root / name
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file()) if out.is_dir() else 0
    files = sorted(p.name for p in out.iterdir() if p.is_file()) if out.is_dir() else []
    stages = rec.get("stages", {})
    peak = max((s["peak_rss_mb"] for s in stages.values()), default=0.0)
    pov = max((s["povray_peak_rss_mb"] for s in stages.values()), default=0.0)
    # while POV-Ray renders, the build process waits beside up to two POV-Ray processes
    validate = stages.get("validate", {})
    with_pov = max(peak, validate.get("peak_rss_mb", 0.0) + 2 * validate.get("povray_peak_rss_mb", 0.0))
    metrics, mse, viewing = {}, {}, {}
    if (out / "metrics.json").is_file():
        m = json.loads((out / "metrics.json").read_text())
        metrics = {v: {"psnr_ideal": x.get("psnr_ideal"), "psnr_lit": x.get("psnr_lit"),
                       "psnr_pov": x.get("psnr_pov")} for v, x in m.get("views", {}).items()}
        mse = dict(m.get("mse", {}))
        viewing = dict(m.get("optimizer", {}).get("viewing", m.get("viewing", {})))
    return {"impl": "build", "spec": str(spec.relative_to(ROOT)) if spec.is_relative_to(ROOT)
            else str(spec), "name": name, "rc": rec.get("rc", proc.returncode),
            "stderr_tail": proc.stderr.strip().splitlines()[-3:],
            "wall_s": wall, "import_s": rec.get("import_s"), "build_s": rec.get("build_s"),
            "stages": stages, "peak_rss_mb": peak, "povray_peak_rss_mb": pov,
            "peak_with_povray_mb": with_pov, "timings_json": rec.get("timings_json"),
            "load_start": rec.get("load_start"), "load_end": rec.get("load_end"),
            "out_bytes": size, "files": files, "metrics": metrics, "mse": mse, "optimised_for": viewing}


def warm_up(out_root: Path) -> float:
    """A tiny build that compiles numba's kernels into their on-disk cache if it is empty."""
    folder = Path(tempfile.mkdtemp(prefix="parallax-bench-warmup-"))
    try:
        spec = folder / "bench-warmup.yaml"
        spec.write_text(WARMUP_SPEC.replace("IMAGE", str(ROOT / "specs/images/fruit.jpg")))
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "compiler", "build", str(spec), "--out",
                        str(out_root), "--quiet", "--allow-outside"], cwd=ROOT, check=True, capture_output=True)
        return time.perf_counter() - t0
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _grid_views(spec: Path) -> tuple[str, int]:
    import yaml

    d = yaml.safe_load(spec.read_text())
    bars = d.get("surface", {}).get("bars", ["?", "?"])
    return f"{bars[0]} x {bars[1]}", len(d.get("views", []))


def markdown(records: list[dict[str, Any]], meta: dict[str, Any]) -> list[str]:
    """The "End-to-end builds" section of bench/results.md."""
    builds = [r for r in records if r.get("impl") == "build"]
    lines = [SECTION, "",
             f"Machine: {meta['machine']}; {meta['cores']} cores; Python {meta['python']}. "
             f"One run of `bench/bench_build.py` ({meta['wall_s']:.0f} s), builds one after "
             f"another, each a fresh `python -m compiler build` process (numba cache warm: the "
             f"warm-up build took {meta['warmup_s']:.1f} s). 1-minute load average "
             f"{meta['load_start']:.2f} at the start and {meta['load_end']:.2f} at the end: "
             "other sessions share this 2-core machine, so a load above ~2 means other jobs "
             "competed with the builds and stretched their wall times (the CPU column is what "
             "the build itself used; POV-Ray's CPU is in it).", "",
             "Wall seconds per stage (`other`: load spec, load targets, workspace, design, "
             "quality gate, publish); `total`: the whole process incl. Python start-up and "
             "imports; `CPU`: user + system seconds of the process and its POV-Ray children.", "",
             "| spec | bars | views | " + " | ".join(COLUMNS) + " | other | total | CPU | load |",
             "|---|---|---:|" + "---:|" * (len(COLUMNS) + 4)]
    for r in builds:
        st = r["stages"]
        cells = _stage_cells(st, "wall_s", "{:.1f}")
        other = sum(v["wall_s"] for k, v in st.items() if k not in COLUMNS)
        cpu = sum(v["cpu_s"] + v["children_cpu_s"] for v in st.values())
        rc = "" if r["rc"] == 0 else f" (exit {r['rc']})"
        lines.append(f"| {r['name']}{rc} | {r['bars']} | {r['views']} | " + " | ".join(cells)
                     + f" | {other:.1f} | **{r['wall_s']:.1f}** | {cpu:.0f} | "
                     f"{r['load_start']:.1f} -> {r['load_end']:.1f} |")
    lines += ["", "Peak resident memory (MB) of the build process during each stage (VmHWM reset "
              "before every stage); `POV-Ray`: the largest POV-Ray process (sampled every 50 ms); "
              "`peak`: the build process's peak; `with POV-Ray`: the larger of that and the "
              "validate stage's peak plus two POV-Ray processes (up to two run at once).", "",
              "| spec | " + " | ".join(COLUMNS) + " | POV-Ray | peak | with POV-Ray | output |",
              "|---|" + "---:|" * (len(COLUMNS) + 4)]
    for r in builds:
        st = r["stages"]
        cells = _stage_cells(st, "peak_rss_mb", "{:.0f}")
        lines.append(f"| {r['name']} | " + " | ".join(cells)
                     + f" | {r['povray_peak_rss_mb']:.0f} | **{r['peak_rss_mb']:.0f}** | "
                     f"{r['peak_with_povray_mb']:.0f} | {r['out_bytes'] / 2**20:.0f} MB |")
    lines += ["", "### Targets (issue 24)", ""]
    for name, (wall, mb) in TARGETS.items():
        r = next((b for b in builds if b["name"] == name), None)
        if r is None:
            lines.append(f"- {name}: not built in this run")
            continue
        ok_wall, ok_mb = r["wall_s"] < wall, r["peak_with_povray_mb"] < mb
        cpu = sum(v["cpu_s"] + v["children_cpu_s"] for v in r["stages"].values())
        lines.append(
            f"- {name} ({r['bars']} bars, {r['views']} views, default effort, every default "
            f"output incl. STEP and POV-Ray validation): {r['wall_s']:.1f} s wall (target < "
            f"{wall:.0f} s: {'met' if ok_wall else 'MISSED'}; CPU {cpu:.0f} s; load "
            f"{r['load_start']:.1f} -> {r['load_end']:.1f}), peak {r['peak_rss_mb']:.0f} MB, "
            f"{r['peak_with_povray_mb']:.0f} MB with POV-Ray (target < {mb:.0f} MB: "
            f"{'met' if ok_mb else 'MISSED'})")
    lines += figure_targets(builds)
    return lines


def _psnr(mse: float | None) -> float:
    import math

    return float("nan") if mse is None else (math.inf if mse <= 0 else -10.0 * math.log10(mse))


def figure_targets(builds: list[dict[str, Any]]) -> list[str]:
    """The quality targets (FIGURE_TARGETS) as met or MISSED, with each figure's PSNR."""
    lines = []
    for name, (ref_name, db) in FIGURE_TARGETS.items():
        r = next((b for b in builds if b["name"] == name), None)
        ref = next((b for b in builds if b["name"] == ref_name), None)
        if r is None or ref is None or not r.get("mse") or not ref.get("mse"):
            lines.append(f"- {name} figures against {ref_name}: not built in this run")
            continue
        got = {f: (_psnr(r["mse"].get(f)), _psnr(ref["mse"].get(f))) for f in FIGURES}
        ok = all(a >= b - db for a, b in got.values())
        vw = r.get("optimised_for", {})
        lines.append(
            f"- {name} figures within {db:g} dB of {ref_name} (PSNR dB, this / reference): "
            + ", ".join(f"{f} {a:.2f} / {b:.2f}" for f, (a, b) in got.items())
            + f": {'met' if ok else 'MISSED'}; optimised for cone {vw.get('cone_deg')} deg, distance "
            f"{vw.get('distance_mm')} mm, light {vw.get('light')}")
    return lines


def write_section(path: Path, lines: list[str]) -> None:
    """Replace (or append) the section in ``path``, keeping everything before it."""
    text = path.read_text() if path.is_file() else ""
    head = text.split(SECTION)[0].rstrip("\n")
    path.write_text((head + "\n\n" if head else "") + "\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results.json")
    ap.add_argument("--md", type=Path, default=None, help="default: --out with .md")
    ap.add_argument("--specs", nargs="*", type=Path, default=None,
                    help="default: specs/*.yaml and bench/specs/*.yaml")
    ap.add_argument("--keep", type=Path, default=None, help="build into this folder and keep it")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        return child(*args.child)
    specs = args.specs or [Path(p) for p in sorted(glob.glob(str(ROOT / "specs/*.yaml")))
                           + sorted(glob.glob(str(ROOT / "bench/specs/*.yaml")))]
    out_root = args.keep or Path(tempfile.mkdtemp(prefix="parallax-bench-build-"))
    t0 = time.perf_counter()
    load_start = os.getloadavg()[0]
    try:
        warm = warm_up(out_root)
        print(f"warm-up build {warm:.1f} s", flush=True)
        records = []
        for spec in specs:
            rec = run_build(Path(spec).resolve(), out_root)
            rec["bars"], rec["views"] = _grid_views(Path(spec))
            records.append(rec)
            st = rec["stages"]
            print(f"{rec['name']:14s} rc={rec['rc']} {rec['wall_s']:6.1f} s  peak "
                  f"{rec['peak_rss_mb']:5.0f} MB  " + "  ".join(
                      f"{k} {v['wall_s']:.1f}" for k, v in st.items() if v["wall_s"] >= 0.5),
                  flush=True)
    finally:
        if args.keep is None:
            shutil.rmtree(out_root, ignore_errors=True)
    meta = {"machine": platform.machine(), "cores": os.cpu_count(),
            "python": platform.python_version(), "wall_s": time.perf_counter() - t0,
            "warmup_s": warm, "load_start": load_start, "load_end": os.getloadavg()[0]}
    old = json.loads(args.out.read_text()) if args.out.is_file() else []
    kept = [r for r in old if r.get("impl") not in ("build", "build-run")]
    args.out.write_text(json.dumps([*kept, {"impl": "build-run", **meta}, *records], indent=1)
                        + "\n")
    md = args.md or args.out.with_suffix(".md")
    write_section(md, markdown(records, meta))
    print(f"wrote {args.out} and {md} in {meta['wall_s']:.0f} s")
    return 0 if all(r["rc"] == 0 for r in records) else 1


if __name__ == "__main__":
    sys.exit(main())
