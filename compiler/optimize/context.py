"""What every phase of one optimisation reads (:class:`Context`) and what it counts (:class:`Tally`).

Both are immutable: a phase takes a context and a tally and returns its result with a new
tally, so nothing is synced back by hand.  Randomness is an explicit Generator argument of
each phase (the search's own stream); the context holds none.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from ..model.geometry import Grid
from ..model.problem import OptimizeConfig, Problem
from .lighting import LightTable, slot_gains
from .objective import Objective
from .options import Options
from .terms import Term, make_terms


@dataclass(frozen=True)
class Tally:
    """The run's counters: objective evaluations (and annealing proposals), solver steps, and
    whether the time cap stopped something."""

    nfev: int = 0
    step: int = 0
    stopped: bool = False

    def add(self, nfev: int = 0, steps: int = 0, stopped: bool = False) -> Tally:
        """The tally after ``nfev`` evaluations and ``steps`` solver steps (``stopped``: the cap hit)."""
        return Tally(self.nfev + int(nfev), self.step + int(steps), self.stopped or bool(stopped))


@dataclass(frozen=True)
class Context:
    """One optimisation's fixed inputs.

    Attributes
    ----------
    problem : Problem being optimised (a repeat unit's, or the whole plate's for the border).
    cfg : OptimizeConfig (bands, base colour, border pass).
    opts : Options of this search (its iterations, phases and annealing).
    weights : ndarray (V,), view weights summing to 1.
    periodic : bool, rays wrap (a repeating unit).
    deadline : float, time.monotonic() of the safety cap.
    progress : callable(dict) or None, gets every history record.
    total : int, solver steps the run plans (progress records' ``total``).
    history : list of dict, the one history of the whole optimisation (appended to).
    """

    problem: Problem
    cfg: OptimizeConfig
    opts: Options
    weights: np.ndarray
    periodic: bool
    deadline: float
    progress: Callable[[dict], None] | None = None
    total: int = 1
    history: list[dict] = field(default_factory=list)

    def with_opts(self, opts: Options) -> Context:
        """The same run with other options (a search's own work)."""
        return replace(self, opts=opts)

    def report(self, tally: Tally, stage: str, level: int, loss: float, exact: float) -> None:
        """Append a progress record (and pass it to ``progress``)."""
        rec = {"stage": stage, "level": level, "step": tally.step, "total": self.total,
               "loss": float(loss), "exact_mse": float(exact), "nfev": tally.nfev}
        self.history.append(rec)
        if self.progress is not None:
            self.progress(rec)

    def terms(self, grid: Grid, s: int, rng: np.random.Generator, problem: Problem | None = None) -> list[Term]:
        """The objective's terms on ``grid`` with ``s`` rays per pixel side, jittered by ``rng``."""
        return make_terms(problem or self.problem, grid, self.problem.viewing, self.weights, s, rng, self.periodic)

    def objective(self, grid: Grid, terms: list[Term], heights: np.ndarray, k: float, kind: str,
                  **kw) -> Objective:
        """The smooth objective over ``terms`` at Heaviside width ``k``, built once with what it
        needs (``free``, ``fixed_h``, ``fixed_c``, ``faces``, ``sample_seed`` in ``kw``); the lit
        terms' sky brightness is that of ``heights``."""
        p, o = self.problem, self.opts
        return Objective(grid, [t.rays for t in terms], [t.target for t in terms],
                         np.array([t.weight for t in terms]), p.h_min, p.h_max, k, kind,
                         lam_barrier=o.lam_barrier, lam_neighbour=o.lam_neighbour,
                         gains=gains(terms, heights, grid, self.periodic), **kw)


def gains(terms: list[Term], heights: np.ndarray, grid: Grid, periodic: bool) -> list | None:
    """Slot gains of the lit terms at these heights (None for the unlit ones, or for all)."""
    if not any(t.lit for t in terms):
        return None
    table = LightTable.build(heights, grid, periodic)
    return [slot_gains(table, heights, t.rays) if t.lit else None for t in terms]
