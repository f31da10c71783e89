"""Optimiser: from target images to bar heights and colours (see run.py for the schedule).

The names below load their modules on first use (PEP 562), so that the light modules of this
package (``outcome``, ``options``) import without the renderers and scipy.
"""

from __future__ import annotations

import importlib
from typing import Any

#: public name -> the module of this package that defines it
_LAZY = {"DEFAULTS": "options", "EFFORT": "options", "Options": "options", "resolve_options": "options",
         "Outcome": "outcome", "optimize": "run"}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
