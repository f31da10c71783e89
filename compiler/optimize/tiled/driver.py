"""Tiled optimisation of large grids: tile plan, halo, colouring, tile solves, stitching.

Occlusion is local: a ray of view v rises ``tan(el)`` mm per mm towards the viewer, so it
can only be blocked by bars within ``reach = h_max / tan(el)`` mm of its anchor
(``render/rays.py``).  The grid is cut into *cores* (disjoint rectangles of bars, aligned
to every view's pixel grid); a tile is a core plus a *halo* of ``halo >= ceil(reach / w) + 1``
bars on every side (clipped at the plate edge).

A tile's sub-problem is the plate cut to the tile's box with the targets cropped to it.  Its
loss keeps exactly the pixels whose rays (all s x s of them, at the final supersampling)
cross a core bar; every such ray stays inside the box (it is anchored in the box, reaches a
core bar, and then goes less than ``reach`` further), so the tile's loss is the full loss
restricted to the terms that depend on the core, up to a constant factor (views are
re-weighted by their share of the plate's alpha).  Optimising a core with its halo pinned
is therefore exact block-coordinate descent on the whole design.

Schedule (:func:`optimize_tiled`):

1. ``free`` pass: every tile at once, ``compiler.optimize.optimize`` on its sub-problem from
   scratch (halo bars free); only the core is kept.
2. ``refine`` sweeps: the tiles in rounds of a colouring (``m x m`` classes, ``m = 2`` when a
   core is at least a halo wide), so no two tiles of a round touch the same bar or pixel.
   Each tile re-runs the last sharpness phases (``k_schedule``) of L-BFGS-B with its halo
   pinned (equal lower and upper bounds), then the exact colour step with the halo colours
   pinned; the result is kept only if the tile's exact loss went down, so a sweep never
   makes the design worse.
3. ``segments`` pass (when the ``segments`` option is on): side segments and top colours of
   every core (``optimize.segments.fit_segments`` on the tile; each colour key of a core bar
   is fitted from rays that all lie in the tile, so this equals the whole-plate fit).
4. ``measure`` pass: exact per-view MSE with ``final_supersample`` rays, each pixel counted
   in the one tile whose core holds its anchor, so no full-grid ray array is ever built.

``cfg.time_limit_s`` bounds the whole run (:class:`_Clock`): every free tile runs, on its
share of the time left; refine rounds and the segments pass start only before the deadline
(a started round finishes), and the measure pass always runs.

Tiles run through ``cluster.TileRunner`` (Dask or in-process), which checkpoints finished
tiles and resumes from them.  The plan and sub-problems are in ``plan``, the tile solves
(worker entry point :func:`run_task`) in ``solve``; this module is the driver (a
:class:`TiledRun` of one pass per method) and re-exports their public names.

Every task and result names its tile explicitly (``"tile"``: :attr:`Tile.key`) beside its
``"key"`` (the checkpoint name, which also says the pass, sweep and round); the driver looks
tiles up by the former and never parses the latter.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np

from ...model.problem import OptimizeConfig, Problem
from .plan import (
    Tile,
    TilePlan,
    anchor_mask,
    core_mask,
    halo_bars,
    masked,
    pixel_unit,
    plan_tiles,
    tile_problem,
    trace_tile,
)
from .solve import (
    SOLVERS,
    TILE_DEFAULTS,
    PinnedObjective,
    anneal_core,
    pinned_ls_colors,
    run_task,
    solve_free,
    solve_measure,
    solve_refine,
    solve_segments,
    tile_options,
)

#: the driver's names and the public names of ``plan`` and ``solve`` it re-exports (tests,
#: pipeline, bench)
__all__ = [
    "SOLVERS",
    "TILE_DEFAULTS",
    "PinnedObjective",
    "PlateState",
    "Tile",
    "TilePlan",
    "TiledRun",
    "anchor_mask",
    "anneal_core",
    "core_mask",
    "halo_bars",
    "masked",
    "optimize_tiled",
    "pinned_ls_colors",
    "pixel_unit",
    "plan_tiles",
    "run_task",
    "segment_task",
    "solve_free",
    "solve_measure",
    "solve_refine",
    "solve_segments",
    "tile_options",
    "tile_problem",
    "tile_task",
    "trace_tile",
]

# ----------------------------------------------------------------------------- tasks


@dataclass
class PlateState:
    """The design being stitched, in full-grid arrays."""

    h: np.ndarray
    c: np.ndarray
    pidx: np.ndarray | None
    history: list[dict] = field(default_factory=list)

    @classmethod
    def start(cls, problem: Problem) -> PlateState:
        """Mid-range heights and mid-grey colours everywhere (what the free pass starts from)."""
        ny, nx = problem.grid.shape
        return cls(np.full((ny, nx), 0.5 * (problem.h_min + problem.h_max)), np.full((ny, nx, 3), 0.5), None)

    def put(self, tile: Tile, res: dict) -> None:
        """Write a result's core (heights, colours, palette indices if any) into the plate."""
        r0, r1, c0, c1 = tile.core
        self.h[r0:r1, c0:c1] = res["h"]
        self.c[r0:r1, c0:c1] = res["c"]
        if res.get("pidx") is not None:
            if self.pidx is None:
                self.pidx = np.zeros(self.h.shape, np.int64)
            self.pidx[r0:r1, c0:c1] = res["pidx"]


def tile_task(problem: Problem, plan_tile: Tile, state: PlateState, mode: str, key: str, cfg, seed, totals,
              budget: float | None = None) -> dict:
    """The task of one tile solve (``solve.run_task``): the tile's sub-problem and the current
    design on its box; ``key`` names the result (checkpoints), ``tile`` the tile
    (:attr:`Tile.key`), and ``budget`` (seconds) is the tile's share of the time limit."""
    R0, R1, C0, C1 = plan_tile.box
    task = {
        "key": key, "tile": plan_tile.key, "mode": mode, "problem": tile_problem(problem, plan_tile),
        "core": plan_tile.local_core(),
        "h": state.h[R0:R1, C0:C1].copy(), "c": state.c[R0:R1, C0:C1].copy(),
        "pidx": None if state.pidx is None else state.pidx[R0:R1, C0:C1].copy(),
        "cfg": cfg, "seed": seed, "alpha_totals": totals, "origin": (R0, C0),
    }
    if budget is not None:
        task["time_limit_s"] = budget
    return task


def segment_task(problem: Problem, plan: TilePlan, tile: Tile, state: PlateState, cfg, totals) -> dict:
    """A segments task on a box two halos wide, fitting every pixel whose rays cross the core
    or its halo: the halo's faces, which share pixels with the core's, then see all their
    pixels too, so the coupling of the pixel least squares is cut one ring further out."""
    ny, nx = plan.shape
    r0, r1, c0, c1 = tile.core
    hh = plan.halo

    def grow(d: int) -> tuple[int, int, int, int]:
        return (max(0, r0 - d), min(ny, r1 + d), max(0, c0 - d), min(nx, c1 + d))

    wide = replace(tile, box=grow(2 * hh))
    task = tile_task(problem, wide, state, "segments", f"g-{tile.key}", cfg, 0, totals)
    R0, _, C0, _ = wide.box
    m0, m1, n0, n1 = grow(hh)
    task["fit_core"] = (m0 - R0, m1 - R0, n0 - C0, n1 - C0)
    return task


def _seed(cfg: OptimizeConfig, *parts: int) -> int:
    return int(np.random.SeedSequence([int(cfg.seed), *parts]).generate_state(1)[0])


# ----------------------------------------------------------------------------- driver


class _Clock:
    """The run's one deadline (``cfg.time_limit_s`` from the start of the run) and what it cut.

    A tile gets a relative budget, not the deadline itself, since workers may run on other
    hosts: its share of the time left, ``left * min(slots, n) / n`` for ``n`` tiles of its
    pass (or round) not yet finished on ``slots`` parallel workers.
    """

    def __init__(self, t_start: float, limit: float):
        self.deadline = t_start + float(limit)
        self.tiles_stopped: dict[str, int] = {}
        self.rounds_skipped = 0
        self.segments_skipped = False

    def passed(self) -> bool:
        return time.monotonic() >= self.deadline

    def share(self, unfinished: int, slots: int) -> float:
        left = max(0.0, self.deadline - time.monotonic())
        n = max(1, unfinished)
        return left * min(slots, n) / n

    def note(self, pass_name: str, res: dict) -> None:
        if res.get("stats", {}).get("stopped_by_time", False):
            self.tiles_stopped[pass_name] = self.tiles_stopped.get(pass_name, 0) + 1

    @property
    def stopped(self) -> bool:
        return bool(self.tiles_stopped) or self.rounds_skipped > 0 or self.segments_skipped

    def stats(self) -> dict:
        cut = set(self.tiles_stopped) | ({"refine"} if self.rounds_skipped else set()) | (
            {"segments"} if self.segments_skipped else set())
        return {"stopped_by_time": self.stopped, "cut_passes": [p for p in ("free", "refine", "segments") if p in cut],
                "tiles_stopped_by_time": dict(sorted(self.tiles_stopped.items())),
                "rounds_skipped": self.rounds_skipped, "segments_skipped": self.segments_skipped}


class TiledRun:
    """One run of :func:`optimize_tiled`: its plan, clock, checkpoints and the design being
    stitched, with one method per pass (module docstring).

    Parameters are those of :func:`optimize_tiled`; ``task_fn`` runs the free and refine
    tiles (the segments and measure passes always use :func:`run_task`).
    """

    def __init__(self, problem: Problem, cfg: OptimizeConfig, tile: tuple[int, int] | int, halo: int | None,
                 checkpoint_dir, progress: Callable[[dict], None] | None, task_fn: Callable[[dict], dict]):
        from .cluster import Checkpoints, fingerprint

        self.t_start = time.monotonic()
        self.clock = _Clock(self.t_start, cfg.time_limit_s)
        self.problem, self.cfg, self.progress, self.task_fn = problem, cfg, progress, task_fn
        self.plan = plan_tiles(problem, tile, halo)
        self.opts, self.knobs = tile_options(cfg)
        self.state = PlateState.start(problem)
        self.totals = [float(v.alpha.sum()) for v in problem.views]
        self.store = None if checkpoint_dir is None else Checkpoints(checkpoint_dir,
                                                                     fingerprint(problem, cfg, self.plan))
        self.rounds = self.plan.rounds()
        self.by_key = {t.key: t for t in self.plan.tiles}
        self.total = len(self.plan.tiles) * (1 + self.knobs.sweeps)  # progress records of free + refine
        self.done = 0
        self.slots = 1
        self.unfinished = 0  # tiles of the current pass (or round) not yet finished
        self.times: dict[str, float] = {}
        self.segments_of: dict[str, list] = {}  # tile key -> its core's segments
        self.segments: list = []

    def execute(self, runner) -> tuple[np.ndarray, np.ndarray]:
        """Every pass on ``runner`` (a TileRunner), timed; the measure pass's per-view sums."""
        self.slots = runner.slots()
        self._timed("free_s", self.solve_tiles, runner, "free", 0, 0, self.plan.tiles)
        self._timed("refine_s", self.refine_sweeps, runner)
        self._timed("segments_s", self.segments_pass, runner)
        return self._timed("measure_s", self.measure_pass, runner)

    def _timed(self, name: str, fn: Callable, *args):
        t0 = time.monotonic()
        out = fn(*args)
        self.times[name] = time.monotonic() - t0
        return out

    def _record(self, pass_name: str, sweep: int, rnd: int, res: dict, cached: bool) -> None:
        """The progress record of a finished free or refine tile (``TileRunner.run``'s report)."""
        self.done += 1
        st = res.get("stats", {})
        rec = {"stage": "tile", "pass": pass_name, "sweep": sweep, "round": rnd,
               "tile": res["tile"], "done": self.done, "total": self.total, "cached": cached,
               "seconds": float(st.get("seconds", 0.0)), "exact_mse": float(st.get("mse", float("nan"))),
               "accepted": bool(st.get("accepted", True)), "nfev": int(st.get("nfev", 0)),
               "stopped_by_time": bool(st.get("stopped_by_time", False)),
               "level": 0, "step": self.done, "loss": float(st.get("mse", float("nan")))}
        self.clock.note(pass_name, res)
        self.state.history.append(rec)
        if self.progress is not None:
            self.progress(rec)

    def _solve_task(self, t: Tile, mode: str, sweep: int, rnd: int) -> dict:
        return tile_task(self.problem, t, self.state, mode, f"s{sweep}-r{rnd}-{t.key}", self.cfg,
                         _seed(self.cfg, sweep, *t.index), self.totals, self.clock.share(self.unfinished, self.slots))

    def solve_tiles(self, runner, mode: str, sweep: int, rnd: int, tiles: Iterable[Tile]) -> None:
        """The free pass (sweep 0) or one refine round: every tile on its share of the time
        left, each result stitched in as it comes (tasks are made lazily, from the design
        as it is then)."""
        tiles = list(tiles)
        self.unfinished = len(tiles)
        tasks = (self._solve_task(t, mode, sweep, rnd) for t in tiles)
        for res in runner.run(self.task_fn, tasks, self.store, partial(self._record, mode, sweep, rnd)):
            self.state.put(self.by_key[res["tile"]], res)
            self.unfinished -= 1

    def refine_sweeps(self, runner) -> None:
        """Refine rounds start only before the deadline, and a started round finishes (its
        tiles keep their result only if better), so the design stays consistent."""
        for sw in range(1, self.knobs.sweeps + 1):
            for ri, group in enumerate(self.rounds):
                if self.clock.passed():
                    self.clock.rounds_skipped += 1
                    continue
                self.solve_tiles(runner, "refine", sw, ri, group)

    def segments_pass(self, runner) -> None:
        """Side segments and top colours of every core (when the ``segments`` option is on
        and the deadline has not passed); ``segments`` sorted by bar, face and height."""
        if self.opts.segments and self.clock.passed():
            self.clock.segments_skipped = True
        elif self.opts.segments:
            tasks = (segment_task(self.problem, self.plan, t, self.state, self.cfg, self.totals)
                     for t in self.plan.tiles)
            for res in runner.run(run_task, tasks, None, None):
                self.state.put(self.by_key[res["tile"]], res)
                self.segments_of[res["tile"]] = res["segments"]
        self.segments = sorted((sg for t in self.plan.tiles for sg in self.segments_of.get(t.key, ())),
                               key=lambda sg: (sg.r, sg.c, sg.face, sg.z0))

    def _segments_in(self, t: Tile) -> list:
        """The segments of bars in a tile's box (from the cores that overlap it)."""
        R0, R1, C0, C1 = t.box
        near = [u for u in self.plan.tiles if u.core[0] < R1 and u.core[1] > R0 and u.core[2] < C1 and u.core[3] > C0]
        return [sg for u in near for sg in self.segments_of.get(u.key, ()) if R0 <= sg.r < R1 and C0 <= sg.c < C1]

    def measure_pass(self, runner) -> tuple[np.ndarray, np.ndarray]:
        """Per-view sums of the alpha-weighted squared errors and of the alpha (exact render at
        ``final_supersample``, each pixel in the tile whose core holds its anchor)."""
        tasks = ({**tile_task(self.problem, t, self.state, "measure", f"m-{t.key}", self.cfg, 0, self.totals),
                  "s": self.opts.final_supersample, "segments": self._segments_in(t)} for t in self.plan.tiles)
        sq = np.zeros(len(self.problem.views))
        ws = np.zeros(len(self.problem.views))
        for res in runner.run(run_task, tasks, None, None):
            sq += res["sq"]
            ws += res["wsum"]
        return sq, ws

    def outcome(self, sq: np.ndarray, ws: np.ndarray, n_workers: int):
        """The stitched design and the run's stats (:func:`optimize_tiled`'s return value)."""
        from ..outcome import Outcome, status_of

        problem, plan, history = self.problem, self.plan, self.state.history
        per = [float(a / (3.0 * b)) if b > 0 else 0.0 for a, b in zip(sq, ws, strict=True)]
        vw = np.array([v.weight for v in problem.views], np.float64)
        vw = vw / vw.sum()
        stats = {
            "tiled": True, "tile": list(plan.tile), "halo": plan.halo, "colouring": plan.period,
            "tiles": len(plan.tiles), "rounds": len(self.rounds), "sweeps": self.knobs.sweeps, "workers": n_workers,
            "exact_mse": float(np.dot(vw, per)), "exact_mse_views": per,
            "nfev": int(sum(r.get("nfev", 0) for r in history)),
            "accepted": int(sum(1 for r in history if r["pass"] == "refine" and r["accepted"])),
            "time_limit_s": float(self.cfg.time_limit_s), **self.clock.stats(),
            # what the tiles were optimised for (the figures are measured for the spec's viewing)
            "viewing": problem.viewing.to_dict(),
        }
        # wall clock and cache state differ between reruns (and a resumed run): timings.json only
        timings = {"wall_s": time.monotonic() - self.t_start, **self.times,
                   "tile_seconds": float(sum(r["seconds"] for r in history)),
                   "cached_tiles": int(sum(1 for r in history if r["cached"]))}
        c = self.state.c
        if problem.palette is not None and self.state.pidx is not None:
            c = np.asarray(problem.palette, np.float64)[self.state.pidx]
        stats["segments"] = len(self.segments)
        return Outcome(self.state.h, c, tuple(self.segments), self.state.pidx, history, stats,
                       status_of(self.clock.stopped), timings=timings)


def optimize_tiled(
    problem: Problem,
    cfg: OptimizeConfig,
    tile: tuple[int, int] | int = (64, 64),
    workers: int | None = None,
    scheduler: str | None = None,
    checkpoint_dir=None,
    progress: Callable[[dict], None] | None = None,
    *,
    retries: int = 2,
    scratch_dir=None,
    halo: int | None = None,
    task_fn: Callable[[dict], dict] | None = None,
):
    """Optimise a problem tile by tile (module docstring) and stitch the tiles.

    Parameters
    ----------
    problem : Problem; with ``repeat`` set, tiling is pointless and this is
        ``compiler.optimize.optimize``.
    cfg : OptimizeConfig; ``options`` may hold ``tile_sweeps`` (refine sweeps, default 1),
        ``tile_refine_phases`` (default 2) and ``tile_anneal_sweeps`` (default 2) besides the
        optimiser's own options.  ``time_limit_s`` bounds the whole run, not each tile.
    tile : (ty, tx) or int, core size in bars.
    workers : int or None, local Dask worker processes (None: one per core; 0: run every
        tile in this process without Dask).
    scheduler : str or None, address of an existing Dask scheduler (``tcp://host:port``);
        overrides ``workers``.
    checkpoint_dir : path or None, folder for finished tiles (``.npz``); a rerun with the
        same problem, configuration and plan resumes from them.
    progress : callable(dict) or None, called once per finished tile with ``{"stage": "tile",
        "pass", "sweep", "round", "tile", "done", "total", "cached", "seconds", "exact_mse",
        "accepted", "nfev", "stopped_by_time", "level", "step", "loss"}`` (``done`` stops
        short of ``total`` when the time limit skips refine rounds).
    retries : int, times a failed tile (or one whose worker died) is resubmitted.
    scratch_dir : path or None, Dask's temporary directory (default: beside the checkpoints).
    halo : int or None, halo width in bars (default :func:`halo_bars`).
    task_fn : callable or None, module-level replacement for :func:`run_task` (fault drills,
        e.g. ``cluster.FailFirst(run_task, ...)``).

    Returns
    -------
    compiler.optimize.Outcome with full-grid heights (ny, nx) mm and colours (ny, nx, 3);
    ``stats`` holds the plan, the tiled exact MSE (``exact_mse``,
    ``exact_mse_views``) and what the time limit cut (``stopped_by_time``, ``cut_passes``,
    ``tiles_stopped_by_time`` per pass, ``rounds_skipped``, ``segments_skipped``);
    ``history`` one record per tile solve; ``timings`` the wall times (``wall_s``, per pass
    ``free_s``, ``refine_s``, ``segments_s``, ``measure_s``, ``tile_seconds``) and
    ``cached_tiles`` (results read from checkpoints), which differ between reruns.
    """
    from .. import optimize
    from .cluster import TileRunner

    if problem.repeat is not None:
        return optimize(problem, cfg, progress)
    run = TiledRun(problem, cfg, tile, halo, checkpoint_dir, progress, run_task if task_fn is None else task_fn)
    with TileRunner(workers=workers, scheduler=scheduler, retries=retries,
                    scratch_dir=scratch_dir if scratch_dir is not None else checkpoint_dir) as runner:
        sq, ws = run.execute(runner)
        n_workers = runner.n_workers
    return run.outcome(sq, ws, n_workers)
