"""The frozen records of a validated spec: Limits, Surface, Printer, ViewSpec, OptimizeSpec,
RenderSpec and Spec (what ``reading.py`` returns and every later stage reads)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..errors import SpecError
from ..model import budget
from ..model.geometry import Grid
from ..model.viewing import Viewing
from .keys import FDM_KEYS, LIMIT_RANGES, OUTPUTS


@dataclass(frozen=True)
class Limits:
    """``limits:``: resource bounds checked before anything is computed (docs/spec-reference.md).

    spec_bytes : size of the spec file.
    image_pixels : pixels of one target image (checked from its header, before decoding).
    bars : bars of the grid (nx * ny).
    ray_cells : what the optimiser holds at once, all views: pixels of the piece optimised
        at once (the view, the repeat unit's share or a tile with its halo) x supersample^2
        x the bars each ray crosses (``cells_per_ray``).
    render_rays : rays of the exact metrics and POV-Ray renders, all views: W x H x
        metrics_supersample^2.
    workers : local worker processes (None: twice the cores).
    name_chars : characters of the design's and every view's name.
    given : the keys the spec set (only these go into design.json: the defaults of some
        depend on the machine).
    """

    spec_bytes: int = 1 << 20
    image_pixels: int = 50_000_000
    bars: int = 1 << 22
    ray_cells: int = 1 << 21
    render_rays: int = 1 << 23
    workers: int | None = None
    name_chars: int = 64
    given: tuple[str, ...] = ()

    @property
    def max_workers(self) -> int:
        """The workers limit: limits.workers, or twice the cores."""
        return self.workers if self.workers is not None else 2 * (os.cpu_count() or 1)

    def to_dict(self) -> dict[str, int]:
        """The limits the spec set."""
        return {k: getattr(self, k) for k in self.given}


@dataclass(frozen=True)
class Surface:
    """``surface:``: footprint (mm), bar grid (nx, ny), bar height bounds (mm), base (mm)."""

    size_mm: tuple[float, float]
    bars: tuple[int, int]
    height_mm: tuple[float, float]
    base_mm: float
    shape: str = "bars"

    @property
    def grid(self) -> Grid:
        """The final bar grid."""
        return Grid(self.size_mm[0], self.size_mm[1], self.bars[0], self.bars[1], self.base_mm)


@dataclass(frozen=True)
class Printer:
    """``printer:``: resolution, optional filament palette ("#rrggbb"), optional layer height,
    and the multi-filament FDM keys (``process: fdm``, the default with a palette: bars are
    stacks of filament bands, compiler/fdm/bands.py).

    ``palette_file`` is the filament list the palette came from (resolved path) and
    ``filaments`` its records (compiler.fdm.filaments.Filament, one per palette colour);
    ``palette_max`` the most filaments a design may use (``palette: {from: FILE, max: K}``);
    ``changes`` "tool" (a filament changer: any filament at any bar's band) or "layer" (one
    filament per layer over the whole plate, swapped by hand at heights: any one-nozzle printer).
    """

    dpi: float = 300.0
    palette: tuple[str, ...] | None = None
    layer_mm: float | None = None
    process: str = "polyjet"
    first_layer_mm: float = 0.2
    nozzle_mm: float = 0.4
    min_band_layers: int = 2
    translucency: bool = False
    purge_mm3: float = 70.0
    changes: str = "tool"
    palette_max: int | None = None
    palette_file: Path | None = None
    palette_text: str | None = None
    filaments: tuple | None = None

    @property
    def min_feature_mm(self) -> float:
        """Smallest printable feature, 25.4 / dpi mm."""
        return 25.4 / self.dpi

    @property
    def fdm(self) -> bool:
        """Bars are printed as stacks of filament bands."""
        return self.process == "fdm"

    @property
    def td_mm(self) -> tuple[float, ...] | None:
        """Transmission distance of every palette colour (mm), when the filament list has all."""
        if not self.filaments or any(f.td_mm is None for f in self.filaments):
            return None
        return tuple(float(f.td_mm) for f in self.filaments)

    def to_dict(self) -> dict[str, Any]:
        """The resolved ``printer:`` section (design.json's ``spec.printer``)."""
        out: dict[str, Any] = {"dpi": self.dpi, "palette": list(self.palette) if self.palette
                               else None, "layer_mm": self.layer_mm, "process": self.process}
        if self.fdm:
            # changes only when set, so that tool-change designs keep their design.json bytes
            out.update({k: getattr(self, k) for k in FDM_KEYS if k != "changes" or self.changes != "tool"})
            if self.palette_max is not None:
                out["palette_max"] = self.palette_max
            if self.td_mm is not None:
                out["td_mm"] = list(self.td_mm)
        if self.palette_text is not None:
            out["palette_from"] = self.palette_text
            out["filaments"] = [f.to_dict() for f in self.filaments or ()]
        return out


@dataclass(frozen=True)
class ViewSpec:
    """One entry of ``views:``; exactly one of ``image`` (resolved path) and ``color``."""

    name: str
    azimuth: float
    elevation: float
    image: Path | None = None
    image_text: str | None = None
    color: str | None = None
    weight: float = 1.0
    resolution: tuple[int, int] | None = None
    min_psnr: float | None = None


@dataclass(frozen=True)
class OptimizeSpec:
    """``optimize:``: the fixed keys and the extra options passed through unchanged."""

    seed: int = 0
    effort: str = "normal"
    time_limit_s: float = 600.0
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class RenderSpec:
    """``render:``: rays per pixel side for optimisation and for the exact metrics."""

    supersample: int = 2
    metrics_supersample: int = 8


@dataclass(frozen=True)
class Spec:
    """A validated spec.

    ``locs`` maps key paths (``views[0].image``) to (line, column), 1-based, so that later
    stages (image loading) can still point at the right place.
    """

    file: str
    name: str
    surface: Surface
    views: tuple[ViewSpec, ...]
    printer: Printer = Printer()
    repeat: tuple[int, int] | None = None
    optimize: OptimizeSpec = OptimizeSpec()
    outputs: tuple[str, ...] = OUTPUTS
    base_color: str = "#ffffff"
    render: RenderSpec = RenderSpec()
    min_psnr: float | None = None
    gate_figure: str = "lit"
    below_floor: str = "warn"
    validate: dict[str, Any] = field(default_factory=dict)
    viewing: Viewing = field(default_factory=Viewing)
    limits: Limits = Limits()
    allow_outside: bool = False
    locs: dict[str, tuple[int, int]] = field(default_factory=dict, compare=False, repr=False)

    @property
    def grid(self) -> Grid:
        """The final bar grid."""
        return self.surface.grid

    def error(self, key_path: str, message: str, hint: str | None = None) -> SpecError:
        """A SpecError pointing at ``key_path`` of this spec (for later stages)."""
        line, col = self.locs.get(key_path, (None, None))
        return SpecError(message, file=self.file, key_path=key_path, line=line, column=col,
                         hint=hint)

    def view_shape(self, v: ViewSpec) -> tuple[int, int]:
        """(H, W) of a view's sample grid: ``resolution`` [W, H] or one pixel per bar."""
        if v.resolution is not None:
            return (v.resolution[1], v.resolution[0])
        return (self.surface.bars[1], self.surface.bars[0])

    def with_overrides(self, seed: int | None = None, effort: str | None = None,
                       workers: int | None = None, scheduler: str | None = None) -> Spec:
        """The spec with command-line overrides of optimize.seed / effort / workers / scheduler."""
        opt = self.optimize
        if seed is not None:
            opt = replace(opt, seed=int(seed))
        if effort is not None:
            opt = replace(opt, effort=effort)
        extra = {k: v for k, v in (("workers", workers), ("scheduler", scheduler)) if v is not None}
        if extra:
            opt = replace(opt, options=dict(sorted({**opt.options, **extra}.items())))
        spec = replace(self, optimize=opt)
        if workers is not None:
            if not 0 <= workers <= LIMIT_RANGES["workers"][1]:
                raise SpecError(f"must be in [0, {LIMIT_RANGES['workers'][1]}], got {workers}",
                                file=self.file, key_path="--workers", hint="0 runs in-process")
            check_workers(spec, "--workers")
        return spec

    def tiling(self) -> tuple[int, int] | None:
        """(tx, ty) of a tiled build (optimize.tile, or AUTO_TILE above AUTO_TILE_BARS), else None."""
        return budget.tiling(self.optimize.options.get("tile"), self.repeat, self.grid.nx, self.grid.ny)

    def to_dict(self) -> dict[str, Any]:
        """The resolved spec as JSON-able data (image paths as written in the spec)."""
        s, p = self.surface, self.printer
        views = []
        for v in self.views:
            d: dict[str, Any] = {"name": v.name, "azimuth": v.azimuth, "elevation": v.elevation,
                                 "weight": v.weight}
            if v.image is not None:
                d["image"] = v.image_text
            else:
                d["color"] = v.color
            if v.resolution is not None:
                d["resolution"] = list(v.resolution)
            if v.min_psnr is not None:
                d["min_psnr"] = v.min_psnr
            views.append(d)
        out: dict[str, Any] = {
            "name": self.name,
            "surface": {"size_mm": list(s.size_mm), "bars": list(s.bars),
                        "height_mm": list(s.height_mm), "base_mm": s.base_mm,
                        # only when set, so that bars designs keep their design.json bytes
                        **({"shape": s.shape} if s.shape != "bars" else {})},
            "printer": p.to_dict(),
            "views": views,
            "repeat": {"unit": list(self.repeat)} if self.repeat else None,
            "optimize": {"seed": self.optimize.seed, "effort": self.optimize.effort,
                         "time_limit_s": self.optimize.time_limit_s, **self.optimize.options},
            "outputs": list(self.outputs),
            "base_color": self.base_color,
            "render": {"supersample": self.render.supersample,
                       "metrics_supersample": self.render.metrics_supersample},
            "quality": {"min_psnr": self.min_psnr, "figure": self.gate_figure,
                        "below_floor": self.below_floor},
            "validate": dict(self.validate),
            "viewing": self.viewing.to_dict(),
        }
        if self.limits.given:
            out["limits"] = self.limits.to_dict()
        if self.allow_outside:
            out["allow_outside"] = True
        return out


def check_workers(spec: Spec, key: str | None = None) -> None:
    """optimize.workers (or ``key``, e.g. --workers) within limits.workers (twice the cores
    unless set) and, in a tiled build on local workers, within the number of tiles."""
    workers = spec.optimize.options.get("workers")
    if workers is None:
        return
    key = key or "optimize.workers"
    lim = spec.limits.max_workers
    if workers > lim:
        why = "limits.workers" if spec.limits.workers is not None else \
            f"twice the {os.cpu_count() or 1} cores (limits.workers)"
        raise spec.error(key, f"{workers} workers, more than {why} = {lim}",
                         f"use at most {lim}, or 0 to run the tiles in this process")
    tile = spec.tiling()
    if tile and spec.optimize.options.get("scheduler") is None:
        g = spec.grid
        tiles = math.ceil(g.nx / tile[0]) * math.ceil(g.ny / tile[1])
        if workers > tiles:
            raise spec.error(key, f"{workers} workers for {tiles} tiles: the others would idle "
                             "(each worker holds a copy of the problem)", f"use at most {tiles}")
