"""Does holding the sky's brightness fixed within a phase converge?  (docs/viewing.md)

The optimiser's lit terms carry the overcast sky's brightness as slot gains computed from the
heights at the start of a chunk of ``light_refresh`` L-BFGS-B iterations (compiler/optimize/
lighting.py).  This study optimises two example specs with the gains refreshed every
iteration, every 5 (the default) and once per sharpness phase (20 iterations), and records the
exact loss of the scoring set after every phase (the optimiser's history) and at the end, plus
the area-faithful lit figure of the result.

    .venv/bin/python tools/lighting_study.py > /tmp/lighting.md
"""

from __future__ import annotations

import itertools
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from compiler.build.metrics import figures_of  # noqa: E402
from compiler.build.problem import to_problem  # noqa: E402
from compiler.optimize import optimize  # noqa: E402
from compiler.render.figures import BarField  # noqa: E402
from compiler.spec import load_spec, load_targets  # noqa: E402

REFRESH = {"every iteration": 1, "every 5 (default)": 5, "once per phase": 0}


def main() -> int:
    rows = []
    for name in ("two-photos", "paper-bw"):
        spec = load_spec(ROOT / "specs" / f"{name}.yaml")
        targets = load_targets(spec)
        problem, cfg = to_problem(spec, targets)
        cfg = replace(cfg, effort="draft")
        for label, every in REFRESH.items():
            t0 = time.perf_counter()
            out = optimize(problem, replace(cfg, options={**cfg.options, "light_refresh": every}))
            wall = time.perf_counter() - t0
            phases = [r["exact_mse"] for r in out.history if r["stage"].endswith(":phase")]
            surf = BarField(spec.grid, out.heights, out.colors, out.segments)
            lit = [figures_of(surf, t, spec.viewing, spec.optimize.seed, k)[0]["psnr_lit"]
                   for k, t in enumerate(targets)]
            drops = sum(1 for a, b in itertools.pairwise(phases) if b > a)
            rows.append(f"| {name} | {label} | {' '.join(f'{p:.4f}' for p in phases)} | {drops} | "
                        f"{out.stats['score']:.4f} | {' / '.join(f'{x:.2f}' for x in lit)} | {wall:.0f} |")
    print("| spec | gains refreshed | exact loss after each phase (on that phase's jittered terms) | rises | "
          "final score | lit PSNR per view | s |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
