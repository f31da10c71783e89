"""Seam study of tiled optimisation: exact-render error near tile boundaries, tiled vs untiled.

The problem is bench_scale.py's (128 x 128 bars of 0.25 mm, two views at 45 degrees), at
effort draft with the optimiser's default options (segments on).  Tiles have 64 x 64 cores
(2 x 2 tiles), run in this process (``workers=0``: same result as on Dask, tested), with
``tile_sweeps`` refine sweeps.  Error is the per-pixel squared sRGB difference of the exact
render (4 x 4 rays per pixel) against the target, averaged in bands by the distance of the
pixel's anchor bar from the tile boundaries (the middle row and column of bars).

Usage::

    .venv/bin/python bench/bench_seams.py --out bench/seams.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

BANDS = ((0, 3), (3, 6), (6, 12), (12, 10**9))


def band_errors(design_h, design_c, segments, problem, n: int) -> dict[str, float]:
    from compiler.render.exact import render_view

    dist = np.minimum(np.abs(np.arange(n) + 0.5 - n / 2), 10**9)
    d2 = np.minimum.outer(dist, dist)  # distance (bars) of pixel (i, j) from either seam
    out: dict[str, float] = {}
    errs = []
    for v in problem.views:
        img = render_view(design_h, design_c, problem.grid, v.azimuth, v.elevation,
                          problem.h_max, n, n, 4, segments)
        errs.append(((img - v.rgb) ** 2).mean(axis=2) * v.alpha)
    err = np.mean(errs, axis=0)
    out["all"] = float(err.mean())
    # row/column profile: error of the pixels at exactly k bars from the nearest seam
    out["profile"] = [float(err[(d2 >= k) & (d2 < k + 1)].mean()) for k in range(8)]
    for lo, hi in BANDS:
        m = (d2 >= lo) & (d2 < hi)
        out[f"{lo}-{hi if hi < 10**9 else 'inf'}"] = float(err[m].mean())
    return out


def main() -> None:
    from bench_scale import make_problem

    from compiler.model.problem import OptimizeConfig, Tiling
    from compiler.optimize import optimize
    from compiler.optimize.tiled.driver import optimize_tiled

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=128)
    ap.add_argument("--sweeps", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--out", type=Path, default=REPO / "bench" / "seams.json")
    args = ap.parse_args()
    n = args.n
    problem = make_problem(n)
    rows = []
    t0 = time.perf_counter()
    res = optimize(problem, OptimizeConfig(0, "draft", 1e9, {}))
    rows.append({"run": "untiled", "wall_s": round(time.perf_counter() - t0, 1),
                 **band_errors(res.heights, res.colors, res.segments, problem, n)})
    print(json.dumps(rows[-1]), flush=True)
    for sweeps in args.sweeps:
        t0 = time.perf_counter()
        res = optimize_tiled(problem, OptimizeConfig(0, "draft", 1e9, tiling=Tiling(sweeps=sweeps)),
                             tile=(n // 2, n // 2), workers=0, scheduler=None,
                             checkpoint_dir=None, progress=None)
        rows.append({"run": f"tiled, {sweeps} refine sweep(s)",
                     "wall_s": round(time.perf_counter() - t0, 1),
                     **band_errors(res.heights, res.colors, res.segments, problem, n)})
        print(json.dumps(rows[-1]), flush=True)
    args.out.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
