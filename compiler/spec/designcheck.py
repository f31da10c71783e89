"""design.json as ``compiler info`` reads it: bounded reading, validation against
``design_schema.json`` and the shapes a schema cannot state, and the summary lines.

Every mistake in the file is a SpecError naming the file and the key path
(``views[0].name``), so a design.json that parses but is wrong (a number where a list was, no
``name``, text heights, JSON nested a thousand deep) is exit status 2, never a traceback.
The validator implements the part of JSON Schema the schema uses (see its description);
arrays of numbers take a fast path, so a 1024 x 1024 design validates in seconds.
"""

from __future__ import annotations

import json
import math
import os
import re
from functools import cache
from pathlib import Path
from typing import Any

from ..errors import SpecError
from .safe_open import FileRefused, open_regular

SCHEMA = Path(__file__).with_name("design_schema.json")
#: design.json is read only up to this many bytes unless ``info --max-mb`` says otherwise
#: (parsed JSON takes about 6 times its text: 256 MB is a 2048 x 2048 design)
MAX_DESIGN_BYTES = 256 << 20
#: the figures info shows per view, when metrics.json has them (older builds: exact, pov)
PSNR_KEYS = ("psnr_exact", "psnr_ideal", "psnr_cone", "psnr_persp", "psnr_lit", "psnr_pov")
_TYPES: dict[str, tuple[type, ...]] = {
    "object": (dict,), "array": (list,), "string": (str,), "boolean": (bool,),
    "null": (type(None),), "integer": (int,), "number": (int, float),
}


@cache
def schema() -> dict[str, Any]:
    """The design.json schema (compiler/spec/design_schema.json)."""
    return json.loads(SCHEMA.read_text(encoding="utf-8"))


def read_design(folder: str | Path, max_bytes: int = MAX_DESIGN_BYTES) -> dict[str, Any]:
    """``folder/design.json`` parsed and validated; SpecError for any mistake."""
    f = Path(folder) / "design.json"
    file = str(f)
    if not Path(folder).is_dir():
        raise SpecError("not a folder", file=str(folder),
                        hint="name a build folder such as out/paper-bw")
    try:
        with open_regular(f) as fh:  # a FIFO or device is refused, never waited on
            raw = fh.read(max_bytes + 1)
    except FileRefused as e:
        raise SpecError(e.message.removeprefix(f"{file} "), file=file,
                        hint="info reads the design.json a build wrote; rebuild it") from None
    except FileNotFoundError:
        raise SpecError("not a compiled design folder: no design.json", file=str(folder),
                        hint="build it first: python -m compiler build SPEC --out DIR") from None
    except OSError as e:
        raise SpecError(f"cannot read: {e.strerror}", file=file, hint="check the permissions") from None
    if len(raw) > max_bytes:
        raise SpecError(f"larger than {max_bytes} bytes", file=file,
                        hint="raise the cap with info --max-mb if the machine has the memory")
    try:
        text = raw.decode("utf-8")
        data = json.loads(text, parse_constant=_no_constant)
    except UnicodeDecodeError as e:
        raise SpecError(f"not UTF-8 (byte offset {e.start})", file=file,
                        hint="design.json is written by build; rebuild it") from None
    except json.JSONDecodeError as e:
        raise SpecError(f"not JSON: {e.msg}", file=file, line=e.lineno, column=e.colno,
                        hint="design.json is written by build; rebuild it") from None
    except (RecursionError, ValueError) as e:
        what = "JSON nested too deeply" if isinstance(e, RecursionError) else f"not JSON: {e}"
        raise SpecError(what, file=file, hint="design.json is written by build; rebuild it") from None
    validate(data, schema(), file)
    check_shapes(data, file)
    return data


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not a JSON number")


def validate(value: Any, sch: dict[str, Any], file: str, path: str = "") -> None:
    """Raise SpecError(file, key path) where ``value`` breaks ``sch`` (the subset in use)."""
    if "anyOf" in sch:
        errors = []
        for alt in sch["anyOf"]:
            try:
                validate(value, alt, file, path)
                return
            except SpecError as e:
                errors.append(e.message)
        _fail(file, path, "; or ".join(errors))
    if "const" in sch and value != sch["const"]:
        _fail(file, path, f"must be {json.dumps(sch['const'])}, got {_show(value)}")
    if "enum" in sch and value not in sch["enum"]:
        _fail(file, path, f"must be one of {', '.join(map(str, sch['enum']))}, got {_show(value)}")
    if "type" in sch:
        _check_type(value, sch["type"], file, path)
    if isinstance(value, str):
        _check_string(value, sch, file, path)
    elif isinstance(value, int | float) and not isinstance(value, bool):
        _check_number(value, sch, file, path)
    elif isinstance(value, list):
        _check_array(value, sch, file, path)
    elif isinstance(value, dict):
        _check_object(value, sch, file, path)


def _check_type(value: Any, kind: str, file: str, path: str) -> None:
    ok = isinstance(value, _TYPES[kind]) and not (isinstance(value, bool) and kind in ("integer", "number"))
    if not ok:
        _fail(file, path, f"must be {'an' if kind[0] in 'aeiou' else 'a'} {kind}, got {_show(value)}")


def _check_string(value: str, sch: dict[str, Any], file: str, path: str) -> None:
    if len(value) > sch.get("maxLength", math.inf):
        _fail(file, path, f"must have at most {sch['maxLength']} characters, got {len(value)}")
    if len(value) < sch.get("minLength", 0):
        _fail(file, path, f"must have at least {sch['minLength']} characters")
    if "pattern" in sch and not re.search(sch["pattern"], value):
        _fail(file, path, f"must match {sch['pattern']}, got {_show(value)}")


def _check_number(value: float, sch: dict[str, Any], file: str, path: str) -> None:
    try:
        finite = math.isfinite(value)
    except OverflowError:  # an integer beyond float range
        finite = False
    if not finite:
        _fail(file, path, f"must be a finite number, got {_show(value)}")
    if value < sch.get("minimum", -math.inf) or value > sch.get("maximum", math.inf):
        _fail(file, path, f"must be in [{sch.get('minimum', '-inf')}, {sch.get('maximum', 'inf')}], "
              f"got {value:g}")
    if "exclusiveMinimum" in sch and not value > sch["exclusiveMinimum"]:
        _fail(file, path, f"must be > {sch['exclusiveMinimum']}, got {value:g}")


def _check_array(value: list, sch: dict[str, Any], file: str, path: str) -> None:
    n = len(value)
    if n < sch.get("minItems", 0) or n > sch.get("maxItems", math.inf):
        want = (f"{sch['minItems']}" if sch.get("minItems") == sch.get("maxItems")
                else f"{sch.get('minItems', 0)} to {sch.get('maxItems', 'any number of')}")
        _fail(file, path, f"must have {want} items, got {n}")
    items = sch.get("items")
    if items is None:
        return
    if items.get("type") in ("number", "integer") and len(items) <= 4:
        _numbers(value, items, file, path)
        return
    for i, v in enumerate(value):
        validate(v, items, file, f"{path}[{i}]")


def _numbers(value: list, sch: dict[str, Any], file: str, path: str) -> None:
    """Fast path: a flat list of numbers against a number schema (type, bounds)."""
    ints = sch["type"] == "integer"
    for i, v in enumerate(value):
        t = type(v)
        if t is not int and (ints or t is not float):
            validate(v, sch, file, f"{path}[{i}]")  # the precise message
    if value:
        for v in (min(value), max(value)):
            validate(v, sch, file, f"{path}[{value.index(v)}]")


def _check_object(value: dict, sch: dict[str, Any], file: str, path: str) -> None:
    for key in sch.get("required", ()):
        if key not in value:
            _fail(file, _join(path, key), "missing")
    props = sch.get("properties", {})
    extra = sch.get("additionalProperties", True)
    for key, v in value.items():
        if key in props:
            validate(v, props[key], file, _join(path, key))
        elif extra is False:
            _fail(file, _join(path, key), "unknown key")
        elif isinstance(extra, dict):
            validate(v, extra, file, _join(path, key))


def check_shapes(d: dict[str, Any], file: str) -> None:
    """What the schema cannot state: grid shapes, segment bars inside it, unique views."""
    nx, ny = d["bars"]
    for key in ("heights_mm", "colors", "palette_index"):
        rows = d.get(key)
        if rows is None:
            continue
        if len(rows) != ny:
            _fail(file, key, f"has {len(rows)} rows, expected {ny} (bars[1])")
        for r, row in enumerate(rows):
            if len(row) != nx:
                _fail(file, f"{key}[{r}]", f"has {len(row)} values, expected {nx} (bars[0])")
    if d.get("palette_index") is not None:
        pal = d.get("palette") or []
        top = max((max(row) for row in d["palette_index"] if row), default=-1)
        if top >= len(pal):
            _fail(file, "palette_index", f"index {top} but the palette has {len(pal)} colours")
    for i, s in enumerate(d["segments"]):
        r, c = s["bar"]
        if r >= ny or c >= nx:
            _fail(file, f"segments[{i}].bar", f"bar [{r}, {c}] is outside the {nx} x {ny} grid")
        if not s["z_mm"][0] < s["z_mm"][1]:
            _fail(file, f"segments[{i}].z_mm", "must be [z0, z1] with z0 < z1")
    names = [v["name"] for v in d["views"]]
    for i, n in enumerate(names):
        if n in names[:i]:
            _fail(file, f"views[{i}].name", f"duplicate view name '{n}'")


def summary(d: dict[str, Any], folder: str | Path) -> list[str]:
    """The lines ``info`` prints for a validated design."""
    nx, ny = d["bars"]
    sx, sy = d["size_mm"]
    lines = [f"{d['name']}: {nx}x{ny} bars of {d['bar_width_mm']:g} mm on a {sx:g} x {sy:g} mm "
             f"plate, base {d['base_mm']:g} mm"]
    rows = [row for row in d["heights_mm"] if row]
    if rows:
        lo, hi = min(min(r) for r in rows), max(max(r) for r in rows)
        lines.append(f"  heights {lo:.3f} .. {hi:.3f} mm above the base")
    pal = d.get("palette")
    lines.append(f"  colours: {'palette ' + ' '.join(pal) if pal else 'full colour'}; "
                 f"{len(d['segments'])} side segments; seed {d['seed']}")
    per_view = (d.get("metrics") or {}).get("views") or {}
    for v in d["views"]:
        m = per_view.get(v["name"]) or {}
        extra = "".join(f", {k} {m[k]:.2f} dB" for k in PSNR_KEYS
                        if isinstance(m.get(k), int | float) and not isinstance(m.get(k), bool))
        lines.append(f"  view {v['name']}: azimuth {v['azimuth']:g}, elevation "
                     f"{v['elevation']:g}{extra}")
    lines.append(f"  files: {' '.join(list_files(folder))}")
    return lines


def list_files(folder: str | Path, limit: int = 10_000) -> list[str]:
    """Files under ``folder`` (relative, sorted; symlinked folders are not followed)."""
    out: list[str] = []
    for root, dirs, files in os.walk(folder):
        dirs.sort()
        out += [os.path.relpath(os.path.join(root, f), folder) for f in files]
        if len(out) > limit:
            return [*sorted(out)[:limit], "..."]
    return sorted(out)


def _join(path: str, key: str) -> str:
    shown = key if len(key) <= 40 else key[:40] + "..."
    return f"{path}.{shown}" if path else shown


def _show(v: Any) -> str:
    text = json.dumps(v) if not isinstance(v, dict | list) else ("an object" if isinstance(v, dict)
                                                                  else "a list")
    return text if len(text) <= 40 else text[:40] + "..."


def _fail(file: str, path: str, message: str) -> None:
    raise SpecError(message, file=file, key_path=path or None,
                    hint="design.json is written by build; rebuild it")
