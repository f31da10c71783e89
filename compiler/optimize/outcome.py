"""What the optimiser returns: an OptimizeResult-like record with a status from a table.

Like ``scipy.optimize.OptimizeResult``: ``success``, ``status`` (an int) and ``message`` (the
status's text from :data:`MESSAGES`), beside the design (heights, colours, side segments,
palette indices) and the run's record (``history``, ``stats``).  ``stats`` holds only what
a rerun of the same problem, configuration and seed reproduces (metrics.json); wall-clock
times and cache state go to ``timings`` (timings.json).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

#: every search of the effort level ran its whole budget
SUCCESS = 0
#: the wall-clock cap (optimize.time_limit_s) cut the run short
TIME_LIMIT = 1
#: status -> message (metrics.json's ``note`` for a build that did not succeed)
MESSAGES: dict[int, str] = {
    SUCCESS: "optimisation finished: every search ran its budget",
    TIME_LIMIT: "stopped by optimize.time_limit_s: this build is not guaranteed to be reproducible",
}


@dataclass(frozen=True)
class Outcome:
    """The optimiser's result.

    Attributes
    ----------
    heights : ndarray (ny, nx) float64, mm above the base (the grid's, or a repeat unit's).
    colors : ndarray (ny, nx, 3) float64, sRGB of the bar tops.
    segments : tuple of model.design.Segment, coloured pieces of side faces.
    palette_index : ndarray (ny, nx) int64, or None for full colour.
    history : list of dict, one progress record per phase or tile (the report's curves).
    stats : dict, deterministic statistics (metrics.json ``optimizer``).
    status : int, a key of :data:`MESSAGES` (SUCCESS or TIME_LIMIT).
    by_level : effort level -> (heights, colours, palette indices, segments) of the best design
        once that level's searches had run (studies read it; not serialised).
    timings : str -> float, wall-clock seconds and cache counts (timings.json only).
    """

    heights: np.ndarray
    colors: np.ndarray
    segments: tuple = ()
    palette_index: np.ndarray | None = None
    history: list[dict] = field(default_factory=list)
    stats: dict = field(default_factory=dict)
    status: int = SUCCESS
    by_level: dict = field(default_factory=dict)
    timings: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        assert self.status in MESSAGES, f"unknown status {self.status}; expected one of {sorted(MESSAGES)}"

    @property
    def success(self) -> bool:
        """The run finished within its budget (scipy's ``success``)."""
        return self.status == SUCCESS

    @property
    def message(self) -> str:
        """The status's text (:data:`MESSAGES`)."""
        return MESSAGES[self.status]

    @property
    def stopped_by_time(self) -> bool:
        """The time limit cut the run short (``status == TIME_LIMIT``)."""
        return self.status == TIME_LIMIT

    def flat_timings(self, prefix: str) -> dict[str, float]:
        """``timings`` as ``"<prefix> <key>"`` (nested mappings: ``"<prefix> <key> <subkey>"``) ->
        number, the rows of timings.json's details."""
        out: dict[str, float] = {}
        for k, v in sorted(self.timings.items()):
            if isinstance(v, Mapping):
                out.update({f"{prefix} {k} {k2}": float(v2) for k2, v2 in sorted(v.items())})
            else:
                out[f"{prefix} {k}"] = float(v)
        return out


def status_of(stopped_by_time: bool) -> int:
    """The status of a run that was, or was not, cut by the time limit."""
    return TIME_LIMIT if stopped_by_time else SUCCESS
