"""The build: a named list of stages from a spec file to a published ``out/<name>/``.

    load spec -> load targets -> workspace -> optimise -> design -> exact metrics
    -> quality gate -> mesh -> emit -> validate -> report -> publish

The first two stages only read (bad input leaves nothing behind).  Everything after is
written into ``out_root/.tmp-<name>-<pid>-<random>/`` and published by an atomic directory
exchange (``compiler.publish``: a build killed at any moment leaves either the old or the new
complete ``out_root/<name>/``; stale temporary folders of crashed builds are removed by the
next build of the same name).  The library never prints: stage messages go to the
``parallax`` logger.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from . import publish as _publish
from .design import Design, Segment, ViewInfo, canonical_json, check_design
from .emit import meshio as _meshio  # bound at import: tests swap compiler.emit out
from .errors import BuildError, SpecError
from .problem import ViewTarget
from .publish import TEMPLATES as TEMPLATES  # re-exported (X as X): __main__ and tests use them
from .publish import dependencies, fsync_tree, make_workspace
from .publish import exchange_dirs as _exchange
from .publish import recover as recover
from .publish import touch_stamp as touch_stamp
from .publish import write_depfile as write_depfile
from .spec import AUTO_TILE, AUTO_TILE_BARS, Spec, hex_to_rgb, load_spec, to_problem

log = logging.getLogger("parallax")

#: a perfect match would have infinite PSNR; MSE is floored here so metrics stay JSON numbers
MSE_FLOOR = 1e-12
#: above this many bars the sweep GIF is left out unless validate.sweep asks for it
SWEEP_MAX_BARS = 256 * 256
#: outputs that are written from the triangle mesh
MESH_FORMATS = {"3mf", "obj", "step"}


class QualityError(BuildError):
    """A build whose design missed a quality gate (exit status 1)."""


@dataclass(frozen=True)
class BuildResult:
    """What one successful build produced."""

    name: str
    spec_file: str
    out_dir: Path
    deps: tuple[Path, ...]
    files: tuple[str, ...]
    metrics: dict[str, Any]
    timings: dict[str, float]


@dataclass
class _Build:
    """Artifacts of one build, filled in stage by stage (each stage's docstring says which)."""

    spec_path: Path
    out_root: Path
    overrides: dict[str, Any]
    progress: Any
    spec: Spec | None = None
    targets: tuple[ViewTarget, ...] = ()
    tmp: Path | None = None
    outcome: Any = None
    design: Design | None = None
    metrics: dict[str, Any] = field(default_factory=dict)
    mesh: Any = None
    files: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    t_start: float = field(default_factory=time.perf_counter)


# ----------------------------------------------------------------------------- reading stages


def prepare(spec_path: str | Path, overrides: dict[str, Any] | None = None,
            ) -> tuple[Spec, tuple[ViewTarget, ...]]:
    """Load and validate a spec and its images (no side effects; ``check`` uses only this)."""
    from .images import load_targets

    spec = load_spec(spec_path)
    ov = {k: v for k, v in (overrides or {}).items() if v is not None}
    spec = spec.with_overrides(seed=ov.get("seed"), effort=ov.get("effort"),
                               workers=ov.get("workers"), scheduler=ov.get("scheduler"))
    return spec, load_targets(spec)


def _stage_spec(b: _Build) -> None:
    """-> spec (SpecError on any user mistake; nothing written)."""
    ov = {k: v for k, v in b.overrides.items() if v is not None}
    b.spec = load_spec(b.spec_path).with_overrides(seed=ov.get("seed"), effort=ov.get("effort"),
                                                   workers=ov.get("workers"), scheduler=ov.get("scheduler"))


def _stage_targets(b: _Build) -> None:
    """-> targets, one per view (SpecError for unreadable images; nothing written)."""
    from .images import load_targets

    assert b.spec is not None
    b.targets = load_targets(b.spec)
    for t, v in zip(b.targets, b.spec.views, strict=True):
        assert t.rgb.shape == (*b.spec.view_shape(v), 3), f"target {t.name}: {t.rgb.shape}"
        assert t.alpha.shape == t.rgb.shape[:2] and np.all(np.isfinite(t.rgb))


def _stage_workspace(b: _Build) -> None:
    """-> tmp: a fresh temporary folder beside the final one (stale ones of crashes removed)."""
    assert b.spec is not None
    b.tmp = make_workspace(b.out_root, b.spec.name)


# ----------------------------------------------------------------------------- compute stages


def _stage_optimise(b: _Build) -> None:
    """-> outcome (compiler.optimize.optimize)."""
    from .optimize import optimize

    assert b.spec is not None
    problem, cfg = to_problem(b.spec, b.targets)
    tile = cfg.options.get("tile")
    g = b.spec.grid
    if not tile and b.spec.repeat is None and g.nx * g.ny > AUTO_TILE_BARS:
        tile = list(AUTO_TILE)  # a large grid is tiled even when the spec does not say so
        b.metrics.setdefault("notes", []).append(
            f"{g.nx} x {g.ny} bars > {AUTO_TILE_BARS}: optimised in tiles of "
            f"{AUTO_TILE[0]} x {AUTO_TILE[1]} (optimize.tile sets the size)")
    if tile:
        from .tiling import optimize_tiled

        ckpt = b.out_root / f".ckpt-{b.spec.name}"
        b.outcome = optimize_tiled(problem, cfg, tile=tuple(tile), workers=cfg.options.get("workers"),
                                   scheduler=cfg.options.get("scheduler"), checkpoint_dir=ckpt,
                                   progress=b.progress)
    else:
        b.outcome = optimize(problem, cfg, b.progress)
    if hasattr(b.progress, "close"):
        b.progress.close()
    g = b.spec.grid
    shapes = [g.shape] + ([(b.spec.repeat[1], b.spec.repeat[0])] if b.spec.repeat else [])
    h = np.asarray(b.outcome.heights)
    assert h.shape in shapes, f"optimiser returned heights {h.shape}, expected one of {shapes}"


def _stage_design(b: _Build) -> None:
    """-> design (tiled over the grid when the spec repeats a unit), checked by check_design."""
    spec, out = b.spec, b.outcome
    assert spec is not None
    g = spec.grid
    heights = np.asarray(out.heights, np.float64)
    colors = np.asarray(out.colors, np.float64)
    pidx = None if out.palette_index is None else np.asarray(out.palette_index, np.int64)
    segments = tuple(out.segments or ())
    if heights.shape != g.shape:
        uy, ux = heights.shape
        reps = (g.ny // uy, g.nx // ux)
        heights = np.tile(heights, reps)
        colors = np.tile(colors, (*reps, 1))
        pidx = None if pidx is None else np.tile(pidx, reps)
        segments = tuple(replace(s, r=s.r + i * uy, c=s.c + j * ux)
                         for i in range(reps[0]) for j in range(reps[1]) for s in segments)
    assert all(isinstance(s, Segment) for s in segments), "segments must be design.Segment"
    b.design = Design(
        name=spec.name, grid=g, heights=heights, colors=colors,
        views=tuple(ViewInfo(v.name, v.azimuth, v.elevation, v.weight) for v in spec.views),
        segments=segments, palette=spec.printer.palette, palette_index=pidx,
        base_color=hex_to_rgb(spec.base_color), spec=spec.to_dict(),
        seed=spec.optimize.seed, metrics={},
    )
    check_design(b.design, *spec.surface.height_mm)
    if pidx is not None:
        assert spec.printer.palette is not None and pidx.shape == g.shape
        assert pidx.min() >= 0 and pidx.max() < len(spec.printer.palette), "palette index range"
        pal = np.array([hex_to_rgb(c) for c in spec.printer.palette])
        err = float(np.abs(pal[pidx] - colors).max())
        assert err <= 1e-6, f"bar colours differ from their palette colours by {err}"
        for sg in segments:
            assert 0 <= sg.palette_index < len(pal), f"segment palette index {sg.palette_index}"


def exact_view_metrics(design: Design, target: ViewTarget, h_max: float, s: int,
                       ) -> tuple[dict[str, float], np.ndarray]:
    """MSE / PSNR of the exact render of one view against its target, and the render.

    MSE is the alpha-weighted mean over pixels and channels of the squared sRGB difference;
    PSNR = 10 log10(1 / MSE), with MSE floored at MSE_FLOOR.
    """
    from .render.exact import render_view

    H, W = target.alpha.shape
    reach = max(h_max, float(design.heights.max()))
    # in blocks of rows: a large design's whole view at s x s rays would not fit in memory
    image = render_view(design.heights, design.colors, design.grid, target.azimuth,
                        target.elevation, reach, H, W, s, design.segments)
    mse = weighted_mse(image, target.rgb, target.alpha)
    return {"mse_exact": mse, "psnr_exact": psnr(mse)}, image


def save_png(path: Path, image: np.ndarray) -> None:
    """8-bit sRGB PNG of an (H, W, 3) image in [0, 1] (deterministic bytes)."""
    from PIL import Image

    data = np.rint(np.clip(image, 0.0, 1.0) * 255.0).astype(np.uint8)
    Image.fromarray(data, "RGB").save(path, "PNG", optimize=False)


def weighted_mse(image: np.ndarray, rgb: np.ndarray, alpha: np.ndarray) -> float:
    """Alpha-weighted MSE over pixels and the three channels, [0, 1] units."""
    err = ((np.asarray(image) - rgb) ** 2).mean(axis=-1)
    return float((err * alpha).sum() / max(alpha.sum(), 1e-300))


def psnr(mse: float) -> float:
    """10 log10(1 / mse) dB (mse floored at MSE_FLOOR)."""
    return 10.0 * math.log10(1.0 / max(mse, MSE_FLOOR))


def _stage_exact_metrics(b: _Build) -> None:
    """-> metrics["views"][name]: mse_exact, psnr_exact (render.exact, metrics_supersample)."""
    spec, design = b.spec, b.design
    assert spec is not None and design is not None
    assert b.tmp is not None
    views: dict[str, dict[str, Any]] = {}
    total = wsum = 0.0
    (b.tmp / "renders").mkdir(exist_ok=True)
    for t in b.targets:
        m, image = exact_view_metrics(design, t, spec.surface.height_mm[1],
                                      spec.render.metrics_supersample)
        save_png(b.tmp / "renders" / f"{t.name}-exact.png", image)
        views[t.name] = {k: _num(v) for k, v in m.items()}
        total += t.weight * m["mse_exact"]
        wsum += t.weight
    out = b.outcome
    b.metrics = {
        **b.metrics,
        "views": views,
        "mse_exact": _num(total / wsum),
        "stopped_by_time": bool(getattr(out, "stopped_by_time", False)),
        "optimizer": _deterministic(getattr(out, "stats", {}) or {}),
        "skipped": {},
    }
    layer = spec.printer.layer_mm
    if layer is not None:
        q = design.heights / layer
        ok = bool(np.all(np.abs(q - np.rint(q)) <= 1e-6))
        b.metrics["layers"] = {"layer_mm": layer, "quantized": ok}
        if not ok:
            log.warning("%s: bar heights are not multiples of printer.layer_mm = %g mm "
                        "(the optimiser did not quantise them)", spec.name, layer)
    if b.metrics["stopped_by_time"]:
        b.metrics["note"] = ("stopped by optimize.time_limit_s: this build is not "
                             "guaranteed to be reproducible")
    for m in views.values():
        assert math.isfinite(m["mse_exact"]) and 0 <= m["mse_exact"] <= 1, m


def _stage_quality(b: _Build) -> None:
    """Quality gates: raise QualityError naming every view below its min_psnr."""
    spec = b.spec
    assert spec is not None
    missed = []
    for v in spec.views:
        need = v.min_psnr if v.min_psnr is not None else spec.min_psnr
        got = b.metrics["views"][v.name]["psnr_exact"]
        b.metrics["views"][v.name]["min_psnr"] = need
        if need is not None and got < need:
            missed.append(f"view '{v.name}' PSNR {got:.2f} dB < required {need:g} dB "
                          f"(missed by {need - got:.2f} dB)")
    if missed:
        raise QualityError(f"{spec.file}: quality gate failed: " + "; ".join(missed))


def _stage_mesh(b: _Build) -> None:
    """-> mesh: a cached compiler.mesh.build_mesh, checked by check_mesh when first built;
    built right here when a mesh format (3mf, obj, step) is requested, unless the design is
    large enough for the mesh emitters to stream it (compiler.emit.meshio: then they check
    the stream and report metrics["mesh"] themselves)."""
    assert b.spec is not None and b.design is not None
    cache: list[Any] = []

    def mesh() -> Any:
        if not cache:
            from .mesh import build_mesh, check_mesh

            m = build_mesh(b.design)
            stats = check_mesh(m)
            cache.append(m)
            b.metrics["mesh"] = {"triangles": len(m.faces), "vertices": len(m.vertices)}
            if isinstance(stats, dict):
                b.metrics["mesh"].update(_deterministic(stats))
            if b.design is not None and b.design.palette is not None:
                from .mesh import split_by_palette

                b.metrics["mesh"]["per_part"] = [
                    {"index": int(i), "triangles": len(part.faces)}
                    for i, part in split_by_palette(m)]
        return cache[0]

    b.mesh = mesh
    ny, nx = b.design.grid.shape
    streamed = nx * ny > int(b.spec.validate.get("mesh_stream_bars", _meshio.MESH_STREAM_BARS))
    if set(b.spec.outputs) & MESH_FORMATS and not streamed:
        mesh()


def _stage_emit(b: _Build) -> None:
    """-> files: every requested output through compiler.emit.EMITTERS."""
    spec, tmp = b.spec, b.tmp
    assert spec is not None and tmp is not None
    if not spec.outputs:
        return
    from .emit import EMITTERS, EmitContext, Skipped

    mesh = b.mesh
    stats: dict[str, Any] = {}
    try:
        for fmt in spec.outputs:
            ctx = EmitContext(design=b.design, out_dir=tmp, mesh=mesh, stats=stats,
                              options={**spec.validate, "format": fmt, "mesh_spool": True,
                                       "metrics_supersample": spec.render.metrics_supersample})
            try:
                paths = EMITTERS[fmt](ctx)
            except Skipped as e:
                b.metrics["skipped"][fmt] = str(getattr(e, "reason", e))
                log.warning("%s: %s output skipped: %s", spec.name, fmt, b.metrics["skipped"][fmt])
                continue
            for p in paths:
                rel = _inside(tmp, Path(p))
                assert (tmp / rel).is_file() and (tmp / rel).stat().st_size > 0, f"{fmt}: {rel} empty"
                b.files.append(rel)
    finally:
        spool = stats.pop("_spool", None)  # the streamed mesh kept for the emitters' replays
        if spool is not None:
            spool.close()
    if "mesh" in stats and "mesh" not in b.metrics:  # a streamed mesh, checked as written
        b.metrics["mesh"] = stats["mesh"]


def _stage_validate(b: _Build) -> None:
    """-> metrics["views"][name] += POV-Ray metrics (compiler.validate.validate), renders/*.png."""
    spec, tmp = b.spec, b.tmp
    assert spec is not None and tmp is not None
    if "pov" not in spec.outputs or "pov" in b.metrics["skipped"]:
        b.metrics["skipped"]["validate"] = "no POV-Ray scene (pov not in outputs)"
        return
    from .validate import validate

    opts = {**spec.validate, "supersample": spec.render.metrics_supersample}
    g = spec.grid
    if "sweep" not in spec.validate and g.nx * g.ny > SWEEP_MAX_BARS:
        # POV-Ray parses the whole scene for every one of the sweep's frames (8 s each at
        # 512 x 512, about 45 s at 1200 x 1200); the views' validation renders still run
        opts["sweep"] = False
        b.metrics.setdefault("notes", []).append(
            f"{g.nx} x {g.ny} bars > {SWEEP_MAX_BARS}: no sweep GIF (validate.sweep: true "
            f"asks for it)")
    result = validate(b.design, b.targets, tmp, opts) or {}
    for name, m in result.get("views", {}).items():
        assert name in b.metrics["views"], f"validate returned an unknown view {name!r}"
        for k, v in m.items():
            if _is_timing(k):
                b.timings[f"validate {name} {k}"] = float(v)
            elif k not in ("mse_exact", "psnr_exact"):
                b.metrics["views"][name][k] = _num(v)
            else:
                # validate's own exact render must agree with the exact-metrics stage
                mine = b.metrics["views"][name][k]
                assert abs(float(v) - mine) <= 1e-6 * max(1.0, abs(mine)), (
                    f"view {name}: validate's {k} {v} != {mine} of the exact-metrics stage")
    for k, v in result.get("povray", {}).items():
        if _is_timing(k):
            b.timings[f"povray {k}"] = float(v)
        else:
            b.metrics.setdefault("povray", {})[k] = _deterministic(v)
    for v in spec.views:
        png = tmp / "renders" / f"{v.name}.png"
        assert png.is_file(), f"validate did not write renders/{png.name}"


def _stage_report(b: _Build) -> None:
    """-> design.json, metrics.json (canonical JSON) and report.html (compiler.report)."""
    tmp, design = b.tmp, b.design
    assert tmp is not None and design is not None
    b.design = design = replace(design, metrics=b.metrics)
    (tmp / "design.json").write_text(design.to_json(), encoding="utf-8")
    (tmp / "metrics.json").write_text(canonical_json(b.metrics), encoding="utf-8")
    b.files += ["design.json", "metrics.json"]
    from .report import write_report

    history = list(getattr(b.outcome, "history", []) or [])
    path = write_report(design, b.targets, b.metrics, history, tmp)
    b.files.append(_inside(tmp, Path(path)))


def _stage_publish(b: _Build) -> None:
    """timings.json, then exchange the temporary folder with out_root/<name> atomically."""
    spec, tmp = b.spec, b.tmp
    assert spec is not None and tmp is not None
    stages = {k: round(v, 3) for k, v in b.timings.items() if k in _STAGE_NAMES}
    details = {k: round(v, 3) for k, v in b.timings.items() if k not in _STAGE_NAMES}
    total = round(time.perf_counter() - b.t_start, 3)
    import resource

    # peak resident memory of this process and of the largest finished child (POV-Ray, ...)
    memory = {"peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
              "children_peak_rss_mb":
                  round(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024)}
    (tmp / "timings.json").write_text(
        canonical_json({"stages_s": stages, "details_s": details, "total_s": total,
                        "memory": memory}),
        encoding="utf-8")
    fsync_tree(tmp)
    final = b.out_root / spec.name
    assert final.parent == b.out_root, "the name cannot escape the output folder"
    publish(tmp, final)
    b.tmp = None
    # tile checkpoints only serve to resume an interrupted build of this spec
    shutil.rmtree(b.out_root / f".ckpt-{spec.name}", ignore_errors=True)


STAGES = (
    ("load spec", _stage_spec),
    ("load targets", _stage_targets),
    ("workspace", _stage_workspace),
    ("optimise", _stage_optimise),
    ("design", _stage_design),
    ("exact metrics", _stage_exact_metrics),
    ("quality gate", _stage_quality),
    ("mesh", _stage_mesh),
    ("emit", _stage_emit),
    ("validate", _stage_validate),
    ("report", _stage_report),
    ("publish", _stage_publish),
)

_STAGE_NAMES = {name for name, _ in STAGES}


def compile_spec(spec_path: str | Path, out_root: str | Path, *, quiet: bool = True,
                 overrides: dict[str, Any] | None = None, progress: Any = None) -> BuildResult:
    """Build one spec into ``out_root/<name>/``.

    Raises SpecError (bad input: nothing written), QualityError or BuildError (exit 1: the
    earlier ``out_root/<name>/`` is left as it was).
    """
    from .progress import Progress

    b = _Build(Path(spec_path), Path(out_root), dict(overrides or {}), progress)
    if b.progress is None:
        b.progress = Progress(Path(spec_path).stem, enabled=False if quiet else None)
    try:
        for name, stage in STAGES:
            t0 = time.perf_counter()
            log.debug("%s: %s", spec_path, name)
            try:
                stage(b)
            except (SpecError, BuildError):
                raise
            except AssertionError as e:
                raise BuildError(f"{spec_path}: stage '{name}' produced an invalid result: {e}"
                                 ) from e
            except Exception as e:
                raise BuildError(f"{spec_path}: stage '{name}' failed: "
                                 f"{type(e).__name__}: {e}") from e
            b.timings[name] = time.perf_counter() - t0
            log.debug("%s: %s done in %.2f s", spec_path, name, b.timings[name])
    finally:
        if hasattr(b.progress, "close"):
            b.progress.close()
        if b.tmp is not None:
            shutil.rmtree(b.tmp, ignore_errors=True)
    assert b.spec is not None
    out_dir = b.out_root / b.spec.name
    return BuildResult(name=b.spec.name, spec_file=str(spec_path), out_dir=out_dir,
                       deps=dependencies(b.spec),
                       files=tuple(sorted(str(p.relative_to(out_dir)) for p in out_dir.rglob("*")
                                          if p.is_file())),
                       metrics=b.metrics, timings=dict(b.timings))


def publish(tmp: Path, final: Path) -> None:
    """``compiler.publish.publish`` with this module's ``_exchange`` (tests replace
    ``pipeline._exchange`` to exercise the two-rename fallback)."""
    _publish.publish(tmp, final, exchange=_exchange)


def _inside(root: Path, p: Path) -> str:
    rel = os.path.relpath(os.path.abspath(p), os.path.abspath(root))
    assert not rel.startswith(".."), f"{p} is outside the build folder"
    return rel


def _num(v: Any) -> Any:
    if isinstance(v, bool) or v is None:
        return v
    if isinstance(v, int | np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        f = float(v)
        return round(f, 12) if math.isfinite(f) else None
    return v


def _is_timing(key: str) -> bool:
    return any(w in str(key).lower() for w in ("time", "wall", "second", "elapsed"))


def _deterministic(d: Any) -> Any:
    """JSON-able copy of optimiser stats without wall-clock entries (those go to timings)."""
    if isinstance(d, dict):
        return {str(k): _deterministic(v) for k, v in sorted(d.items(), key=lambda kv: str(kv[0]))
                if not _is_timing(k)}
    if isinstance(d, list | tuple):
        return [_deterministic(v) for v in d]
    if isinstance(d, np.ndarray):
        return _deterministic(d.tolist())
    return _num(d) if isinstance(d, int | float | bool | np.generic) or d is None else str(d)
