"""OpenSCAD export benchmark: wall time of ``openscad -o x.stl`` on the emitted ``.scad``.

For each design (a ``design.json`` of a build, or a random n x n one), the ``.scad`` is
written by ``compiler.emit.scad`` and exported by Debian's OpenSCAD (no X needed for STL)
once per part asked (``-D part=K``: -1 all, -3 bars, K a filament).  Reported per run: wall
seconds, whether OpenSCAD warned that the export "may not be a valid 2-manifold", whether a
CGAL boolean ran (its "CGAL Polyhedrons in cache" count), triangles and the .scad's size.
``--scad FILE`` times an existing .scad instead (e.g. one written by an older compiler).

Usage::

    .venv/bin/python bench/bench_scad.py out/paper-bw/design.json --parts -1 0 1
    .venv/bin/python bench/bench_scad.py --random 32 64 128
    .venv/bin/python bench/bench_scad.py --scad old/paper-bw.scad
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))


def random_design(n: int):
    """n x n bars of 1 mm, heights in [0.5, 3] mm with checkerboard corners, 4 filaments."""
    import numpy as np

    from compiler.model.design import Design
    from compiler.model.geometry import Grid

    rng = np.random.default_rng(0)
    h = np.round(rng.uniform(0.5, 3.0, (n, n)), 3)
    h[::2, ::2], h[1::2, 1::2] = 3.0, 3.0
    pal = ("#ffffff", "#000000", "#e02020", "#2060e0")
    rgb = np.array([[1, 1, 1], [0, 0, 0], [0.88, 0.13, 0.13], [0.13, 0.38, 0.88]], float)
    pidx = rng.integers(0, 4, (n, n))
    return Design(f"rand{n}", Grid(float(n), float(n), n, n, 1.0), h, rgb[pidx], palette=pal,
                  palette_index=pidx, base_color=(1.0, 1.0, 1.0))


def export(scad: Path, part: str, tmp: Path) -> dict:
    """Run ``openscad -D part=P -o x.stl`` once; its wall time and what it said."""
    env = dict(os.environ, HOME=str(tmp), XDG_CACHE_HOME=str(tmp / ".cache"))
    out = tmp / f"part{part}.stl"
    t0 = time.perf_counter()
    proc = subprocess.run(["openscad", "-D", f"part={part}", "-o", str(out), str(scad)],
                          capture_output=True, text=True, env=env, timeout=1800, check=False)
    wall = time.perf_counter() - t0
    log = proc.stdout + proc.stderr
    cache = re.search(r"CGAL Polyhedrons in cache: (\d+)", log)
    facets = re.search(r"Facets:\s+(\d+)", log)
    return {"part": part, "s": wall, "rc": proc.returncode, "manifold_warning": "2-manifold" in log,
            "cgal_polyhedra": int(cache.group(1)) if cache else None,
            "facets": int(facets.group(1)) if facets else None}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("designs", nargs="*", type=Path, help="design.json files")
    ap.add_argument("--random", nargs="*", type=int, default=[], help="random n x n designs")
    ap.add_argument("--scad", nargs="*", type=Path, default=[], help="existing .scad files")
    ap.add_argument("--parts", nargs="*", default=["-1"], help="part values (default -1: all)")
    args = ap.parse_args()
    from compiler.emit.scad import render_scad
    from compiler.model.design import Design

    rows = []
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        jobs = [(str(p), p) for p in args.scad]
        for path in args.designs:
            d = Design.from_json(path.read_text())
            jobs.append((str(path), d))
        jobs += [(f"random {n} x {n}", random_design(n)) for n in args.random]
        for label, src in jobs:
            if isinstance(src, Path):
                scad = src
            else:
                t0 = time.perf_counter()
                scad = tmp / f"{src.name}.scad"
                scad.write_text(render_scad(src), encoding="ascii")
                label += f" (emit {time.perf_counter() - t0:.1f} s)"
            for part in args.parts:
                rows.append((label, scad.stat().st_size, export(scad, part, tmp)))
    sys.stdout.write("| scad | size (KB) | part | openscad -o x.stl (s) | manifold warning "
                     "| CGAL polyhedra | facets |\n|---|---|---|---|---|---|---|\n")
    for label, size, r in rows:
        sys.stdout.write(f"| {label} | {size / 1024:.0f} | {r['part']} | {r['s']:.1f}"
                         f"{'' if r['rc'] == 0 else ' (failed)'} | "
                         f"{'yes' if r['manifold_warning'] else 'no'} | {r['cgal_polyhedra']} | "
                         f"{r['facets']} |\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
