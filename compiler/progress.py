"""Progress of a build: a tqdm bar with loss and ETA on a terminal, silent otherwise.

The optimiser calls ``progress(dict)`` with ``{"stage", "level", "step", "total", "loss",
"exact_mse"}`` (docs/INTERNALS.md); every key is optional here.
"""

from __future__ import annotations

import sys
from typing import Any, TextIO


class Progress:
    """Callable progress sink; a new bar starts whenever (stage, level) or total changes."""

    def __init__(self, label: str, enabled: bool | None = None, stream: TextIO | None = None):
        self.stream = stream if stream is not None else sys.stderr
        if enabled is None:
            enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.enabled = enabled
        self.label = label
        self._bar: Any = None
        self._key: tuple | None = None

    def __call__(self, info: dict[str, Any]) -> None:
        if not self.enabled:
            return
        from tqdm import tqdm

        key = (info.get("stage"), info.get("level"), info.get("total"))
        if key != self._key:
            self.close()
            desc = " ".join(str(p) for p in (self.label, info.get("stage"),
                                             _level(info.get("level"))) if p)
            self._bar = tqdm(total=info.get("total"), desc=desc, file=self.stream,
                             leave=False, dynamic_ncols=True, unit="it")
            self._key = key
        step = info.get("step")
        if step is not None and self._bar.total is not None:
            self._bar.update(max(0, int(step) - self._bar.n))
        elif step is not None:
            self._bar.update(1)
        post = {k: f"{info[k]:.4g}" for k in ("loss", "exact_mse")
                if isinstance(info.get(k), int | float)}
        if post:
            self._bar.set_postfix(post, refresh=False)

    def close(self) -> None:
        """Remove the current bar, if any."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
            self._key = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _level(level: Any) -> str:
    return f"L{level}" if level is not None else ""
