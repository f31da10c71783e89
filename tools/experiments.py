"""Reproduce the paper's studies with our code and write docs/results.md (+ docs/figures/).

    .venv/bin/python tools/experiments.py --out docs/results.md           # full run (~15-20 min)
    .venv/bin/python tools/experiments.py --quick --out /tmp/results.md   # small subset, effort draft
    .venv/bin/python tools/experiments.py --only table3,compat --out /tmp/r.md

Every quality number is the exact-render MSE (hard visibility, area-faithful: 16 x 16
stratified jittered rays per pixel from a seed no optimiser uses, view weights equal; the ideal
figure of ../shared/viewing.md) of the design as returned; the smooth MSE beside it is the paper's loss (tanh
Heaviside, k = 0.1 mm, 2 x 2 rays).  "paper" runs are tools/paper_baseline.py (Adam, k = 0.1 mm,
with the paper's techniques switched as the column says); "ours" is compiler.optimize.optimize
with its defaults at an effort level.  Times are CPU seconds of this process (BLAS limited
to one thread) measured in this one run; the machine is shared, so compare ratios within a
run, and wall times are in the log only; nfev counts objective evaluations (plus
annealing proposals where annealing runs).  Seeds are fixed: the numbers, not the times,
are reproducible bit for bit.  A run that raises is reported as an error and the rest goes on.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass, field, replace
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path[:0] = [str(ROOT), str(HERE)]
# One BLAS thread: on a shared 2-core machine OpenBLAS's threads spin against other jobs and
# made scipy's L-BFGS-B step (setulb) 4x slower; set before numpy is imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import cases  # noqa: E402
import numpy as np  # noqa: E402
from paper_baseline import K_MM, paper_method  # noqa: E402
from PIL import Image  # noqa: E402

from compiler.model.problem import OptimizeConfig, Problem  # noqa: E402
from compiler.optimize import DEFAULTS, optimize  # noqa: E402
from compiler.optimize.colors import ls_colors  # noqa: E402
from compiler.optimize.objective import Objective  # noqa: E402
from compiler.optimize.schedule import trace_all  # noqa: E402
from compiler.optimize.segments import fit_segments  # noqa: E402
from compiler.render.exact import render_exact  # noqa: E402

#: issue 3: the paper method's exact MSE at 1000 steps, as measured by the issue's author
PAPER_TARGETS = {"black/white": 0.053, "random/random2": 0.024, "black/random": 0.029,
                 "black/stripes": 0.010, "random/stripes": 0.030, "cmyk": 0.106,
                 "black/white h16": 0.0085}
SEED = 0


# --- measuring ------------------------------------------------------------------------------


@dataclass
class Run:
    """One optimisation and its measurements."""

    label: str
    mse: float = math.nan
    per: list = field(default_factory=list)
    smooth: float = math.nan
    wall: float = math.nan
    cpu: float = math.nan
    nfev: int = 0
    error: str | None = None
    heights: np.ndarray | None = None
    colors: np.ndarray | None = None
    segments: tuple = ()
    stats: dict = field(default_factory=dict)


_RAYS: dict[int, tuple] = {}


def rays_of(problem: Problem) -> tuple[list, list]:
    """(exact rays 4 x 4, smooth rays 2 x 2) of a problem's final grid, cached per problem."""
    key = id(problem)
    if key not in _RAYS:
        _RAYS[key] = (problem, trace_all(problem, problem.grid, 4, False), trace_all(problem, problem.grid, 2, False))
    return _RAYS[key][1], _RAYS[key][2]


def equal_weights(problem: Problem) -> np.ndarray:
    return np.full(len(problem.views), 1.0 / len(problem.views))


def measure(problem: Problem, h: np.ndarray, c: np.ndarray, segments: tuple = ()) -> tuple[float, list, float]:
    """(exact MSE, per-view exact MSE, smooth MSE at k = 0.1 mm; nan with segments).

    The exact MSE is the ideal figure of ../shared/viewing.md, area-faithful: 16 x 16
    stratified jittered rays per pixel with a seed no optimiser uses (compiler.build.metrics)."""
    from compiler.build.metrics import figures_of, weighted_mse  # noqa: F401
    from compiler.render.figures import BarField, render_rays

    _, coarse = rays_of(problem)
    w = equal_weights(problem)
    surf = BarField(problem.grid, h, c, segments)
    per = []
    for k, t in enumerate(problem.views):
        img = render_rays(surf, t.azimuth, t.elevation, *t.alpha.shape, 16,
                          rng=np.random.default_rng([0x5EED_F16, SEED, k]))
        per.append(weighted_mse(img, t.rgb, t.alpha))
    mse = float(np.dot(w, per))
    smooth = math.nan
    if not segments:
        obj = Objective(problem.grid, coarse, list(problem.views), w, problem.h_min, problem.h_max, K_MM, "tanh")
        obj(obj.pack(h, c))
        smooth = float(obj.last["smooth_mse"])
    return float(mse), [float(p) for p in per], smooth


def _finish(run: Run, problem: Problem, h, c, segments, clock, nfev, stats) -> Run:
    run.heights, run.colors, run.segments, run.nfev, run.stats = h, c, segments, nfev, stats
    run.wall, run.cpu = time.perf_counter() - clock[0], time.process_time() - clock[1]
    run.mse, run.per, run.smooth = measure(problem, h, c, segments)
    log(f"  {run.label}: exact {run.mse:.4f} smooth {run.smooth:.4f} {run.wall:.1f} s wall "
        f"{run.cpu:.1f} s cpu nfev {nfev}")
    return run


def _failed(run: Run) -> Run:
    run.error = traceback.format_exc(limit=2).strip().splitlines()[-1]
    log(f"  {run.label}: ERROR {run.error}")
    return run


def ours(problem: Problem, effort: str, label: str | None = None, **options) -> Run:
    """compiler.optimize.optimize with its defaults (plus ``options``) at ``effort``."""
    run = Run(label or f"ours {effort}")
    try:
        clock = (time.perf_counter(), time.process_time())
        out = optimize(problem, OptimizeConfig(seed=SEED, effort=effort, time_limit_s=900.0, options=options))
        return _finish(run, problem, out.heights, out.colors, tuple(out.segments), clock,
                       int(out.stats.get("nfev", 0)), dict(out.stats))
    except Exception:
        return _failed(run)


def paper(problem: Problem, steps: int, label: str | None = None, **kw) -> Run:
    """tools/paper_baseline.paper_method."""
    run = Run(label or f"paper {steps}")
    try:
        clock = (time.perf_counter(), time.process_time())
        out = paper_method(problem, steps, seed=SEED, **kw)
        return _finish(run, problem, out.heights, out.colors, (), clock,
                       out.stats["nfev"] + out.stats["anneal_proposals"], out.stats)
    except Exception:
        return _failed(run)


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# --- formatting -----------------------------------------------------------------------------


def f4(x: float) -> str:
    if x is None or not np.isfinite(x):
        return "—"
    return f"{x:.4f}" if x == 0 or x >= 1e-4 else f"{x:.1e}"


def cell(r: Run, smooth: bool = True) -> str:
    if r.error:
        return f"error: {r.error[:60]}"
    s = f"**{f4(r.mse)}**"
    if smooth and np.isfinite(r.smooth):
        s += f" ({f4(r.smooth)})"
    return s


def tcell(r: Run) -> str:
    return "—" if r.error else f"{r.cpu:.1f} s / {r.nfev}"  # cpu seconds / evaluations


def table(headers: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    out += ["| " + " | ".join(str(x) for x in row) + " |" for row in rows]
    return "\n".join(out) + "\n"


# --- figures --------------------------------------------------------------------------------

COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e"]


def svg_plot(path: Path, title: str, xlabel: str, series: list[tuple[str, list, list]],
             threshold: float | None = 0.1, vline: float | None = None) -> None:
    """A small line plot (exact MSE vs x) written by hand as SVG."""
    W, H, L, R, T, B = 560, 340, 60, 150, 30, 45
    xs = [x for _, sx, _ in series for x in sx]
    ys = [y for _, _, sy in series for y in sy if np.isfinite(y)]
    if not xs or not ys:
        return
    x0, x1 = min(xs), max(xs)
    y1 = max([*ys, threshold or 0.0]) * 1.08 or 1.0
    px = (lambda x: L + (x - x0) / max(x1 - x0, 1e-9) * (W - L - R))  # noqa: E731
    py = (lambda y: T + (1 - y / y1) * (H - T - B))  # noqa: E731
    el = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif" font-size="11">',
          f'<rect width="{W}" height="{H}" fill="white"/>',
          f'<text x="{W / 2 - R / 2}" y="18" text-anchor="middle" font-size="13">{title}</text>',
          f'<line x1="{L}" y1="{H - B}" x2="{W - R}" y2="{H - B}" stroke="black"/>',
          f'<line x1="{L}" y1="{T}" x2="{L}" y2="{H - B}" stroke="black"/>',
          f'<text x="{(L + W - R) / 2}" y="{H - 10}" text-anchor="middle">{xlabel}</text>',
          f'<text x="14" y="{(T + H - B) / 2}" text-anchor="middle" '
          f'transform="rotate(-90 14 {(T + H - B) / 2})">exact MSE</text>']
    for i in range(6):
        y = y1 * i / 5
        el.append(f'<line x1="{L - 4}" y1="{py(y):.1f}" x2="{L}" y2="{py(y):.1f}" stroke="black"/>')
        el.append(f'<text x="{L - 6}" y="{py(y) + 4:.1f}" text-anchor="end">{y:.3f}</text>')
    for x in sorted(set(xs)):
        el.append(f'<line x1="{px(x):.1f}" y1="{H - B}" x2="{px(x):.1f}" y2="{H - B + 4}" stroke="black"/>')
        el.append(f'<text x="{px(x):.1f}" y="{H - B + 16}" text-anchor="middle">{x:g}</text>')
    if threshold is not None:
        el.append(f'<line x1="{L}" y1="{py(threshold):.1f}" x2="{W - R}" y2="{py(threshold):.1f}" '
                  f'stroke="gray" stroke-dasharray="5,4"/>')
        el.append(f'<text x="{W - R + 4}" y="{py(threshold) + 4:.1f}" fill="gray">MSE {threshold:g}</text>')
    if vline is not None:
        el.append(f'<line x1="{px(vline):.1f}" y1="{T}" x2="{px(vline):.1f}" y2="{H - B}" '
                  f'stroke="gray" stroke-dasharray="2,3"/>')
    for i, (name, sx, sy) in enumerate(series):
        col = COLORS[i % len(COLORS)]
        pts = [(px(x), py(y)) for x, y in zip(sx, sy, strict=True) if np.isfinite(y)]
        el.append('<polyline fill="none" stroke="{}" stroke-width="2" points="{}"/>'.format(
            col, " ".join(f"{a:.1f},{b:.1f}" for a, b in pts)))
        el += [f'<circle cx="{a:.1f}" cy="{b:.1f}" r="3" fill="{col}"/>' for a, b in pts]
        el.append(f'<rect x="{W - R + 10}" y="{T + 18 * i}" width="12" height="3" fill="{col}"/>')
        el.append(f'<text x="{W - R + 26}" y="{T + 18 * i + 5}">{name}</text>')
    el.append("</svg>")
    path.write_text("\n".join(el) + "\n")


def image_strip(path: Path, problem: Problem, run: Run, scale: int = 4) -> None:
    """Targets (top row) over exact renders (bottom row), one column per view, as a PNG."""
    fine, _ = rays_of(problem)
    tiles = []
    for v, rays in zip(problem.views, fine, strict=True):
        checker = 0.75 + 0.1 * ((np.indices(v.alpha.shape).sum(axis=0) // 2) % 2)[..., None]
        tgt = v.rgb * v.alpha[..., None] + checker * (1 - v.alpha[..., None])
        img = render_exact(run.heights, run.colors, rays, run.segments)
        tiles.append((tgt, img))
    h, w = tiles[0][0].shape[:2]
    gap = 4
    canvas = np.ones((2 * h * scale + gap, len(tiles) * (w * scale + gap) - gap, 3))
    for i, (tgt, img) in enumerate(tiles):
        x = i * (w * scale + gap)
        for j, a in enumerate((tgt, img)):
            y = j * (h * scale + gap)
            canvas[y:y + h * scale, x:x + w * scale] = np.kron(a, np.ones((scale, scale, 1)))
    Image.fromarray((np.clip(canvas, 0, 1) * 255 + 0.5).astype(np.uint8)).save(path, optimize=True)


# --- sections -------------------------------------------------------------------------------


class Study:
    """Shared state of one invocation: options, the runs kept for later sections, output."""

    def __init__(self, quick: bool, figures: Path, out: Path):
        self.quick = quick
        self.figures = figures
        self.out = out
        self.effort_hi = "draft" if quick else "normal"
        self.keep: dict[str, tuple[Problem, Run]] = {}
        self.cache: dict[tuple, Run] = {}

    def ours(self, key: str, problem: Problem, effort: str, label: str | None = None, **options) -> Run:
        """``ours`` run, shared between sections (``key`` names the problem uniquely)."""
        options.setdefault("segments", False)  # one colour per bar unless asked
        opts = {k: v for k, v in sorted(options.items()) if DEFAULTS.get(k, object()) != v}
        ck = ("ours", key, effort, tuple(opts.items()))
        if ck not in self.cache:
            self.cache[ck] = ours(problem, effort, label, **opts)
        else:
            log(f"  (reused {label or effort} for {key})")
        return self.cache[ck]

    @staticmethod
    def key_of(keep_key: str) -> str:
        """Cache key of a problem kept under ``keep_key``."""
        return keep_key

    def paper(self, key: str, problem: Problem, steps: int, label: str | None = None, **kw) -> Run:
        """``paper`` run, shared between sections."""
        full = {"coarse_to_fine": True, "block_coordinate": True, "anneal": True, "init": "flat",
                "lam_barrier": 0.0, "lam_neighbour": 0.0, **kw}
        ck = ("paper", key, steps, tuple(sorted(full.items())))
        if ck not in self.cache:
            self.cache[ck] = paper(problem, steps, label, **kw)
        else:
            log(f"  (reused {label or steps} for {key})")
        return self.cache[ck]

    def fig(self, name: str) -> str:
        """Relative link from the results file to a figure."""
        return os.path.relpath(self.figures / name, self.out.parent)


def table3_cases(st: Study) -> list[tuple[str, Problem]]:
    pairs = [*cases.TABLE3[:1], ("black", "random")] if st.quick else cases.TABLE3
    out = [(f"{a}/{b}", cases.table3(a, b)) for a, b in pairs]
    if not st.quick:
        out += [("black/white h8", cases.table3("black", "white", 8.0)),
                ("black/white h16", cases.table3("black", "white", 16.0))]
    return out


def sec_table3(st: Study) -> str:
    budgets = [100] if st.quick else [100, 1000]
    efforts = ["draft"] if st.quick else ["draft", "normal", "best"]
    variants = [("none", dict(coarse_to_fine=False, block_coordinate=False, anneal=False)),
                ("coarse-to-fine", dict(coarse_to_fine=True, block_coordinate=False, anneal=False)),
                ("coordinate descent", dict(coarse_to_fine=False, block_coordinate=True, anneal=False)),
                ("all (paper)", dict(coarse_to_fine=True, block_coordinate=True, anneal=True))]
    md = ["## Table 3: two views (azimuth 0 / 180, elevation 45), 32 x 32 bars of 1 mm\n",
          "h in [0.1, 4] mm (h8 / h16: h_max 8 / 16 mm), base 1 mm.  Cells: **exact MSE** (smooth MSE at "
          "k = 0.1 mm).  The paper-method columns are Adam at k = 0.1 mm with the techniques named "
          f"(tools/paper_baseline.py); 'ours' is `optimize()` defaults with `segments: False` (one colour per "
          f"bar, as the issue's targets ask) at effort {' / '.join(efforts)} "
          "(draft sits next to the 100-step budget, normal, the default, next to 1000; best is the largest budget; "
          "their evaluation counts are in the time table).\n\n"]
    rows, trows = [], []
    results = {}
    for name, prob in table3_cases(st):
        log(f"table3 {name}")
        row, trow = [name], [name]
        for steps in budgets:
            for vname, kw in variants:
                r = st.paper(f"t3 {name}", prob, steps, f"{vname} {steps}", **kw)
                results[(name, vname, steps)] = r
                row.append(cell(r))
                trow.append(tcell(r))
        for eff in efforts:
            r = st.ours(f"t3 {name}", prob, eff)
            results[(name, "ours", eff)] = r
            row.append(cell(r))
            trow.append(tcell(r))
        st.keep[f"t3 {name}"] = (prob, results[(name, "ours", st.effort_hi)])
        rows.append(row)
        trows.append(trow)
    heads = ["case"] + [f"{v} {s}" for s in budgets for v, _ in variants] + [f"ours {e}" for e in efforts]
    md += [table(heads, rows), "\nCPU time and evaluations (nfev; annealing proposals included):\n\n",
           table(heads, trows)]
    st.table3 = results  # type: ignore[attr-defined]
    st.table3_budgets = (budgets, efforts)  # type: ignore[attr-defined]
    return "".join(md)


def sec_cmyk(st: Study) -> str:
    prob = cases.cmyk()
    log("cmyk")
    steps = 100 if st.quick else 1000
    rp = st.paper("cmyk", prob, steps, f"all (paper) {steps}")
    ro = st.ours("cmyk", prob, st.effort_hi)
    runs = [rp, ro]
    if not st.quick:
        runs.append(st.ours("cmyk", prob, "best"))
    runs.append(st.ours("cmyk", prob, st.effort_hi, f"ours {st.effort_hi} + segments (defaults)", segments=True))
    st.keep["cmyk"] = (prob, ro)
    st.cmyk = (rp, ro)  # type: ignore[attr-defined]
    st.cmyk_runs = runs  # type: ignore[attr-defined]
    return ("## Four views (CMYK, azimuths 0/90/180/270, elevation 30, 32 x 32 bars of 1 mm, h in [0.1, 4] mm)\n\n"
            "Ours with one colour per bar unless the row says segments.\n\n"
            + table(["method", "exact MSE (smooth)", "per view (C, M, Y, K)", "cpu s / nfev"],
                    [[r.label, cell(r), ", ".join(f4(p) for p in r.per), tcell(r)] for r in runs]))


def sec_targets(st: Study) -> str:
    res = getattr(st, "table3", None)
    if res is None:
        return ""
    budgets, _ = st.table3_budgets  # type: ignore[attr-defined]
    steps, eff = budgets[-1], st.effort_hi
    variants = ["none", "coarse-to-fine", "coordinate descent", "all (paper)"]
    rows = []
    ratios, ratios_here = [], []
    names = [n for n, _ in table3_cases(st)]
    entries = []
    for n in names:
        ok = [res[(n, v, steps)] for v in variants if not res[(n, v, steps)].error]
        best = min(ok, key=lambda r: r.mse) if ok else res[(n, "all (paper)", steps)]
        entries.append((n, res[(n, "all (paper)", steps)], best, res[(n, "ours", eff)], res.get((n, "ours", "best"))))
    if hasattr(st, "cmyk"):
        rp, ro = st.cmyk  # type: ignore[attr-defined]
        rbest = next((r for r in getattr(st, "cmyk_runs", []) if r.label == "ours best"), None)
        entries.append(("cmyk", rp, rp, ro, rbest))
    for name, rp, rb, ro, robest in entries:
        tgt = PAPER_TARGETS.get(name)
        bound = 0.05 if name == "cmyk" else tgt
        q = verdict(ro, bound)
        qb = "—" if robest is None else f"{f4(robest.mse)} · {robest.cpu:.1f} s: {verdict(robest, bound)}"
        tr = ro.cpu / rp.cpu if not (ro.error or rp.error) and rp.cpu > 0 else math.nan
        sp = "—" if not np.isfinite(tr) else ("met" if tr <= 1 / 3 else "missed")
        if tgt is not None and name in PAPER_TARGETS and name != "cmyk" and "h16" not in name and not ro.error:
            ratios.append(ro.mse / tgt)
            if rb.mse > 0:
                ratios_here.append(ro.mse / rb.mse)
        rows.append([name, f4(tgt) if tgt else "—", f"{cell(rp, False)} · {rp.cpu:.1f} s",
                     f"{f4(rb.mse)} ({rb.label.rsplit(' ', 1)[0]})", f"{cell(ro, False)} · {ro.cpu:.1f} s", q,
                     f"{tr:.2f}x: {sp}" if np.isfinite(tr) else "—", qb])
    md = [f"## Issue 3 targets (paper method at {steps} steps, ours = effort {eff}, same run)\n\n",
          "Times here are CPU seconds of this process (one BLAS thread), which the other jobs on the machine "
          "disturb less than wall time.  Quality target: at most the issue's paper figure (CMYK: 0.05); speed "
          "target: ours at most 1/3 of the paper method's ('all') time.\n\n",
          table(["case", "issue's paper MSE", "paper 'all' here · cpu", "paper best variant here",
                 f"ours {eff} · cpu", "quality target", "cpu ours / paper", "ours best · cpu: quality"], rows)]
    if ratios:
        md.append(f"\nMean over the five Table 3 cases of ours / issue's paper figure: **{np.mean(ratios):.2f}** "
                  f"(target <= 0.5: {'met' if np.mean(ratios) <= 0.5 else 'missed'}); of ours / this run's best "
                  f"paper variant (cases where it is > 0): **{np.mean(ratios_here):.2f}**.\n")
    return "".join(md)


#: the figures docs/results.md published before issue 13 (compiler 5dbac7d): the exact MSE at the
#: fixed 4 x 4 lattice of sample rays the optimiser was tuned on, not an area-faithful figure
PREVIOUS = {("black/white", "normal"): 0.0413, ("black/white", "best"): 0.0445,
            ("random/random2", "normal"): 0.0232, ("random/random2", "best"): 0.0228,
            ("black/random", "normal"): 0.0275, ("black/random", "best"): 0.0267,
            ("black/stripes", "normal"): 3.9e-34, ("black/stripes", "best"): 0.0,
            ("random/stripes", "normal"): 0.0286, ("random/stripes", "best"): 0.0271,
            ("black/white h8", "normal"): 0.0117, ("black/white h8", "best"): 0.0168,
            ("black/white h16", "normal"): 3.3e-33, ("black/white h16", "best"): 2.8e-33,
            ("cmyk", "ours normal"): 0.1143, ("cmyk", "ours best"): 0.1079,
            ("cmyk", "ours normal + segments (defaults)"): 0.0351}


def sec_changed(st: Study) -> str:
    """Which published figures changed since the lattice measure was replaced, and by how much."""
    res = getattr(st, "table3", None)
    rows = []
    for (name, what), old in PREVIOUS.items():
        if name == "cmyk":
            r = next((r for r in getattr(st, "cmyk_runs", []) if r.label == what), None)
        else:
            r = None if res is None else res.get((name, "ours", what))
        if r is None or r.error:
            continue
        rows.append([name, what, f4(old), f4(r.mse), f"{r.mse - old:+.4f}"])
    if not rows:
        return ""
    return ("## Figures that changed (issue 13)\n\n"
            "Before issue 13 this page (compiler 5dbac7d) reported the exact MSE at the fixed 4 x 4 lattice of rays "
            "per pixel that the optimiser was tuned on; every figure here is now area-faithful (above).  Both the "
            "measure and the optimiser changed in between (jittered samples re-drawn every phase, the effort ladder, "
            "the floor guard), so a difference mixes the two; the old figures were optimistic where a design had "
            "been fitted to the lattice (black/stripes and the h16 case: 0 at the lattice, not in the area).  The "
            "old mean ratio to the issue's paper figures was 0.73, now the figure of the targets section.\n\n"
            + table(["case", "ours", "published before (4 x 4 lattice)", "this run (area-faithful)", "change"], rows))


def verdict(r: Run, bound: float | None) -> str:
    """Met / missed against an upper bound on the exact MSE."""
    if bound is None or r.error:
        return "—"
    if r.mse <= bound:
        return f"met ({r.mse / bound:.2f}x)" if bound > 0 else "met"
    return f"missed by {r.mse - bound:+.4f} ({r.mse / bound:.2f}x)" if bound > 0 else "missed"


def ratio(a: float, b: float) -> str:
    """a / b as 'N.NNx', or '—' when both are ~0."""
    if not (np.isfinite(a) and np.isfinite(b)) or max(a, b) < 1e-9:
        return "—"
    return f"{a / b:.2f}x" if b > 0 else "inf"


def sec_regularisers(st: Study) -> str:
    combos = [("none", 0.0, 0.0), ("barrier", 1e-3, 0.0), ("neighbour", 0.0, 1e-3), ("both", 1e-3, 1e-3)]
    if st.quick:
        combos = combos[:2]
    probs = [("black/white", cases.table3("black", "white"))]
    if not st.quick:
        probs.append(("black/random", cases.table3("black", "random")))
    probs = [(n, st.keep[f"t3 {n}"][0] if f"t3 {n}" in st.keep else p) for n, p in probs]
    steps = 100 if st.quick else 1000
    rows = []
    for name, prob in probs:
        log(f"regularisers {name}")
        for cname, lb, ln in combos:
            rp = st.paper(f"t3 {name}", prob, steps, f"paper {cname}", lam_barrier=lb, lam_neighbour=ln)
            ro = st.ours(f"t3 {name}", prob, st.effort_hi, f"ours {cname}", lam_barrier=lb, lam_neighbour=ln)
            rows.append([name, cname, lb, ln, cell(rp), tcell(rp), cell(ro), tcell(ro)])
    return ("## Table 1: regulariser ablation\n\nlam_barrier / lam_neighbour as in compiler/objective.py (the "
            "paper's equations 9 and 10 with their signs fixed).  Paper method: all techniques, "
            f"{steps} steps; ours: effort {st.effort_hi}.\n\n"
            + table(["case", "regulariser", "lam_barrier", "lam_neighbour", "paper exact (smooth)",
                     "paper cpu s / nfev", "ours exact (smooth)", "ours cpu s / nfev"], rows))


def sec_heaviside(st: Study) -> str:
    kinds = ["tanh", "circle"] if st.quick else ["tanh", "erfc", "circle", "circle-distance", "log"]
    probs = [("black/white", cases.table3("black", "white"))]
    if not st.quick:
        probs.append(("random/stripes", cases.table3("random", "stripes")))
    probs = [(n, st.keep[f"t3 {n}"][0] if f"t3 {n}" in st.keep else p) for n, p in probs]
    rows = []
    for name, prob in probs:
        log(f"heaviside {name}")
        for kind in kinds:
            r = st.ours(f"t3 {name}", prob, st.effort_hi, f"ours {kind}", heaviside=kind)
            rows.append([name, kind, cell(r), tcell(r)])
    return (f"## Heaviside ablation (paper Fig. 6)\n\nOurs at effort {st.effort_hi} with `heaviside` set; the "
            "smooth MSE in parentheses is always measured with tanh at k = 0.1 mm so that the rows compare.  "
            "circle-distance and log are the stochastic kinds (sampled visibility); a low nfev there means "
            "L-BFGS-B stopped early.\n\n"
            + table(["case", "heaviside", "exact (smooth)", "cpu s / nfev"], rows))


def sec_init(st: Study) -> str:
    inits = ["flat", "random"] if st.quick else ["flat", "wall-x", "wall-y", "criss-cross", "random"]
    prob = st.keep["cmyk"][0] if "cmyk" in st.keep else cases.cmyk()
    steps = 100 if st.quick else 1000
    rows = []
    log("init cmyk")
    for init in inits:
        ro = st.ours("cmyk", prob, st.effort_hi, f"ours {init}", init=init, portfolio=False)
        rp = st.paper("cmyk", prob, steps, f"paper {init}", init=init)
        rows.append([init, cell(ro), tcell(ro), cell(rp), tcell(rp)])
    return (f"## Initial configuration (paper Fig. 8), 4-view CMYK problem\n\nOurs: effort {st.effort_hi} with "
            f"`portfolio: False` so that the start matters; paper method: all techniques, {steps} steps.\n\n"
            + table(["init", "ours exact (smooth)", "ours cpu s / nfev", "paper exact (smooth)", "paper cpu s / nfev"],
                    rows))


def sec_compat(st: Study) -> str:
    azs = [30, 90] if st.quick else [10, 20, 30, 45, 60, 90, 120, 150, 180]
    els = [40] if st.quick else [25, 30, 40, 50, 60, 75, 90]
    steps = 100 if st.quick else 1000
    md = ["## View compatibility (paper Fig. 13): black vs white\n\n"
          f"Ours at effort {st.effort_hi} with one colour per bar, the paper method (all techniques) at {steps} "
          "steps, and ours with the default segment-aware side segments.\n\n"]
    out = {}
    for axis, vals in (("azimuth", azs), ("elevation", els)):
        rows = []
        so, sp, ss = [], [], []
        for x in vals:
            if axis == "azimuth":
                prob = cases.views_problem([(0, 60, "black"), (x, 60, "white")])
                diff = x
            else:
                prob = cases.views_problem([(0, 20, "black"), (0, x, "white")])
                diff = x - 20
            log(f"compat {axis} {x}")
            ro = st.ours(f"compat {axis} {x}", prob, st.effort_hi, f"ours {axis} {x}")
            rp = st.paper(f"compat {axis} {x}", prob, steps, f"paper {axis} {x}")
            rs = st.ours(f"compat {axis} {x}", prob, st.effort_hi, f"ours+seg {axis} {x}", segments=True)
            so.append(ro.mse)
            sp.append(rp.mse)
            ss.append(rs.mse)
            rows.append([x, diff, cell(ro), tcell(ro), cell(rp), tcell(rp), cell(rs), tcell(rs)])
        diffs = [x if axis == "azimuth" else x - 20 for x in vals]
        name = f"compat-{axis}.svg"
        svg_plot(st.figures / name, f"black vs white, {axis} difference", f"{axis} difference (degrees)",
                 [(f"ours {st.effort_hi}", diffs, so), (f"paper {steps}", diffs, sp), ("ours+segments", diffs, ss)],
                 vline=30 if axis == "azimuth" else 20)
        out[axis] = dict(zip(diffs, so, strict=True))
        out[axis + "-seg"] = dict(zip(diffs, ss, strict=True))
        head = ("view 1 el 60 az 0, view 2 el 60 at this azimuth" if axis == "azimuth"
                else "view 1 el 20 az 0, view 2 az 0 at this elevation")
        md += [f"### {axis.capitalize()} ({head})\n\n![{axis}]({st.fig(name)})\n\n",
               table([axis, "difference", "ours exact (smooth)", "ours cpu s / nfev", f"paper {steps} exact (smooth)",
                      "paper cpu s / nfev", "ours + segments (defaults)", "cpu s / nfev"], rows), "\n"]
    def verdict(v):
        return f"{f4(v)} ({'met' if v is not None and v < 0.1 else 'missed'})"

    md.append(f"Target MSE < 0.1 at 30 degrees of azimuth difference: ours (one colour per bar) "
              f"{verdict(out['azimuth'].get(30))}, with segments {verdict(out['azimuth-seg'].get(30))}; at 20 "
              f"degrees of elevation difference: {verdict(out['elevation'].get(20))}, with segments "
              f"{verdict(out['elevation-seg'].get(20))}.  The paper's Fig. 13 needs 60 and 40 degrees.\n")
    return "".join(md)


def sec_views(st: Study) -> str:
    ns = [3] if st.quick else [3, 4, 5, 6, 8]
    rows = []
    figs = []
    for n in ns:
        prob = cases.n_views(n)
        log(f"views {n}")
        r = st.ours(f"views {n}", prob, st.effort_hi, f"ours {n} views")
        rs = st.ours(f"views {n}", prob, st.effort_hi, f"ours+seg {n} views", segments=True)
        per = r.per + [math.nan] * (8 - len(r.per))
        rows.append([n, cell(r), *[f4(p) for p in per], tcell(r), cell(rs, False),
                     "—" if rs.error else f4(max(rs.per))])
        if not r.error:
            name = f"views-{n}.png"
            image_strip(st.figures / name, prob, r)
            figs.append(f"{n} views:\n\n![{n} views]({st.fig(name)})\n")
    return ("## Number of views\n\nn views at azimuths 360 i / n, elevation 45, 32 x 32 bars of 1 mm, h in "
            "[0.1, 4] mm; distinct pictures (specs/images: digits 1 to 5, heart, star, moon; the digits' "
            f"transparent corners do not count).  Ours at effort {st.effort_hi}, one colour per bar (and, in the "
            "last two columns, with the default segment-aware side segments).  Figures: targets (top) over exact "
            "renders (bottom).\n\n"
            + table(["views", "mean exact (smooth)", *[f"v{i}" for i in range(8)], "cpu s / nfev",
                     "with segments: mean", "with segments: worst view"], rows)
            + "\n" + "\n".join(figs))


def sec_segments(st: Study) -> str:
    extra = [("two photos", cases.two_photos())]
    if not st.quick:
        extra.append(("cmyk", cases.cmyk()))
    rows = []
    for name, prob in extra:
        if name not in st.keep:
            log(f"segments {name}")
            st.keep[name] = (prob, st.ours(name, prob, st.effort_hi, f"ours {st.effort_hi} {name}"))
    for key, (prob, r) in list(st.keep.items()):
        if r.error or r.heights is None or prob.palette is not None:
            continue
        log(f"segments {key}")
        try:
            fine, _ = rays_of(prob)
            w = equal_weights(prob)
            t0 = time.process_time()
            c1 = ls_colors(r.heights, r.colors, fine, list(prob.views), w)
            one = measure(prob, r.heights, c1)[0]
            # what options {segments: True, segment_aware: False} does after the same descent
            # (run.py): 4 x 4 rays, segment length max(25.4 / dpi, layer)
            seg_mm = max(prob.min_feature_mm, prob.layer_mm or 0.0)
            dense = trace_all(prob, prob.grid, 4, False)
            ct, segs, _ = fit_segments(r.heights, c1, dense, list(prob.views), w, seg_mm, None)
            seg = measure(prob, r.heights, ct, segs)[0]
            dt = time.process_time() - t0
            effort = r.label.split()[1] if r.label.startswith("ours ") else "draft"
            ra = st.ours(st.key_of(key), prob, effort, f"ours {effort} segment-aware", segments=True,
                         segment_aware=True)
            aware = "error" if ra.error else f"{f4(ra.mse)} ({len(ra.segments)} seg, {ra.cpu:.1f} s)"
            gain = "—" if ra.error else ratio(seg, ra.mse)
            rows.append([key.removeprefix("t3 "), r.label, f4(one), f"{f4(seg)} ({len(segs)} seg, +{dt:.1f} s)",
                         ratio(one, seg), aware, gain])
        except Exception:
            err = traceback.format_exc(limit=1).strip().splitlines()[-1][:60]
            rows.append([key.removeprefix("t3 "), r.label, f"error: {err}", "", "", "", ""])
    return ("## Side segments (issue 7)\n\nOne colour per bar: ours with `segments: False` (effort as labelled), "
            "colours by the exact least-squares step.  Projected segments: compiler.optimize.segments.fit_segments "
            "on those same heights (what `segments: True, segment_aware: False` does after the descent; side faces "
            "cut every 25.4 / 300 mm).  Segment-aware: ours with `segments: True, segment_aware: True` (the current "
            "defaults), a separate run at the same effort.  Gains are MSE ratios (higher is better).\n\n"
            + table(["case", "heights from", "one colour per bar", "projected segments", "projection gain",
                     "segment-aware optimisation", "gain over projection"], rows))


PALETTES = {
    "CMYK (4)": ["#00ffff", "#ff00ff", "#ffff00", "#000000"],
    "CMYK+white (5)": ["#00ffff", "#ff00ff", "#ffff00", "#000000", "#ffffff"],
    "8 spread": ["#000000", "#ffffff", "#e02020", "#20a040", "#2040e0", "#00ffff", "#ff00ff", "#ffff00"],
}


def hexes(p: list[str]) -> np.ndarray:
    return np.array([[int(h[i:i + 2], 16) / 255 for i in (1, 3, 5)] for h in p])


def sec_palette(st: Study) -> str:
    probs = [("two photos", cases.two_photos())]
    if not st.quick:
        probs.append(("cmyk", cases.cmyk()))
    probs = [(n, st.keep[n][0] if n in st.keep else p) for n, p in probs]
    pals = dict(list(PALETTES.items())[:1]) if st.quick else PALETTES
    rows = []
    for name, prob in probs:
        full = st.ours(name, prob, st.effort_hi, f"ours {st.effort_hi} {name}")
        row = [name, cell(full, False)]
        for pname, hx in pals.items():
            log(f"palette {name} {pname}")
            r = ours(replace(prob, palette=hexes(hx)), st.effort_hi, f"ours {pname}")
            # the palette constraint must hold on every bar
            ok = not r.error and bool(np.all(np.min(np.abs(r.colors.reshape(-1, 1, 3) - hexes(hx)[None]).sum(-1),
                                                    axis=1) < 1e-9))
            row.append(f"{cell(r, False)}{'' if ok or r.error else ' (off-palette colours!)'}")
        rows.append(row)
    legend = "; ".join(f"{k}: {' '.join(v)}" for k, v in pals.items())
    return (f"## Palettes (issue 7)\n\nOurs at effort {st.effort_hi}, one colour per bar, every bar one filament "
            f"({legend}).\n\n"
            + table(["case", "full colour", *pals], rows))


def _bench_block(path: Path, begin: str, end: str) -> str:
    """The table a benchmark wrote between two markers of a doc page."""
    text = path.read_text()
    return text.split(begin, 1)[1].split(end, 1)[0].strip() + "\n"


def sec_scale(st: Study) -> str:
    """Issue 8's measurements, as the benchmarks of ``make bench`` last recorded them."""
    seams = json.loads((ROOT / "bench" / "seams.json").read_text())
    rows = "".join(f"| {r['run']} | {r['all']:.6f} | {r['0-3']:.6f} | {r['3-6']:.6f} | "
                   f"{r['6-12']:.6f} | {r['12-inf']:.6f} |\n" for r in seams)
    return ("## Scale (issue 8)\n\nNot re-measured by `make experiments`: these are the records of "
            "`make bench` (`bench/bench_scale.py`, `bench/bench_mesh.py`) and of "
            "`bench/bench_seams.py`, copied from docs/scale.md and docs/outputs-mesh.md, "
            "which explain them.\n\nTiled optimisation against grid size (2 views), and 1 against "
            "2 local Dask workers:\n\n"
            + _bench_block(HERE / "scale.md", "<!-- bench:begin -->", "<!-- bench:end -->")
            + "\n3MF + STL of a worst-case design, the whole mesh against the streamed writers:\n\n"
            + _bench_block(HERE / "outputs-mesh.md", "<!-- bench-mesh:begin -->",
                           "<!-- bench-mesh:end -->")
            + "\nSeams at 128 x 128 (exact MSE by distance from the tile boundaries, bars; "
              "`bench/seams.json`):\n\n| run | all | < 3 | 3..6 | 6..12 | farther |\n"
              "|---|---|---|---|---|---|\n" + rows)


def sec_hard(st: Study) -> str:
    """Issue 14: hard specs against their floors, at the three efforts (one run at effort best
    gives all three: each level's design is the best once its searches had run)."""
    import hard_cases

    from compiler.build.metrics import figures_of, floor_colors
    from compiler.render.figures import BarField

    md = ["## Hard specs against their floors (issue 14)\n\n",
          "Each case is a 24 x 24 design of 1.25 mm bars for the person of ../shared/viewing.md (cone 5 deg, "
          "eye at 350 mm, overcast sky), optimised once at effort best with default options (side segments "
          "on); the draft and normal designs are the best after those levels' searches of the same run (the "
          "ladder of compiler/optimize/search.py: each level contains the one below, same seeds). Cells: the "
          "smallest margin over the case's views of the ideal and of the lit figure above the floor (the best "
          "flat plate), dB, area-faithful (16 x 16 / 8 x 8 jittered rays per pixel, a seed the optimiser "
          "never used); then the floors' PSNR; the time is the wall time until that level's design existed, "
          "from one run on this shared machine.\n\n"]
    rows = []
    levels = ("draft", "normal", "best")
    cases_ = hard_cases.cases()[:4] if st.quick else hard_cases.cases()
    worst_all = []
    for name, prob in cases_:
        log(f"hard {name}")
        try:
            clock = time.perf_counter()
            # a repeating design gets the border pass a spec's build would give it (the whole
            # plate of these cases fits limits.ray_cells); the draft and normal columns are
            # those levels' unit solutions tiled, without it
            opts = {"border_pass": True} if prob.repeat else {}
            out = optimize(prob, OptimizeConfig(seed=SEED, effort="draft" if st.quick else "best",
                                                time_limit_s=1800.0, options=opts))
        except Exception:
            rows.append([name, "error: " + traceback.format_exc(limit=2).strip().splitlines()[-1]] + [""] * 5)
            continue
        wall = time.perf_counter() - clock
        g = prob.grid
        floor = BarField(g, np.full(g.shape, prob.h_min), floor_colors(prob.views, g))
        low = [figures_of(floor, t, prob.viewing, SEED, k)[0] for k, t in enumerate(prob.views)]
        cells = []
        for level in levels:
            if level not in out.by_level:
                cells.append("—")
                continue
            h, c, _, segs = out.by_level[level]
            surf = BarField(g, h, c, segs)
            figs = [figures_of(surf, t, prob.viewing, SEED, k)[0] for k, t in enumerate(prob.views)]
            mi = min(f["psnr_ideal"] - lo["psnr_ideal"] for f, lo in zip(figs, low, strict=True))
            ml = min(f["psnr_lit"] - lo["psnr_lit"] for f, lo in zip(figs, low, strict=True))
            secs = out.timings.get("level_seconds", {}).get(level, float("nan"))
            cells.append(f"{mi:+.1f} / {ml:+.1f} ({secs:.0f} s)")
            if level == levels[-1] or st.quick:
                worst_all.append((name, mi, ml))
        floors = " / ".join(f"{lo['psnr_ideal']:.1f}" for lo in low)
        scores = out.stats.get("level_scores", {})
        mono = all(scores[a] >= scores[b] for a, b in itertools.pairwise(levels)
                   if a in scores and b in scores)
        rows.append([name, str(len(prob.views)), *cells, floors, "yes" if mono else "NO", f"{wall:.0f}"])
    md.append(table(["case", "views", "draft: ideal / lit margin (time)", "normal", "best",
                     "floor ideal PSNR per view", "best <= normal <= draft", "wall s"], rows))
    bad = [(n, a, b) for n, a, b in worst_all if min(a, b) < 3.0]
    md.append(f"\nCases within 3 dB of their floor in some view at the highest effort run: {len(bad)} of "
              f"{len(worst_all)}" + ("" if not bad else ": " + "; ".join(f"{n} ({a:+.1f} / {b:+.1f})"
                                                                          for n, a, b in bad)) + ".\n")
    return "".join(md)


SECTIONS = {"table3": sec_table3, "cmyk": sec_cmyk, "targets": sec_targets,
            "changed": sec_changed, "regularisers": sec_regularisers,
            "heaviside": sec_heaviside, "init": sec_init, "compat": sec_compat, "views": sec_views,
            "segments": sec_segments, "palette": sec_palette, "scale": sec_scale, "hard": sec_hard}


def git_state() -> str:
    try:
        head = subprocess.run(["git", "log", "-1", "--format=%h", "--", "compiler"], cwd=ROOT, capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "compiler"], cwd=ROOT, capture_output=True,
                               text=True, check=True).stdout.strip()
        return head + (" (compiler/ has uncommitted changes)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=HERE / "results.md")
    ap.add_argument("--figures", type=Path, default=None, help="figure folder (default: figures/ next to --out)")
    ap.add_argument("--quick", action="store_true", help="small subset at effort draft and 100 steps")
    ap.add_argument("--only", default="", help=f"comma-separated sections: {','.join(SECTIONS)}")
    args = ap.parse_args(argv)
    names = [s for s in args.only.split(",") if s] or list(SECTIONS)
    unknown = set(names) - set(SECTIONS)
    if unknown:
        ap.error(f"unknown sections {sorted(unknown)}; expected {list(SECTIONS)}")
    figures = args.figures or args.out.parent / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    st = Study(args.quick, figures, args.out)
    t0, c0 = time.perf_counter(), time.process_time()
    state0 = git_state()
    load0 = os.getloadavg()[0]
    parts = []
    for name in names:
        ts = time.perf_counter()
        try:
            parts.append(SECTIONS[name](st))
        except Exception:
            parts.append(f"## {name}\n\nsection failed: `{traceback.format_exc(limit=3).strip().splitlines()[-1]}`\n")
            log(traceback.format_exc())
        log(f"section {name}: {time.perf_counter() - ts:.0f} s")
    total = time.perf_counter() - t0
    head = ("# Experiments: the paper's studies with our code\n\n"
            "Generated by `make experiments` (`.venv/bin/python tools/experiments.py --out docs/results.md"
            f"{' --quick' if args.quick else ''}`); do not edit by hand.  compiler/ at commit {state0}"
            f"{'' if git_state() == state0 else ' (the tree changed while it ran: numbers are from the start)'}; "
            f"{os.cpu_count()} cores, load average {load0:.1f} at the start and {os.getloadavg()[0]:.1f} at the end; "
            f"total {total / 60:.1f} min wall, {(time.process_time() - c0) / 60:.1f} min CPU.\n\n"
            + (__doc__ or "").split("\n\n", 2)[2].strip() + "\n\n")
    args.out.write_text(head + "\n".join(parts))
    log(f"wrote {args.out} in {total:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
