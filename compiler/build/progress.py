"""Progress of a build: a tqdm bar with loss and ETA on a terminal, silent otherwise.

The optimiser calls ``progress(dict)`` with ``{"stage", "level", "step", "total", "loss",
"exact_mse"}`` (docs/INTERNALS.md); every key is optional here.  ``step`` counts the
whole optimisation and ``total`` may be revised as the optimiser learns its schedule.
"""

from __future__ import annotations

import sys
from typing import Any, TextIO


class Progress:
    """Callable progress sink: one bar per build, its description the current stage/level."""

    def __init__(self, label: str, enabled: bool | None = None, stream: TextIO | None = None):
        self.stream = stream if stream is not None else sys.stderr
        if enabled is None:
            enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.enabled = enabled
        self.label = label
        self._bar: Any = None

    def __call__(self, info: dict[str, Any]) -> None:
        if not self.enabled:
            return
        from tqdm import tqdm

        total = info.get("total")
        if self._bar is None:
            self._bar = tqdm(total=total, desc=self.label, file=self.stream, leave=False,
                             dynamic_ncols=True, unit="step", mininterval=0.2)
        bar = self._bar
        if total is not None and total != bar.total:
            bar.total = total
        desc = " ".join(str(p) for p in (self.label, info.get("stage"),
                                         _level(info.get("level"))) if p)
        if desc != bar.desc:
            bar.set_description_str(desc, refresh=False)
        step = info.get("step")
        if step is not None:
            bar.update(max(0, int(step) - bar.n))
        post = {k: f"{info[k]:.4g}" for k in ("loss", "exact_mse")
                if isinstance(info.get(k), int | float)}
        if post:
            bar.set_postfix(post, refresh=False)

    def close(self) -> None:
        """Remove the bar, if any."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _level(level: Any) -> str:
    return f"L{level}" if level is not None else ""
