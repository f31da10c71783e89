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

The searches and rescues of every level are the one effort table, compiler/model/effort.py.
"""

from __future__ import annotations

import numpy as np

from ..model.effort import EFFORTS, LEVELS, Search, ladder
from ..model.quality import FLOOR_MARGIN_DB, psnr

__all__ = ["LADDER", "ORDER", "RESCUES", "Search", "floor_failures", "ladder", "view_figures"]


#: the effort table (compiler/model/effort.py), read here by level name
LADDER: dict[str, tuple[Search, ...]] = {lv.name: lv.searches for lv in LEVELS}
RESCUES: dict[str, tuple[Search, ...]] = {lv.name: lv.rescues for lv in LEVELS}
ORDER = EFFORTS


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
