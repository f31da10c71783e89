"""The stages of a build, each a function from frozen inputs to a frozen output.

``compiler.build.pipeline`` lists them and folds a build over them; this module holds the stage
functions and the records they hand each other.  The first two stages only read (bad input
leaves nothing behind); everything after writes into the build's temporary folder.  Heavy
modules (optimiser, mesher, emitters, POV-Ray validation) are imported inside the stages
that use them, by their package names, so ``import compiler.build.pipeline`` stays cheap and tests
can put doubles in their place.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import BuildError
from ..model import budget, outputs
from ..model.budget import AUTO_TILE, AUTO_TILE_BARS
from ..model.color import hex_to_rgb
from ..model.design import Caps, Design, Segment, canonical_json, check_design
from ..model.pngio import save_png
from ..model.problem import View, ViewTarget
from ..model.viewing import Viewing
from ..spec.reading import load_spec
from ..spec.records import Spec
from . import publish as _publish
from .metrics import (
    FIGURE_SAMPLES,
    FLOOR_MARGIN_DB,
    deterministic,
    distinct_of,
    figures_of,
    floor_colors,
    gated_psnr,
    is_timing,
    json_number,
    not_distinct,
)
from .problem import to_problem

if TYPE_CHECKING:  # heavy packages, imported by the stages that use them
    from ..mesh.build import Mesh
    from ..optimize.outcome import Outcome

log = logging.getLogger("parallax")

#: above this many bars the sweep GIF is left out unless validate.sweep asks for it
SWEEP_MAX_BARS = 256 * 256


class QualityError(BuildError):
    """A build whose design missed a quality gate (exit status 1)."""


# ----------------------------------------------------------------------------- records


@dataclass(frozen=True)
class Request:
    """What the caller asked for: the spec file, the output root, command-line overrides
    (``seed``, ``effort``, ``workers``, ``scheduler``; None = not given) and the progress
    callback (or None)."""

    spec_path: Path
    out_root: Path
    overrides: Mapping[str, Any]
    progress: Callable[[dict], None] | None


@dataclass(frozen=True)
class Optimised:
    """The optimiser's outcome (``compiler.optimize.Outcome``) and notes for metrics.json."""

    outcome: Outcome
    notes: tuple[str, ...] = ()
    caps: Caps | None = None
    shape: Mapping[str, Any] | None = None  # surface.shape auto: the candidates and the one kept

    @property
    def timings(self) -> dict[str, float]:
        """The optimiser's wall times and cache counts (timings.json's details)."""
        return self.outcome.flat_timings("optimizer")


@dataclass(frozen=True)
class ExactMetrics:
    """Exact renders of every view (written as ``renders/<view>-exact.png``) and their figures.

    images : view name -> {"ideal", "persp", "lit", "cone" (its worst direction)} -> ndarray
        (H, W, 3) sRGB.
    views : view name -> {"mse_<figure>", "psnr_<figure>", "mse_cone_worst", ...,
        "psnr_floor_<figure>", ...} (metrics.figures_of).
    mse : figure -> weighted mean of the views' MSE.
    layers : {"layer_mm", "quantized"} when the printer has a layer height, else None.
    distinct : view name -> {"ideal", "lit"} -> metrics.looks_like() of that render against
        every view's target (viewing.md section 5).
    """

    images: Mapping[str, Mapping[str, np.ndarray]]
    views: Mapping[str, Mapping[str, float]]
    mse: Mapping[str, float]
    layers: Mapping[str, Any] | None
    viewing: Viewing
    shape: Mapping[str, Any] | None = None  # capped designs: the shape and its lit model
    distinct: Mapping[str, Mapping[str, Mapping[str, Any]]] = field(default_factory=dict)


@dataclass(frozen=True)
class Gate:
    """The quality gate passed: the min_psnr required of each view (None = no gate) in the
    gated figure."""

    min_psnr: Mapping[str, float | None]
    figure: str = "lit"
    below_floor: tuple[Mapping[str, Any], ...] = ()


@dataclass(frozen=True)
class MeshStage:
    """The whole mesh (checked) when a mesh output needs it and the design is small enough
    not to stream; ``mesh`` is None otherwise.  ``stats`` go to metrics.json["mesh"]."""

    mesh: Mesh | None
    stats: Mapping[str, Any] | None
    streamed: bool


@dataclass(frozen=True)
class Emitted:
    """Files the emitters wrote (relative to the build folder), formats skipped with their
    reasons, the POV-Ray scene (or None) and a streamed mesh's check figures (or None)."""

    files: tuple[str, ...]
    skipped: Mapping[str, str]
    scene: Path | None
    mesh_stats: Mapping[str, Any] | None


@dataclass(frozen=True)
class Validation:
    """POV-Ray figures per view, POV-Ray's own figures, wall times, notes and what was
    skipped (``{"validate": reason}`` when no scene was rendered)."""

    views: Mapping[str, Mapping[str, Any]]
    povray: Mapping[str, Any]
    timings: Mapping[str, float]
    notes: tuple[str, ...] = ()
    skipped: Mapping[str, str] | None = None


@dataclass(frozen=True)
class Reported:
    """metrics.json's content and the files the report stage wrote."""

    metrics: Mapping[str, Any]
    files: tuple[str, ...]


# ----------------------------------------------------------------------------- reading stages


def read_spec(request: Request) -> Spec:
    """-> the validated spec with the command-line overrides (SpecError on any mistake)."""
    ov = {k: v for k, v in request.overrides.items() if v is not None}
    return load_spec(request.spec_path).with_overrides(
        seed=ov.get("seed"), effort=ov.get("effort"), workers=ov.get("workers"),
        scheduler=ov.get("scheduler"))


def read_targets(spec: Spec) -> tuple[ViewTarget, ...]:
    """-> one target per view (SpecError for unreadable images; nothing written)."""
    from ..spec import load_targets

    targets = load_targets(spec)
    for t, v in zip(targets, spec.views, strict=True):
        assert t.rgb.shape == (*spec.view_shape(v), 3), f"target {t.name}: {t.rgb.shape}"
        assert t.alpha.shape == t.rgb.shape[:2] and np.all(np.isfinite(t.rgb))
    return targets


def workspace(request: Request, spec: Spec) -> Path:
    """-> a fresh temporary folder beside the final one (stale ones of crashes removed)."""
    return _publish.make_workspace(request.out_root, spec.name)


# ----------------------------------------------------------------------------- compute stages


def optimise(request: Request, spec: Spec, targets: tuple[ViewTarget, ...]) -> Optimised:
    """-> the optimiser's outcome (tiled above AUTO_TILE_BARS bars or when optimize.tile is set)."""
    from .. import optimize as optimize_pkg

    problem, cfg = to_problem(spec, targets)
    tile = cfg.tiling.tile
    g = spec.grid
    notes: tuple[str, ...] = ()
    if budget.auto_tiled(tile, spec.repeat, g.nx, g.ny, AUTO_TILE_BARS):
        tile = list(AUTO_TILE)  # a large grid is tiled even when the spec does not say so
        notes = (f"{g.nx} x {g.ny} bars > {AUTO_TILE_BARS}: optimised in tiles of "
                 f"{AUTO_TILE[0]} x {AUTO_TILE[1]} (optimize.tile sets the size)",)
    progress = request.progress
    if spec.surface.shape == "ridges":
        return ridged(problem, cfg.seed)
    if spec.surface.shape == "auto":  # the better candidate in the gated figure (issue 22)
        from .shapechoice import choose_shape

        as_bars = replace(spec, surface=replace(spec.surface, shape="bars"))
        return choose_shape(spec, targets, lambda: optimise(request, as_bars, targets),
                            lambda: ridged(problem, cfg.seed), make_design)
    if tile:
        from ..optimize.tiled import driver

        outcome = driver.optimize_tiled(
            problem, cfg, tile=tuple(tile), workers=cfg.tiling.workers,
            scheduler=cfg.tiling.scheduler,
            checkpoint_dir=request.out_root / f".ckpt-{spec.name}", progress=progress)
    else:
        outcome = optimize_pkg.optimize(problem, cfg, progress)
    if hasattr(progress, "close"):
        progress.close()
    shapes = [g.shape] + ([(spec.repeat[1], spec.repeat[0])] if spec.repeat else [])
    h = np.asarray(outcome.heights)
    assert h.shape in shapes, f"optimiser returned heights {h.shape}, expected one of {shapes}"
    return Optimised(outcome, notes)


def ridged(problem: Any, seed: int) -> Optimised:
    """-> the ridged design of ``surface.shape: ridges`` (compiler.optimize.ridges: the painted
    construction with the exact colour fit), as an Outcome plus its caps."""
    from ..optimize.outcome import Outcome
    from ..optimize.ridges import ridge_design

    rd = ridge_design(problem, seed)
    outcome = Outcome(heights=rd.heights, colors=rd.colors, stats=rd.stats)
    return Optimised(outcome, (f"surface.shape ridges: bars at {rd.stats['bar_height_mm']:.4g} mm, "
                               f"ridges along {rd.axis} tilted {rd.stats['tilt_deg']:g} degrees (the least "
                               f"loss of {len(rd.stats['candidates'])} candidate tilts and heights), face "
                               "colours by the exact colour step over ideal, cone and lit (self-occluded "
                               "sky) terms (heights not optimised per bar)",),
                     Caps("ridges", rd.axis, rd.cap, rd.cap_colors))


def make_design(spec: Spec, optimised: Optimised) -> Design:
    """-> the design (tiled over the grid when the spec repeats a unit), checked."""
    out, g = optimised.outcome, spec.grid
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
    design = Design(
        name=spec.name, grid=g, heights=heights, colors=colors,
        views=tuple(View(v.name, v.azimuth, v.elevation, v.weight) for v in spec.views),
        segments=segments, palette=spec.printer.palette, palette_index=pidx,
        base_color=hex_to_rgb(spec.base_color), spec=spec.to_dict(),
        seed=spec.optimize.seed, metrics={}, caps=optimised.caps,
    )
    from ..fdm.project import printable

    design = printable(design, *spec.surface.height_mm, spec.printer.layer_mm)
    check_design(design, *spec.surface.height_mm)
    if pidx is not None:
        assert spec.printer.palette is not None and pidx.shape == g.shape
        assert pidx.min() >= 0 and pidx.max() < len(spec.printer.palette), "palette index range"
        pal = np.array([hex_to_rgb(c) for c in spec.printer.palette])
        err = float(np.abs(pal[pidx] - colors).max())
        assert err <= 1e-6, f"bar colours differ from their palette colours by {err}"
        for sg in segments:
            assert 0 <= sg.palette_index < len(pal), f"segment palette index {sg.palette_index}"
    return design


def exact_metrics(spec: Spec, design: Design, targets: tuple[ViewTarget, ...],
                  tmp: Path) -> ExactMetrics:
    """-> the figures of ../shared/viewing.md of every view (ideal, cone, persp, lit, and the
    floor's), exact renders jittered with a seed the optimiser never used, and the renders
    (``renders/<view>-ideal.png``, ``-persp.png``, ``-lit.png``, ``-cone.png``: the cone's worst)."""
    from ..model.surface import surface_of
    from ..render.figures import BarField

    (tmp / outputs.RENDERS).mkdir(exist_ok=True)
    viewing = spec.viewing
    surface = surface_of(design)  # figure_images renders every shape (capped: render/capped.py)
    shape = None
    if design.caps is not None:
        from ..render.capfigures import LIT_MODEL

        shape = {"kept": design.caps.shape, "renderer": "render/capped.py", "lit_model": LIT_MODEL,
                 "viewer": "report/capview.py: the capped mesh, sky with self-occlusion"}
    g = design.grid
    floor = BarField(g, np.full(g.shape, spec.surface.height_mm[0]), floor_colors(targets, g))
    images: dict[str, dict[str, np.ndarray]] = {}
    views: dict[str, dict[str, float]] = {}
    total = {f: 0.0 for f in FIGURE_SAMPLES}
    wsum = 0.0
    for k, t in enumerate(targets):
        figs, ims = figures_of(surface, t, viewing, spec.optimize.seed, k)
        low, _ = figures_of(floor, t, viewing, spec.optimize.seed, k)
        for f in FIGURE_SAMPLES:
            assert math.isfinite(figs[f"mse_{f}"]) and 0 <= figs[f"mse_{f}"] <= 1, (t.name, f, figs)
            total[f] += t.weight * figs[f"mse_{f}"]
        for name, im in ims.items():
            save_png(tmp / outputs.view_render(t.name, name), im)
        images[t.name] = ims
        views[t.name] = {k2: json_number(v) for k2, v in figs.items()}
        views[t.name].update({f"{k2.split('_', 1)[0]}_floor_{k2.split('_', 1)[1]}": json_number(v)
                              for k2, v in low.items()})
        wsum += t.weight
    layers = None
    layer = spec.printer.layer_mm
    if layer is not None:
        q = design.heights / layer
        ok = bool(np.all(np.abs(q - np.rint(q)) <= 1e-6))
        layers = {"layer_mm": layer, "quantized": ok}
        if not ok:
            log.warning("%s: bar heights are not multiples of printer.layer_mm = %g mm "
                        "(the optimiser did not quantise them)", spec.name, layer)
    return ExactMetrics(images, views, {f: v / wsum for f, v in total.items()}, layers,
                        viewing, shape, distinct_of(images, targets))


def quality_gate(spec: Spec, exact: ExactMetrics) -> Gate:
    """-> the gate of every view; raises QualityError naming every view below its min_psnr in
    the gated figure (quality.figure, default lit)."""
    missed, need_of = [], {}
    fig = spec.gate_figure
    for v in spec.views:
        need = v.min_psnr if v.min_psnr is not None else spec.min_psnr
        got = gated_psnr(exact.views[v.name], fig)
        need_of[v.name] = need
        if need is not None and got < need:
            missed.append(f"view '{v.name}' {fig} PSNR {got:.2f} dB < required {need:g} dB "
                          f"(missed by {need - got:.2f} dB)")
    below = tuple({"view": v.name, "figure": f, "psnr": exact.views[v.name][f"psnr_{f}"],
                   "floor": exact.views[v.name][f"psnr_floor_{f}"]}
                  for v in spec.views for f in ("ideal", "lit")
                  if exact.views[v.name][f"psnr_{f}"] < exact.views[v.name][f"psnr_floor_{f}"] + FLOOR_MARGIN_DB)
    if below:
        text = "; ".join(f"view '{b['view']}' {b['figure']} {b['psnr']:.2f} dB, floor {b['floor']:.2f} dB"
                         for b in below)
        if spec.below_floor == "fail":
            missed.append(f"below the floor (the best flat plate) by less than {FLOOR_MARGIN_DB:g} dB: {text}")
        else:
            log.warning("%s: does not beat its floor (the best flat plate) by %g dB: %s",
                        spec.name, FLOOR_MARGIN_DB, text)
    alike = not_distinct(exact.distinct)
    if alike:
        log.warning("%s: not distinct (viewing.md section 5): %s", spec.name,
                    "; ".join(f"view '{v}' {f} looks like '{o}'" for v, f, o in alike))
    if missed:
        raise QualityError(f"{spec.file}: quality gate failed: " + "; ".join(missed))
    return Gate(need_of, fig, below)


def mesh_stage(spec: Spec, design: Design) -> MeshStage:
    """-> the whole mesh, checked by check_mesh, when an output is written from it; None when
    none is, or when the design streams (the mesh emitters then check their streams)."""
    from .. import mesh as mesh_pkg
    from ..mesh.stream import needs_whole_mesh, streams

    streamed = streams(design.grid)  # the spec has no streaming key: the default policy
    if streamed or not needs_whole_mesh(spec.outputs, str(spec.validate.get("pov_geometry", "mesh"))):
        return MeshStage(None, None, streamed)
    m = mesh_pkg.design_mesh(design)  # bars, or capped bars (mesh.capped)
    checked = mesh_pkg.check_mesh(m)
    stats: dict[str, Any] = {"triangles": len(m.faces), "vertices": len(m.vertices)}
    if isinstance(checked, dict):
        stats.update(deterministic(checked))
    if design.palette is not None:
        stats["per_part"] = [{"index": int(i), "triangles": len(part.faces)}
                             for i, part in mesh_pkg.split_by_palette(m)]
    return MeshStage(m, stats, streamed)


def emit(spec: Spec, design: Design, mesh: MeshStage, tmp: Path) -> Emitted:
    """-> every requested output through compiler.emit.EMITTERS."""
    from .. import emit as emit_pkg

    files: list[str] = []
    skipped: dict[str, str] = {}
    scene = None
    from ..mesh.stream import MeshSpool

    built = mesh.mesh
    stats: dict[str, Any] = {}  # shared by the emitters: a streamed mesh's figures
    spool = MeshSpool(tmp)  # the streamed mesh kept for the emitters' replays
    try:
        for fmt in spec.outputs:
            options = emit_pkg.EmitOptions.from_dict(
                {**spec.validate, "format": fmt, "metrics_supersample": spec.render.metrics_supersample})
            ctx = emit_pkg.EmitContext(
                design=design, out_dir=tmp, mesh=(lambda: built) if built is not None else None,
                stats=stats, options=options, spool=spool)
            try:
                paths = emit_pkg.EMITTERS[fmt](ctx)
            except emit_pkg.Skipped as e:
                skipped[fmt] = e.reason
                log.warning("%s: %s output skipped: %s", spec.name, fmt, skipped[fmt])
                continue
            for p in paths:
                rel = inside(tmp, Path(p))
                assert (tmp / rel).is_file() and (tmp / rel).stat().st_size > 0, f"{fmt}: {rel} empty"
                files.append(rel)
            if fmt == "pov":
                scene = tmp / f"{design.name}.pov"
                assert scene.is_file(), "the pov emitter did not write the scene"
    finally:
        spool.close()
    return Emitted(tuple(files), skipped, scene, stats.get("mesh"))


def validate(spec: Spec, design: Design, targets: tuple[ViewTarget, ...], exact: ExactMetrics,
             mesh: MeshStage, emitted: Emitted) -> Validation:
    """-> POV-Ray figures of every view (compiler.validate.views.validate) and renders/*.png."""
    if emitted.scene is None:
        return Validation({}, {}, {}, skipped={"validate": "no POV-Ray scene (pov not in outputs)"})
    from ..validate import views as validate_mod

    opts = {**spec.validate, "supersample": spec.render.metrics_supersample,
            "streamed": mesh.streamed}
    g = spec.grid
    notes: tuple[str, ...] = ()
    if "sweep" not in spec.validate and g.nx * g.ny > SWEEP_MAX_BARS:
        # POV-Ray parses the whole scene for every one of the sweep's frames (8 s each at
        # 512 x 512, about 45 s at 1200 x 1200); the views' validation renders still run
        opts["sweep"] = False
        notes = (f"{g.nx} x {g.ny} bars > {SWEEP_MAX_BARS}: no sweep GIF (validate.sweep: true "
                 f"asks for it)",)
    result = validate_mod.validate(design, targets, emitted.scene, exact.images, opts) or {}
    views: dict[str, dict[str, Any]] = {}
    timings: dict[str, float] = {}
    for name, m in result.get("views", {}).items():
        assert name in exact.views, f"validate returned an unknown view {name!r}"
        views[name] = {}
        for k, v in m.items():
            if is_timing(k):
                timings[f"validate {name} {k}"] = float(v)
            else:
                views[name][k] = json_number(v)
    povray: dict[str, Any] = {}
    for k, v in result.get("povray", {}).items():
        if is_timing(k):
            timings[f"povray {k}"] = float(v)
        else:
            povray[k] = deterministic(v)
    for v in spec.views:
        png = emitted.scene.parent / outputs.view_render(v.name, "pov")
        assert png.is_file(), f"validate did not write {outputs.view_render(v.name, 'pov')}"
    return Validation(views, povray, timings, notes)


def assemble_metrics(optimised: Optimised, exact: ExactMetrics, gate: Gate, mesh: MeshStage,
                     emitted: Emitted, validation: Validation) -> dict[str, Any]:
    """metrics.json: the figures of every stage in one canonical dict."""
    views = {name: {**m, "min_psnr": gate.min_psnr[name], "gate_figure": gate.figure,
                    **validation.views.get(name, {}), "distinct": dict(exact.distinct.get(name, {}))}
             for name, m in exact.views.items()}
    out = optimised.outcome
    stopped = not out.success
    metrics: dict[str, Any] = {
        "views": views,
        "mse": {f: json_number(v) for f, v in exact.mse.items()},
        "viewing": {**exact.viewing.to_dict(), "samples": dict(FIGURE_SAMPLES),
                    "sampling": "stratified, jittered by a seed the optimiser never used"},
        "stopped_by_time": stopped,
        "optimizer": deterministic(out.stats),
        "skipped": {**emitted.skipped, **(validation.skipped or {})},
        "below_floor": [dict(b) for b in gate.below_floor],
        "floor_margin_db": FLOOR_MARGIN_DB,
        "not_distinct": not_distinct(exact.distinct),
    }
    notes = optimised.notes + validation.notes
    if notes:
        metrics["notes"] = list(notes)
    if exact.layers is not None:
        metrics["layers"] = dict(exact.layers)
    if exact.shape is not None or optimised.shape is not None:
        metrics["shape"] = {**(exact.shape or {}), **(optimised.shape or {})}
    if stopped:
        metrics["note"] = out.message
    mesh_stats = mesh.stats if mesh.stats is not None else emitted.mesh_stats
    if mesh_stats is not None:
        metrics["mesh"] = dict(mesh_stats)
    if validation.povray:
        metrics["povray"] = dict(validation.povray)
    return metrics


def report(design: Design, targets: tuple[ViewTarget, ...], optimised: Optimised,
           exact: ExactMetrics, gate: Gate, mesh: MeshStage, emitted: Emitted,
           validation: Validation, tmp: Path) -> Reported:
    """-> design.json, metrics.json (canonical JSON) and report.html (compiler.report.page)."""
    from ..report.page import write_report

    metrics = assemble_metrics(optimised, exact, gate, mesh, emitted, validation)
    design = replace(design, metrics=metrics)
    (tmp / outputs.DESIGN_JSON).write_text(design.to_json(), encoding="utf-8")
    (tmp / outputs.METRICS_JSON).write_text(canonical_json(metrics), encoding="utf-8")
    history = list(optimised.outcome.history)
    capped = None  # the report's viewer draws a capped design's mesh (issue 22)
    if design.caps is not None:
        from ..mesh.shaped import design_mesh

        capped = mesh.mesh if mesh.mesh is not None else design_mesh(design)
    path = write_report(design, targets, metrics, history, tmp, capped)
    return Reported(metrics, (outputs.DESIGN_JSON, outputs.METRICS_JSON, inside(tmp, Path(path))))


def publish(request: Request, spec: Spec, tmp: Path, timings: Mapping[str, float],
            t_start: float, stage_names: frozenset[str],
            exchange: Callable[[Path, Path], bool] | None = None) -> Path:
    """timings.json, then exchange the temporary folder with out_root/<name> atomically."""
    import resource

    stages = {k: round(v, 3) for k, v in timings.items() if k in stage_names}
    details = {k: round(v, 3) for k, v in timings.items() if k not in stage_names}
    # peak resident memory of this process and of the largest finished child (POV-Ray, ...)
    memory = {"peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
              "children_peak_rss_mb":
                  round(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024)}
    (tmp / outputs.TIMINGS_JSON).write_text(
        canonical_json({"stages_s": stages, "details_s": details,
                        "total_s": round(time.perf_counter() - t_start, 3), "memory": memory}),
        encoding="utf-8")
    _publish.fsync_tree(tmp)
    final = request.out_root / spec.name
    assert final.parent == request.out_root, "the name cannot escape the output folder"
    _publish.publish(tmp, final, exchange=exchange)
    # tile checkpoints only serve to resume an interrupted build of this spec
    shutil.rmtree(request.out_root / f".ckpt-{spec.name}", ignore_errors=True)
    return final


def inside(root: Path, p: Path) -> str:
    """``p`` relative to ``root`` (which it must be inside)."""
    rel = os.path.relpath(os.path.abspath(p), os.path.abspath(root))
    assert not rel.startswith(".."), f"{p} is outside the build folder"
    return rel
