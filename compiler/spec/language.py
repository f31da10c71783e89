"""The spec language: YAML text -> a validated, frozen ``Spec`` (../shared/spec.md).

Every value is read from the ``yaml.compose`` node tree, so every error names the file,
the key path (``views[0].elevation``), the line and the column.  Validation is by hand
(one small typed reader per value, ``yamlnodes.NodeReader``), which keeps each message a
sentence we chose and tested.
Nothing here touches the output folder; image *contents* are read by ``images.py``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..color import hex_to_rgb
from ..errors import SpecError
from ..geometry import Grid
from .yamlnodes import HEX_RE as HEX_RE  # re-exported: part of this module's interface
from .yamlnodes import NodeReader, fmt_num, read_document

NAME_RE = re.compile(r"[a-z0-9_-]+")
EFFORTS = ("draft", "normal", "best")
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
#: grids with more bars than this are optimised in tiles (AUTO_TILE) unless optimize.tile
#: is given: the untiled optimiser's rays and state grow with the whole grid
AUTO_TILE_BARS = 256 * 256
AUTO_TILE = (128, 128)
MAX_RESOLUTION = 2048

TOP_KEYS = ("name", "surface", "printer", "views", "repeat", "optimize", "outputs",
            "base_color", "render", "quality", "validate")
SURFACE_KEYS = ("size_mm", "bars", "height_mm", "base_mm")
PRINTER_KEYS = ("dpi", "palette", "layer_mm")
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
QUALITY_KEYS = ("min_psnr",)
VALIDATE_KEYS = ("photo", "sweep", "timeout_s", "pov_geometry")
POV_GEOMETRIES = ("boxes", "mesh")
#: every mapping of the language and its keys (schema.json is tested against this table)
SECTIONS: dict[str, tuple[str, ...]] = {
    "": TOP_KEYS, "surface": SURFACE_KEYS, "printer": PRINTER_KEYS, "views[]": VIEW_KEYS,
    "repeat": REPEAT_KEYS, "optimize": OPTIMIZE_KEYS, "render": RENDER_KEYS,
    "quality": QUALITY_KEYS, "validate": VALIDATE_KEYS,
}
REQUIRED = {"": ("surface", "views"), "surface": SURFACE_KEYS, "views[]": ("azimuth", "elevation"),
            "repeat": ("unit",)}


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
    """``printer:``: resolution, optional filament palette ("#rrggbb"), optional layer height."""

    dpi: float = 300.0
    palette: tuple[str, ...] | None = None
    layer_mm: float | None = None

    @property
    def min_feature_mm(self) -> float:
        """Smallest printable feature, 25.4 / dpi mm."""
        return 25.4 / self.dpi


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
    metrics_supersample: int = 4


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
    validate: dict[str, Any] = field(default_factory=dict)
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
        return replace(self, optimize=opt)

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
            "printer": {"dpi": p.dpi, "palette": list(p.palette) if p.palette else None,
                        "layer_mm": p.layer_mm},
            "views": views,
            "repeat": {"unit": list(self.repeat)} if self.repeat else None,
            "optimize": {"seed": self.optimize.seed, "effort": self.optimize.effort,
                         "time_limit_s": self.optimize.time_limit_s, **self.optimize.options},
            "outputs": list(self.outputs),
            "base_color": self.base_color,
            "render": {"supersample": self.render.supersample,
                       "metrics_supersample": self.render.metrics_supersample},
            "quality": {"min_psnr": self.min_psnr},
            "validate": dict(self.validate),
        }
        return out


# ----------------------------------------------------------------------------- the language


def load_spec(path: str | Path) -> Spec:
    """Read and validate a spec file.  Raises SpecError for every user mistake."""
    file = str(path)
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError("spec file not found", file=file) from None
    except IsADirectoryError:
        raise SpecError("is a directory, expected a .yaml spec file", file=file) from None
    except UnicodeDecodeError as e:
        raise SpecError(f"not UTF-8 text ({e.reason} at byte {e.start})", file=file) from None
    except OSError as e:
        raise SpecError(f"cannot read spec file: {e.strerror}", file=file) from None
    return parse_spec(text, file=file, base_dir=p.parent, stem=p.stem)


def parse_spec(text: str, *, file: str = "<spec>", base_dir: Path = Path("."),
               stem: str | None = None) -> Spec:
    """Validate spec text; image paths are resolved against ``base_dir``."""
    return read_document(text, file, lambda rd, root: _read_spec(rd, root, base_dir, stem),
                         sections=SECTIONS, required=REQUIRED,
                         empty="empty spec: expected keys surface: and views:")


def _read_spec(rd: NodeReader, root: yaml.Node, base_dir: Path, stem: str | None) -> Spec:
    top = rd.mapping(root, "", "")
    if "name" in top:
        name = rd.string(top["name"], "name")
        if not NAME_RE.fullmatch(name):
            raise rd.fail(top["name"], "name",
                          f"must match [a-z0-9_-]+ (it names the output folder), got {name!r}")
    else:
        name = stem or ""
        if not NAME_RE.fullmatch(name):
            raise rd.fail(root, "name", f"the file name '{stem}' is not a valid design name",
                          "add name: with lowercase letters, digits, '_' or '-'")
    surface = _read_surface(rd, top["surface"])
    printer = _read_printer(rd, top.get("printer"), surface)
    views = _read_views(rd, top["views"], base_dir)
    repeat = None
    if "repeat" in top:
        rep = rd.mapping(top["repeat"], "repeat", "repeat")
        repeat = rd.pair(rep["unit"], "repeat.unit",
                         lambda n, p: rd.integer(n, p, 1, MAX_BARS))
        for i, (u, n, axis) in enumerate(zip(repeat, surface.bars, "xy", strict=True)):
            if n % u:
                raise rd.fail(rep["unit"].value[i], f"repeat.unit[{i}]",
                              f"{u} does not divide the grid's {n} bars along {axis}")
        tiles = (surface.bars[0] // repeat[0], surface.bars[1] // repeat[1])
        for i, v in enumerate(views):
            if v.resolution and (v.resolution[0] % tiles[0] or v.resolution[1] % tiles[1]):
                raise rd.fail(None, f"views[{i}].resolution",
                              f"{list(v.resolution)} must be divisible by the {tiles[0]} x "
                              f"{tiles[1]} tiles of the repeat unit")
    optimize = _read_optimize(rd, top.get("optimize"))
    if not (isinstance(top.get("optimize"), yaml.MappingNode)
            and any(k.value == "time_limit_s" for k, _ in top["optimize"].value)):
        optimize = replace(optimize, time_limit_s=default_time_limit_s(
            surface.bars[0] * surface.bars[1]))
    outputs = OUTPUTS
    if "outputs" in top:
        seen: list[str] = []
        for i, n in enumerate(rd.sequence(top["outputs"], "outputs")):
            o = rd.choice(n, f"outputs[{i}]", OUTPUTS)
            if o in seen:
                raise rd.fail(n, f"outputs[{i}]", f"'{o}' is listed twice")
            seen.append(o)
        outputs = tuple(seen)
    base_color = rd.color(top["base_color"], "base_color") if "base_color" in top else "#ffffff"
    render = RenderSpec()
    if "render" in top:
        r = rd.mapping(top["render"], "render", "render")
        render = RenderSpec(
            supersample=rd.integer(r["supersample"], "render.supersample", 1, 8)
            if "supersample" in r else 2,
            metrics_supersample=rd.integer(r["metrics_supersample"],
                                           "render.metrics_supersample", 1, 16)
            if "metrics_supersample" in r else 4,
        )
    min_psnr = None
    if "quality" in top:
        q = rd.mapping(top["quality"], "quality", "quality")
        if "min_psnr" in q:
            min_psnr = rd.number(q["min_psnr"], "quality.min_psnr")
    validate: dict[str, Any] = {}
    if "validate" in top:
        vm = rd.mapping(top["validate"], "validate", "validate")
        for key, vnode in vm.items():
            p = f"validate.{key}"
            if key in ("photo", "sweep"):
                validate[key] = rd.boolean(vnode, p)
            elif key == "timeout_s":
                validate[key] = rd.positive(vnode, p)
            else:
                validate[key] = rd.choice(vnode, p, POV_GEOMETRIES)
    return Spec(file=rd.file, name=name, surface=surface, views=views, printer=printer,
                repeat=repeat, optimize=optimize, outputs=outputs, base_color=base_color,
                render=render, min_psnr=min_psnr, validate=dict(sorted(validate.items())),
                locs=dict(rd.locs))


def _read_surface(rd: NodeReader, node: yaml.Node) -> Surface:
    m = rd.mapping(node, "surface", "surface")
    size = rd.pair(m["size_mm"], "surface.size_mm", rd.positive)
    bars = rd.pair(m["bars"], "surface.bars", lambda n, p: rd.integer(n, p, 1, MAX_BARS))
    h_min, h_max = rd.pair(m["height_mm"], "surface.height_mm", rd.number)
    if h_min <= 0:
        raise rd.fail(m["height_mm"].value[0], "surface.height_mm[0]",
                      f"h_min must be > 0 (every bar must exist), got {fmt_num(h_min)}")
    if h_min >= h_max:
        raise rd.fail(m["height_mm"], "surface.height_mm",
                      f"h_min must be < h_max, got [{fmt_num(h_min)}, {fmt_num(h_max)}]")
    base = rd.positive(m["base_mm"], "surface.base_mm")
    wx, wy = size[0] / bars[0], size[1] / bars[1]
    if abs(wx - wy) > 1e-9 * max(wx, wy):
        raise rd.fail(m["bars"], "surface.bars",
                      f"bars must be square: size_x/nx = {fmt_num(wx)} mm "
                      f"but size_y/ny = {fmt_num(wy)} mm",
                      f"try bars: [{bars[0]}, {round(size[1] / wx)}]"
                      if abs(size[1] / wx - round(size[1] / wx)) < 1e-9 else None)
    return Surface(size_mm=size, bars=bars, height_mm=(h_min, h_max), base_mm=base)


def _read_printer(rd: NodeReader, node: yaml.Node | None, surface: Surface) -> Printer:
    if node is None:
        printer = Printer()
        m: dict[str, yaml.Node] = {}
    else:
        m = rd.mapping(node, "printer", "printer")
        dpi = rd.positive(m["dpi"], "printer.dpi") if "dpi" in m else 300.0
        palette = None
        if "palette" in m:
            nodes = rd.sequence(m["palette"], "printer.palette")
            if not nodes:
                raise rd.fail(m["palette"], "printer.palette", "must list at least one colour")
            cols: list[str] = []
            for i, n in enumerate(nodes):
                c = rd.color(n, f"printer.palette[{i}]")
                if c in cols:
                    raise rd.fail(n, f"printer.palette[{i}]", f"colour {c} is listed twice")
                cols.append(c)
            palette = tuple(cols)
        layer = None
        if "layer_mm" in m:
            layer = rd.positive(m["layer_mm"], "printer.layer_mm")
            if layer > surface.height_mm[1]:
                raise rd.fail(m["layer_mm"], "printer.layer_mm",
                              f"layer {fmt_num(layer)} mm is taller than h_max "
                              f"{fmt_num(surface.height_mm[1])} mm")
        printer = Printer(dpi=dpi, palette=palette, layer_mm=layer)
    w = surface.size_mm[0] / surface.bars[0]
    if w < printer.min_feature_mm * (1 - 1e-9):
        at = m.get("dpi")
        raise rd.fail(at, "printer.dpi" if at is not None else "surface.bars",
                      f"bar width {fmt_num(w)} mm is narrower than the printer's smallest feature "
                      f"25.4/{fmt_num(printer.dpi)} = {printer.min_feature_mm:.4g} mm",
                      "use fewer bars or a larger size_mm")
    return printer


def _read_views(rd: NodeReader, node: yaml.Node, base_dir: Path) -> tuple[ViewSpec, ...]:
    nodes = rd.sequence(node, "views")
    if not nodes:
        raise rd.fail(node, "views", "needs at least one view")
    views: list[ViewSpec] = []
    names: dict[str, int] = {}
    for i, vn in enumerate(nodes):
        p = f"views[{i}]"
        m = rd.mapping(vn, p, "views[]")
        rd.locs.setdefault(p, (vn.start_mark.line + 1, vn.start_mark.column + 1))
        name = f"view-{i}"
        if "name" in m:
            name = rd.string(m["name"], f"{p}.name")
            if not NAME_RE.fullmatch(name):
                raise rd.fail(m["name"], f"{p}.name",
                              f"must match [a-z0-9_-]+ (it names files), got {name!r}")
        if name in names:
            raise rd.fail(m.get("name", vn), f"{p}.name",
                          f"duplicate view name '{name}' (also views[{names[name]}])")
        names[name] = i
        az = rd.number(m["azimuth"], f"{p}.azimuth") % 360.0
        az = 0.0 if az >= 360.0 else az + 0.0
        el = rd.number(m["elevation"], f"{p}.elevation")
        if not 0 < el <= 90:
            raise rd.fail(m["elevation"], f"{p}.elevation",
                          f"must be in (0, 90] degrees above the plate, got {fmt_num(el)}")
        if ("image" in m) == ("color" in m):
            raise rd.fail(vn, p, "needs exactly one of image: or color:")
        image = image_text = color = None
        if "image" in m:
            image_text = rd.string(m["image"], f"{p}.image")
            image = _resolve_image(rd, m["image"], f"{p}.image", image_text, base_dir)
        else:
            color = rd.color(m["color"], f"{p}.color")
        weight = rd.positive(m["weight"], f"{p}.weight") if "weight" in m else 1.0
        res = None
        if "resolution" in m:
            res = rd.pair(m["resolution"], f"{p}.resolution",
                          lambda n, q: rd.integer(n, q, 1, MAX_RESOLUTION))
        mp = rd.number(m["min_psnr"], f"{p}.min_psnr") if "min_psnr" in m else None
        views.append(ViewSpec(name=name, azimuth=az, elevation=el, image=image,
                          image_text=image_text, color=color, weight=weight, resolution=res,
                          min_psnr=mp))
    return tuple(views)


def _resolve_image(rd: NodeReader, node: yaml.Node, path: str, text: str, base_dir: Path) -> Path:
    if not text.strip() or "\0" in text:
        raise rd.fail(node, path, f"not a file path: {text!r}")
    f = Path(text) if Path(text).is_absolute() else base_dir / text
    try:
        ok = f.is_file()
    except OSError as e:
        raise rd.fail(node, path, f"cannot access image {text!r}: {e.strerror}") from None
    if not ok:
        what = "is a directory, not an image" if f.is_dir() else "image file not found"
        raise rd.fail(node, path, f"{what}: {text!r} (resolved to {f})",
                      "paths are relative to the spec file")
    return f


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
            opts[key] = rd.positive(vnode, p)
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


# ----------------------------------------------------------------------------- to the optimiser


def to_problem(spec: Spec, targets: tuple) -> tuple:
    """(Problem, OptimizeConfig) for the optimiser from a spec and its loaded targets.

    ``OptimizeConfig.options`` holds the spec's extra ``optimize:`` keys plus
    ``supersample`` (render.supersample) and ``base_color`` (sRGB triple).
    """
    from ..problem import OptimizeConfig, Problem

    pal = spec.printer.palette
    problem = Problem(
        grid=spec.grid,
        h_min=spec.surface.height_mm[0],
        h_max=spec.surface.height_mm[1],
        views=tuple(targets),
        palette=np.array([hex_to_rgb(c) for c in pal], np.float64) if pal else None,
        repeat=spec.repeat,
        min_feature_mm=spec.printer.min_feature_mm,
        layer_mm=spec.printer.layer_mm,
    )
    options = dict(spec.optimize.options)
    options["supersample"] = spec.render.supersample
    options["base_color"] = hex_to_rgb(spec.base_color)
    cfg = OptimizeConfig(seed=spec.optimize.seed, effort=spec.optimize.effort,
                         time_limit_s=spec.optimize.time_limit_s, options=options)
    return problem, cfg
