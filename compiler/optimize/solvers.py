"""Continuous solvers over an Objective: scipy's L-BFGS-B (default) and Adam (the paper's)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

CONVERGED, BUDGET_USED, TIME_LIMIT, STOPPED = 0, 1, 2, 3
STATUS = {
    CONVERGED: "converged",
    BUDGET_USED: "iteration budget used",
    TIME_LIMIT: "time limit reached",
    STOPPED: "stopped by callback",
}


@dataclass(frozen=True)
class SolveResult:
    """OptimizeResult-like record."""

    x: np.ndarray
    fun: float
    nit: int
    nfev: int
    status: int
    message: str

    @property
    def success(self) -> bool:
        """True unless the time cap stopped it."""
        return self.status in (CONVERGED, BUDGET_USED)

    @property
    def timed_out(self) -> bool:
        """The safety cap (``deadline``) stopped it."""
        return self.status == TIME_LIMIT


class _Stop(Exception):
    pass


def solve(
    fun: Callable[[np.ndarray], tuple[float, np.ndarray]],
    x0: np.ndarray,
    bounds: list[tuple[float, float]],
    maxiter: int,
    method: str = "lbfgs",
    deadline: float = np.inf,
    callback: Callable[[int, float], None] | None = None,
    lr: float = 0.05,
) -> SolveResult:
    """Minimise fun (returning value and gradient) within box bounds for maxiter iterations.

    ``deadline`` is a ``time.monotonic()`` value: a safety cap only (status 2 when it hits).
    """
    if method == "adam":
        return _adam(fun, x0, bounds, maxiter, deadline, callback, lr)
    if method != "lbfgs":
        raise ValueError(f"unknown solver {method!r}; expected 'lbfgs' or 'adam'")
    state = {"nit": 0, "best": (np.inf, x0), "timed_out": False}

    def wrapped(x: np.ndarray) -> tuple[float, np.ndarray]:
        f, g = fun(x)
        if f < state["best"][0]:
            state["best"] = (f, x.copy())
        return f, g

    def cb(intermediate_result) -> None:  # scipy >= 1.11 signature
        state["nit"] += 1
        if callback is not None:
            callback(state["nit"], float(intermediate_result.fun))
        if time.monotonic() > deadline:
            state["timed_out"] = True
            raise StopIteration

    res = minimize(
        wrapped, x0, jac=True, method="L-BFGS-B", bounds=bounds, callback=cb,
        options={"maxiter": maxiter, "maxcor": 10, "ftol": 1e-12, "gtol": 1e-10},
    )
    f_best, x_best = state["best"]
    x = res.x if res.fun <= f_best else x_best
    status = TIME_LIMIT if state["timed_out"] else (BUDGET_USED if res.nit >= maxiter else CONVERGED)
    return SolveResult(np.asarray(x), float(min(res.fun, f_best)), int(res.nit), int(res.nfev), status, STATUS[status])


def _adam(fun, x0, bounds, maxiter, deadline, callback, lr) -> SolveResult:
    """Projected Adam (Kingma & Ba) with the step scaled to each bound's span."""
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    step = lr * (hi - lo)
    x = np.clip(np.asarray(x0, np.float64).copy(), lo, hi)
    m = np.zeros_like(x)
    v = np.zeros_like(x)
    b1, b2, eps = 0.9, 0.999, 1e-12
    best = (np.inf, x.copy())
    status = BUDGET_USED
    it = 0
    for it in range(1, maxiter + 1):
        f, g = fun(x)
        if f < best[0]:
            best = (f, x.copy())
        m = b1 * m + (1 - b1) * g
        v = b2 * v + (1 - b2) * g * g
        mh = m / (1 - b1**it)
        vh = v / (1 - b2**it)
        x = np.clip(x - step * mh / (np.sqrt(vh) + eps), lo, hi)
        if callback is not None:
            callback(it, f)
        if time.monotonic() > deadline:
            status = TIME_LIMIT
            break
    f, _ = fun(x)
    if f < best[0]:
        best = (f, x.copy())
    return SolveResult(best[1], float(best[0]), it, it + 1, status, STATUS[status])
