"""numba's on-disk kernel cache (issue 24): the first build on a machine against the second.

``python bench/bench_cache.py [--spec specs/paper-bw.yaml] [--out bench/cache.json]`` builds the
spec three times, each a fresh ``python -m compiler build`` process with its own output folder:

1. ``cold``: an empty ``NUMBA_CACHE_DIR`` (what a fresh machine did before ``make setup`` warmed
   the cache): every kernel compiles during the build;
2. ``second``: the same cache folder, now filled by build 1;
3. ``after warm-up``: another empty cache folder, first filled by ``tools/warm_kernels.py``
   (what ``make setup`` runs), then the build: it should compile nothing, so its time is the
   second build's.

Reports wall and CPU seconds per build (CPU: user + system of the build process, which a loaded
machine stretches less than wall) and how many cache files each build added (0 = it compiled
nothing), as JSON (``--out``) and as a Markdown table on stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _files(folder: Path) -> int:
    return sum(1 for p in folder.rglob("*") if p.is_file()) if folder.is_dir() else 0


def _run(cmd: list[str], cache: Path) -> dict[str, float]:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    files0 = _files(cache)
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, env=env, check=True, capture_output=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": round(wall, 2), "cpu_s": round(cpu, 2), "cache_files_added": _files(cache) - files0,
            "load": round(os.getloadavg()[0], 2)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spec", type=Path, default=ROOT / "specs/paper-bw.yaml")
    ap.add_argument("--out", type=Path, default=ROOT / "bench/cache.json")
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="parallax-bench-cache-"))
    try:
        def build(tag: str, cache: Path) -> dict[str, float]:
            cmd = [sys.executable, "-m", "compiler", "build", str(args.spec.resolve()), "--out",
                   str(work / f"out-{tag}"), "--quiet"]
            return _run(cmd, cache)

        rows = {"cold": build("cold", work / "cache-a"), "second": build("second", work / "cache-a")}
        rows["warm-up (tools/warm_kernels.py)"] = _run(
            [sys.executable, str(ROOT / "tools/warm_kernels.py")], work / "cache-b")
        rows["after warm-up"] = build("warmed", work / "cache-b")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    record = {"spec": str(args.spec), "cores": os.cpu_count(), "runs": rows}
    args.out.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    print(f"numba kernel cache, `{args.spec.name}` ({os.cpu_count()} cores; `load`: 1-minute load "
          "average after the run)\n")
    print("| run | wall s | CPU s | cache files added | load |\n|---|---:|---:|---:|---:|")
    for name, r in rows.items():
        print(f"| {name} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} | {r['cache_files_added']} | {r['load']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
