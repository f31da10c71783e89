"""The optimisation schedule: levels (coarse to fine) x sharpness phases x solver steps.

The loss is the expected loss over the viewing model of ../shared/viewing.md (terms.py): every
view contributes orthographic, cone and lit terms whose sample rays are jittered anew in every
phase, and the lit terms carry the overcast sky's brightness, held fixed within a phase
(lighting.py).  Per level and per Heaviside width k of a geometric schedule, the solver moves
heights and colours (jointly, or in alternating blocks) on that phase's terms, and the exact
colour step (fit.py) ends the phase; then every bar splits into 2 x 2 and the next level goes
on.  Candidates (the portfolio's descents, annealing, segment-aware and palette phases) are
kept only when the exact loss on one fixed, independently jittered scoring set improves.  Side
segments are fitted last on a dense jittered set.  Everything is a deterministic function of
the problem, the options and the seed; the only wall-clock input is the safety cap.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from threadpoolctl import threadpool_limits

from ..build.metrics import floor_colors
from ..fdm.bands import BandRules
from ..fdm.project import band_segments, nearest_index
from ..model.design import Segment
from ..model.geometry import Grid
from ..model.problem import OptimizeConfig, Problem
from .anneal import anneal_heights
from .bandopt import choose_filaments, fit_bands_pixel
from .colors import blur_mse, dither_palette
from .fit import exact_loss, fit_colors, look
from .init import initial_heights, level_shapes, upsample
from .lighting import LightTable, slot_gains
from .objective import Objective
from .options import Options, resolve_options
from .outcome import Outcome, status_of
from .schedule import coarse_targets, k_schedule, quantize, reduce_repeat, segment_length, segment_phase
from .search import ORDER, RESCUES, Search, floor_failures, ladder
from .solvers import solve
from .terms import Term, make_terms


@dataclass
class _Run:
    """Mutable state of one optimisation, shared with its progress reports."""

    problem: Problem
    cfg: OptimizeConfig
    opts: Options
    weights: np.ndarray
    periodic: bool
    rng: np.random.Generator
    deadline: float
    progress: Callable[[dict], None] | None
    history: list[dict] = field(default_factory=list)
    nfev: int = 0
    step: int = 0
    total: int = 1
    stopped: bool = False
    border: dict | None = None  # the border pass's record (repeating units)

    def report(self, stage: str, level: int, loss: float, exact: float) -> None:
        rec = {"stage": stage, "level": level, "step": self.step, "total": self.total,
               "loss": float(loss), "exact_mse": float(exact), "nfev": self.nfev}
        self.history.append(rec)
        if self.progress is not None:
            self.progress(rec)

    def terms(self, grid: Grid, s: int, problem: Problem | None = None,
              rng: np.random.Generator | None = None) -> list[Term]:
        """The objective's terms on ``grid``, jittered by ``rng`` (default: the run's, so every
        call draws new sample positions)."""
        return make_terms(problem or self.problem, grid, self.problem.viewing, self.weights, s,
                          self.rng if rng is None else rng, self.periodic)


def _gains(terms: list[Term], heights: np.ndarray, grid: Grid, periodic: bool) -> list | None:
    """Slot gains of the lit terms at these heights (None for the unlit ones, or for all)."""
    if not any(t.lit for t in terms):
        return None
    table = LightTable.build(heights, grid, periodic)
    return [slot_gains(table, heights, t.rays) if t.lit else None for t in terms]


def _objective(run: _Run, grid: Grid, terms: list[Term], heights: np.ndarray, k: float,
               kind: str, **kw) -> Objective:
    problem, opts = run.problem, run.opts
    return Objective(grid, [t.rays for t in terms], [t.target for t in terms],
                     np.array([t.weight for t in terms]), problem.h_min, problem.h_max, k, kind,
                     lam_barrier=opts.lam_barrier, lam_neighbour=opts.lam_neighbour,
                     gains=_gains(terms, heights, grid, run.periodic), **kw)


def _descend(run: _Run, shapes: list[tuple[int, int]], h: np.ndarray, c: np.ndarray, tag: str):
    """Coarse-to-fine over ``shapes`` from (h, c) on shapes[0]; returns (h, c) on shapes[-1]."""
    opts, problem = run.opts, run.problem
    g_final = problem.grid
    for li, (nx, ny) in enumerate(shapes):
        if li > 0:
            fy, fx = ny // shapes[li - 1][1], nx // shapes[li - 1][0]
            h, c = upsample(h, fy, fx), upsample(c, fy, fx)
        grid = g_final.with_bars(nx, ny)
        f = g_final.nx // nx
        if not opts.coarse_images or any(v.alpha.shape[0] % f or v.alpha.shape[1] % f for v in problem.views):
            f = 1
        lvl = replace(problem, views=tuple(coarse_targets(list(problem.views), f)))
        s_rays = opts.supersample if li == len(shapes) - 1 else opts.coarse_supersample
        for pi, k in enumerate(k_schedule(opts, problem, grid.w)):
            terms = run.terms(grid, s_rays, lvl)
            if opts.color_step and pi == 0:
                c = fit_colors(h, c, grid, terms, periodic=run.periodic, quick=True)[0]
            blocks = ["heights", "colors"] if opts.block_coordinate else ["both"]
            iters = max(1, opts.iters // len(blocks))
            # the sky's brightness is held fixed for light_refresh iterations at a time
            chunk = iters if not opts.light_refresh else max(1, min(iters, opts.light_refresh))
            seed = int(run.rng.integers(2**62))
            for block in blocks:
                done = 0
                while done < iters and not run.stopped:
                    obj = _objective(run, grid, terms, h, k, opts.heaviside, sample_seed=seed)
                    obj.free = block
                    obj.fixed_h, obj.fixed_c = h, c
                    n = min(chunk, iters - done)
                    res = solve(obj, obj.pack(h, c), obj.bounds(), n, opts.solver, run.deadline, lr=opts.lr)
                    h, c = (a.copy() for a in obj.unpack(res.x))
                    done += n
                    run.step += n
                    run.nfev += obj.nfev
                    run.stopped = run.stopped or res.timed_out
            seen = look(h, grid, terms, run.periodic)
            if opts.color_step:
                c = fit_colors(h, c, grid, terms, periodic=run.periodic, seen=seen, quick=True)[0]
            run.report(f"{tag}:phase", li, obj.last.get("loss", float("nan")),
                       exact_loss(h, c, grid, terms, (), run.periodic, seen)[0])
            if run.stopped:
                return _to_shape(h, c, g_final.shape)
    return h, c


def _score(run: _Run, scoring: list[Term], h: np.ndarray, c: np.ndarray, segments: tuple = (),
           seen=None) -> float:
    return exact_loss(h, c, run.problem.grid, scoring, segments, run.periodic, seen)[0]


def _faces_array(top: np.ndarray, segments: tuple) -> np.ndarray:
    """Per-face colours (ny, nx, 5, 3) from bar colours and one segment per face."""
    faces = np.repeat(top[:, :, None, :], 5, axis=2)
    for sg in segments:
        faces[sg.r, sg.c, sg.face] = sg.color
    return faces


def _segment_aware(run: _Run, h: np.ndarray, c: np.ndarray, scoring: list[Term]):
    """Height phases that know every face gets its own colour (render/faces.py), each ended by
    the exact per-face colour step; keeps the result only if the exact loss with segments improves."""
    opts, problem = run.opts, run.problem
    grid = problem.grid
    seg_mm = segment_length(problem, opts.segment_mm)
    phase = segment_phase(problem, seg_mm)
    one_per_face = float(problem.h_max) + 1.0

    def seg_loss(heights, colors):
        seen = look(heights, grid, scoring, run.periodic)
        top, segs, _ = fit_colors(heights, colors, grid, scoring, seg_mm, periodic=run.periodic, seen=seen,
                                  seg_phase=phase)
        return _score(run, scoring, heights, top, segs, seen)

    start = seg_loss(h, c)
    h_new = h
    top, segs, _ = fit_colors(h, c, grid, run.terms(grid, opts.supersample), one_per_face,
                              periodic=run.periodic)
    faces = _faces_array(top, segs)
    kind = opts.heaviside if opts.heaviside in ("tanh", "erfc", "circle") else "tanh"
    for k in k_schedule(opts, problem, grid.w)[-opts.segment_phases:]:
        terms = run.terms(grid, opts.supersample)
        obj = _objective(run, grid, terms, h_new, k, kind, faces=True)
        res = solve(obj, obj.pack(h_new, faces), obj.bounds(), opts.iters, "lbfgs", run.deadline)
        h_new, faces = (a.copy() for a in obj.unpack(res.x))
        if problem.layer_mm:
            h_new = quantize(h_new, problem.layer_mm, problem.h_min, problem.h_max)
        top, segs, _ = fit_colors(h_new, faces[:, :, 0, :], grid, terms, one_per_face,
                                  periodic=run.periodic)
        faces = _faces_array(top, segs)
        run.nfev += obj.nfev
        run.step += opts.iters
        run.stopped = run.stopped or res.timed_out
        run.report("segment-aware", 0, obj.last.get("loss", float("nan")), float("nan"))
        if run.stopped:
            break
    top = faces[:, :, 0, :]
    if seg_loss(h_new, top) < start:
        return h_new, top
    return h, c


def _palette_phases(run: _Run, h: np.ndarray, c: np.ndarray, scoring: list[Term], pal: np.ndarray):
    """Heights optimised with a palette in the loop: each phase fixes every bar to its best
    palette colour (exact) and moves heights only; kept only if the exact loss improves."""
    opts, problem = run.opts, run.problem
    grid = problem.grid

    def pal_loss(heights):
        seen = look(heights, grid, scoring, run.periodic)
        colors = fit_colors(heights, c, grid, scoring, palette=pal, periodic=run.periodic, seen=seen)[0]
        return _score(run, scoring, heights, colors, (), seen), colors

    best_loss, best_c = pal_loss(h)
    best = (best_loss, h, best_c)
    h_new = h
    for k in k_schedule(opts, problem, grid.w)[-opts.palette_phases:]:
        terms = run.terms(grid, opts.supersample)
        c1 = fit_colors(h_new, c, grid, terms, palette=pal, periodic=run.periodic)[0]
        obj = _objective(run, grid, terms, h_new, k, "tanh", free="heights", fixed_c=c1)
        res = solve(obj, obj.pack(h_new, c1), obj.bounds(), opts.iters, "lbfgs", run.deadline)
        h_new = obj.unpack(res.x)[0].copy()
        if problem.layer_mm:
            h_new = quantize(h_new, problem.layer_mm, problem.h_min, problem.h_max)
        run.nfev += obj.nfev
        run.step += opts.iters
        loss, colors = pal_loss(h_new)
        run.report("palette", 0, obj.last.get("loss", float("nan")), loss)
        if loss < best[0]:
            best = (loss, h_new, colors)
        if res.timed_out:
            run.stopped = True
            break
    return best[1], best[2]


def _to_shape(h: np.ndarray, c: np.ndarray, shape: tuple[int, int]):
    fy, fx = shape[0] // h.shape[0], shape[1] // h.shape[1]
    return upsample(h, fy, fx), upsample(c, fy, fx)


def optimize(
    problem: Problem, cfg: OptimizeConfig, progress: Callable[[dict], None] | None = None
) -> Outcome:
    """Heights and colours whose exact renders match the targets (see the module docstring).

    The effort level's searches (search.py: every level runs the searches of the one below and
    adds its own, each a whole pipeline from its own start) and, while the best candidate does
    not beat the floor in some view, the level's rescue searches; the best candidate under the
    exact loss of one fixed scoring set wins.
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return _optimize(problem, cfg, progress)


@dataclass(frozen=True)
class _Candidate:
    """One search's design and its exact loss on the scoring set (total and per term)."""

    name: str
    heights: np.ndarray
    colors: np.ndarray
    segments: tuple
    palette_index: np.ndarray | None
    score: float
    per_term: list


#: seed streams of the scoring set and of the rescue searches (search k uses stream k)
_SCORING_STREAM, _RESCUE_STREAM, _BORDER_STREAM = 1_000_000, 2_000_000, 3_000_000


def _optimize(problem: Problem, cfg: OptimizeConfig, progress: Callable[[dict], None] | None) -> Outcome:
    # (BLAS threads are limited by the caller: L-BFGS-B's small vector ops spend most of
    # their time in thread start-up otherwise, 30x slower here on two cores)
    opts = resolve_options(cfg)
    full = problem
    problem, periodic = reduce_repeat(problem)
    weights = np.array([v.weight for v in problem.views], np.float64)
    weights = weights / weights.sum()
    deadline = time.monotonic() + float(cfg.time_limit_s)
    shared = _Run(problem, cfg, opts, weights, periodic, np.random.default_rng([cfg.seed, _SCORING_STREAM]),
                  deadline, progress)
    # one fixed, independently jittered set scores every candidate of every search
    scoring = shared.terms(problem.grid, opts.final_supersample)
    kinds = [(t.view, t.kind) for t in scoring]
    g = problem.grid
    floor = exact_loss(np.full(g.shape, problem.h_min), floor_colors(problem.views, g), g, scoring,
                       (), periodic)[1]
    # options the spec (or a caller) gives explicitly override every search's own
    given = {k: v for k, v in cfg.options.items() if v is not None}
    searches = [(level, _with_given(s, given)) for level, s in ladder(cfg.effort)]
    if not opts.portfolio:
        searches = searches[:1]
    shared.total = sum(s.iters * s.phases * (3 if s.plan == "c2f" else 1) for _, s in searches)
    candidates: list[_Candidate] = []
    by_level: dict[str, _Candidate] = {}
    seconds: dict[str, float] = {}
    t_start = time.monotonic()
    for number, (level, search) in enumerate(searches):
        if shared.stopped:
            break
        candidates.append(_search(shared, search, number, scoring, cfg.seed))
        if searches[min(number + 1, len(searches) - 1)][0] != level or number == len(searches) - 1:
            _rescue(shared, level, candidates, scoring, floor, kinds, cfg.seed, given)
            by_level[level] = min(candidates, key=lambda cand: cand.score)
            seconds[level] = time.monotonic() - t_start
    best = min(candidates, key=lambda cand: cand.score)
    h, c, pal_idx, segments = best.heights, best.colors, best.palette_index, best.segments
    if periodic:
        h, c, pal_idx, segments = _tile_unit(full.grid, h, c, pal_idx, segments)
        if cfg.border_pass and not shared.stopped:
            h, c, pal_idx, segments = _border_pass(full, opts, weights, cfg.seed, deadline, progress,
                                                   h, c, pal_idx, segments, shared)
    fails = floor_failures(best.per_term, floor, kinds)
    stats = {"nfev": shared.nfev, "options": _jsonable({**opts.as_dict(), **cfg.recorded()}),
             "stopped_by_time": shared.stopped,
             "chosen": best.name, "segments": len(segments), "score": best.score,
             "searches": [{"name": cand.name, "score": cand.score} for cand in candidates],
             "below_floor_scoring": [{"view": problem.views[v].name, "figure": k, "psnr": p, "floor": f}
                                     for v, k, p, f in fails]}
    levels = {}
    for level, cand in by_level.items():
        lv = (cand.heights, cand.colors, cand.palette_index, cand.segments)
        levels[level] = _tile_unit(full.grid, *lv) if periodic else lv
    if shared.border is not None:
        stats["border"] = shared.border
        if by_level and by_level[max(by_level, key=ORDER.index)] is best:
            # the highest level's design is the result, border pass included
            levels[max(by_level, key=ORDER.index)] = (h, c, pal_idx, segments)
    stats["level_scores"] = {level: cand.score for level, cand in by_level.items()}
    return Outcome(h, c, segments, pal_idx, shared.history, stats, status_of(shared.stopped), levels,
                   timings={"level_seconds": seconds})


def _with_given(search: Search, given: dict) -> Search:
    """A search with the explicitly given work options (iters, phases, init, annealing)."""
    return replace(search, iters=int(given.get("iters", search.iters)),
                   phases=int(given.get("phases", search.phases)),
                   init="spec" if "init" in given and search.init == "spec" else search.init,
                   anneal_sweeps=(0 if given.get("anneal") is False else
                                  max(search.anneal_sweeps, 4) if given.get("anneal") is True else
                                  search.anneal_sweeps))


def _rescue(shared: _Run, level: str, candidates: list, scoring: list[Term], floor: list,
            kinds: list, seed: int, given: dict) -> None:
    """The floor guard of one level: its rescue searches, in order, while the best candidate so
    far does not beat the floor in some view (and the time cap allows)."""
    for k, search in enumerate(RESCUES[level] if shared.opts.floor_guard else ()):
        best = min(candidates, key=lambda cand: cand.score)
        if shared.stopped or not floor_failures(best.per_term, floor, kinds):
            return
        number = _RESCUE_STREAM + 100 * ORDER.index(level) + k
        candidates.append(_search(shared, _with_given(search, given), number, scoring, seed, tag="rescue"))


def _search(shared: _Run, search: Search, number: int, scoring: list[Term], seed: int,
            tag: str = "search") -> _Candidate:
    """One whole pipeline from one start, on the search's own Generator (stream ``number``)."""
    opts = replace(shared.opts, iters=search.iters, phases=search.phases,
                   anneal=search.anneal_sweeps > 0, anneal_sweeps=search.anneal_sweeps)
    run = replace(shared, opts=opts, rng=np.random.default_rng([seed, number]))
    run.history = shared.history  # one history for the whole optimisation
    problem, g = run.problem, run.problem.grid
    final_shape = (g.nx, g.ny)
    shapes = (level_shapes(g.nx, g.ny, opts.coarse) if search.plan == "c2f" and opts.coarse_to_fine
              else [final_shape])
    init = opts.init if search.init == "spec" else search.init
    nx0, ny0 = shapes[0]
    h0 = initial_heights(init, (ny0, nx0), problem.h_min, problem.h_max, run.rng)
    # a seeded nudge of every bar: a symmetric start (all bars alike) is a stationary point
    span = problem.h_max - problem.h_min
    h0 = np.clip(h0 + run.rng.uniform(-0.03, 0.03, h0.shape) * span, problem.h_min, problem.h_max)
    h, c = _descend(run, shapes, h0, np.full((ny0, nx0, 3), 0.5), f"{tag} {search.name}")
    c = fit_colors(h, c, g, scoring, periodic=run.periodic)[0]
    if opts.anneal and not run.stopped:
        h, c = _anneal(run, scoring, h, c, len(shapes) - 1)
    if problem.layer_mm:
        h = quantize(h, problem.layer_mm, problem.h_min, problem.h_max)
    if problem.palette is not None and not run.stopped:
        h, c = _palette_phases(run, h, c, scoring, problem.palette)
    if opts.segments and opts.segment_aware and problem.palette is None and not run.stopped:
        h, c = _segment_aware(run, h, c, scoring)
    c, segments, pal_idx = _final_colours(run, h, c, scoring)
    total, per = exact_loss(h, c, g, scoring, segments, run.periodic)
    shared.nfev += run.nfev
    shared.step = run.step
    shared.stopped = shared.stopped or run.stopped
    run.report(f"{tag} {search.name}", len(shapes) - 1, float("nan"), total)
    return _Candidate(search.name, h, c, segments, pal_idx, float(total), list(per))


def _anneal(run: _Run, scoring: list[Term], h: np.ndarray, c: np.ndarray, level: int,
            free: np.ndarray | None = None, sweeps: int | None = None):
    """The paper's annealing of heights under the exact loss of the unlit terms (of the bars
    ``free``, flat indices, or all); kept only if the exact loss of every term (lit ones
    included) improves."""
    problem, grid = run.problem, run.problem.grid
    unlit = [t for t in scoring if not t.lit] or scoring
    w = np.array([t.weight for t in unlit])
    h_a, c_a, ann = anneal_heights(h, c, [t.rays for t in unlit], [t.target for t in unlit],
                                   w / w.sum(), problem.h_min, problem.h_max, run.rng,
                                   sweeps=run.opts.anneal_sweeps if sweeps is None else sweeps,
                                   deadline=run.deadline, palette=problem.palette, free=free)
    run.nfev += ann["proposals"]
    run.stopped = run.stopped or ann["stopped"]
    c_a = fit_colors(h_a, c_a, grid, scoring, periodic=run.periodic)[0]
    before, after = _score(run, scoring, h, c), _score(run, scoring, h_a, c_a)
    run.report("anneal", level, float("nan"), min(before, after))
    return (h_a, c_a) if after < before else (h, c)


def _final_colours(run: _Run, h: np.ndarray, c: np.ndarray, scoring: list[Term],
                   filaments: tuple[int, ...] | None = None):
    """The exact colour step for the final heights, then side segments fitted on a dense
    jittered set (and dithering of a palette): returns (top colours, segments, palette
    indices or None).  ``filaments`` fixes the filaments an FDM design's bands may use
    (default: ``palette_max`` of them chosen here)."""
    opts, problem = run.opts, run.problem
    grid, pal = problem.grid, problem.palette
    full_colour = c
    dense = run.terms(grid, opts.segment_supersample)
    segments: tuple[Segment, ...] = ()
    seg_mm = segment_length(problem, opts.segment_mm) if opts.segments else None
    phase = segment_phase(problem, seg_mm) if seg_mm else 0.0
    rules = run.cfg.bands
    if rules is not None and pal is not None:
        return _final_bands(run, h, full_colour, dense, rules, filaments)
    c, segments, pal_idx = fit_colors(h, c, grid, dense, seg_mm, pal, run.periodic, seg_phase=phase)
    if pal is not None and opts.dither:
        ideal = fit_colors(h, full_colour, grid, dense, seg_mm, None, run.periodic, seg_phase=phase)[0]
        c, pal_idx = _dither(run, h, c, pal_idx, ideal, scoring, segments)
    return c, segments, pal_idx


def _final_bands(run: _Run, h: np.ndarray, c: np.ndarray, dense: list[Term], rules: BandRules,
                 filaments: tuple[int, ...] | None = None):
    """Filament bands for the final heights (bandopt.py: the filaments of ``palette_max`` chosen
    first, the base's among them), as top colours, the bands' side segments and top indices."""
    pal = np.asarray(run.problem.palette, np.float64)
    seen = look(h, run.problem.grid, dense, run.periodic)
    allowed = None
    if filaments is not None:
        allowed = np.zeros(len(pal), bool)
        allowed[list(filaments)] = True
    elif rules.palette_max and rules.palette_max < len(pal):
        base = run.cfg.base_color
        keep = () if base is None else (int(nearest_index(pal, np.asarray(base, np.float64))),)
        chosen = choose_filaments(h, run.problem.grid, dense, pal, int(rules.palette_max), rules, keep,
                                  run.periodic, seen)
        allowed = np.zeros(len(pal), bool)
        allowed[chosen] = True
    bands, info = fit_bands_pixel(h, run.problem.grid, dense, pal, rules, c, run.periodic, allowed, seen=seen)
    top = bands.top_index()
    colors = pal[top.reshape(-1)].reshape(*h.shape, 3)
    run.report("bands", 0, float("nan"), info["loss"][-1])
    return colors, band_segments(bands, pal, colors), top.reshape(h.shape)


def _dither(run: _Run, h, c, idx, ideal, scoring: list[Term], segments=()):
    """Error-diffused palette choice of the tops, kept only if it lowers the perceived (blurred)
    error of the unlit terms."""
    unlit = [t for t in scoring if not t.lit] or scoring
    rays, targets = [t.rays for t in unlit], [t.target for t in unlit]
    w = np.array([t.weight for t in unlit])
    w = w / w.sum()
    cd, idd = dither_palette(h, ideal, run.problem.palette)
    if blur_mse(h, cd, rays, targets, w, segments=segments) < blur_mse(h, c, rays, targets, w,
                                                                        segments=segments):
        return cd, idd
    return c, idx


def _tile_unit(grid, h: np.ndarray, c: np.ndarray, pal_idx: np.ndarray | None, segments: tuple):
    """A repeating unit's design tiled over the whole grid."""
    uy, ux = h.shape
    tx, ty = grid.nx // ux, grid.ny // uy
    h, c = np.tile(h, (ty, tx)), np.tile(c, (ty, tx, 1))
    pal_idx = np.tile(pal_idx, (ty, tx)) if pal_idx is not None else None
    segments = tuple(replace(sg, r=sg.r + a * uy, c=sg.c + b * ux)
                     for a in range(ty) for b in range(tx) for sg in segments)
    return h, c, pal_idx, segments


#: annealing sweeps over the border strip's bars (at least; more when the effort anneals more)
BORDER_SWEEPS = 2


def border_width(problem: Problem) -> int:
    """Bars from the plate's edge within which a repeating unit's periodic solution is wrong:
    the farthest a ray reaches across bars (h_max / tan(el - cone), the lowest view), plus one."""
    g = problem.grid
    cone = problem.viewing.cone_deg
    els = [max(v.elevation - cone, 1.0) for v in problem.views if v.elevation < 90]
    if not els:
        return 1
    reach = problem.h_max / math.tan(math.radians(min(els)))
    return min(max(g.nx, g.ny), math.ceil(reach / g.w) + 1)


def _border_pass(full: Problem, opts: Options, weights: np.ndarray, seed: int, deadline: float,
                 progress, h, c, pal_idx, segments, shared: _Run):
    """The plate's border strip under a repeating unit, optimised as part of the whole plate.

    The unit's periodic solution assumes periodic neighbours; within ``border_width`` bars of
    the edge the plate ends instead.  On the whole plate (non-periodic rays, its own jittered
    terms) the border bars' heights are annealed and their colours and segments re-fitted with
    the interior fixed; the result is kept only if the whole plate's exact loss is lower.  A
    plate that is all border (no interior) keeps the tiled unit: the spec asked for the unit
    tiled over the grid, and the border pass only mends its edge.
    """
    g = full.grid
    run = _Run(full, shared.cfg, opts, weights, False, np.random.default_rng([seed, _BORDER_STREAM]), deadline,
               progress)
    scoring = run.terms(g, opts.final_supersample)
    b = border_width(full)
    rows, cols = np.indices(g.shape)
    mask = (rows < b) | (cols < b) | (rows >= g.ny - b) | (cols >= g.nx - b)
    if mask.all() or not mask.any():
        # no interior: nothing of the unit would be left (spec.md: the unit is tiled)
        return h, c, pal_idx, segments
    before = exact_loss(h, c, g, scoring, segments, False)[0]
    h_b, c_b = _anneal(run, scoring, h, c, 0, free=np.flatnonzero(mask),
                       sweeps=max(opts.anneal_sweeps, BORDER_SWEEPS))
    if full.layer_mm:
        h_b = quantize(h_b, full.layer_mm, full.h_min, full.h_max)
    h_b = np.where(mask, h_b, h)
    # the border may use only the filaments the tiled unit uses (palette_max holds for the plate)
    used = None if pal_idx is None else tuple(sorted(
        {int(i) for i in np.unique(pal_idx)} | {sg.palette_index for sg in segments if sg.palette_index >= 0}))
    c_f, segs_f, idx_f = _final_colours(run, h_b, c_b, scoring, used)
    c_b = np.where(mask[..., None], c_f, c)
    idx_b = None if pal_idx is None or idx_f is None else np.where(mask, idx_f, pal_idx)
    segs_b = tuple(sg for sg in segments if not mask[sg.r, sg.c]) + \
        tuple(sg for sg in segs_f if mask[sg.r, sg.c])
    after = exact_loss(h_b, c_b, g, scoring, segs_b, False)[0]
    shared.nfev += run.nfev
    shared.stopped = shared.stopped or run.stopped
    shared.report("border", 0, float("nan"), min(before, after))
    shared.border = {"width": b, "before": float(before), "after": float(after), "kept": bool(after < before)}
    if after < before:
        return h_b, c_b, idx_b, tuple(sorted(segs_b, key=lambda sg: (sg.r, sg.c, sg.face, sg.z0)))
    return h, c, pal_idx, segments


def _jsonable(opts: dict) -> dict:
    return {k: (v if isinstance(v, (int, float, str, bool)) or v is None else str(v)) for k, v in opts.items()}

