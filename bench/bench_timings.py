"""Wall-clock figures that tests must not assert (issue 21): they depend on the machine's load.

``python bench/bench_timings.py [--out bench/timings.json]`` measures

- ``time_limit``: tests/test_tiling.py's 48 x 48 two-view problem, 16 tiles at effort draft,
  optimised with a 1 s limit for the whole run on the real clock: wall time against the limit
  plus the slowest tile's solve and the measure pass (the bound the test checks on a fake
  clock), and the same run without a limit;
- ``viewer``: a 256 x 256 random design's report written (viewer data baked), and, when
  Chromium is installed, its first frame in the viewer (ms after navigation start, as the page
  measured it, and the wall time until the canvas was read back).

Writes JSON (``--out``) and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))


def time_limit() -> dict[str, float]:
    from test_tiling import make_problem

    from compiler.model.problem import OptimizeConfig
    from compiler.optimize.tiled.driver import optimize_tiled

    p = make_problem(48)
    rec = {}
    for tag, limit in (("unlimited", 1e9), ("limit_1s", 1.0)):
        t0 = time.monotonic()
        out = optimize_tiled(p, OptimizeConfig(3, "draft", limit, {}), tile=12, workers=0)
        rec[f"{tag}_wall_s"] = time.monotonic() - t0
        if tag == "limit_1s":
            rec["bound_s"] = (limit + 2 * max(r["seconds"] for r in out.history) + out.timings["measure_s"])
            rec["stopped_by_time"] = bool(out.stopped_by_time)
    return rec


def viewer() -> dict[str, float | None]:
    import test_viewer as tv

    from compiler.report.page import write_report

    d, targets = tv.random_design(256, seed=1)
    folder = Path(tempfile.mkdtemp(prefix="parallax-bench-viewer-"))
    try:
        t0 = time.perf_counter()
        path = write_report(d, targets, {}, [], folder)
        rec: dict[str, float | None] = {"report_s": time.perf_counter() - t0, "first_frame_ms": None,
                                        "drawn_s": None}
        if os.path.exists(tv.CHROMIUM) and tv.find_three() is not None:
            b = tv.Browser(folder / "profile", folder / "chromium.log")
            try:
                t0 = time.perf_counter()
                ready, _ = tv.open_viewer(b, path)
                b.js("document.getElementById('viewer-canvas').toDataURL('image/png')")
                rec.update(first_frame_ms=ready, drawn_s=time.perf_counter() - t0)
            finally:
                b.close()
        return rec
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "bench/timings.json")
    args = ap.parse_args(argv)
    rec = {"cores": os.cpu_count(), "load_start": os.getloadavg()[0], "time_limit": time_limit(),
           "viewer": viewer(), "load_end": os.getloadavg()[0]}
    args.out.write_text(json.dumps(rec, indent=1, sort_keys=True) + "\n")
    tl, vw = rec["time_limit"], rec["viewer"]
    print("| measure | value |\n|---|---:|")
    print(f"| tiled 48 x 48, draft, no limit: wall s | {tl['unlimited_wall_s']:.1f} |")
    print(f"| same, 1 s limit: wall s (bound s) | {tl['limit_1s_wall_s']:.1f} ({tl['bound_s']:.1f}) |")
    print(f"| 256 x 256 report written: s | {vw['report_s']:.1f} |")
    if vw["first_frame_ms"] is not None:
        print(f"| first frame: ms after navigation (drawn and read back, s) | {vw['first_frame_ms']:.0f} "
              f"({vw['drawn_s']:.1f}) |")
    print(f"\nload {rec['load_start']:.2f} -> {rec['load_end']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
