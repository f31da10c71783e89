"""facets.md's painted construction, computed (issue 22, milestone 1).

For a spec with two opposite views (two-photos: az 270 / 90, el 40): every bar at one height
h = w tan(el) (the picture shifts by exactly one bar row), each capped by a ridge along the axis
perpendicular to the views' azimuth with both faces tilted by the elevation (a face turned away
from a view is edge-on), and every face's colour the bounded least-squares fit
(scipy.optimize.lsq_linear, colours in [0, 1]) of the pixels it covers, over both views, from
samples drawn with one seed.  It reports the ideal figure per view with the exact capped
renderer (render/capped.py) at 8 x 8, 12 x 12 and 16 x 16 jittered samples per pixel from
another seed (viewing.md section 1), with the colours as the 3MF stores them (8 bits), the
cone and persp figures at the same three sample counts (with viewing.md's area-faithful flag),
lit with self-occlusion (render/capsky.py's shadow rays; slow, so at 4 and 8) and without it,
writes ``<out>/<name>/<name>.3mf`` (the project's 3MF writer, mesh from mesh/capped.py) and, with
``--viewcheck 3,8``, runs ../shared/tools/viewcheck on it from the command line at those sample
counts and prints the four figures beside ours.

viewcheck's estimate is a regular lattice (samples x samples sub-pixels, each 3 x 3 POV-Ray
rays, no jitter): on these ridges the face turned away from a view is a sliver at the same
place in every pixel (tests/test_caps.py), which a lattice over- or under-counts in every
pixel at once, so its cone and persp figures move with the sample count (not area-faithful).

    .venv/bin/python tools/ridges_painted.py specs/two-photos.yaml --out /tmp/ridges \
        [--json F] [--viewcheck 3,8] [--lit-samples 4,8]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from compiler.build.metrics import psnr, weighted_mse  # noqa: E402
from compiler.mesh.capped import capped_mesh  # noqa: E402
from compiler.mesh.check import check_mesh  # noqa: E402
from compiler.model.caps import Ridges, ridges_for  # noqa: E402
from compiler.model.color import rgb8  # noqa: E402
from compiler.optimize.ridges import fit_colors as fit_ideal_colors  # noqa: E402
from compiler.render.capped import render_capped  # noqa: E402
from compiler.spec import load_spec, load_targets  # noqa: E402

FIT_SEED = 7001
MEASURE_SEED = 9001
FIT_S = 8


def ridge_axis(views) -> str:
    """Ridges run perpendicular to the views' azimuth: along x for views towards +-y."""
    az = np.radians(views[0].azimuth)
    return "x" if abs(np.sin(az)) >= abs(np.cos(az)) else "y"


def fit_colors(surf: Ridges, targets, s: int = FIT_S, seed: int = FIT_SEED) -> Ridges:
    """Surface with every face's colour the bounded least-squares fit over all views (the
    compiler's ideal-only fit, compiler.optimize.ridges.fit_colors, from this tool's seed)."""
    return fit_ideal_colors(surf, targets, np.random.default_rng(seed), s)


def quantised(surf: Ridges) -> Ridges:
    """The colours as a 3MF stores them (8-bit sRGB)."""
    q = lambda a: rgb8(a) / 255.0  # noqa: E731
    return Ridges(surf.grid, surf.heights, q(surf.colors), surf.cap, surf.axis, q(surf.cap_colors))


def ideal_psnr(surf: Ridges, targets, s: int, seed: int = MEASURE_SEED) -> list[float]:
    rng = np.random.default_rng(seed)
    out = []
    for t in targets:
        h, w = t.rgb.shape[:2]
        img = render_capped(surf, t.azimuth, t.elevation, h, w, s, rng=rng)
        out.append(psnr(weighted_mse(img, t.rgb, t.alpha)))
    return out


AREA_S = (8, 12, 16)
#: viewing.md section 1: estimates at 8, 12 and 16 per side agreeing within this are area-faithful
FAITHFUL_DB = 0.3


def _faithful(by_s: dict) -> dict:
    """{"by_s": {s: [per view]}, "area_faithful": [per view]} of one figure."""
    vals = np.array(list(by_s.values()))
    return {"by_s": {str(k): v for k, v in by_s.items()},
            "area_faithful": [bool(np.ptp(vals[:, i]) <= FAITHFUL_DB) for i in range(vals.shape[1])]}


def cross_mse(a: np.ndarray, b: np.ndarray, rgb: np.ndarray, alpha: np.ndarray) -> float:
    """Unbiased estimate of the area average's MSE from two independent jittered renders:
    E[(a - t)(b - t)] = (mean - t)^2 exactly, where the MSE of one render is biased up by its
    sampling variance (which dominates at these PSNRs when slivers are thin)."""
    err = ((a - rgb) * (b - rgb)).mean(axis=-1)
    return float((err * alpha).sum() / max(float(np.sum(alpha)), 1e-300))


def person_psnr(surf: Ridges, targets, viewing, seed: int = MEASURE_SEED + 1,
                lit_s: tuple[int, ...] = (4, 8)) -> dict:
    """cone (mean, worst) and persp at 8, 12 and 16 jittered samples per side (viewing.md
    section 1), lit with self-occlusion at ``lit_s`` (the shadow rays are slow), and lit
    without it (an upper bound) at 8, per view."""
    from compiler.model.viewing import cone_directions
    from compiler.render.capsky import lit_occluded, lit_unoccluded

    rng = np.random.default_rng(seed)
    d = viewing.distance_mm
    mean, worst, persp, cross, lit = {}, {}, {}, {}, {}
    for s in AREA_S:
        mean[s], worst[s], persp[s], cross[s] = [], [], [], []
        for t in targets:
            h, w = t.rgb.shape[:2]
            mse = [weighted_mse(render_capped(surf, a, e, h, w, s, rng=rng), t.rgb, t.alpha)
                   for a, e in cone_directions(t.azimuth, t.elevation, viewing.cone_deg)]
            mean[s].append(psnr(float(np.mean(mse))))
            worst[s].append(psnr(max(mse)))
            img = render_capped(surf, t.azimuth, t.elevation, h, w, s, d, rng=rng)
            persp[s].append(psnr(weighted_mse(img, t.rgb, t.alpha)))
            other = render_capped(surf, t.azimuth, t.elevation, h, w, s, d, rng=rng)
            cross[s].append(psnr(cross_mse(img, other, t.rgb, t.alpha)))
    for s in lit_s:
        lit[s] = [psnr(weighted_mse(render_capped(surf, t.azimuth, t.elevation, *t.rgb.shape[:2], s,
                                                  d, rng=rng, lit=lit_occluded), t.rgb, t.alpha))
                  for t in targets]
    unocc = [psnr(weighted_mse(render_capped(surf, t.azimuth, t.elevation, *t.rgb.shape[:2], 8, d,
                                             rng=rng, lit=lit_unoccluded), t.rgb, t.alpha))
             for t in targets]
    return {"cone_mean": _faithful(mean), "cone_worst": _faithful(worst), "persp": _faithful(persp),
            "persp_unbiased": _faithful(cross),
            "lit": {"by_s": {str(k): v for k, v in lit.items()}}, "lit_unoccluded_8": unocc}


def viewcheck(spec_path: str, out_dir: Path, samples: int) -> list[dict]:
    """../shared/tools/viewcheck run from the command line on the written 3MF."""
    import subprocess
    import tempfile

    tool = ROOT.parent / "shared" / "tools" / "viewcheck" / "viewcheck.py"
    with tempfile.TemporaryDirectory() as tmp:
        js = Path(tmp) / "vc.json"
        subprocess.run([sys.executable, str(tool), spec_path, str(out_dir), "--samples", str(samples),
                        "--json", str(js)], check=True, capture_output=True, text=True)
        return json.loads(js.read_text())


def table(report: dict) -> str:
    """The four figures per view, ours (the largest sample count of each) beside viewcheck's."""
    def last(fig: dict) -> tuple[str, list]:
        k = max(fig["by_s"], key=int)
        return k, fig["by_s"][k]

    rows = ["| view | figure | ours | viewcheck (samples) |", "|---|---|---|---|"]
    for i, v in enumerate(report["views"]):
        ours = {"ideal": ("16", report["ideal_psnr"]["16"]), "cone": last(report["cone_mean"]),
                "cone_worst": last(report["cone_worst"]), "persp": last(report["persp"]),
                "persp_unbiased": last(report["persp_unbiased"]),
                "lit": last(report["lit"])}
        for fig, (k, vals) in ours.items():
            key = fig.replace("_unbiased", "") + "_psnr"
            vc = ", ".join(f"{run[i][key]:.2f} ({n})" for n, run in report.get("viewcheck", {}).items())
            rows.append(f"| {v} | {fig} | {vals[i]:.2f} (s={k}) | {vc} |")
    return "\n".join(rows)


def painted(spec_path: str) -> tuple[object, Ridges, tuple]:
    spec = load_spec(spec_path)
    targets = load_targets(spec)
    from compiler.build.problem import to_problem

    problem, _ = to_problem(spec, targets)
    g = problem.grid
    el = float(targets[0].elevation)
    h = np.full(g.shape, g.w * np.tan(np.radians(el)))
    surf = ridges_for(g, h, np.full((*g.shape, 3), 0.5), el, ridge_axis(targets))
    return spec, fit_colors(surf, targets), targets


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("spec")
    ap.add_argument("--out", default="/tmp/ridges")
    ap.add_argument("--json", default=None)
    ap.add_argument("--lit-samples", default="4,8", help="samples per side of the occluded lit figure")
    ap.add_argument("--viewcheck", default="", help="viewcheck sample counts to run, e.g. 3,8 (none: skip)")
    a = ap.parse_args(argv)
    spec, surf, targets = painted(a.spec)
    surf8 = quantised(surf)
    report = {"views": [t.name for t in targets], "cap_mm": float(surf.cap.max()),
              "height_mm": float(surf.heights.max()), "axis": surf.axis,
              "ideal_psnr": {str(s): ideal_psnr(surf8, targets, s) for s in (8, 12, 16)}}
    report["ideal_psnr_float_colours_16"] = ideal_psnr(surf, targets, 16)
    report.update(person_psnr(surf8, targets, spec.viewing,
                              lit_s=tuple(int(k) for k in a.lit_samples.split(","))))
    mesh, _, _ = capped_mesh(surf8)
    g = surf.grid
    vol = g.size_x * g.size_y * g.base + g.w ** 2 * float(np.sum(surf.heights + 0.5 * surf.cap))
    report["mesh"] = check_mesh(mesh, vol)
    from types import SimpleNamespace

    from compiler.emit.threemf.core import threemf_bytes

    out = Path(a.out) / spec.name
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{spec.name}.3mf").write_bytes(threemf_bytes(SimpleNamespace(name=spec.name,
                                                                         palette=None), mesh))
    report["viewcheck"] = {k: viewcheck(a.spec, out, int(k)) for k in a.viewcheck.split(",") if k}
    text = json.dumps(report, indent=1, sort_keys=True)
    if a.json:
        Path(a.json).write_text(text + "\n")
    sys.stdout.write(text + "\n" + table(report) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
