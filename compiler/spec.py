"""The spec language: YAML text -> a validated, frozen ``Spec`` (../shared/spec.md).

Every value is read from the ``yaml.compose`` node tree, so every error names the file,
the key path (``views[0].elevation``), the line and the column.  Validation is by hand
(one small reader per type), which keeps each message a sentence we chose and tested.
Nothing here touches the output folder; image *contents* are read by ``images.py``.
"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .errors import SpecError
from .geometry import Grid

NAME_RE = re.compile(r"[a-z0-9_-]+")
_FLOAT12 = re.compile(r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?")
HEX_RE = re.compile(r"#([0-9a-fA-F]{6}|[0-9a-fA-F]{3})")
EFFORTS = ("draft", "normal", "best")
OUTPUTS = ("scad", "step", "3mf", "stl", "obj", "pov")
#: optimize: keys passed through to OptimizeConfig.options, with their allowed values
OPTION_CHOICES: dict[str, tuple[str, ...]] = {
    "solver": ("lbfgs", "adam"),
    "heaviside": ("tanh", "erfc", "circle", "circle-distance", "log"),
    "init": ("flat", "wall-x", "wall-y", "criss-cross", "random"),
}
OPTION_BOOLS = ("coarse_to_fine", "block_coordinate", "anneal", "segments")
MAX_BARS = 1024
MAX_RESOLUTION = 2048

TOP_KEYS = ("name", "surface", "printer", "views", "repeat", "optimize", "outputs",
            "base_color", "render", "quality", "validate")
SURFACE_KEYS = ("size_mm", "bars", "height_mm", "base_mm")
PRINTER_KEYS = ("dpi", "palette", "layer_mm")
VIEW_KEYS = ("name", "azimuth", "elevation", "image", "color", "weight", "resolution", "min_psnr")
REPEAT_KEYS = ("unit",)
OPTIMIZE_KEYS = ("seed", "effort", "time_limit_s", "k_mm", *OPTION_CHOICES, *OPTION_BOOLS)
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
class View:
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
    views: tuple[View, ...]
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

    def view_shape(self, v: View) -> tuple[int, int]:
        """(H, W) of a view's sample grid: ``resolution`` [W, H] or one pixel per bar."""
        if v.resolution is not None:
            return (v.resolution[1], v.resolution[0])
        return (self.surface.bars[1], self.surface.bars[0])

    def with_overrides(self, seed: int | None = None, effort: str | None = None) -> Spec:
        """The spec with command-line overrides of optimize.seed / optimize.effort."""
        opt = self.optimize
        if seed is not None:
            opt = replace(opt, seed=int(seed))
        if effort is not None:
            opt = replace(opt, effort=effort)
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


# ----------------------------------------------------------------------------- reading nodes


class _Reader:
    """Typed reads from a composed YAML node tree, every failure a located SpecError."""

    def __init__(self, file: str, loader: yaml.SafeLoader) -> None:
        self.file = file
        self.loader = loader
        self.locs: dict[str, tuple[int, int]] = {}

    def fail(self, node: yaml.Node | None, path: str, message: str,
             hint: str | None = None) -> SpecError:
        line, col = self.locs.get(path, (None, None))
        if node is not None:
            line, col = node.start_mark.line + 1, node.start_mark.column + 1
        return SpecError(message, file=self.file, key_path=path or None, line=line, column=col,
                         hint=hint)

    def mapping(self, node: yaml.Node, path: str, section: str) -> dict[str, yaml.Node]:
        """Keys -> value nodes; unknown, duplicate and missing keys are errors."""
        if not isinstance(node, yaml.MappingNode):
            raise self.fail(node, path, f"must be a mapping (key: value lines), got {_kind(node)}")
        allowed = SECTIONS[section]
        out: dict[str, yaml.Node] = {}
        for knode, vnode in node.value:
            key = knode.value if isinstance(knode, yaml.ScalarNode) else None
            kpath = _join(path, str(key))
            if not isinstance(key, str) or key not in allowed:
                close = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.6)
                hint = f"did you mean '{close[0]}'?" if close else (
                    "allowed keys: " + ", ".join(allowed))
                raise self.fail(knode, kpath, f"unknown key '{key}'", hint)
            if key in out:
                raise self.fail(knode, kpath, "duplicate key")
            out[key] = vnode
            self.locs[kpath] = (vnode.start_mark.line + 1, vnode.start_mark.column + 1)
        for key in REQUIRED.get(section, ()):
            if key not in out:
                raise self.fail(node, _join(path, key), "missing required key")
        return out

    def scalar(self, node: yaml.Node, path: str) -> Any:
        if not isinstance(node, yaml.ScalarNode):
            raise self.fail(node, path, f"must be a single value, got {_kind(node)}")
        try:
            return self.loader.construct_object(node, deep=True)
        except (yaml.YAMLError, ValueError, OverflowError) as e:
            raise self.fail(node, path, f"cannot read value: {e}") from None

    def number(self, node: yaml.Node, path: str) -> float:
        v = self.scalar(node, path)
        if isinstance(v, str) and node.style is None and _FLOAT12.fullmatch(v):
            v = float(v)  # YAML 1.2 floats such as 1e-3, which YAML 1.1 reads as text
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(node, path, f"must be a number, got {_show(v)}")
        if not math.isfinite(v):
            raise self.fail(node, path, f"must be a finite number, got {v}")
        return float(v)

    def positive(self, node: yaml.Node, path: str) -> float:
        v = self.number(node, path)
        if v <= 0:
            raise self.fail(node, path, f"must be > 0, got {_g(v)}")
        return v

    def integer(self, node: yaml.Node, path: str, lo: int, hi: int) -> int:
        v = self.scalar(node, path)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(node, path, f"must be an integer, got {_show(v)}")
        if not lo <= v <= hi:
            raise self.fail(node, path, f"must be in [{lo}, {hi}], got {v}")
        return v

    def boolean(self, node: yaml.Node, path: str) -> bool:
        v = self.scalar(node, path)
        if not isinstance(v, bool):
            raise self.fail(node, path, f"must be true or false, got {_show(v)}")
        return v

    def string(self, node: yaml.Node, path: str) -> str:
        v = self.scalar(node, path)
        if not isinstance(v, str):
            raise self.fail(node, path, f"must be a string, got {_show(v)}")
        return v

    def choice(self, node: yaml.Node, path: str, choices: tuple[str, ...]) -> str:
        v = self.scalar(node, path)
        if not isinstance(v, str) or v not in choices:
            close = difflib.get_close_matches(str(v), choices, n=1, cutoff=0.6)
            hint = f"did you mean '{close[0]}'?" if close else None
            raise self.fail(node, path, f"must be one of {', '.join(choices)}; got {_show(v)}",
                            hint)
        return v

    def color(self, node: yaml.Node, path: str) -> str:
        v = self.scalar(node, path)
        if v is None:
            raise self.fail(node, path, "missing colour",
                            "quote it, e.g. \"#ff0000\": an unquoted # starts a YAML comment")
        if not isinstance(v, str) or not HEX_RE.fullmatch(v):
            raise self.fail(node, path, f"must be a hex colour \"#rrggbb\", got {_show(v)}")
        h = v[1:].lower()
        return "#" + (h if len(h) == 6 else "".join(ch * 2 for ch in h))

    def sequence(self, node: yaml.Node, path: str, n: int | None = None) -> list[yaml.Node]:
        if not isinstance(node, yaml.SequenceNode):
            what = f"a list of {n}" if n else "a list"
            raise self.fail(node, path, f"must be {what}, got {_kind(node)}")
        if n is not None and len(node.value) != n:
            raise self.fail(node, path, f"must be a list of {n} values, got {len(node.value)}")
        return list(node.value)

    def pair(self, node: yaml.Node, path: str, read: Any) -> tuple[Any, Any]:
        a, b = self.sequence(node, path, 2)
        return read(a, f"{path}[0]"), read(b, f"{path}[1]")


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _kind(node: yaml.Node | None) -> str:
    if isinstance(node, yaml.MappingNode):
        return "a mapping"
    if isinstance(node, yaml.SequenceNode):
        return "a list"
    return f"'{getattr(node, 'value', '')}'"


def _show(v: Any) -> str:
    if v is None:
        return "nothing (null)"
    if isinstance(v, bool):
        return str(v).lower()
    return repr(v) if isinstance(v, str) else f"{v}"


def _g(v: float) -> str:
    return f"{v:g}"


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
    try:
        loader = yaml.SafeLoader(text)
    except yaml.reader.ReaderError as e:
        raise _reader_error(e, text, file) from None
    try:
        try:
            root = loader.get_single_node()
        except yaml.reader.ReaderError as e:
            raise _reader_error(e, text, file) from None
        except yaml.MarkedYAMLError as e:
            mark = e.problem_mark or e.context_mark
            msg = f"YAML syntax error: {e.problem or e.context}"
            raise SpecError(msg, file=file, line=mark.line + 1 if mark else None,
                            column=mark.column + 1 if mark else None) from None
        except yaml.YAMLError as e:
            raise SpecError(f"YAML error: {e}", file=file) from None
        except RecursionError:
            raise SpecError("YAML nested too deeply", file=file) from None
        if root is None:
            raise SpecError("empty spec: expected keys surface: and views:", file=file)
        try:
            return _read_spec(_Reader(file, loader), root, base_dir, stem)
        except RecursionError:
            raise SpecError("YAML nested too deeply", file=file) from None
    finally:
        loader.dispose()


def _reader_error(e: yaml.reader.ReaderError, text: str, file: str) -> SpecError:
    before = text[: e.position]
    line = before.count("\n") + 1
    col = e.position - (before.rfind("\n") + 1) + 1
    ch = f"U+{e.character:04X}" if isinstance(e.character, int) else repr(e.character)
    return SpecError(f"character {ch} is not allowed in YAML", file=file,
                     line=line, column=col, hint="remove control characters")


def _read_spec(rd: _Reader, root: yaml.Node, base_dir: Path, stem: str | None) -> Spec:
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


def _read_surface(rd: _Reader, node: yaml.Node) -> Surface:
    m = rd.mapping(node, "surface", "surface")
    size = rd.pair(m["size_mm"], "surface.size_mm", rd.positive)
    bars = rd.pair(m["bars"], "surface.bars", lambda n, p: rd.integer(n, p, 1, MAX_BARS))
    h_min, h_max = rd.pair(m["height_mm"], "surface.height_mm", rd.number)
    if h_min <= 0:
        raise rd.fail(m["height_mm"].value[0], "surface.height_mm[0]",
                      f"h_min must be > 0 (every bar must exist), got {_g(h_min)}")
    if h_min >= h_max:
        raise rd.fail(m["height_mm"], "surface.height_mm",
                      f"h_min must be < h_max, got [{_g(h_min)}, {_g(h_max)}]")
    base = rd.positive(m["base_mm"], "surface.base_mm")
    wx, wy = size[0] / bars[0], size[1] / bars[1]
    if abs(wx - wy) > 1e-9 * max(wx, wy):
        raise rd.fail(m["bars"], "surface.bars",
                      f"bars must be square: size_x/nx = {_g(wx)} mm but size_y/ny = {_g(wy)} mm",
                      f"try bars: [{bars[0]}, {round(size[1] / wx)}]"
                      if abs(size[1] / wx - round(size[1] / wx)) < 1e-9 else None)
    return Surface(size_mm=size, bars=bars, height_mm=(h_min, h_max), base_mm=base)


def _read_printer(rd: _Reader, node: yaml.Node | None, surface: Surface) -> Printer:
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
                              f"layer {_g(layer)} mm is taller than h_max "
                              f"{_g(surface.height_mm[1])} mm")
        printer = Printer(dpi=dpi, palette=palette, layer_mm=layer)
    w = surface.size_mm[0] / surface.bars[0]
    if w < printer.min_feature_mm * (1 - 1e-9):
        at = m.get("dpi")
        raise rd.fail(at, "printer.dpi" if at is not None else "surface.bars",
                      f"bar width {_g(w)} mm is narrower than the printer's smallest feature "
                      f"25.4/{_g(printer.dpi)} = {printer.min_feature_mm:.4g} mm",
                      "use fewer bars or a larger size_mm")
    return printer


def _read_views(rd: _Reader, node: yaml.Node, base_dir: Path) -> tuple[View, ...]:
    nodes = rd.sequence(node, "views")
    if not nodes:
        raise rd.fail(node, "views", "needs at least one view")
    views: list[View] = []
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
                          f"must be in (0, 90] degrees above the plate, got {_g(el)}")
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
        views.append(View(name=name, azimuth=az, elevation=el, image=image,
                          image_text=image_text, color=color, weight=weight, resolution=res,
                          min_psnr=mp))
    return tuple(views)


def _resolve_image(rd: _Reader, node: yaml.Node, path: str, text: str, base_dir: Path) -> Path:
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


def _read_optimize(rd: _Reader, node: yaml.Node | None) -> OptimizeSpec:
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
    return OptimizeSpec(
        seed=rd.integer(m["seed"], "optimize.seed", 0, 2**32 - 1) if "seed" in m else 0,
        effort=rd.choice(m["effort"], "optimize.effort", EFFORTS) if "effort" in m else "normal",
        time_limit_s=rd.positive(m["time_limit_s"], "optimize.time_limit_s")
        if "time_limit_s" in m else 600.0,
        options=dict(sorted(opts.items())),
    )


# ----------------------------------------------------------------------------- to the optimiser


def hex_to_rgb(c: str) -> tuple[float, float, float]:
    """"#rrggbb" -> sRGB floats in [0, 1]."""
    return (int(c[1:3], 16) / 255.0, int(c[3:5], 16) / 255.0, int(c[5:7], 16) / 255.0)


def to_problem(spec: Spec, targets: tuple) -> tuple:
    """(Problem, OptimizeConfig) for the optimiser from a spec and its loaded targets.

    ``OptimizeConfig.options`` holds the spec's extra ``optimize:`` keys plus
    ``supersample`` (render.supersample) and ``base_color`` (sRGB triple).
    """
    from .problem import OptimizeConfig, Problem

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
