"""Renderers: view geometry (rays), exact hard visibility, and the smooth one with its adjoint."""

from . import kernel as kernel  # first: points numba's on-disk cache at kernel.cache_dir() (issue 24)
