"""Typed, located reads from a ``yaml.compose`` node tree (the spec language's YAML layer).

``read_document`` composes YAML text into nodes and hands them to a ``NodeReader``, whose
every failure is a ``SpecError`` naming the file, the key path (``views[0].elevation``),
the line and the column.  Which keys each mapping allows is the caller's table
(``compiler.spec.SECTIONS``); nothing here knows the spec language itself.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Callable
from typing import Any, TypeVar

import yaml

from ..errors import SpecError

_FLOAT12 = re.compile(r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?")
HEX_RE = re.compile(r"#([0-9a-fA-F]{6}|[0-9a-fA-F]{3})")

T = TypeVar("T")


class NodeReader:
    """Typed reads from a composed YAML node tree, every failure a located SpecError."""

    def __init__(self, file: str, loader: yaml.SafeLoader, sections: dict[str, tuple[str, ...]],
                 required: dict[str, tuple[str, ...]]) -> None:
        self.file = file
        self.loader = loader
        self.sections = sections
        self.required = required
        self.locs: dict[str, tuple[int, int]] = {}

    def fail(self, node: yaml.Node | None, path: str, message: str,
             hint: str | None = None) -> SpecError:
        line, col = self.locs.get(path, (None, None))
        if node is not None:
            line, col = node.start_mark.line + 1, node.start_mark.column + 1
        return SpecError(message, file=self.file, key_path=path or None, line=line, column=col,
                         hint=hint)

    def mapping(self, node: yaml.Node, path: str, section: str) -> dict[str, yaml.Node]:
        """Keys -> value nodes of ``sections[section]``; unknown, duplicate and missing keys
        (``required[section]``) are errors."""
        if not isinstance(node, yaml.MappingNode):
            raise self.fail(node, path,
                            f"must be a mapping (key: value lines), got {node_kind(node)}")
        allowed = self.sections[section]
        out: dict[str, yaml.Node] = {}
        for knode, vnode in node.value:
            key = knode.value if isinstance(knode, yaml.ScalarNode) else None
            kpath = join_path(path, str(key))
            if not isinstance(key, str) or key not in allowed:
                close = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.6)
                hint = f"did you mean '{close[0]}'?" if close else (
                    "allowed keys: " + ", ".join(allowed))
                raise self.fail(knode, kpath, f"unknown key '{key}'", hint)
            if key in out:
                raise self.fail(knode, kpath, "duplicate key")
            out[key] = vnode
            self.locs[kpath] = (vnode.start_mark.line + 1, vnode.start_mark.column + 1)
        for key in self.required.get(section, ()):
            if key not in out:
                raise self.fail(node, join_path(path, key), "missing required key")
        return out

    def scalar(self, node: yaml.Node, path: str) -> Any:
        if not isinstance(node, yaml.ScalarNode):
            raise self.fail(node, path, f"must be a single value, got {node_kind(node)}")
        try:
            return self.loader.construct_object(node, deep=True)
        except (yaml.YAMLError, ValueError, OverflowError) as e:
            raise self.fail(node, path, f"cannot read value: {e}") from None

    def number(self, node: yaml.Node, path: str) -> float:
        v = self.scalar(node, path)
        if isinstance(v, str) and node.style is None and _FLOAT12.fullmatch(v):
            v = float(v)  # YAML 1.2 floats such as 1e-3, which YAML 1.1 reads as text
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(node, path, f"must be a number, got {show_value(v)}")
        if not math.isfinite(v):
            raise self.fail(node, path, f"must be a finite number, got {v}")
        return float(v)

    def positive(self, node: yaml.Node, path: str) -> float:
        v = self.number(node, path)
        if v <= 0:
            raise self.fail(node, path, f"must be > 0, got {fmt_num(v)}")
        return v

    def integer(self, node: yaml.Node, path: str, lo: int, hi: int) -> int:
        v = self.scalar(node, path)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(node, path, f"must be an integer, got {show_value(v)}")
        if not lo <= v <= hi:
            raise self.fail(node, path, f"must be in [{lo}, {hi}], got {v}")
        return v

    def boolean(self, node: yaml.Node, path: str) -> bool:
        v = self.scalar(node, path)
        if not isinstance(v, bool):
            raise self.fail(node, path, f"must be true or false, got {show_value(v)}")
        return v

    def string(self, node: yaml.Node, path: str) -> str:
        v = self.scalar(node, path)
        if not isinstance(v, str):
            raise self.fail(node, path, f"must be a string, got {show_value(v)}")
        return v

    def choice(self, node: yaml.Node, path: str, choices: tuple[str, ...]) -> str:
        v = self.scalar(node, path)
        if not isinstance(v, str) or v not in choices:
            close = difflib.get_close_matches(str(v), choices, n=1, cutoff=0.6)
            hint = f"did you mean '{close[0]}'?" if close else None
            raise self.fail(node, path, f"must be one of {', '.join(choices)}; got {show_value(v)}",
                            hint)
        return v

    def color(self, node: yaml.Node, path: str) -> str:
        v = self.scalar(node, path)
        if v is None:
            raise self.fail(node, path, "missing colour",
                            "quote it, e.g. \"#ff0000\": an unquoted # starts a YAML comment")
        if not isinstance(v, str) or not HEX_RE.fullmatch(v):
            raise self.fail(node, path, f"must be a hex colour \"#rrggbb\", got {show_value(v)}")
        h = v[1:].lower()
        return "#" + (h if len(h) == 6 else "".join(ch * 2 for ch in h))

    def sequence(self, node: yaml.Node, path: str, n: int | None = None) -> list[yaml.Node]:
        if not isinstance(node, yaml.SequenceNode):
            what = f"a list of {n}" if n else "a list"
            raise self.fail(node, path, f"must be {what}, got {node_kind(node)}")
        if n is not None and len(node.value) != n:
            raise self.fail(node, path, f"must be a list of {n} values, got {len(node.value)}")
        return list(node.value)

    def pair(self, node: yaml.Node, path: str, read: Any) -> tuple[Any, Any]:
        a, b = self.sequence(node, path, 2)
        return read(a, f"{path}[0]"), read(b, f"{path}[1]")


def join_path(path: str, key: str) -> str:
    """Key path of ``key`` inside ``path`` ("" is the top level)."""
    return f"{path}.{key}" if path else key


def node_kind(node: yaml.Node | None) -> str:
    """What a node is, for messages: a mapping, a list or the quoted scalar text."""
    if isinstance(node, yaml.MappingNode):
        return "a mapping"
    if isinstance(node, yaml.SequenceNode):
        return "a list"
    return f"'{getattr(node, 'value', '')}'"


def show_value(v: Any) -> str:
    """A read value as YAML users write it (null, true, 'text', 1.5)."""
    if v is None:
        return "nothing (null)"
    if isinstance(v, bool):
        return str(v).lower()
    return repr(v) if isinstance(v, str) else f"{v}"


def fmt_num(v: float) -> str:
    """A number in messages, %g style."""
    return f"{v:g}"


def read_document(text: str, file: str, read: Callable[[NodeReader, yaml.Node], T], *,
                  sections: dict[str, tuple[str, ...]], required: dict[str, tuple[str, ...]],
                  empty: str) -> T:
    """Compose one YAML document and return ``read(reader, root)``.

    YAML errors (bad characters, syntax, nesting too deep) and an empty document
    (message ``empty``) are located SpecErrors; ``read``'s own SpecErrors pass through.
    """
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
            raise SpecError(empty, file=file)
        try:
            return read(NodeReader(file, loader, sections, required), root)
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
