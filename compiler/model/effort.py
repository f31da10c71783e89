"""The effort table: what ``optimize.effort`` means, tiled and untiled (one copy).

A *search* is one whole optimisation from one start (compiler/optimize/search.py).  Each level
runs the searches of the level below and adds its own, and has rescue searches that the floor
guard runs while a view does not beat its floor.  A level's *lead* search (its first) is its
work per solve wherever one budget is asked for: the tiled optimiser's refine steps, the
border pass of a repeating unit, and the options record (``Options.iters``, ``phases``,
``anneal``, ``anneal_sweeps``).

Plain data (no imports from the rest of compiler), so that the spec reader can take the level
names from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Search:
    """One start: ``plan`` "c2f" (coarse to fine) or "direct" (final grid), ``init`` an
    initial configuration (optimize.init.INITS; "spec" = the spec's ``optimize.init``), and
    the work of each sharpness phase: ``iters`` solver iterations, ``phases`` phases,
    ``anneal_sweeps`` annealing sweeps after the descent (0: none)."""

    plan: str
    init: str
    iters: int
    phases: int
    anneal_sweeps: int = 0

    @property
    def name(self) -> str:
        return f"{self.plan}:{self.init}"


@dataclass(frozen=True)
class Level:
    """One effort level: the searches it adds to the level below, and its rescue searches."""

    name: str
    searches: tuple[Search, ...]
    rescues: tuple[Search, ...]

    @property
    def lead(self) -> Search:
        """The level's own first search: its work per solve."""
        return self.searches[0]

    def budget(self) -> dict[str, Any]:
        """The lead search's work as optimiser options (iters, phases, anneal, anneal_sweeps)."""
        s = self.lead
        return {"iters": s.iters, "phases": s.phases, "anneal": s.anneal_sweeps > 0,
                "anneal_sweeps": s.anneal_sweeps}


#: the levels, lowest first
LEVELS: tuple[Level, ...] = (
    Level("draft", (Search("c2f", "spec", 15, 3),), (Search("c2f", "criss-cross", 15, 3),)),
    Level("normal", (Search("direct", "flat", 20, 3),), (Search("c2f", "wall-x", 20, 3),)),
    Level("best", (Search("c2f", "spec", 60, 5, anneal_sweeps=4), Search("c2f", "criss-cross", 40, 4),
                   Search("direct", "random", 40, 4)),
          (Search("c2f", "wall-y", 40, 4), Search("direct", "random", 40, 4))),
)
#: level name -> level
EFFORT: dict[str, Level] = {lv.name: lv for lv in LEVELS}
#: the names, lowest first (the spec's ``optimize.effort`` choices)
EFFORTS: tuple[str, ...] = tuple(EFFORT)


def ladder(effort: str) -> list[tuple[str, Search]]:
    """The searches of an effort level and the levels below, in order, with their level."""
    out = []
    for level in LEVELS[: EFFORTS.index(effort) + 1]:
        out += [(level.name, s) for s in level.searches]
    return out
