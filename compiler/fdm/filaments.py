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

import csv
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
    data = _read(p, file)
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


def _read(p: Path, file: str) -> bytes:
    """The file's bytes (at most MAX_BYTES), never blocking on a FIFO or device."""
    from ..model.safe_open import FileRefused, read_bytes

    try:
        return read_bytes(p, MAX_BYTES)
    except FileNotFoundError:
        raise SpecError("filament file not found", file=file,
                        hint="paths are relative to the spec file") from None
    except FileRefused as e:
        if e.reason == "too_large":
            raise SpecError(f"filament file is larger than {MAX_BYTES} bytes", file=file, line=1,
                            column=1, hint="a filament list is a short text file") from None
        if p.is_dir():
            raise SpecError("is a directory, expected a .csv or .json filament list",
                            file=file) from None
        raise SpecError(e.message, file=file, hint="name a .csv or .json filament list "
                        "that is a regular file") from None
    except OSError as e:
        raise SpecError(f"cannot read filament file: {e.strerror}", file=file) from None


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


class _Strict(csv.Dialect):
    """RFC 4180 CSV as HueForge writes it, read strictly (a stray quote is an error)."""

    delimiter = ","
    quotechar = '"'
    doublequote = True
    skipinitialspace = True
    lineterminator = "\n"
    quoting = csv.QUOTE_MINIMAL
    strict = True


class _Lines:
    """The physical lines of a text (only \\n and \\r\\n end one, unlike str.splitlines,
    which also splits at U+2028 and friends), counting how many the CSV reader took."""

    def __init__(self, text: str) -> None:
        self.lines = re.split(r"(?<=\n)", text)
        if self.lines and self.lines[-1] == "":
            self.lines.pop()
        self.taken = 0

    def __iter__(self) -> _Lines:
        return self

    def __next__(self) -> str:
        if self.taken >= len(self.lines):
            raise StopIteration
        self.taken += 1
        return self.lines[self.taken - 1]


def _scan(raw: str, line: int) -> tuple[list[tuple[int, int]], tuple[int, int, str] | None]:
    """(line, column) where each field of one CSV record starts (its text, after spaces), and
    the first quoting problem as (line, column, "open" | "after"), for messages: the csv
    module reads the values but says nowhere where a field is."""
    starts: list[tuple[int, int]] = []
    col, i, n = 1, 0, len(raw)

    def step() -> None:
        nonlocal line, col, i
        line, col = (line + 1, 1) if raw[i] == "\n" else (line, col + 1)
        i += 1

    while True:
        while i < n and raw[i] == " ":
            step()
        starts.append((line, col))
        if i < n and raw[i] == '"':
            opened = (line, col)
            step()
            while True:
                if i >= n:
                    return starts, (*opened, "open")
                if raw[i] == '"' and raw[i + 1:i + 2] == '"':
                    step()
                elif raw[i] == '"':
                    step()
                    break
                step()
            if i < n and raw[i] not in ",\r\n":
                return starts, (line, col, "after")
        while i < n and raw[i] not in ",\n":
            step()
        if i >= n or raw[i] != ",":
            return starts, None
        step()


def _records(text: str, file: str) -> list[tuple[int, list[str], list[tuple[int, int]]]]:
    """(first line, fields, where each field starts) of every CSV record that is not blank."""
    src = _Lines(text)
    reader = csv.reader(src, dialect=_Strict)
    out = []
    while True:
        first = src.taken
        try:
            fields = next(reader)
        except StopIteration:
            return out
        except csv.Error as e:
            raw = "".join(src.lines[first:])
            _, problem = _scan(raw, first + 1)
            if problem is None:
                raise SpecError(f"not CSV: {e}", file=file, line=first + 1, column=1,
                                hint="save the list as plain CSV (comma-separated, "
                                     "fields with commas in double quotes)") from None
            line, col, what = problem
            if what == "open":
                raise SpecError("a quoted field is never closed", file=file, line=line,
                                column=col, hint="add the closing double quote") from None
            raise SpecError(f"a quoted field must end at its closing quote, found "
                            f"{raw_char(src.lines, line, col)!r}", file=file, line=line,
                            column=col, hint='write a quote inside a quoted field as "" and '
                                             "quote the whole field") from None
        if any(f.strip() for f in fields):
            starts, _ = _scan("".join(src.lines[first:src.taken]), first + 1)
            out.append((first + 1, fields, starts))


def raw_char(lines: list[str], line: int, col: int) -> str:
    """The character at 1-based (line, col) of the physical lines."""
    text = lines[line - 1] if 0 < line <= len(lines) else ""
    return text[col - 1:col] or "end of line"


def _header(header: tuple[int, list[str], list[tuple[int, int]]], file: str
            ) -> dict[int, tuple[str, str]]:
    """Column index -> (field, column name) of the known fields; duplicates refused."""
    _, names, starts = header
    cols: dict[int, tuple[str, str]] = {}
    seen: dict[str, int] = {}
    for k, name in enumerate(names):
        norm = re.sub(r"[\s_]", "", name).lower()
        if not norm:
            continue
        key = FIELDS.get(norm, norm)
        if key in seen:
            j = seen[key]
            same = "" if norm == re.sub(r"[\s_]", "", names[j]).lower() else \
                f", the same field as {names[j].strip()!r}"
            line, col = starts[k] if k < len(starts) else header[2][-1]
            raise SpecError(f"duplicate column {name.strip()!r}{same} (column {j + 1} is "
                            f"{names[j].strip()!r})", file=file, line=line, column=col,
                            key_path=name.strip(), hint="keep one of the two columns")
        seen[key] = k
        if norm in FIELDS:
            cols[k] = (key, name.strip())
    return cols


def _csv_rows(text: str, file: str) -> list[dict[str, _Cell | None]]:
    records = _records(text, file)
    if not records:
        raise SpecError("empty filament file", file=file, line=1, column=1,
                        hint="a header row (Brand, Name, Color, TD) and one filament per row")
    cols = _header(records[0], file)
    if "color" not in {v[0] for v in cols.values()}:
        raise SpecError("no colour column in the header row", file=file, line=records[0][0],
                        column=1, hint="name one column Color (hex #rrggbb), as HueForge does")
    width = len(records[0][1])
    rows = []
    for line, fields, starts in records[1:]:
        extra = [k for k in range(width, len(fields)) if fields[k].strip()]
        if extra:
            at = starts[extra[0]] if extra[0] < len(starts) else (line, 1)
            raise SpecError(f"row has {len(fields)} fields, the header {width}", file=file,
                            line=at[0], column=at[1],
                            hint="quote fields that hold commas, or add the column's name "
                                 "to the header")
        row: dict[str, _Cell | None] = {}
        for k, (key, name) in cols.items():
            if k < len(fields):
                at = starts[k] if k < len(starts) else (line, 1)
                row[key] = (fields[k].strip(), at[0], at[1], name)
            else:
                end = starts[-1] if starts else (line, 1)
                row[key] = ("", end[0], end[1], name)
        rows.append(row)
    return rows


def _json_rows(text: str, file: str) -> list[dict[str, _Cell | None]]:
    try:
        data = json.loads(text, object_pairs_hook=_unique_pairs)
    except _DuplicateKey as e:
        line, col, path = _json_duplicate(text, e.key)
        raise SpecError(f"duplicate key {e.key!r}", file=file, line=line, column=col,
                        key_path=path, hint="keep one of them") from None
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
            if key is not None and key in row:
                kl, kc = where.get(f"{ip}.{k}@key", (line, col))
                raise SpecError(f"duplicate: {k!r} is the same field as {row[key][3].split('.')[-1]!r}",
                                file=file, key_path=f"{ip}.{k}", line=kl, column=kc,
                                hint="keep one of them")
            if key is not None:
                vl, vc = where.get(f"{ip}.{k}", (line, col))
                row[key] = (v, vl, vc, f"{ip}.{k}")
        if not row:
            raise SpecError("a filament without a colour", file=file, key_path=ip, line=line,
                            column=col, hint="add \"Color\": \"#rrggbb\"")
        row["_at"] = (None, line, col, ip)
        rows.append(row)
    return rows


class _DuplicateKey(Exception):
    def __init__(self, key: str) -> None:
        super().__init__(key)
        self.key = key


def _unique_pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """json's object_pairs_hook: an object, refusing a key given twice."""
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise _DuplicateKey(k)
        out[k] = v
    return out


def _json_duplicate(text: str, key: str) -> tuple[int, int, str | None]:
    """(line, column, key path) of the second ``key`` of an object, as far as YAML finds it."""
    import yaml

    try:
        root = yaml.compose(text.replace("\t", " "), Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return 1, 1, None

    def walk(node: Any, path: str) -> tuple[int, int, str] | None:
        found = None
        if isinstance(node, yaml.MappingNode):
            seen: set[str] = set()
            for k, v in node.value:
                sub = f"{path}.{k.value}" if path else str(k.value)
                if k.value == key and key in seen:
                    return k.start_mark.line + 1, k.start_mark.column + 1, sub
                seen.add(k.value)
                found = found or walk(v, sub)
        elif isinstance(node, yaml.SequenceNode):
            for i, v in enumerate(node.value):
                found = found or walk(v, f"{path}[{i}]")
        return found

    return (walk(root, "") if root is not None else None) or (1, 1, None)


def _json_positions(text: str) -> dict[str, tuple[int, int]]:
    """Key path -> (line, column) of each value of a JSON text, and ``path@key`` -> where
    its key is (composed as YAML, with tabs read as spaces); empty when YAML cannot compose
    it."""
    import yaml

    try:
        root = yaml.compose(text.replace("\t", " "), Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return {}
    out: dict[str, tuple[int, int]] = {}

    def walk(node: Any, path: str) -> None:
        out.setdefault(path, (node.start_mark.line + 1, node.start_mark.column + 1))
        if isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                sub = f"{path}.{k.value}" if path else str(k.value)
                at = (k.start_mark.line + 1, k.start_mark.column + 1)
                out.setdefault(f"{sub}@key", at)
                walk(v, sub)
        elif isinstance(node, yaml.SequenceNode):
            for i, v in enumerate(node.value):
                walk(v, f"{path}[{i}]")

    if root is not None:
        walk(root, "")
    return out
