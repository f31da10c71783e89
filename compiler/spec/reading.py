"""The spec language: YAML text -> a validated, frozen ``Spec`` (../shared/spec.md).

Every value is read from the ``yaml.compose`` node tree, so every error names the file,
the key path (``views[0].elevation``), the line and the column.  Validation is by hand
(one small typed reader per value, ``yamlnodes.NodeReader``), which keeps each message a
sentence we chose and tested.  The key tables are in ``keys.py``, the records in
``records.py``, ``printer:`` in ``printer.py``, file resolution in ``files.py`` and the
resource checks in ``resources.py``.
Nothing here touches the output folder; image *contents* are read by ``images.py``.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml

from ..errors import SpecError
from ..model.outputs import collisions, make_problem
from ..model.viewing import DEFAULT_CONE_DEG, DEFAULT_DISTANCE_MM, FIGURES, LIGHTS, Viewing, is_infinite
from .files import resolve_image
from .keys import (
    DEFAULT_TIME_LIMIT_S,
    EFFORTS,
    FLOOR_GATES,
    MAX_BARS,
    MAX_CONE_DEG,
    MAX_LENGTH_MM,
    MAX_RESOLUTION,
    MAX_TILE_TUNING,
    MAX_VIEWS,
    NAME_RE,
    OPTION_BOOLS,
    OPTION_CHOICES,
    OUTPUTS,
    POV_GEOMETRIES,
    REQUIRED,
    SCHEDULER_RE,
    SECTIONS,
    SHAPES,
    SPEC_BYTES_CEILING,
    TILE_TUNING,
    default_time_limit_s,
)
from .printer import read_length, read_printer
from .records import Limits, OptimizeSpec, RenderSpec, Spec, Surface, ViewSpec, check_workers
from .resources import check_rays
from .safe_open import FileRefused, open_regular
from .shapes import check_shape
from .trust import allowed_limits, lowered, outside_allowed
from .yamlnodes import NodeReader, fmt_num, read_document


def load_spec(path: str | Path) -> Spec:
    """Read and validate a spec file.  Raises SpecError for every user mistake."""
    file = str(path)
    p = Path(path)
    problem = make_problem(file)
    if problem:
        raise SpecError(f"the spec's path has {problem}, which make cannot read in a depfile",
                        file=file, hint="rename the file or its folder")
    try:
        # a FIFO, device or socket is refused before anything is read (never waited on)
        with open_regular(p) as f:
            data = f.read(SPEC_BYTES_CEILING + 1)  # never more than the ceiling
    except FileRefused as e:
        if not p.is_dir():
            raise SpecError(e.message, file=file, hint="name the spec's YAML file") from None
        raise SpecError("is a directory, expected a .yaml spec file", file=file,
                        hint="name the spec file itself, e.g. specs/*.yaml") from None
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
    top = allowed_limits().spec_bytes  # a spec's own limits.spec_bytes can only lower it
    if size > top:
        raise SpecError(f"spec file has {size} bytes, more than limits.spec_bytes = {top}", file=file,
                        line=1, column=1, hint="a spec is a short YAML text; if this one must be this long, "
                                               "raise it with --limits FILE (spec_bytes: N)")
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
    allow_outside, outside = outside_allowed(rd, top.get("allow_outside"))
    name = _read_name(rd, top, root, stem, limits)
    surface = _read_surface(rd, top["surface"])
    if surface.bars[0] * surface.bars[1] > limits.bars:
        raise rd.fail(None, "surface.bars",
                      f"{surface.bars[0]} x {surface.bars[1]} = {surface.bars[0] * surface.bars[1]} "
                      f"bars, more than limits.bars = {limits.bars}",
                      "use fewer bars, or raise limits.bars (about 1 KB of memory per bar)")
    printer = read_printer(rd, top.get("printer"), surface, base_dir,
                            outside)
    views = _read_views(rd, top["views"], base_dir, limits,
                        outside)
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
    check_rays(spec)
    check_workers(spec)
    check_shape(spec)
    return spec


def _read_limits(rd: NodeReader, node: yaml.Node | None) -> Limits:
    """``limits:``: integers in LIMIT_RANGES, each at most the command line's (trust.py);
    omitted keys keep the command line's limits."""
    if node is None:
        return allowed_limits()
    return lowered(rd, rd.mapping(node, "limits", "limits"))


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


def _read_surface(rd: NodeReader, node: yaml.Node) -> Surface:
    m = rd.mapping(node, "surface", "surface")
    size = rd.pair(m["size_mm"], "surface.size_mm", lambda n, p: read_length(rd, n, p))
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
        read_length(rd, m["height_mm"].value[1], "surface.height_mm[1]")
    base = read_length(rd, m["base_mm"], "surface.base_mm")
    shape = rd.choice(m["shape"], "surface.shape", SHAPES) if "shape" in m else "bars"
    wx, wy = size[0] / bars[0], size[1] / bars[1]
    if abs(wx - wy) > 1e-9 * max(wx, wy):
        a, b = fmt_pair(wx, wy)
        ny = round(size[1] / wx)
        raise rd.fail(m["bars"], "surface.bars",
                      f"bars must be square: size_x/nx = {a} mm but size_y/ny = {b} mm",
                      f"try bars: [{bars[0]}, {ny}]" if ny >= 1 and abs(size[1] / wx - ny) < 1e-9
                      else "make size_mm[0] / bars[0] equal size_mm[1] / bars[1]")
    return Surface(size_mm=size, bars=bars, height_mm=(h_min, h_max), base_mm=base, shape=shape)


def fmt_pair(a: float, b: float) -> tuple[str, str]:
    """Two numbers that differ, with as many digits as it takes to show that they do."""
    for digits in range(6, 18):
        x, y = f"{a:.{digits}g}", f"{b:.{digits}g}"
        if x != y:
            return x, y
    return repr(a), repr(b)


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
        image = resolve_image(rd, m["image"], f"{p}.image", image_text, base_dir, allow_outside)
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
            opts[key] = read_length(rd, vnode, p)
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
