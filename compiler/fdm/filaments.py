"""The user's own filaments: HueForge / AutoForge style filament lists (CSV or JSON).

A CSV has a header row and one filament per row; a JSON file is a list of filament
objects or ``{"Filaments": [...]}`` (HueForge's library export).  Field names are matched
without regard to case or surrounding spaces:

* ``Color`` (also ``Colour``, ``Hex``, ``Hex Color``): "#rrggbb", required;
* ``Brand``, ``Name``, ``Type``: text, optional;
* ``TD`` (also ``Transmissivity``, ``Transmission Distance``): HueForge's transmission
  distance in mm, a number > 0, optional (needed by ``printer.translucency``);
* ``Owned``: true / false, optional: when a file has it, only owned filaments are used.

Other fields (``Uuid`` ...) are ignored.  Every mistake is a SpecError naming the file,
the line, the column and the field (``Filaments[2].Color``, or the CSV column's name).
Two filaments of one colour are one palette entry (the first wins).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import SpecError
from .materials import allowed, material_of

#: field name (lower case, no spaces) -> canonical field
FIELDS = {
    "color": "color", "colour": "color", "hex": "color", "hexcolor": "color",
    "hexcolour": "color", "colorhex": "color",
    "brand": "brand", "name": "name", "type": "type", "material": "type",
    "td": "td", "transmissivity": "td", "transmissiondistance": "td",
    "owned": "owned",
}
#: largest filament file read, bytes (a list of a few hundred filaments is ~50 KB)
MAX_BYTES = 4 << 20
HEX6 = re.compile(r"#?[0-9a-fA-F]{6}")
_TRUE = {"true", "yes", "1", "y", "x"}
_FALSE = {"false", "no", "0", "n", ""}


@dataclass(frozen=True)
class Filament:
    """One filament of a list.

    Attributes
    ----------
    color : "#rrggbb" (lower case).
    brand, name, type : str ("" when not given).
    td_mm : float or None, transmission distance in mm.
    owned : bool.
    line : int, where it is in the file (1-based).
    """

    color: str
    brand: str = ""
    name: str = ""
    type: str = ""
    td_mm: float | None = None
    owned: bool = True
    line: int = 0

    @property
    def label(self) -> str:
        """"Brand Name (Type)", as much of it as is known, else the colour."""
        text = " ".join(p for p in (self.brand, self.name) if p)
        if self.type:
            text = f"{text} ({self.type})" if text else self.type
        return text or self.color

    def to_dict(self) -> dict[str, Any]:
        """JSON-able record (design.json's ``spec.printer.filaments``)."""
        return {"color": self.color, "brand": self.brand, "name": self.name,
                "type": self.type, "td_mm": self.td_mm}


def read_filaments(path: str | Path, owned_only: bool = True) -> tuple[Filament, ...]:
    """The filaments of a CSV or JSON list, owned ones only when the file says which.

    Raises SpecError (file, line, column, field) for every mistake: unreadable file, no
    colour column, a bad colour or TD, no filament left.
    """
    p = Path(path)
    file = str(path)
    try:
        with open(p, "rb") as fh:
            data = fh.read(MAX_BYTES + 1)
    except FileNotFoundError:
        raise SpecError("filament file not found", file=file,
                        hint="paths are relative to the spec file") from None
    except IsADirectoryError:
        raise SpecError("is a directory, expected a .csv or .json filament list",
                        file=file) from None
    except OSError as e:
        raise SpecError(f"cannot read filament file: {e.strerror}", file=file) from None
    if len(data) > MAX_BYTES:
        raise SpecError(f"filament file is larger than {MAX_BYTES} bytes", file=file, line=1,
                        column=1, hint="a filament list is a short text file")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise SpecError(f"not UTF-8 text (byte offset {e.start})", file=file,
                        hint="save the list as UTF-8") from None
    is_json = p.suffix.lower() == ".json" or text.lstrip()[:1] in ("[", "{")
    rows = _json_rows(text, file) if is_json else _csv_rows(text, file)
    fils = [_filament(row, file) for row in rows]
    has_owned = any(row.get("owned") is not None for row in rows)
    if owned_only and has_owned:
        fils = [f for f in fils if f.owned]
        if not fils:
            raise SpecError("no filament is marked Owned", file=file, key_path="Owned",
                            line=1, column=1,
                            hint="set Owned to true for the filaments you have, or remove "
                                 "the Owned column")
    if not fils:
        raise SpecError("lists no filament", file=file, line=1, column=1,
                        hint="one filament per row: Brand, Name, Color (#rrggbb), TD")
    seen: dict[str, Filament] = {}
    for f in fils:
        seen.setdefault(f.color, f)
    return tuple(seen.values())


# a field read from a file: (value, line, column, key path)
_Cell = tuple[Any, int, int, str]


def _filament(row: dict[str, _Cell | None], file: str) -> Filament:
    first = next(c for k, c in row.items() if c is not None and k != "_at")

    def text(key: str) -> str:
        c = row.get(key)
        if c is None or c[0] is None:
            return ""
        if not isinstance(c[0], str | int | float) or isinstance(c[0], bool):
            raise _fail(c, file, "must be text")
        return str(c[0]).strip()

    c = row.get("color")
    if c is None:
        at = row.get("_at") or first
        raise SpecError("a filament without a colour", file=file, line=at[1], column=at[2],
                        key_path=at[3] if row.get("_at") else "Color",
                        hint="add its colour as \"#rrggbb\" in a Color field")
    if not isinstance(c[0], str) or not HEX6.fullmatch(c[0].strip()):
        raise _fail(c, file, f"must be a hex colour \"#rrggbb\", got {c[0]!r}",
                    "write the colour as #rrggbb, e.g. #ff8800")
    color = "#" + c[0].strip().lstrip("#").lower()
    td = None
    t = row.get("td")
    if t is not None and t[0] not in (None, ""):
        try:
            td = float(t[0]) if not isinstance(t[0], bool) else None
        except (TypeError, ValueError):
            td = None
        if td is None or not (td > 0 and td < 1e4):
            raise _fail(t, file, f"must be a transmission distance in mm (a number > 0), "
                        f"got {t[0]!r}", "HueForge TD values are about 0.5 to 10")
    owned = True
    o = row.get("owned")
    if o is not None:
        v = o[0]
        word = str(v).strip().lower() if not isinstance(v, bool) else ("true" if v else "false")
        if word not in _TRUE | _FALSE:
            raise _fail(o, file, f"must be true or false, got {v!r}", "write true or false")
        owned = word in _TRUE
    ty = row.get("type")
    if ty is not None and material_of(text("type")) is None:  # the slicer projects need it
        raise _fail(ty, file, f"unknown filament type {text('type')!r}",
                    f"use one of {allowed()} (PLA+, Silk PLA ... count as PLA)")
    return Filament(color=color, brand=text("brand"), name=text("name"), type=text("type"),
                    td_mm=td, owned=owned, line=c[1])


def _fail(cell: _Cell, file: str, message: str, hint: str | None = None) -> SpecError:
    return SpecError(message, file=file, line=cell[1], column=cell[2], key_path=cell[3],
                     hint=hint)


def _split_csv_line(line: str) -> list[tuple[str, int]]:
    """Fields of one CSV line with the 1-based column where each starts (RFC 4180 quotes)."""
    out: list[tuple[str, int]] = []
    i, n = 0, len(line)
    while True:
        start = i
        if i < n and line[i] == '"':
            i += 1
            buf = []
            while i < n:
                if line[i] == '"':
                    if i + 1 < n and line[i + 1] == '"':
                        buf.append('"')
                        i += 2
                        continue
                    i += 1
                    break
                buf.append(line[i])
                i += 1
            while i < n and line[i] != ",":
                buf.append(line[i])
                i += 1
            field = "".join(buf)
        else:
            j = line.find(",", i)
            j = n if j < 0 else j
            field = line[i:j]
            i = j
        out.append((field, start + 1))
        if i >= n:
            return out
        i += 1  # the comma


def _csv_rows(text: str, file: str) -> list[dict[str, _Cell | None]]:
    lines = text.splitlines()
    header_at = next((i for i, ln in enumerate(lines) if ln.strip()), None)
    if header_at is None:
        raise SpecError("empty filament file", file=file, line=1, column=1,
                        hint="a header row (Brand, Name, Color, TD) and one filament per row")
    header = _split_csv_line(lines[header_at])
    cols: dict[int, tuple[str, str]] = {}
    for k, (name, _col) in enumerate(header):
        key = FIELDS.get(re.sub(r"[\s_]", "", name).lower())
        if key is not None and key not in {v[0] for v in cols.values()}:
            cols[k] = (key, name.strip())
    if "color" not in {v[0] for v in cols.values()}:
        raise SpecError("no colour column in the header row", file=file, line=header_at + 1,
                        column=1, hint="name one column Color (hex #rrggbb), as HueForge does")
    rows = []
    for i in range(header_at + 1, len(lines)):
        if not lines[i].strip():
            continue
        fields = _split_csv_line(lines[i])
        row: dict[str, _Cell | None] = {}
        for k, (key, name) in cols.items():
            if k < len(fields):
                value, col = fields[k]
                row[key] = (value.strip(), i + 1, col + len(value) - len(value.lstrip()), name)
            else:
                row[key] = ("", i + 1, len(lines[i]) + 1, name)
        rows.append(row)
    return rows


def _json_rows(text: str, file: str) -> list[dict[str, _Cell | None]]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise SpecError(f"not JSON: {e.msg}", file=file, line=e.lineno, column=e.colno,
                        hint="check the brackets, commas and quotes near here") from None
    except RecursionError:
        raise SpecError("JSON nested too deeply", file=file, line=1, column=1) from None
    where = _json_positions(text)
    path = ""
    items = data
    if isinstance(data, dict):
        key = next((k for k in data if re.sub(r"\s", "", str(k)).lower() == "filaments"), None)
        if key is None:
            raise SpecError("expected a list of filaments or {\"Filaments\": [...]}", file=file,
                            line=1, column=1, hint="HueForge exports {\"Filaments\": [...]}")
        items, path = data[key], key
    if not isinstance(items, list):
        line, col = where.get(path, (1, 1))
        raise SpecError("must be a list of filaments", file=file, key_path=path or None,
                        line=line, column=col)
    rows = []
    for i, item in enumerate(items):
        ip = f"{path}[{i}]"
        line, col = where.get(ip, (1, 1))
        if not isinstance(item, dict):
            raise SpecError("a filament must be an object {\"Color\": \"#rrggbb\", ...}",
                            file=file, key_path=ip, line=line, column=col)
        row: dict[str, _Cell | None] = {}
        for k, v in item.items():
            key = FIELDS.get(re.sub(r"[\s_]", "", str(k)).lower())
            if key is not None and key not in row:
                vl, vc = where.get(f"{ip}.{k}", (line, col))
                row[key] = (v, vl, vc, f"{ip}.{k}")
        if not row:
            raise SpecError("a filament without a colour", file=file, key_path=ip, line=line,
                            column=col, hint="add \"Color\": \"#rrggbb\"")
        row["_at"] = (None, line, col, ip)
        rows.append(row)
    return rows


def _json_positions(text: str) -> dict[str, tuple[int, int]]:
    """Key path -> (line, column) of each value of a JSON text (composed as YAML, with tabs
    read as spaces); empty when YAML cannot compose it."""
    import yaml

    try:
        root = yaml.compose(text.replace("\t", " "), Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return {}
    out: dict[str, tuple[int, int]] = {}

    def walk(node: Any, path: str) -> None:
        out[path] = (node.start_mark.line + 1, node.start_mark.column + 1)
        if isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                walk(v, f"{path}.{k.value}" if path else str(k.value))
        elif isinstance(node, yaml.SequenceNode):
            for i, v in enumerate(node.value):
                walk(v, f"{path}[{i}]")

    if root is not None:
        walk(root, "")
    return out
