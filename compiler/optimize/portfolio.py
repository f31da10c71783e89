"""The portfolio of searches: each one whole pipeline from its own start (search.py's effort
ladder), and the floor guard's rescue searches; every candidate scored on one fixed set."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .context import Context, Tally
from .finish import final_colours
from .fit import exact_loss, fit_colors
from .init import initial_heights, level_shapes
from .phases import anneal, descend, palette_phases, segment_aware
from .schedule import quantize
from .search import ORDER, RESCUES, Search, floor_failures
from .terms import Term

#: seed stream of the rescue searches (rescue k of level l uses stream RESCUE_STREAM + 100 l + k)
RESCUE_STREAM = 2_000_000


@dataclass(frozen=True)
class Candidate:
    """One search's design and its exact loss on the scoring set (total and per term)."""

    name: str
    heights: np.ndarray
    colors: np.ndarray
    segments: tuple
    palette_index: np.ndarray | None
    score: float
    per_term: list


def with_given(search: Search, given: dict) -> Search:
    """A search with the explicitly given work options (iters, phases, init, annealing)."""
    return replace(search, iters=int(given.get("iters", search.iters)),
                   phases=int(given.get("phases", search.phases)),
                   init="spec" if "init" in given and search.init == "spec" else search.init,
                   anneal_sweeps=(0 if given.get("anneal") is False else
                                  max(search.anneal_sweeps, 4) if given.get("anneal") is True else
                                  search.anneal_sweeps))


def run_search(ctx: Context, tally: Tally, search: Search, number: int, scoring: list[Term],
               tag: str = "search") -> tuple[Candidate, Tally]:
    """One whole pipeline from one start, on the search's own Generator (stream ``number``);
    its tally continues the run's."""
    opts = replace(ctx.opts, iters=search.iters, phases=search.phases,
                   anneal=search.anneal_sweeps > 0, anneal_sweeps=search.anneal_sweeps)
    ctx = ctx.with_opts(opts)
    rng = np.random.default_rng([ctx.cfg.seed, number])
    problem, g = ctx.problem, ctx.problem.grid
    shapes = (level_shapes(g.nx, g.ny, opts.coarse) if search.plan == "c2f" and opts.coarse_to_fine
              else [(g.nx, g.ny)])
    init = opts.init if search.init == "spec" else search.init
    nx0, ny0 = shapes[0]
    h0 = initial_heights(init, (ny0, nx0), problem.h_min, problem.h_max, rng)
    # a seeded nudge of every bar: a symmetric start (all bars alike) is a stationary point
    span = problem.h_max - problem.h_min
    h0 = np.clip(h0 + rng.uniform(-0.03, 0.03, h0.shape) * span, problem.h_min, problem.h_max)
    h, c, tally = descend(ctx, tally, rng, shapes, h0, np.full((ny0, nx0, 3), 0.5), f"{tag} {search.name}")
    c = fit_colors(h, c, g, scoring, periodic=ctx.periodic)[0]
    if opts.anneal and not tally.stopped:
        (h, c), tally = anneal(ctx, tally, rng, scoring, h, c, len(shapes) - 1)
    if problem.layer_mm:
        h = quantize(h, problem.layer_mm, problem.h_min, problem.h_max)
    if problem.palette is not None and not tally.stopped:
        h, c, tally = palette_phases(ctx, tally, rng, h, c, scoring, problem.palette)
    if opts.segments and opts.segment_aware and problem.palette is None and not tally.stopped:
        h, c, tally = segment_aware(ctx, tally, rng, h, c, scoring)
    c, segments, pal_idx = final_colours(ctx, tally, rng, h, c, scoring)
    total, per = exact_loss(h, c, g, scoring, segments, ctx.periodic)
    ctx.report(tally, f"{tag} {search.name}", len(shapes) - 1, float("nan"), total)
    return Candidate(search.name, h, c, segments, pal_idx, float(total), list(per)), tally


def rescue(ctx: Context, tally: Tally, level: str, candidates: list[Candidate], scoring: list[Term],
           floor: list, kinds: list, given: dict) -> Tally:
    """The floor guard of one level: its rescue searches, in order, while the best candidate so
    far does not beat the floor in some view (and the time cap allows); appends to ``candidates``."""
    for k, search in enumerate(RESCUES[level] if ctx.opts.floor_guard else ()):
        best = min(candidates, key=lambda cand: cand.score)
        if tally.stopped or not floor_failures(best.per_term, floor, kinds):
            return tally
        number = RESCUE_STREAM + 100 * ORDER.index(level) + k
        cand, after = run_search(ctx, tally, with_given(search, given), number, scoring, tag="rescue")
        candidates.append(cand)
        tally = merge(tally, after)
    return tally


def merge(shared: Tally, search: Tally) -> Tally:
    """The run's tally after a search that started from it: the search's tally continues the
    run's (its evaluations already include the run's, so they are not added again)."""
    assert search.nfev >= shared.nfev, f"a search's tally ({search.nfev}) continues the run's ({shared.nfev})"
    return Tally(search.nfev, search.step, shared.stopped or search.stopped)
