"""Mesh emitter benchmark: wall time and peak memory of writing the 3MF and STL of a design,
whole (lib3mf, the mesh built in memory) against streamed (compiler.mesh.stream, band by
band), for square grids of 128 to 1024 bars.

The design is a worst case for the mesher: continuous random heights (no two bars merge),
a random colour per bar and side segments on 5% of the bars, about 7 triangles per bar.
Each measurement runs in a fresh subprocess, so its peak RSS (``ru_maxrss``) is its own;
the figure reported is the peak minus the RSS after the design was made (the design
itself is O(bars) and the same for both writers).

Writes ``--out`` (JSON list) and the table between the ``<!-- bench-mesh:begin -->`` /
``<!-- bench-mesh:end -->`` markers of ``--md``.

Usage::

    .venv/bin/python bench/bench_mesh.py --out bench/mesh.json --md docs/outputs-mesh.md
    .venv/bin/python bench/bench_mesh.py --grids 128 256 --whole-max 256    # quicker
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

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))


def make_design(n: int):
    """n x n bars of 0.25 mm, heights uniform in 0.2..1 mm, random colours, segments."""
    import numpy as np

    from compiler.model.design import Design, Segment
    from compiler.model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, Grid

    rng = np.random.default_rng(n)
    h = rng.uniform(0.2, 1.0, (n, n))
    colors = rng.random((n, n, 3))
    segs = {}
    faces = (FACE_PX, FACE_NX, FACE_PY, FACE_NY)
    for r, c in rng.integers(0, n, (n * n // 20, 2)).tolist():
        f = faces[int(rng.integers(4))]
        z1 = float(h[r, c]) * float(rng.uniform(0.3, 1.0))
        segs[(r, c, f)] = Segment(r, c, f, 0.0, z1, tuple(rng.random(3).tolist()), -1)
    return Design(f"bench{n}", Grid(n * 0.25, n * 0.25, n, n, 1.0), h, colors,
                  segments=tuple(segs.values()))


def child(n: int, mode: str) -> dict:
    """One measurement (in its own process): write <name>.3mf and <name>.stl."""
    from compiler.emit import EMITTERS, EmitContext

    d = make_design(n)
    base_mb = _rss_mb()
    opts = {"mesh_stream_bars": 0} if mode == "stream" else {"mesh_stream_bars": 10**12}
    with tempfile.TemporaryDirectory() as tmp:
        ctx = EmitContext(d, Path(tmp), options=opts)
        t0, c0 = time.perf_counter(), time.process_time()
        paths = EMITTERS["3mf"](ctx)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        sizes = {p.suffix: p.stat().st_size for p in paths}
        tris = ctx.stats.get("mesh", {}).get("triangles") or len(ctx.mesh().faces)
    return {"grid": n, "bars": n * n, "mode": mode, "wall_s": round(wall, 2),
            "cpu_s": round(cpu, 2), "triangles": int(tris),
            "mb_3mf": round(sizes[".3mf"] / 2**20, 1), "mb_stl": round(sizes[".stl"] / 2**20, 1),
            "design_rss_mb": round(base_mb), "peak_rss_mb": round(_peak_mb()),
            "emit_peak_mb": round(_peak_mb() - base_mb)}


def _rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return 0.0


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _markdown(rows: list[dict], header: str) -> str:
    out = [header, "",
           "| grid | bars | writer | triangles | wall s | CPU s | CPU us / bar "
           "| peak MB above the design | 3MF MB | STL MB |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "skipped" in r:
            out.append(f"| {r['grid']} | {r['grid'] ** 2} | {r['mode']} | | skipped: "
                       f"{r['skipped']} | | | | | |")
            continue
        out.append(f"| {r['grid']} | {r['bars']} | {r['mode']} | {r['triangles']} | "
                   f"{r['wall_s']} | {r['cpu_s']} | {1e6 * r['cpu_s'] / r['bars']:.0f} "
                   f"| {r['emit_peak_mb']} "
                   f"| {r['mb_3mf']} | {r['mb_stl']} |")
    return "\n".join(out) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grids", type=int, nargs="+", default=[128, 256, 512, 1024])
    ap.add_argument("--whole-max", type=int, default=512,
                    help="largest grid also written whole (lib3mf, in memory)")
    ap.add_argument("--out", type=Path, default=REPO / "bench" / "mesh.json")
    ap.add_argument("--md", type=Path, default=None)
    ap.add_argument("--md-only", action="store_true",
                    help="only rewrite --md from the records in --out (no measurement)")
    ap.add_argument("--child", nargs=2, metavar=("N", "MODE"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(int(args.child[0]), args.child[1])))
        return
    if args.md_only:
        rows = json.loads(args.out.read_text())
        text = args.md.read_text()
        begin = text.split("<!-- bench-mesh:begin -->", 1)[1].lstrip("\n")
        _write_md(args.md, rows, begin.split("\n", 1)[0])
        return
    rows = []
    for n in args.grids:
        for mode in ("whole", "stream"):
            if mode == "whole" and n > args.whole_max:
                continue
            res = subprocess.run([sys.executable, __file__, "--child", str(n), mode],
                                 capture_output=True, text=True, check=False,
                                 env=dict(os.environ, PYTHONPATH=str(REPO)))
            if res.returncode != 0:
                rows.append({"grid": n, "mode": mode,
                             "skipped": res.stderr.strip().splitlines()[-1][:120]})
            else:
                rows.append(json.loads(res.stdout.strip().splitlines()[-1]))
            print(json.dumps(rows[-1]), flush=True)
    args.out.write_text(json.dumps(rows, indent=1) + "\n")
    if args.md:
        load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
        header = (f"_Measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on "
                  f"{platform.machine()}, {os.cpu_count()} CPUs (shared, load {load}); "
                  f"`bench/bench_mesh.py`, 3MF + STL of a worst-case design (random heights, "
                  f"colours and 5% side segments)._")
        _write_md(args.md, rows, header)


def _write_md(md: Path, rows: list[dict], header: str) -> None:
    text = md.read_text()
    begin, end = "<!-- bench-mesh:begin -->", "<!-- bench-mesh:end -->"
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    md.write_text(head + begin + "\n" + _markdown(rows, header) + end + tail)


if __name__ == "__main__":
    main()
