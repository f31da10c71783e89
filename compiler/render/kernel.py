"""Which implementation runs the hot loops: the compiled kernels (numba, default) or the NumPy
reference they are tested against (``PARALLAX_KERNEL=numpy``); and where the compiled kernels
are cached.

The kernels (trace_nb.py, smooth_nb.py) are compiled with ``cache=True``: numba writes the
machine code to disk on first use and loads it in every later process.  Importing this module
(``compiler/render/__init__.py`` does, before any kernel module imports numba) points numba's
cache at ``cache_dir()``: ``$NUMBA_CACHE_DIR`` if the user set it, else
``$XDG_CACHE_HOME/parallax/numba`` (``~/.cache/parallax/numba``), a folder that survives
between processes, checkouts and ``make clean``.  ``make setup`` fills it
(``tools/warm_kernels.py`` runs every kernel a build uses once on a tiny input), so that the
first build on a machine is as fast as the second.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

KERNELS = ("numba", "numpy")


def kernel() -> str:
    """``PARALLAX_KERNEL`` (default "numba"); an unknown value is an error, not a silent default."""
    k = os.environ.get("PARALLAX_KERNEL", "numba").strip().lower() or "numba"
    if k not in KERNELS:
        raise ValueError(f"PARALLAX_KERNEL must be one of {', '.join(KERNELS)}, got {k!r}")
    return k


def compiled() -> bool:
    """True when the numba kernels are to be used."""
    return kernel() == "numba"


def default_cache_dir(environ: dict[str, str] | os._Environ = os.environ) -> Path:
    """Where the kernels are cached when ``NUMBA_CACHE_DIR`` is not set: the user's cache dir."""
    base = environ.get("XDG_CACHE_HOME", "").strip()
    root = Path(base) if base else Path.home() / ".cache"
    return root / "parallax" / "numba"


def cache_dir() -> Path:
    """The folder numba caches the compiled kernels in (``NUMBA_CACHE_DIR``, set on import)."""
    return Path(os.environ["NUMBA_CACHE_DIR"])


def _point_numba_cache() -> None:
    if os.environ.get("NUMBA_CACHE_DIR", "").strip():
        return
    os.environ["NUMBA_CACHE_DIR"] = str(default_cache_dir())
    if "numba" in sys.modules:  # numba read its environment already: make it read it again
        from numba.core import config

        config.reload_config()


_point_numba_cache()
