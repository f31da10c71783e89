"""The spec language: YAML text -> a validated, frozen ``Spec`` (../shared/spec.md).

Every value is read from the ``yaml.compose`` node tree, so every error names the file,
the key path (``views[0].elevation``), the line and the column.  Validation is by hand
(one small typed reader per value, ``yamlnodes.NodeReader``), which keeps each message a
sentence we chose and tested.
Nothing here touches the output folder; image *contents* are read by ``images.py``.
"""

from __future__ import annotations

import contextvars
import difflib
import math
import os
import re
import stat
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from ..errors import SpecError
from ..model import budget
from ..model.budget import AUTO_TILE as AUTO_TILE  # re-exported: the spec package's public names
from ..model.budget import AUTO_TILE_BARS as AUTO_TILE_BARS
from ..model.budget import ViewGrid
from ..model.effort import EFFORTS as EFFORTS  # the effort table's levels (re-exported)
from ..model.geometry import Grid
from ..model.outputs import collisions, make_problem
from ..model.viewing import DEFAULT_CONE_DEG, DEFAULT_DISTANCE_MM, FIGURES, LIGHTS, Viewing, is_infinite
from .yamlnodes import HEX_RE as HEX_RE  # re-exported: part of this module's interface
from .yamlnodes import NodeReader, fmt_num, read_document

NAME_RE = re.compile(r"[a-z0-9_-]+")
OUTPUTS = ("scad", "step", "3mf", "stl", "obj", "pov")
#: optimize: keys passed through to OptimizeConfig.options, with their allowed values
OPTION_CHOICES: dict[str, tuple[str, ...]] = {
    "solver": ("lbfgs", "adam"),
    "heaviside": ("tanh", "erfc", "circle", "circle-distance", "log"),
    "init": ("flat", "wall-x", "wall-y", "criss-cross", "random"),
}
OPTION_BOOLS = ("coarse_to_fine", "block_coordinate", "anneal", "segments", "dither")
#: largest grid side, bars: a 1.3 m poster at 300 dpi (tiled, see AUTO_TILE_BARS)
MAX_BARS = 16384
MAX_RESOLUTION = 2048
#: lengths (size_mm, height_mm, base_mm, layer_mm, k_mm) above this are refused: 100 m is no
#: print, and products of such numbers overflow (1e308 mm plates gave inf volumes)
MAX_LENGTH_MM = 1e5
#: dpi above this is refused (a feature of 25.4 nm)
MAX_DPI = 1e5
#: views and palette colours of one spec (each view is a target, a ray set and renders)
MAX_VIEWS = 100
MAX_PALETTE = 256
#: a spec file is read only up to this many bytes (the most limits.spec_bytes may allow)
SPEC_BYTES_CEILING = 16 << 20
#: the longest name limits.name_chars may allow: the temporary folder
#: ``.tmp-<name>-<pid>-<8 hex>`` and ``<name>-<k>-<rrggbb>.stl`` stay below NAME_MAX (255)
NAME_CHARS_CEILING = 200

TOP_KEYS = ("name", "surface", "printer", "views", "repeat", "optimize", "outputs",
            "base_color", "render", "quality", "validate", "viewing", "limits", "allow_outside")
SURFACE_KEYS = ("size_mm", "bars", "height_mm", "base_mm")
PRINTER_KEYS = ("dpi", "palette", "layer_mm", "process", "first_layer_mm", "nozzle_mm",
                "min_band_layers", "translucency", "purge_mm3")
#: printer.process: filament bands (multi-filament FDM) or per-face colours (PolyJet)
PROCESSES = ("fdm", "polyjet")
#: printer: keys that only a banded (fdm) print has
FDM_KEYS = ("first_layer_mm", "nozzle_mm", "min_band_layers", "translucency", "purge_mm3")
#: keys of ``palette: {from: FILE, max: K}`` (a filament list and how many of it to use)
PALETTE_SOURCE_KEYS = ("from", "max")
#: FDM defaults (docs/spec-reference.md)
FDM_LAYER_MM = 0.2
MAX_BAND_LAYERS = 1000
VIEW_KEYS = ("name", "azimuth", "elevation", "image", "color", "weight", "resolution", "min_psnr")
REPEAT_KEYS = ("unit",)
#: tiling tuning keys (integers, passed through to compiler.tilesolve.TILE_DEFAULTS)
TILE_TUNING = ("tile_sweeps", "tile_refine_phases", "tile_anneal_sweeps")
MAX_TILE_TUNING = 100
TILE_KEYS = ("tile", "workers", "scheduler", *TILE_TUNING)
OPTIMIZE_KEYS = ("seed", "effort", "time_limit_s", "k_mm", *OPTION_CHOICES, *OPTION_BOOLS, *TILE_KEYS)
#: a Dask scheduler address: tcp:// or tls://, host name or address, port
SCHEDULER_RE = re.compile(r"(tcp|tls)://[A-Za-z0-9.\-]+:[0-9]{1,5}")
RENDER_KEYS = ("supersample", "metrics_supersample")
QUALITY_KEYS = ("min_psnr", "figure", "below_floor")
#: what a build does when a view does not beat its floor (viewing.md) in ideal or lit
FLOOR_GATES = ("warn", "fail")
VIEWING_KEYS = ("cone_deg", "distance_mm", "light")
#: largest cone half-angle, degrees (a person a few degrees off the view, not another view)
MAX_CONE_DEG = 30.0
VALIDATE_KEYS = ("photo", "sweep", "timeout_s", "pov_geometry")
POV_GEOMETRIES = ("boxes", "mesh")
#: limits: key -> (smallest, largest value a spec may set)
LIMIT_RANGES: dict[str, tuple[int, int]] = {
    "spec_bytes": (1, SPEC_BYTES_CEILING),
    "image_pixels": (1, 1 << 32),
    "bars": (1, MAX_BARS * MAX_BARS),
    "ray_cells": (1, 1 << 40),
    "render_rays": (1, 1 << 40),
    "workers": (0, 4096),
    "name_chars": (1, NAME_CHARS_CEILING),
}
LIMIT_KEYS = tuple(LIMIT_RANGES)
#: every mapping of the language and its keys (schema.json is tested against this table)
SECTIONS: dict[str, tuple[str, ...]] = {
    "": TOP_KEYS, "surface": SURFACE_KEYS, "printer": PRINTER_KEYS, "views[]": VIEW_KEYS,
    "repeat": REPEAT_KEYS, "optimize": OPTIMIZE_KEYS, "render": RENDER_KEYS,
    "quality": QUALITY_KEYS, "validate": VALIDATE_KEYS, "viewing": VIEWING_KEYS,
    "limits": LIMIT_KEYS,
}
REQUIRED = {"": ("surface", "views"), "surface": SURFACE_KEYS, "views[]": ("azimuth", "elevation"),
            "repeat": ("unit",)}

#: ``--allow-outside``: images outside the spec's folder tree are read for every spec loaded
#: in this context (the spec key ``allow_outside: true`` allows them for one spec)
ALLOW_OUTSIDE: contextvars.ContextVar[bool] = contextvars.ContextVar("allow_outside", default=False)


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
    ``palette_max`` the most filaments a design may use (``palette: {from: FILE, max: K}``).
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
            out.update({k: getattr(self, k) for k in FDM_KEYS})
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
                        "height_mm": list(s.height_mm), "base_mm": s.base_mm},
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


# ----------------------------------------------------------------------------- the language


def load_spec(path: str | Path) -> Spec:
    """Read and validate a spec file.  Raises SpecError for every user mistake."""
    file = str(path)
    p = Path(path)
    problem = make_problem(file)
    if problem:
        raise SpecError(f"the spec's path has {problem}, which make cannot read in a depfile",
                        file=file, hint="rename the file or its folder")
    try:
        with open(p, "rb") as f:
            if not stat.S_ISREG(os.fstat(f.fileno()).st_mode) and p.is_dir():
                raise IsADirectoryError
            # never more than the ceiling: /dev/zero or a huge file stop here
            data = f.read(SPEC_BYTES_CEILING + 1)
    except FileNotFoundError:
        raise SpecError("spec file not found", file=file,
                        hint="check the path; specs are YAML files such as specs/paper-bw.yaml") from None
    except IsADirectoryError:
        raise SpecError("is a directory, expected a .yaml spec file", file=file,
                        hint="name the spec file itself, e.g. specs/*.yaml") from None
    except OSError as e:
        raise SpecError(f"cannot read spec file: {e.strerror}", file=file,
                        hint="check the file's permissions") from None
    if len(data) > SPEC_BYTES_CEILING:
        raise SpecError(f"spec file is larger than {SPEC_BYTES_CEILING} bytes, the most "
                        "limits.spec_bytes can allow", file=file, line=1, column=1,
                        hint="a spec is a short YAML text; check that this is the right file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line, col = text_position(data[: e.start].decode("utf-8", "replace"))
        raise SpecError(f"not UTF-8 text (byte 0x{data[e.start]:02x} at byte offset {e.start}: "
                        f"{e.reason})", file=file, line=line, column=col,
                        hint="save the spec as UTF-8") from None
    return parse_spec(text, file=file, base_dir=p.parent, stem=p.stem)


def text_position(before: str) -> tuple[int, int]:
    """(line, column), 1-based, of the character after ``before``."""
    return before.count("\n") + 1, len(before) - (before.rfind("\n") + 1) + 1


def parse_spec(text: str, *, file: str = "<spec>", base_dir: Path = Path("."),
               stem: str | None = None) -> Spec:
    """Validate spec text; image paths are resolved against ``base_dir``."""
    size = len(text.encode("utf-8", "surrogatepass"))
    if size > Limits.spec_bytes and "spec_bytes" not in text:
        raise SpecError(f"spec file has {size} bytes, more than limits.spec_bytes = "
                        f"{Limits.spec_bytes}", file=file, line=1, column=1,
                        hint="a spec is a short YAML text; add limits: {spec_bytes: N} "
                             "if this one must be this long")
    return read_document(text, file, lambda rd, root: _read_spec(rd, root, base_dir, stem, size),
                         sections=SECTIONS, required=REQUIRED,
                         empty="empty spec: expected keys surface: and views:")


def _read_spec(rd: NodeReader, root: yaml.Node, base_dir: Path, stem: str | None,
               size: int) -> Spec:
    top = rd.mapping(root, "", "")
    limits = _read_limits(rd, top.get("limits"))
    if size > limits.spec_bytes:
        raise rd.fail(top.get("limits"), "limits.spec_bytes" if "limits" in top else "",
                      f"spec file has {size} bytes, more than limits.spec_bytes = "
                      f"{limits.spec_bytes}", "shorten the spec or raise limits.spec_bytes")
    allow_outside = rd.boolean(top["allow_outside"], "allow_outside") if "allow_outside" in top \
        else False
    name = _read_name(rd, top, root, stem, limits)
    surface = _read_surface(rd, top["surface"])
    if surface.bars[0] * surface.bars[1] > limits.bars:
        raise rd.fail(None, "surface.bars",
                      f"{surface.bars[0]} x {surface.bars[1]} = {surface.bars[0] * surface.bars[1]} "
                      f"bars, more than limits.bars = {limits.bars}",
                      "use fewer bars, or raise limits.bars (about 1 KB of memory per bar)")
    printer = _read_printer(rd, top.get("printer"), surface, base_dir,
                            allow_outside or ALLOW_OUTSIDE.get())
    views = _read_views(rd, top["views"], base_dir, limits,
                        allow_outside or ALLOW_OUTSIDE.get())
    repeat = _read_repeat(rd, top, surface, views)
    optimize = _read_optimize(rd, top.get("optimize"))
    if not (isinstance(top.get("optimize"), yaml.MappingNode)
            and any(k.value == "time_limit_s" for k, _ in top["optimize"].value)):
        optimize = replace(optimize, time_limit_s=default_time_limit_s(
            surface.bars[0] * surface.bars[1]))
    min_psnr, gate_figure, below_floor = _read_quality(rd, top.get("quality"))
    spec = Spec(file=rd.file, name=name, surface=surface, views=views, printer=printer,
                repeat=repeat, optimize=optimize, outputs=_read_outputs(rd, top.get("outputs")),
                base_color=rd.color(top["base_color"], "base_color") if "base_color" in top
                else "#ffffff",
                render=_read_render(rd, top.get("render")), min_psnr=min_psnr,
                gate_figure=gate_figure, below_floor=below_floor,
                validate=_read_validate(rd, top.get("validate")),
                viewing=_read_viewing(rd, top.get("viewing")), limits=limits,
                allow_outside=allow_outside, locs=dict(rd.locs))
    _check_outputs(rd, spec, top["views"])
    _check_rays(spec)
    check_workers(spec)
    return spec


def _read_limits(rd: NodeReader, node: yaml.Node | None) -> Limits:
    """``limits:``: integers in LIMIT_RANGES; omitted keys keep Limits' defaults."""
    if node is None:
        return Limits()
    m = rd.mapping(node, "limits", "limits")
    values = {k: rd.integer(v, f"limits.{k}", *LIMIT_RANGES[k]) for k, v in m.items()}
    return Limits(**values, given=tuple(sorted(values)))


def _read_name(rd: NodeReader, top: dict[str, yaml.Node], root: yaml.Node, stem: str | None,
               limits: Limits) -> str:
    if "name" in top:
        name = rd.string(top["name"], "name")
        if not NAME_RE.fullmatch(name):
            raise rd.fail(top["name"], "name",
                          f"must match [a-z0-9_-]+ (it names the output folder), got {name!r}",
                          "use lowercase letters, digits, '_' or '-'")
        node: yaml.Node = top["name"]
    else:
        name = stem or ""
        if not NAME_RE.fullmatch(name):
            raise rd.fail(root, "name", f"the file name '{stem}' is not a valid design name",
                          "add name: with lowercase letters, digits, '_' or '-'")
        node = root
    _check_length(rd, node, "name", name, limits)
    return name


def _check_length(rd: NodeReader, node: yaml.Node, path: str, name: str, limits: Limits) -> None:
    if len(name) > limits.name_chars:
        raise rd.fail(node, path, f"name has {len(name)} characters, more than limits.name_chars "
                      f"= {limits.name_chars}", "use a shorter name (it names files and folders)")


def _read_repeat(rd: NodeReader, top: dict[str, yaml.Node], surface: Surface,
                 views: tuple[ViewSpec, ...]) -> tuple[int, int] | None:
    if "repeat" not in top:
        return None
    rep = rd.mapping(top["repeat"], "repeat", "repeat")
    repeat = rd.pair(rep["unit"], "repeat.unit", lambda n, p: rd.integer(n, p, 1, MAX_BARS))
    for i, (u, n, axis) in enumerate(zip(repeat, surface.bars, "xy", strict=True)):
        if n % u:
            divisors = [d for d in range(u, 0, -1) if n % d == 0][:1]
            raise rd.fail(rep["unit"].value[i], f"repeat.unit[{i}]",
                          f"{u} does not divide the grid's {n} bars along {axis}",
                          f"try {divisors[0]}" if divisors and divisors[0] > 1 else None)
    tiles = (surface.bars[0] // repeat[0], surface.bars[1] // repeat[1])
    for i, v in enumerate(views):
        if v.resolution and (v.resolution[0] % tiles[0] or v.resolution[1] % tiles[1]):
            raise rd.fail(None, f"views[{i}].resolution",
                          f"{list(v.resolution)} must be divisible by the {tiles[0]} x "
                          f"{tiles[1]} tiles of the repeat unit",
                          f"try resolution: [{_multiple(v.resolution[0], tiles[0])}, "
                          f"{_multiple(v.resolution[1], tiles[1])}]")
    return repeat


def _multiple(v: int, k: int) -> int:
    """The multiple of ``k`` nearest ``v`` (at least k)."""
    return max(k, round(v / k) * k)


def _read_outputs(rd: NodeReader, node: yaml.Node | None) -> tuple[str, ...]:
    if node is None:
        return OUTPUTS
    seen: list[str] = []
    for i, n in enumerate(rd.sequence(node, "outputs")):
        o = rd.choice(n, f"outputs[{i}]", OUTPUTS)
        if o in seen:
            raise rd.fail(n, f"outputs[{i}]", f"'{o}' is listed twice", "remove one of them")
        seen.append(o)
    return tuple(seen)


def _read_render(rd: NodeReader, node: yaml.Node | None) -> RenderSpec:
    if node is None:
        return RenderSpec()
    r = rd.mapping(node, "render", "render")
    return RenderSpec(
        supersample=rd.integer(r["supersample"], "render.supersample", 1, 8)
        if "supersample" in r else 2,
        metrics_supersample=rd.integer(r["metrics_supersample"], "render.metrics_supersample",
                                       1, 16) if "metrics_supersample" in r else 8,
    )


def _read_quality(rd: NodeReader, node: yaml.Node | None) -> tuple[float | None, str, str]:
    if node is None:
        return None, "lit", "warn"
    q = rd.mapping(node, "quality", "quality")
    min_psnr = rd.number(q["min_psnr"], "quality.min_psnr") if "min_psnr" in q else None
    figure = rd.choice(q["figure"], "quality.figure", FIGURES) if "figure" in q else "lit"
    floor = rd.choice(q["below_floor"], "quality.below_floor", FLOOR_GATES) if "below_floor" in q else "warn"
    return min_psnr, figure, floor


def _read_validate(rd: NodeReader, node: yaml.Node | None) -> dict[str, Any]:
    if node is None:
        return {}
    validate: dict[str, Any] = {}
    for key, vnode in rd.mapping(node, "validate", "validate").items():
        p = f"validate.{key}"
        if key in ("photo", "sweep"):
            validate[key] = rd.boolean(vnode, p)
        elif key == "timeout_s":
            validate[key] = rd.positive(vnode, p)
        else:
            validate[key] = rd.choice(vnode, p, POV_GEOMETRIES)
    return dict(sorted(validate.items()))


def _check_outputs(rd: NodeReader, spec: Spec, views_node: yaml.Node) -> None:
    """Refuse view names whose renders would overwrite another output (compiler.model.outputs)."""
    clashes = collisions(spec.name, [v.name for v in spec.views], OUTPUTS, spec.printer.palette,
                         spec.printer.fdm)
    if not clashes:
        return
    path, first, second = clashes[0]
    index = {v.name: i for i, v in enumerate(spec.views)}
    # rename the view of the second owner (the later one in the table), or else the first's
    culprit = next((v for v in index if second.endswith(f"view '{v}'")), None) or next(
        v for v in index if first.endswith(f"view '{v}'"))
    i = index[culprit]
    node = views_node.value[i] if isinstance(views_node, yaml.SequenceNode) else None
    if isinstance(node, yaml.MappingNode):
        node = next((vn for kn, vn in node.value if kn.value == "name"), node)
    raise rd.fail(node, f"views[{i}].name",
                  f"{second} would be {path}, which is also {first}",
                  f"rename view '{culprit}'; its renders are renders/{culprit}.png and "
                  f"renders/{culprit}-<kind>.png")


def _read_viewing(rd: NodeReader, node: yaml.Node | None) -> Viewing:
    """``viewing:`` (../shared/viewing.md): cone half-angle, eye distance, light."""
    if node is None:
        return Viewing()
    m = rd.mapping(node, "viewing", "viewing")
    cone = DEFAULT_CONE_DEG
    if "cone_deg" in m:
        cone = rd.number(m["cone_deg"], "viewing.cone_deg")
        if not 0 <= cone <= MAX_CONE_DEG:
            raise rd.fail(m["cone_deg"], "viewing.cone_deg",
                          f"must be in [0, {fmt_num(MAX_CONE_DEG)}] degrees, got {fmt_num(cone)}",
                          "a few degrees: a viewer a little off the view; 0 for none")
    dist = DEFAULT_DISTANCE_MM
    if "distance_mm" in m:
        dnode = m["distance_mm"]
        raw = rd.scalar(dnode, "viewing.distance_mm")
        if is_infinite(raw):
            dist = math.inf
        else:
            dist = rd.positive(dnode, "viewing.distance_mm")
    light = rd.choice(m["light"], "viewing.light", LIGHTS) if "light" in m else "overcast"
    return Viewing(cone_deg=cone, distance_mm=dist, light=light)


def _length(rd: NodeReader, node: yaml.Node, path: str) -> float:
    """A length in mm: > 0 and at most MAX_LENGTH_MM."""
    v = rd.positive(node, path)
    if v > MAX_LENGTH_MM:
        raise rd.fail(node, path, f"must be at most {fmt_num(MAX_LENGTH_MM)} mm, got {fmt_num(v)}",
                      "lengths are millimetres")
    return v


def _read_surface(rd: NodeReader, node: yaml.Node) -> Surface:
    m = rd.mapping(node, "surface", "surface")
    size = rd.pair(m["size_mm"], "surface.size_mm", lambda n, p: _length(rd, n, p))
    bars = rd.pair(m["bars"], "surface.bars", lambda n, p: rd.integer(n, p, 1, MAX_BARS))
    h_min, h_max = rd.pair(m["height_mm"], "surface.height_mm", rd.number)
    if h_min <= 0:
        raise rd.fail(m["height_mm"].value[0], "surface.height_mm[0]",
                      f"h_min must be > 0 (every bar must exist), got {fmt_num(h_min)}",
                      "use a small positive height such as 0.2")
    if h_min >= h_max:
        raise rd.fail(m["height_mm"], "surface.height_mm",
                      f"h_min must be < h_max, got [{fmt_num(h_min)}, {fmt_num(h_max)}]",
                      "write [lowest, highest]")
    if h_max > MAX_LENGTH_MM:
        _length(rd, m["height_mm"].value[1], "surface.height_mm[1]")
    base = _length(rd, m["base_mm"], "surface.base_mm")
    wx, wy = size[0] / bars[0], size[1] / bars[1]
    if abs(wx - wy) > 1e-9 * max(wx, wy):
        a, b = fmt_pair(wx, wy)
        ny = round(size[1] / wx)
        raise rd.fail(m["bars"], "surface.bars",
                      f"bars must be square: size_x/nx = {a} mm but size_y/ny = {b} mm",
                      f"try bars: [{bars[0]}, {ny}]" if ny >= 1 and abs(size[1] / wx - ny) < 1e-9
                      else "make size_mm[0] / bars[0] equal size_mm[1] / bars[1]")
    return Surface(size_mm=size, bars=bars, height_mm=(h_min, h_max), base_mm=base)


def fmt_pair(a: float, b: float) -> tuple[str, str]:
    """Two numbers that differ, with as many digits as it takes to show that they do."""
    for digits in range(6, 18):
        x, y = f"{a:.{digits}g}", f"{b:.{digits}g}"
        if x != y:
            return x, y
    return repr(a), repr(b)


def _read_palette(rd: NodeReader, node: yaml.Node) -> tuple[str, ...]:
    nodes = rd.sequence(node, "printer.palette")
    if not nodes:
        raise rd.fail(node, "printer.palette", "must list at least one colour",
                      'e.g. palette: ["#ffffff", "#000000"], or leave it out for full colour')
    if len(nodes) > MAX_PALETTE:
        raise rd.fail(node, "printer.palette",
                      f"lists {len(nodes)} colours, more than the {MAX_PALETTE} allowed",
                      "leave palette out for full colour")
    cols: list[str] = []
    for i, n in enumerate(nodes):
        c = rd.color(n, f"printer.palette[{i}]")
        if c in cols:
            raise rd.fail(n, f"printer.palette[{i}]", f"colour {c} is listed twice",
                          "remove one of them")
        cols.append(c)
    return tuple(cols)


def _read_printer(rd: NodeReader, node: yaml.Node | None, surface: Surface,
                  base_dir: Path = Path("."), allow_outside: bool = False) -> Printer:
    if node is None:
        printer = Printer()
        m: dict[str, yaml.Node] = {}
    else:
        m = rd.mapping(node, "printer", "printer")
        dpi = rd.positive(m["dpi"], "printer.dpi") if "dpi" in m else 300.0
        if dpi > MAX_DPI:
            raise rd.fail(m["dpi"], "printer.dpi", f"must be at most {fmt_num(MAX_DPI)}, got "
                          f"{fmt_num(dpi)}", "FDM printers have about 250 to 600 dpi")
        printer = Printer(dpi=dpi)
        if "palette" in m:
            printer = _read_palette_entry(rd, m["palette"], printer, base_dir, allow_outside)
        layer = None
        if "layer_mm" in m:
            layer = rd.positive(m["layer_mm"], "printer.layer_mm")
            if layer > surface.height_mm[1]:
                raise rd.fail(m["layer_mm"], "printer.layer_mm",
                              f"layer {fmt_num(layer)} mm is taller than h_max "
                              f"{fmt_num(surface.height_mm[1])} mm",
                              "layers are typically 0.05 to 0.3 mm")
        printer = replace(printer, layer_mm=layer)
        printer = _read_fdm(rd, m, printer)
    w = surface.size_mm[0] / surface.bars[0]
    if w < printer.min_feature_mm * (1 - 1e-9):
        at = m.get("dpi")
        raise rd.fail(at, "printer.dpi" if at is not None else "surface.bars",
                      f"bar width {fmt_num(w)} mm is narrower than the printer's smallest feature "
                      f"25.4/{fmt_num(printer.dpi)} = {printer.min_feature_mm:.4g} mm",
                      "use fewer bars or a larger size_mm")
    if printer.fdm:
        _check_fdm(rd, m, printer, surface)
    return printer


def _read_palette_entry(rd: NodeReader, node: yaml.Node, printer: Printer, base_dir: Path,
                        allow_outside: bool) -> Printer:
    """``palette:``: a list of colours, a filament list file, or ``{from: FILE, max: K}``."""
    if isinstance(node, yaml.SequenceNode):
        return replace(printer, palette=_read_palette(rd, node))
    k_max = None
    if isinstance(node, yaml.MappingNode):
        m = _mapping_of(rd, node, "printer.palette", PALETTE_SOURCE_KEYS,
                        'palette: {from: filaments.csv, max: 4}')
        if "from" not in m:
            raise rd.fail(node, "printer.palette.from", "missing required key",
                          "name the filament list: palette: {from: filaments.csv, max: 4}")
        path, fnode = "printer.palette.from", m["from"]
        if "max" in m:
            k_max = rd.integer(m["max"], "printer.palette.max", 1, MAX_PALETTE)
    elif isinstance(node, yaml.ScalarNode) and isinstance(rd.scalar(node, "printer.palette"), str):
        path, fnode = "printer.palette", node
    else:
        raise rd.fail(node, "printer.palette", "must be a list of colours, a filament list file "
                      "or {from: FILE, max: K}",
                      'e.g. palette: ["#ffffff", "#000000"] or palette: {from: mine.csv, max: 4}')
    from ..fdm.filaments import read_filaments

    text = rd.string(fnode, path)
    f = _resolve_file(rd, fnode, path, text, base_dir, allow_outside, "filament list")
    fils = read_filaments(f)
    if len(fils) > MAX_PALETTE:
        raise rd.fail(fnode, path, f"the filament list has {len(fils)} colours, more than the "
                      f"{MAX_PALETTE} allowed", "keep the filaments you own")
    return replace(printer, palette=tuple(x.color for x in fils), palette_max=k_max,
                   palette_file=f, palette_text=text, filaments=fils)


def _mapping_of(rd: NodeReader, node: yaml.MappingNode, path: str, keys: tuple[str, ...],
                example: str) -> dict[str, yaml.Node]:
    """Keys -> value nodes of a small mapping of the language that is not a SECTIONS entry."""
    out: dict[str, yaml.Node] = {}
    for knode, vnode in node.value:
        key = knode.value if isinstance(knode, yaml.ScalarNode) else None
        if not isinstance(key, str) or key not in keys:
            close = difflib.get_close_matches(str(key), keys, n=1, cutoff=0.6)
            raise rd.fail(knode, f"{path}.{key}", f"unknown key '{key}'",
                          f"did you mean '{close[0]}'?" if close else f"write {example}")
        if key in out:
            raise rd.fail(knode, f"{path}.{key}", "duplicate key", "remove one of them")
        out[key] = vnode
        rd.locs[f"{path}.{key}"] = (vnode.start_mark.line + 1, vnode.start_mark.column + 1)
    return out


def _read_fdm(rd: NodeReader, m: dict[str, yaml.Node], printer: Printer) -> Printer:
    """``printer.process`` and the FDM keys (defaults: fdm with a palette, 0.2 mm layers)."""
    if "process" in m:
        process = rd.choice(m["process"], "printer.process", PROCESSES)
        if process == "fdm" and not printer.palette:
            raise rd.fail(m["process"], "printer.process", "process: fdm needs a palette (the "
                          "filaments)", 'add palette: ["#ffffff", "#000000"] or a filament list')
    else:
        process = "fdm" if printer.palette else "polyjet"
    if process != "fdm":
        for key in FDM_KEYS:
            if key in m:
                raise rd.fail(m[key], f"printer.{key}", "is a setting of filament bands, "
                              "which only process: fdm prints",
                              "remove it, or set process: fdm")
        return replace(printer, process=process)
    vals: dict[str, Any] = {"process": process}
    if printer.layer_mm is None:
        vals["layer_mm"] = FDM_LAYER_MM
    for key in ("first_layer_mm", "nozzle_mm"):
        if key in m:
            vals[key] = _length(rd, m[key], f"printer.{key}")
    if "min_band_layers" in m:
        vals["min_band_layers"] = rd.integer(m["min_band_layers"], "printer.min_band_layers", 1,
                                             MAX_BAND_LAYERS)
    if "translucency" in m:
        vals["translucency"] = rd.boolean(m["translucency"], "printer.translucency")
    if "purge_mm3" in m:
        v = rd.number(m["purge_mm3"], "printer.purge_mm3")
        if not 0 <= v <= 1e5:
            raise rd.fail(m["purge_mm3"], "printer.purge_mm3",
                          f"must be in [0, 100000] mm^3, got {fmt_num(v)}",
                          "PrusaSlicer purges about 70 mm^3 per change, Bambu printers 100 to 600")
        vals["purge_mm3"] = v
    return replace(printer, **vals)


def _check_fdm(rd: NodeReader, m: dict[str, yaml.Node], p: Printer, surface: Surface) -> None:
    """The rules of a banded print (each its own exit-2 message, docs/spec-reference.md)."""
    w = surface.size_mm[0] / surface.bars[0]
    layer = float(p.layer_mm or FDM_LAYER_MM)
    if w < 2 * p.nozzle_mm * (1 - 1e-9):
        raise rd.fail(m.get("nozzle_mm"), "printer.nozzle_mm" if "nozzle_mm" in m else
                      "surface.bars", f"bar width {fmt_num(w)} mm is narrower than two nozzle "
                      f"widths (2 x {fmt_num(p.nozzle_mm)} mm): an FDM nozzle cannot print "
                      "thinner bars", "use fewer bars, a larger size_mm or a finer nozzle")
    h_min, h_max = surface.height_mm
    k0, k1 = math.ceil(h_min / layer - 1e-9), math.floor(h_max / layer + 1e-9)
    if k1 < max(k0, 1):
        raise rd.fail(m.get("layer_mm"), "surface.height_mm" if "layer_mm" not in m else
                      "printer.layer_mm", f"no bar height on the layer grid: no multiple of "
                      f"{fmt_num(layer)} mm lies in [{fmt_num(h_min)}, {fmt_num(h_max)}]",
                      "widen height_mm or use thinner layers")
    base, first = surface.base_mm, p.first_layer_mm
    n = (base - first) / layer
    if first > base + 1e-9 or abs(n - round(n)) > 1e-6:
        good = [first + k * layer for k in (math.floor(n), math.ceil(n)) if k >= 0]
        raise rd.fail(m.get("first_layer_mm"), "printer.first_layer_mm" if "first_layer_mm" in m
                      else "surface.base_mm", f"base {fmt_num(base)} mm is not the first layer "
                      f"({fmt_num(first)} mm) plus whole layers of {fmt_num(layer)} mm, so band "
                      "edges would fall between the printer's layers",
                      "use base_mm: " + " or ".join(f"{g:.4g}" for g in good) if good else
                      "make the base at least one first layer thick")
    band = p.min_band_layers * layer
    if band > h_max + 1e-9:
        raise rd.fail(m.get("min_band_layers"), "printer.min_band_layers",
                      f"a band of {p.min_band_layers} layers ({fmt_num(band)} mm) is taller than "
                      f"h_max {fmt_num(h_max)} mm", "use fewer layers per band")
    if p.translucency and p.td_mm is None:
        missing = next((f for f in p.filaments or () if f.td_mm is None), None)
        raise rd.fail(m.get("translucency"), "printer.translucency",
                      "needs every filament's transmission distance (TD)" +
                      (f"; {missing.label} has none" if missing else ""),
                      "give the palette as a filament list with a TD column, or turn it off")


def _resolve_file(rd: NodeReader, node: yaml.Node, path: str, text: str, base_dir: Path,
                  allow_outside: bool, what: str) -> Path:
    """A regular file named in the spec (relative to ``base_dir``), inside the spec's folder
    tree unless ``allow_outside``, with a path make can read."""
    if not text.strip() or "\0" in text:
        raise rd.fail(node, path, f"not a file path: {text!r}", "write a path such as mine.csv")
    f = Path(text) if Path(text).is_absolute() else base_dir / text
    problem = make_problem(str(f))
    if problem:
        raise rd.fail(node, path, f"{what} path {text!r} has {problem}, which make cannot read "
                      "in a depfile", "rename the file")
    if not f.is_file():
        raise rd.fail(node, path, f"{what} not found: {text!r} (resolved to {f})",
                      "paths are relative to the spec file")
    if not allow_outside and not f.resolve().is_relative_to(base_dir.resolve()):
        raise rd.fail(node, path, f"{what} {text!r} is outside the spec's folder",
                      "move it beside the spec, or allow it with allow_outside: true")
    return f


def _read_views(rd: NodeReader, node: yaml.Node, base_dir: Path, limits: Limits,
                allow_outside: bool) -> tuple[ViewSpec, ...]:
    nodes = rd.sequence(node, "views")
    if not nodes:
        raise rd.fail(node, "views", "needs at least one view",
                      "add - {azimuth: 0, elevation: 45, image: a.png}")
    if len(nodes) > MAX_VIEWS:
        raise rd.fail(node, "views", f"lists {len(nodes)} views, more than the {MAX_VIEWS} allowed",
                      "a print shows a few pictures; use fewer views")
    views: list[ViewSpec] = []
    names: dict[str, int] = {}
    for i, vn in enumerate(nodes):
        v = _read_view(rd, vn, i, base_dir, limits, allow_outside)
        if v.name in names:
            m = vn.value if isinstance(vn, yaml.MappingNode) else []
            at = next((n for k, n in m if k.value == "name"), vn)
            raise rd.fail(at, f"views[{i}].name",
                          f"duplicate view name '{v.name}' (also views[{names[v.name]}])",
                          "give every view its own name")
        names[v.name] = i
        views.append(v)
    return tuple(views)


def _read_view(rd: NodeReader, vn: yaml.Node, i: int, base_dir: Path, limits: Limits,
               allow_outside: bool) -> ViewSpec:
    p = f"views[{i}]"
    m = rd.mapping(vn, p, "views[]")
    rd.locs.setdefault(p, (vn.start_mark.line + 1, vn.start_mark.column + 1))
    name = f"view-{i}"
    if "name" in m:
        name = rd.string(m["name"], f"{p}.name")
        if not NAME_RE.fullmatch(name):
            raise rd.fail(m["name"], f"{p}.name",
                          f"must match [a-z0-9_-]+ (it names files), got {name!r}",
                          "use lowercase letters, digits, '_' or '-'")
        _check_length(rd, m["name"], f"{p}.name", name, limits)
    az = rd.number(m["azimuth"], f"{p}.azimuth") % 360.0
    az = 0.0 if az >= 360.0 else az + 0.0
    el = rd.number(m["elevation"], f"{p}.elevation")
    if not 0 < el <= 90:
        raise rd.fail(m["elevation"], f"{p}.elevation",
                      f"must be in (0, 90] degrees above the plate, got {fmt_num(el)}",
                      "90 is straight above, 45 a typical view")
    if ("image" in m) == ("color" in m):
        raise rd.fail(vn, p, "needs exactly one of image: or color:",
                      "remove one of them" if "image" in m else "add image: or color:")
    image = image_text = color = None
    if "image" in m:
        image_text = rd.string(m["image"], f"{p}.image")
        image = _resolve_image(rd, m["image"], f"{p}.image", image_text, base_dir, allow_outside)
    else:
        color = rd.color(m["color"], f"{p}.color")
    weight = rd.positive(m["weight"], f"{p}.weight") if "weight" in m else 1.0
    res = None
    if "resolution" in m:
        res = rd.pair(m["resolution"], f"{p}.resolution",
                      lambda n, q: rd.integer(n, q, 1, MAX_RESOLUTION))
    mp = rd.number(m["min_psnr"], f"{p}.min_psnr") if "min_psnr" in m else None
    return ViewSpec(name=name, azimuth=az, elevation=el, image=image, image_text=image_text,
                    color=color, weight=weight, resolution=res, min_psnr=mp)


def _resolve_image(rd: NodeReader, node: yaml.Node, path: str, text: str, base_dir: Path,
                   allow_outside: bool) -> Path:
    """The image file at ``text`` (relative to ``base_dir``): a regular file, inside the spec's
    folder tree after resolving symlinks unless ``allow_outside``, with a path make can read."""
    if not text.strip() or "\0" in text:
        raise rd.fail(node, path, f"not a file path: {text!r}", "write a path such as images/a.png")
    f = Path(text) if Path(text).is_absolute() else base_dir / text
    problem = make_problem(str(f))
    if problem:
        raise rd.fail(node, path, f"image path {text!r} has {problem}, which make cannot read "
                      "in a depfile", "rename the file")
    try:
        mode = f.stat().st_mode  # follows symlinks
    except FileNotFoundError:
        raise rd.fail(node, path, f"image file not found: {text!r} (resolved to {f})",
                      "paths are relative to the spec file") from None
    except OSError as e:
        raise rd.fail(node, path, f"cannot access image {text!r}: {e.strerror}",
                      "check the path and its permissions") from None
    if stat.S_ISDIR(mode):
        raise rd.fail(node, path, f"is a directory, not an image: {text!r} (resolved to {f})",
                      "name a PNG or JPEG file inside it")
    if not stat.S_ISREG(mode):
        raise rd.fail(node, path, f"{text!r} is {_file_kind(mode)}, not a regular file",
                      "name a PNG or JPEG file")
    if not allow_outside:
        real, root = f.resolve(), base_dir.resolve()
        if not real.is_relative_to(root):
            raise rd.fail(node, path, f"image {text!r} is outside the spec's folder "
                          f"{str(root)!r} (it resolves to {str(real)!r})",
                          "move it beside the spec, or allow it with allow_outside: true "
                          "or --allow-outside")
    return f


def _file_kind(mode: int) -> str:
    for test, what in ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return what
    return "a special file"


#: optimize.time_limit_s when the spec gives none: 600 s per 65536 bars (256 x 256), and at
#: least 600 s.  It is a safety cap (spec.md), so it grows with the work: a tiled 512 x 512
#: build at effort draft takes 10 to 20 minutes on 2 cores, and a flat 600 s would cut it.
DEFAULT_TIME_LIMIT_S = 600.0


def default_time_limit_s(bars: int) -> float:
    """The default safety cap of a grid of ``bars`` bars, seconds."""
    return DEFAULT_TIME_LIMIT_S * max(1.0, bars / 65536.0)


def _read_optimize(rd: NodeReader, node: yaml.Node | None) -> OptimizeSpec:
    if node is None:
        return OptimizeSpec()
    m = rd.mapping(node, "optimize", "optimize")
    opts: dict[str, Any] = {}
    for key, vnode in m.items():
        p = f"optimize.{key}"
        if key in OPTION_CHOICES:
            opts[key] = rd.choice(vnode, p, OPTION_CHOICES[key])
        elif key in OPTION_BOOLS:
            opts[key] = rd.boolean(vnode, p)
        elif key == "k_mm":
            opts[key] = _length(rd, vnode, p)
        elif key == "tile":
            opts[key] = list(rd.pair(vnode, p, lambda n, q: rd.integer(n, q, 4, MAX_BARS)))
        elif key == "workers":
            opts[key] = rd.integer(vnode, p, 0, 256)
        elif key in TILE_TUNING:
            opts[key] = rd.integer(vnode, p, 0, MAX_TILE_TUNING)
        elif key == "scheduler":
            text = rd.string(vnode, p)
            if not SCHEDULER_RE.fullmatch(text):
                raise rd.fail(vnode, p, f"not a Dask scheduler address: {text!r}",
                              "expected tcp://HOST:PORT or tls://HOST:PORT")
            opts[key] = text
    return OptimizeSpec(
        seed=rd.integer(m["seed"], "optimize.seed", 0, 2**32 - 1) if "seed" in m else 0,
        effort=rd.choice(m["effort"], "optimize.effort", EFFORTS) if "effort" in m else "normal",
        time_limit_s=rd.positive(m["time_limit_s"], "optimize.time_limit_s")
        if "time_limit_s" in m else DEFAULT_TIME_LIMIT_S,
        options=dict(sorted(opts.items())),
    )


# ----------------------------------------------------------------------------- resources


def view_grids(spec: Spec) -> list[ViewGrid]:
    """The budget's view records of a spec's views (direction and sample grid)."""
    return [ViewGrid(v.azimuth, v.elevation, spec.view_shape(v)) for v in spec.views]


def tiling(spec: Spec) -> tuple[int, int] | None:
    """(tx, ty) of a tiled build (optimize.tile, or AUTO_TILE above AUTO_TILE_BARS), else None."""
    return budget.tiling(spec.optimize.options.get("tile"), spec.repeat, spec.grid.nx, spec.grid.ny)


def cells_per_ray(spec: Spec, v: ViewSpec) -> int:
    """Bars a ray of view ``v`` crosses, at most (compiler.model.budget.cells_per_ray)."""
    return budget.cells_per_ray(spec.grid, spec.surface.height_mm[1], v.azimuth, v.elevation,
                                spec.viewing.cone_deg, bool(spec.repeat))


def full_plate_cells(spec: Spec) -> int:
    """Optimiser ray cells of the whole plate (a repeating design's border pass)."""
    return budget.full_plate_cells(spec.grid, spec.surface.height_mm[1], view_grids(spec),
                                   spec.render.supersample, spec.viewing.cone_deg)


def ray_counts(spec: Spec) -> tuple[int, int]:
    """(optimiser ray cells, render rays): the rays the optimiser traces at once times the
    bars each crosses (limits.ray_cells), and the rays of the exact metrics and POV-Ray renders
    of all views (limits.render_rays)."""
    views = view_grids(spec)
    cells = budget.ray_cells(spec.grid, spec.surface.height_mm[1], views, spec.render.supersample,
                             spec.viewing.cone_deg, tiling(spec), spec.repeat)
    return cells, budget.render_rays(views, spec.render.metrics_supersample)


def _check_rays(spec: Spec) -> None:
    cells, renders = ray_counts(spec)
    lim = spec.limits
    at_ss = "render.supersample" if "render.supersample" in spec.locs else "limits.ray_cells" \
        if "limits.ray_cells" in spec.locs else "views"
    if cells > lim.ray_cells:
        raise spec.error(at_ss, f"the optimiser would trace {cells} ray cells at once (views' "
                         f"pixels x render.supersample^2 = {spec.render.supersample}^2 x the bars "
                         f"each ray crosses), more than limits.ray_cells = {lim.ray_cells}",
                         "lower render.supersample or views[].resolution, tile the grid "
                         "(optimize.tile), or raise limits.ray_cells (about 1 KB of memory per ray cell)")
    at_ms = "render.metrics_supersample" if "render.metrics_supersample" in spec.locs else \
        "limits.render_rays" if "limits.render_rays" in spec.locs else "views"
    if renders > lim.render_rays:
        raise spec.error(at_ms, f"the metrics would render {renders} rays (views' pixels x "
                         f"render.metrics_supersample^2 = {spec.render.metrics_supersample}^2), "
                         f"more than limits.render_rays = {lim.render_rays}",
                         "lower render.metrics_supersample or views[].resolution, or raise "
                         "limits.render_rays (about 150 bytes of memory per ray)")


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
    tile = tiling(spec)
    if tile and spec.optimize.options.get("scheduler") is None:
        g = spec.grid
        tiles = math.ceil(g.nx / tile[0]) * math.ceil(g.ny / tile[1])
        if workers > tiles:
            raise spec.error(key, f"{workers} workers for {tiles} tiles: the others would idle "
                             "(each worker holds a copy of the problem)", f"use at most {tiles}")
