"""The effort ladder: which searches run, and the floor guard (issue 14).

A *search* is one whole optimisation pipeline from one start: the descent (coarse to fine or
direct on the final grid, from an initial configuration perturbed by the search's own seeded
Generator, so that no start is a stationary point), then annealing, palette and segment-aware
phases and the final colour fit; its result is scored by the exact loss on one fixed,
independently jittered scoring set.  Each effort level runs the searches of the level below,
with the same Generators, and adds its own; the result is the best candidate under that one
score, so ``best`` <= ``normal`` <= ``draft`` by construction.

The floor guard: a candidate that does not beat the best flat plate (viewing.md's floor) by
``FLOOR_MARGIN_DB`` in the ideal or the lit figure of some view, on the scoring set, makes the
level run its rescue searches (other starts: walls, criss-cross, random) while the time cap
allows; the figures of the final design against their floors are reported by the pipeline
(metrics.json ``below_floor``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..build.metrics import FLOOR_MARGIN_DB, psnr


@dataclass(frozen=True)
class Search:
    """One start: ``plan`` "c2f" (coarse to fine) or "direct" (final grid), ``init`` an
    initial configuration (optimize.init.INITS), and the work of each sharpness phase."""

    plan: str
    init: str
    iters: int
    phases: int
    anneal_sweeps: int = 0

    @property
    def name(self) -> str:
        return f"{self.plan}:{self.init}"


#: effort -> the searches it adds to the level below (the default ``init`` is the spec's)
LADDER: dict[str, tuple[Search, ...]] = {
    "draft": (Search("c2f", "spec", 15, 3),),
    "normal": (Search("direct", "flat", 20, 3),),
    "best": (Search("c2f", "spec", 60, 5, anneal_sweeps=4), Search("c2f", "criss-cross", 40, 4),
             Search("direct", "random", 40, 4)),
}
#: effort -> rescue searches tried, in order, while the best candidate fails the floor guard
RESCUES: dict[str, tuple[Search, ...]] = {
    "draft": (Search("c2f", "criss-cross", 15, 3),),
    "normal": (Search("c2f", "wall-x", 20, 3),),
    "best": (Search("c2f", "wall-y", 40, 4), Search("direct", "random", 40, 4)),
}
ORDER = ("draft", "normal", "best")


def ladder(effort: str) -> list[tuple[str, Search]]:
    """The searches of an effort level and the levels below, in order, with their level."""
    out = []
    for level in ORDER[: ORDER.index(effort) + 1]:
        out += [(level, s) for s in LADDER[level]]
    return out


def view_figures(per_term: list[float], kinds: list[tuple[int, str]]) -> dict[tuple[int, str], float]:
    """Per (view, kind) the mean MSE of its terms (the cone's four directions average)."""
    acc: dict[tuple[int, str], list[float]] = {}
    for mse, key in zip(per_term, kinds, strict=True):
        acc.setdefault(key, []).append(mse)
    return {k: float(np.mean(v)) for k, v in acc.items()}


def floor_failures(per_term: list[float], floor_per_term: list[float], kinds: list[tuple[int, str]],
                   margin_db: float = FLOOR_MARGIN_DB) -> list[tuple[int, str, float, float]]:
    """(view, kind, PSNR, floor PSNR) of every ideal or lit figure that does not beat its
    floor by ``margin_db`` on the scoring set."""
    got, low = view_figures(per_term, kinds), view_figures(floor_per_term, kinds)
    out = []
    for key in sorted(got):
        if key[1] not in ("ideal", "lit"):
            continue
        p, f = psnr(got[key]), psnr(low[key])
        if p < f + margin_db:
            out.append((key[0], key[1], p, f))
    return out
