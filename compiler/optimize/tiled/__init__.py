"""Tiled optimisation of large grids: plan (``plan``), worker-side solves (``solve``), the
Dask or in-process runner with checkpoints (``cluster``) and the driver (``driver``)."""

from .driver import optimize_tiled

__all__ = ["optimize_tiled"]
