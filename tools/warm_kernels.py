"""Compile numba's kernels into their on-disk cache once per machine (``make setup`` runs it).

``python tools/warm_kernels.py`` runs every compiled kernel a build uses on a tiny input
(compiler/render/kernel.py says where the cache is: ``$NUMBA_CACHE_DIR``, else
``$XDG_CACHE_HOME/parallax/numba``); with a warm cache it takes a few seconds and compiles
nothing.  ``--json`` prints, per kernel dispatcher, its cache hits and misses (a miss is a
compilation), which tests/test_kernels.py uses to check that a second process compiles nothing.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from compiler.render import kernel  # sets NUMBA_CACHE_DIR before numba loads)


def warm() -> list[str]:
    """Compile (or load from the cache) every kernel a build runs, on tiny inputs.

    Runs the compiled forward and adjoint of both smooth renderers for every deterministic
    Heaviside, serial and parallel twins, and the traversal kernels (hits, sky irradiance) of
    the exact figures.  Returns what ran; the results are discarded.
    """
    import numpy as np

    from compiler.model.geometry import Grid
    from compiler.render import faces, smooth, smooth_nb
    from compiler.render.figures import BarField, render_rays
    from compiler.render.rays import trace_view

    rng = np.random.default_rng(0)
    grid = Grid(8.0, 8.0, 4, 4, 1.0)
    heights = rng.uniform(0.3, 3.0, grid.shape)
    colors = rng.uniform(0.0, 1.0, (*grid.shape, 3))
    face_colors = rng.uniform(0.0, 1.0, (*grid.shape, 5, 3))
    rays = trace_view(grid, 30.0, 40.0, 3.0, 4, 4, 2, False)
    ran = []
    saved = smooth_nb.PARALLEL_SLOTS, smooth_nb.REDUCE_PARALLEL
    try:
        for twin, slots in (("serial", sys.maxsize), ("parallel", 0)):
            smooth_nb.PARALLEL_SLOTS = smooth_nb.REDUCE_PARALLEL = slots  # the parallel reduction too
            for kind in smooth.DETERMINISTIC:
                img, cache = smooth.render_smooth(heights, colors, rays, 0.3, kind)
                smooth.render_smooth_vjp(cache, np.ones_like(img))
                img, cache = faces.render_faces(heights, face_colors, rays, 0.3, kind)
                faces.render_faces_vjp(cache, np.ones_like(img))
                ran.append(f"smooth+faces {kind} ({twin})")
    finally:
        smooth_nb.PARALLEL_SLOTS, smooth_nb.REDUCE_PARALLEL = saved
    render_rays(BarField(grid, heights, colors), 30.0, 40.0, 4, 4, 2, distance_mm=300.0, lit=True)
    ran.append("trace_hits_nb + irradiance_nb")
    return ran


def cache_stats() -> dict[str, dict[str, int]]:
    """Per compiled dispatcher of trace_nb / smooth_nb: cache hits and misses in this process."""
    import numba

    from compiler.render import smooth_nb, trace_nb

    out = {}
    for mod in (trace_nb, smooth_nb):
        for name, obj in vars(mod).items():
            if isinstance(obj, numba.core.registry.CPUDispatcher) and obj.stats is not None:
                out[f"{mod.__name__.rsplit('.', 1)[-1]}.{name}"] = {
                    "hits": sum(obj.stats.cache_hits.values()),
                    "misses": sum(obj.stats.cache_misses.values())}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="print cache hits/misses per kernel as JSON")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    ran = warm()
    wall = time.perf_counter() - t0
    stats = cache_stats()
    if args.json:
        print(json.dumps({"cache_dir": str(kernel.cache_dir()), "wall_s": wall, "kernels": stats}))
    else:
        misses = sum(s["misses"] for s in stats.values())
        print(f"numba kernels ({len(ran)} runs) ready in {kernel.cache_dir()}: {wall:.1f} s, "
              f"{misses} compiled now")
    return 0


if __name__ == "__main__":
    sys.exit(main())
