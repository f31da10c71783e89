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

import time
from collections.abc import Callable

import numpy as np
from threadpoolctl import threadpool_limits

from ..model.problem import OptimizeConfig, Problem
from .border import border_pass
from .context import Context, Tally
from .finish import tile_unit
from .fit import exact_loss
from .floor import floor_colors
from .options import resolve_options
from .outcome import Outcome, status_of
from .portfolio import Candidate, merge, rescue, run_search, with_given
from .schedule import reduce_repeat
from .search import ORDER, floor_failures, ladder

#: seed stream of the scoring set (the searches' streams: portfolio.py, the border's: border.py)
SCORING_STREAM = 1_000_000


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


def _optimize(problem: Problem, cfg: OptimizeConfig, progress: Callable[[dict], None] | None) -> Outcome:
    # (BLAS threads are limited by the caller: L-BFGS-B's small vector ops spend most of
    # their time in thread start-up otherwise, 30x slower here on two cores)
    opts = resolve_options(cfg)
    full = problem
    problem, periodic = reduce_repeat(problem)
    weights = np.array([v.weight for v in problem.views], np.float64)
    weights = weights / weights.sum()
    deadline = time.monotonic() + float(cfg.time_limit_s)
    # options the spec (or a caller) gives explicitly override every search's own
    given = {k: v for k, v in cfg.options.items() if v is not None}
    searches = [(level, with_given(s, given)) for level, s in ladder(cfg.effort)]
    if not opts.portfolio:
        searches = searches[:1]
    total = sum(s.iters * s.phases * (3 if s.plan == "c2f" else 1) for _, s in searches)
    ctx = Context(problem, cfg, opts, weights, periodic, deadline, progress, total)
    # one fixed, independently jittered set scores every candidate of every search
    scoring = ctx.terms(problem.grid, opts.final_supersample, np.random.default_rng([cfg.seed, SCORING_STREAM]))
    kinds = [(t.view, t.kind) for t in scoring]
    g = problem.grid
    floor = exact_loss(np.full(g.shape, problem.h_min), floor_colors(problem.views, g), g, scoring,
                       (), periodic)[1]
    tally = Tally()
    candidates: list[Candidate] = []
    by_level: dict[str, Candidate] = {}
    seconds: dict[str, float] = {}
    t_start = time.monotonic()
    for number, (level, search) in enumerate(searches):
        if tally.stopped:
            break
        cand, after = run_search(ctx, tally, search, number, scoring)
        candidates.append(cand)
        tally = merge(tally, after)
        if searches[min(number + 1, len(searches) - 1)][0] != level or number == len(searches) - 1:
            tally = rescue(ctx, tally, level, candidates, scoring, floor, kinds, given)
            by_level[level] = min(candidates, key=lambda cand: cand.score)
            seconds[level] = time.monotonic() - t_start
    best = min(candidates, key=lambda cand: cand.score)
    design = (best.heights, best.colors, best.palette_index, best.segments)
    border = None
    if periodic:
        design = tile_unit(full.grid, *design)
        if cfg.border_pass and not tally.stopped:
            done = border_pass(full, cfg, opts, weights, deadline, progress, ctx.history, design)
            design, border = done.design, done.record
            tally = Tally(tally.nfev + done.tally.nfev, tally.step, tally.stopped or done.tally.stopped)
            if border is not None:
                ctx.report(tally, "border", 0, float("nan"), min(border["before"], border["after"]))
    h, c, pal_idx, segments = design
    fails = floor_failures(best.per_term, floor, kinds)
    stats = {"nfev": tally.nfev, "options": _jsonable({**opts.as_dict(), **cfg.recorded()}),
             "stopped_by_time": tally.stopped,
             "chosen": best.name, "segments": len(segments), "score": best.score,
             "searches": [{"name": cand.name, "score": cand.score} for cand in candidates],
             "below_floor_scoring": [{"view": problem.views[v].name, "figure": k, "psnr": p, "floor": f}
                                     for v, k, p, f in fails]}
    levels = {}
    for level, cand in by_level.items():
        lv = (cand.heights, cand.colors, cand.palette_index, cand.segments)
        levels[level] = tile_unit(full.grid, *lv) if periodic else lv
    if border is not None:
        stats["border"] = border
        if by_level and by_level[max(by_level, key=ORDER.index)] is best:
            # the highest level's design is the result, border pass included
            levels[max(by_level, key=ORDER.index)] = (h, c, pal_idx, segments)
    stats["level_scores"] = {level: cand.score for level, cand in by_level.items()}
    return Outcome(h, c, segments, pal_idx, ctx.history, stats, status_of(tally.stopped), levels,
                   timings={"level_seconds": seconds})


def _jsonable(opts: dict) -> dict:
    return {k: (v if isinstance(v, (int, float, str, bool)) or v is None else str(v)) for k, v in opts.items()}
