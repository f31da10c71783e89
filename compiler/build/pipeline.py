"""The build: a named list of stages from a spec file to a published ``out/<name>/``.

    load spec -> load targets -> workspace -> optimise -> design -> exact metrics
    -> quality gate -> mesh -> emit -> validate -> report -> publish

Each stage (``compiler.build.stages``) is a function of the outputs of earlier stages, named in
its row of ``STAGES``, returning one frozen value; the build is a fold over the rows.  The
first two stages only read (bad input leaves nothing behind).  Everything after is written
into ``out_root/.tmp-<name>-<pid>-<random>/`` and published by an atomic directory exchange
(``compiler.build.publish``: a build killed at any moment leaves either the old or the new complete
``out_root/<name>/``; stale temporary folders of crashed builds are removed by the next build
of the same name).  The library never prints: stage messages go to the ``parallax`` logger.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..errors import BuildError, SpecError, interrupted, printable
from ..model.design import Design
from ..model.problem import ViewTarget
from ..spec.records import Spec
from . import publish as _publish
from . import stages
from .publish import TEMPLATES as TEMPLATES  # re-exported (X as X): __main__ and tests use them
from .publish import dependencies
from .publish import exchange_dirs as _exchange
from .publish import recover as recover
from .publish import touch_stamp as touch_stamp
from .publish import write_depfile as write_depfile
from .stages import QualityError as QualityError  # re-exported: raised by compile_spec

log = logging.getLogger("parallax")


@dataclass(frozen=True)
class BuildResult:
    """What one successful build produced."""

    name: str
    spec_file: str
    out_dir: Path
    deps: tuple[Path, ...]
    files: tuple[str, ...]
    metrics: Mapping[str, Any]
    timings: Mapping[str, float]


@dataclass(frozen=True)
class Build:
    """The fold's accumulator: the request and each stage's output so far (None = not yet)."""

    request: stages.Request
    t_start: float
    spec: Spec | None = None
    targets: tuple[ViewTarget, ...] | None = None
    tmp: Path | None = None
    optimised: stages.Optimised | None = None
    design: Design | None = None
    exact: stages.ExactMetrics | None = None
    gate: stages.Gate | None = None
    mesh: stages.MeshStage | None = None
    emitted: stages.Emitted | None = None
    validation: stages.Validation | None = None
    reported: stages.Reported | None = None
    published: Path | None = None
    timings: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Stage:
    """One row of the build: ``output = fn(*inputs)`` over fields of ``Build``."""

    name: str
    fn: Callable[..., Any]
    inputs: tuple[str, ...]
    output: str | None


def _publish_stage(request: stages.Request, spec: Spec, tmp: Path, timings: Mapping[str, float],
                   optimised: stages.Optimised, validation: stages.Validation, t_start: float) -> Path:
    # (through this module's _exchange, which tests replace)
    return stages.publish(request, spec, tmp, {**timings, **optimised.timings, **validation.timings}, t_start,
                          _STAGE_NAMES, exchange=_exchange)


STAGES: tuple[Stage, ...] = (
    Stage("load spec", stages.read_spec, ("request",), "spec"),
    Stage("load targets", stages.read_targets, ("spec",), "targets"),
    Stage("workspace", stages.workspace, ("request", "spec"), "tmp"),
    Stage("optimise", stages.optimise, ("request", "spec", "targets"), "optimised"),
    Stage("design", stages.make_design, ("spec", "optimised"), "design"),
    Stage("exact metrics", stages.exact_metrics, ("spec", "design", "targets", "tmp"), "exact"),
    Stage("quality gate", stages.quality_gate, ("spec", "exact"), "gate"),
    Stage("mesh", stages.mesh_stage, ("spec", "design"), "mesh"),
    Stage("emit", stages.emit, ("spec", "design", "mesh", "tmp"), "emitted"),
    Stage("validate", stages.validate,
          ("spec", "design", "targets", "exact", "mesh", "emitted"), "validation"),
    Stage("report", stages.report,
          ("design", "targets", "optimised", "exact", "gate", "mesh", "emitted", "validation", "tmp"),
          "reported"),
    Stage("publish", _publish_stage, ("request", "spec", "tmp", "timings", "optimised", "validation", "t_start"),
          "published"),
)

_STAGE_NAMES = frozenset(s.name for s in STAGES)


def prepare(spec_path: str | Path, overrides: dict[str, Any] | None = None,
            ) -> tuple[Spec, tuple[ViewTarget, ...]]:
    """Load and validate a spec and its images (no side effects; ``check`` uses only this)."""
    request = stages.Request(Path(spec_path), Path("."), dict(overrides or {}), None)
    spec = stages.read_spec(request)
    return spec, stages.read_targets(spec)


def run_stage(b: Build, stage: Stage) -> Build:
    """One step of the fold: run the stage on its inputs, record its output and wall time.

    Raises SpecError and BuildError (QualityError) as they are; any other failure becomes a
    BuildError naming the stage.  After a SIGINT or SIGTERM (``errors.on_signal``) every
    outcome of the stage, whatever a library made of the signal, is ``errors.Interrupted``.
    """
    where = b.request.spec_path
    t0 = time.perf_counter()
    log.debug("%s: %s", where, stage.name)
    try:
        value = stage.fn(*(getattr(b, name) for name in stage.inputs))
    except Exception as e:
        stop = interrupted()
        if stop is not None:
            raise stop from e
        if isinstance(e, SpecError | BuildError):
            raise
        if isinstance(e, AssertionError):
            raise BuildError(f"{where}: stage '{stage.name}' produced an invalid result: {e}") from e
        raise BuildError(f"{where}: stage '{stage.name}' failed: {type(e).__name__}: {e}") from e
    stop = interrupted()
    if stop is not None:
        raise stop
    seconds = time.perf_counter() - t0
    log.debug("%s: %s done in %.2f s", where, stage.name, seconds)
    changes: dict[str, Any] = {"timings": {**b.timings, stage.name: seconds}}
    if stage.output is not None:
        changes[stage.output] = value
    return replace(b, **changes)


def compile_spec(spec_path: str | Path, out_root: str | Path, *, quiet: bool = True,
                 overrides: dict[str, Any] | None = None, progress: Any = None,
                 before_publish: Callable[[Spec], None] | None = None) -> BuildResult:
    """Build one spec into ``out_root/<name>/``.

    ``before_publish(spec)`` runs once everything but the publish stage succeeded (the
    command line writes the depfile there, so a failure to write it publishes nothing).
    Raises SpecError (bad input: nothing written), QualityError or BuildError (exit 1: the
    earlier ``out_root/<name>/`` is left as it was).
    """
    from .progress import Progress

    if progress is None:
        progress = Progress(printable(Path(spec_path).stem), enabled=False if quiet else None)
    b = Build(stages.Request(Path(spec_path), Path(out_root), dict(overrides or {}), progress),
              time.perf_counter())
    try:
        for stage in STAGES:
            if stage.name == "publish" and before_publish is not None:
                assert b.spec is not None
                before_publish(b.spec)
            b = run_stage(b, stage)
    finally:
        with _signals_held():  # a second Ctrl-C must not cut the clean-up short
            if hasattr(progress, "close"):
                progress.close()
            if b.published is None:
                _clean_up(b)
    assert b.spec is not None and b.reported is not None
    out_dir = Path(out_root) / b.spec.name
    return BuildResult(name=b.spec.name, spec_file=str(spec_path), out_dir=out_dir,
                       deps=dependencies(b.spec),
                       files=tuple(sorted(str(p.relative_to(out_dir)) for p in out_dir.rglob("*")
                                          if p.is_file())),
                       metrics=b.reported.metrics,
                       timings={**b.timings, **(b.validation.timings if b.validation else {})})


def _clean_up(b: Build) -> None:
    """Remove what an unfinished build wrote: its temporary folder (also one the workspace
    stage made but did not return, when a signal cut it short), and restore a folder that an
    interrupted two-rename publish moved aside."""
    if b.tmp is not None:
        _publish.remove(b.tmp)
    if b.spec is not None:
        root = b.request.out_root
        for p in _publish.own_workspaces(root, b.spec.name):
            _publish.remove(p)
        if root.is_dir():
            _publish.recover(root, b.spec.name)


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM (delivered on exit) while the block runs."""
    held = {signal.SIGINT, signal.SIGTERM}
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    except (AttributeError, OSError, ValueError):
        yield
        return
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def publish(tmp: Path, final: Path) -> None:
    """``compiler.build.publish.publish`` with this module's ``_exchange`` (tests replace
    ``pipeline._exchange`` to exercise the two-rename fallback)."""
    _publish.publish(tmp, final, exchange=_exchange)
