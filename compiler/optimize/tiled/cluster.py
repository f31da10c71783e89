"""Running tile solves: in this process, on a local Dask cluster, or on an existing one.

:class:`TileRunner` takes a list of independent tasks (dicts; see ``driver``) and yields
their results as they finish.  Finished results are written to :class:`Checkpoints`
at once, by the driver, so a build that dies (or is killed) loses at most the tiles still
running, and a rerun with the same fingerprint loads them instead of recomputing.

- ``workers=0``: every task runs in this process, in order (no Dask needed).
- ``workers=n`` (default: one per core): a ``dask.distributed.LocalCluster`` of ``n``
  single-threaded worker processes on 127.0.0.1, no dashboard, its scratch space under
  ``scratch_dir`` (dask otherwise writes ``dask-scratch-space`` in the system temp folder).
- ``scheduler="tcp://host:port"``: an existing cluster; its workers need only this package.

A task that raises is resubmitted ``retries`` times (Dask ``retries=``); a task whose worker
process dies is rescheduled by the scheduler up to ``allowed-failures`` times (set to
``retries`` for clusters made here).  Dask imports happen only inside the runner, and a
script using a local cluster needs the usual ``if __name__ == "__main__":`` guard.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import resource
import signal
import warnings
import zipfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import ExitStack
from pathlib import Path

import numpy as np

#: bumped whenever a tile solve changes meaning, so old checkpoints are not reused
CHECKPOINT_VERSION = 1

#: worker processes do one thing at a time: keep BLAS/OpenMP from oversubscribing the cores
SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

#: Dask keeps the last ``low-level-log-length`` (default 1000) messages of every connection
#: for debugging, every tile task under 1 MB among them: at 1024 x 1024 bars that was every
#: task of the run, about 0.8 KB per bar in the driver (client and LocalCluster scheduler)
DASK_CONFIG = {"distributed.admin.low-level-log-length": 0}


class TileFailed(RuntimeError):
    """A tile failed on every attempt (its original error is the ``__cause__``)."""


# ----------------------------------------------------------------------------- checkpoints


def fingerprint(problem, cfg, plan) -> str:
    """SHA-256 (hex) of everything a tile result depends on: grid, bounds, palette, views
    (angles, weights, pixels), seed, effort, options, tile plan and CHECKPOINT_VERSION."""
    d = hashlib.sha256()
    g = problem.grid
    head = {"v": CHECKPOINT_VERSION, "grid": [g.size_x, g.size_y, g.nx, g.ny, g.base],
            "h": [problem.h_min, problem.h_max], "seed": cfg.seed, "effort": cfg.effort,
            "options": {k: str(v) for k, v in sorted({**cfg.options, **cfg.recorded()}.items())},
            "bands": str(cfg.bands),
            "plan": [list(plan.tile), plan.halo, plan.period],
            "views": [[v.name, v.azimuth, v.elevation, v.weight] for v in problem.views]}
    d.update(json.dumps(head, sort_keys=True).encode())
    if problem.palette is not None:
        d.update(np.ascontiguousarray(problem.palette, np.float64).tobytes())
    for v in problem.views:
        d.update(np.ascontiguousarray(v.rgb, np.float64).tobytes())
        d.update(np.ascontiguousarray(v.alpha, np.float64).tobytes())
    return d.hexdigest()


class Checkpoints:
    """Finished tile results as ``<root>/<fingerprint[:16]>/<key>.npz``.

    Parameters
    ----------
    root : path of the checkpoint folder (created).
    fp : str, :func:`fingerprint` of the run; results of other runs are never read.
    """

    def __init__(self, root, fp: str):
        self.dir = Path(root) / fp[:16]
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / "fingerprint.txt").write_text(fp + "\n")

    def path(self, key: str) -> Path:
        """File of one result."""
        return self.dir / f"{key}.npz"

    def load(self, key: str) -> dict | None:
        """The saved result of ``key``, or None (also for a truncated or corrupt file)."""
        p = self.path(key)
        if not p.exists():
            return None
        try:
            with open(p, "rb") as f, np.load(f, allow_pickle=False) as z:
                pidx = z["pidx"]
                return {"key": key, "h": z["h"].copy(), "c": z["c"].copy(),
                        "pidx": pidx.copy() if pidx.ndim == 2 else None,
                        "stats": json.loads(str(z["stats"]))}
        except (OSError, ValueError, KeyError, zipfile.BadZipFile):
            p.unlink(missing_ok=True)
            return None

    def save(self, res: dict) -> None:
        """Write a result atomically (temporary file, fsync, rename)."""
        tmp = self.dir / f".{res['key']}.{os.getpid()}.tmp"
        pidx = res.get("pidx")
        with open(tmp, "wb") as f:
            np.savez(f, h=res["h"], c=res["c"], pidx=np.zeros(0, np.int64) if pidx is None else pidx,
                     stats=np.array(json.dumps(res.get("stats", {}), sort_keys=True)))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path(res["key"]))

    def keys(self) -> list[str]:
        """Keys of the results saved so far, sorted."""
        return sorted(p.stem for p in self.dir.glob("*.npz"))


# ----------------------------------------------------------------------------- runner


class TileRunner:
    """Context manager that runs lists of tasks and yields results (module docstring).

    Parameters
    ----------
    workers : int or None, local worker processes (None: ``os.cpu_count()``; 0: in-process).
    scheduler : str or None, address of an existing Dask scheduler.
    retries : int, resubmissions of a failed task.
    scratch_dir : path or None, folder for Dask's temporary files (``dask-scratch`` inside it).
    """

    def __init__(self, workers: int | None = None, scheduler: str | None = None, retries: int = 2,
                 scratch_dir=None):
        if workers is not None and workers < 0:
            raise ValueError(f"workers must be >= 0, got {workers}")
        self.workers = (os.cpu_count() or 1) if workers is None else int(workers)
        self.scheduler = scheduler
        self.retries = int(retries)
        self.scratch_dir = None if scratch_dir is None else Path(scratch_dir)
        self.client = None
        #: set once a result stopped by a time limit: it and every later result (which may
        #: depend on it) are not checkpointed, so a rerun recomputes them
        self.tainted = False
        self._stack = ExitStack()

    @property
    def inline(self) -> bool:
        """True when tasks run in this process."""
        return self.scheduler is None and self.workers == 0

    @property
    def n_workers(self) -> int:
        """Workers currently connected (1 in-process)."""
        if self.client is None:
            return 1
        return len(self.client.scheduler_info(n_workers=-1)["workers"])

    def __enter__(self) -> TileRunner:
        if self.inline:
            return self
        import dask
        from dask.distributed import Client, LocalCluster

        conf = {**DASK_CONFIG, "distributed.scheduler.allowed-failures": max(self.retries, 0)}
        if self.scratch_dir is not None:
            scratch = self.scratch_dir / "dask-scratch"
            scratch.mkdir(parents=True, exist_ok=True)
            conf["temporary-directory"] = str(scratch)
        self._stack.enter_context(dask.config.set(conf))
        # Ctrl-C goes to the whole process group: worker processes started while SIGINT is
        # ignored ignore it for life (Python keeps an inherited SIG_IGN), so only this process
        # handles it and closes the cluster, without a traceback per worker (issue 25; a
        # Ctrl-C while the cluster starts is lost, and the cluster is never left half-built)
        try:
            old_int = signal.signal(signal.SIGINT, signal.SIG_IGN)
        except ValueError:  # not the main thread: signals are not ours to handle
            old_int = None
        try:
            if self.scheduler is not None:
                self.client = self._stack.enter_context(Client(self.scheduler, timeout="30s"))
            else:
                with warnings.catch_warnings():
                    # the scheduler's HTTP server (no dashboard) falls back to a free port when
                    # another cluster has 8787 (make -j2 of two tiled specs); not the user's
                    # concern, so not on their terminal
                    warnings.filterwarnings("ignore", message=r"Port \d+ is already in use")
                    cluster = self._stack.enter_context(LocalCluster(
                        n_workers=self.workers, threads_per_worker=1, processes=True,
                        # CRITICAL: a tile's failure reaches us as its exception (retried,
                        # then TileFailed); distributed's own shutdown noise (heartbeats to a
                        # closed scheduler, nannies killing slow workers) is not the user's
                        host="127.0.0.1", dashboard_address=None, silence_logs=logging.CRITICAL,
                        env=dict(SINGLE_THREAD_ENV),
                        local_directory=None if self.scratch_dir is None
                        else str(self.scratch_dir / "dask-scratch"),
                    ))
                self.client = self._stack.enter_context(Client(cluster))
        except BaseException:
            self._stack.close()
            raise
        finally:
            if old_int is not None:
                signal.signal(signal.SIGINT, old_int)
        return self

    def __exit__(self, *exc: object) -> None:
        self.client = None
        self._stack.close()

    def peak_rss_mb(self) -> dict:
        """Peak resident memory (MiB) of this process and of every worker process."""
        def peak() -> float:
            return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

        out = {"driver": peak(), "workers": []}
        if self.client is not None:
            out["workers"] = sorted(self.client.run(peak).values())
        return out

    def run(
        self,
        fn: Callable[[dict], dict],
        tasks: Iterable[dict],
        store=None,
        report: Callable[[dict, bool], None] | None = None,
    ) -> Iterator[dict]:
        """Yield ``fn(task)`` for every task, saved results at once, the others as they finish.

        ``tasks`` is consumed lazily and at most ``2 * slots + 2`` tasks are in flight, so the
        driver never holds every tile's data at once.

        Parameters
        ----------
        fn : module-level callable (picklable by reference) from a task dict to a result dict
            with at least ``key``.
        tasks : iterable of dicts with a unique ``key`` (and optionally a ``tile``, the
            name of their tile, which saved results get back from their task).
        store : Checkpoints or None; saved results are reused and new ones saved.
        report : callable(result, cached) or None, called once per result.

        A result whose ``stats["stopped_by_time"]`` is true is not saved, nor is any later
        result of this runner (:attr:`tainted`).
        """

        def done(res: dict, cached: bool) -> dict:
            self.tainted = self.tainted or bool(res.get("stats", {}).get("stopped_by_time", False))
            if store is not None and not cached and not self.tainted:
                store.save(res)
            if report is not None:
                report(res, cached)
            return res

        if self.inline:
            for t in tasks:
                res = _load(store, t)
                yield done(res, True) if res is not None else done(self._call_inline(fn, t), False)
            return
        from dask.distributed import as_completed

        assert self.client is not None
        limit = 2 * self.slots() + 2
        keys: dict = {}
        queue = as_completed([])
        try:
            for t in tasks:
                res = _load(store, t)
                if res is not None:
                    yield done(res, True)
                    continue
                fut = self.client.submit(fn, t, key=f"tile-{t['key']}-{os.urandom(4).hex()}",
                                         retries=self.retries, pure=False)
                keys[fut] = t["key"]
                queue.add(fut)
                while queue.count() >= limit:
                    yield done(self._result(next(queue), keys), False)
            for fut in queue:
                yield done(self._result(fut, keys), False)
        finally:
            pending = [f for f in keys if not f.done()]
            if pending:
                self.client.cancel(pending)

    def slots(self) -> int:
        """Worker threads available (at least 1)."""
        if self.client is None:
            return 1
        info = self.client.scheduler_info(n_workers=-1)["workers"]
        return max(1, sum(int(w.get("nthreads", 1)) for w in info.values()))

    def _call_inline(self, fn, t: dict) -> dict:
        for attempt in range(self.retries + 1):
            try:
                return fn(t)
            except Exception as err:
                if attempt == self.retries:
                    raise TileFailed(f"tile {t['key']} failed {attempt + 1} times: {err}") from err
        raise AssertionError("unreachable")

    def _result(self, fut, keys: dict) -> dict:
        try:
            res = fut.result()
        except Exception as err:
            raise TileFailed(f"tile {keys[fut]} failed after {self.retries} retries: {err}") from err
        fut.release()
        return res


def _load(store, task: dict) -> dict | None:
    """The saved result of a task, or None; with the task's ``tile``, which a checkpoint file
    does not hold (its name is the task's ``key``)."""
    res = store.load(task["key"]) if store is not None else None
    if res is not None and "tile" in task:
        res["tile"] = task["tile"]
    return res


# ----------------------------------------------------------------------------- fault drills


class FailFirst:
    """Wrap a task function so that chosen tasks fail on their first attempt (drills, tests).

    Parameters
    ----------
    fn : the task function to wrap (module-level).
    marker_dir : str, folder for one marker file per task that has failed once.
    keys : iterable of str, task keys that fail (the others run normally).
    how : "raise" (an exception: Dask ``retries``) or "exit" (the worker process dies:
        the scheduler reschedules the task on a new worker).
    """

    def __init__(self, fn: Callable[[dict], dict], marker_dir, keys: Iterable[str], how: str = "raise"):
        if how not in ("raise", "exit"):
            raise ValueError(f"how must be 'raise' or 'exit', got {how!r}")
        self.fn, self.marker_dir, self.keys, self.how = fn, str(marker_dir), frozenset(keys), how

    def __call__(self, task: dict) -> dict:
        """Fail once for a chosen key (leaving a marker), else run ``fn``."""
        key = task["key"]
        marker = Path(self.marker_dir) / f"{key}.failed"
        if key in self.keys and not marker.exists():
            marker.write_text(str(os.getpid()))
            if self.how == "exit":
                os._exit(3)
            raise RuntimeError(f"drill: tile {key} fails once")
        return self.fn(task)
