"""Which implementation runs the hot loops: the compiled kernels (numba, default) or the NumPy
reference they are tested against (``PARALLAX_KERNEL=numpy``)."""

from __future__ import annotations

import os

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
