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
from ..model.names import HEX_RE as HEX_RE  # the colour rule (model/names.py)

_FLOAT12 = re.compile(r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?")

#: YAML nodes of one document, at most: a spec has a few hundred; the cap bounds the memory
#: of composing any text the size cap lets through (about 1 KB per node)
MAX_NODES = 100_000
#: nesting depth of collections, at most (a spec nests 3 deep; deeper is a mistake or an attack)
MAX_DEPTH = 32

T = TypeVar("T")


class _Bounded(yaml.SafeLoader):
    """SafeLoader that stops composing beyond MAX_NODES nodes or MAX_DEPTH levels, at a mark."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self.nodes = 0
        self.depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        event = self.peek_event()
        if not isinstance(event, yaml.AliasEvent):
            self.nodes += 1
            if self.nodes > MAX_NODES:
                raise _TooBig(f"more than {MAX_NODES} YAML values", event.start_mark,
                              "a spec is a short text; check that this is the right file")
        if self.depth >= MAX_DEPTH and isinstance(event, yaml.CollectionStartEvent):
            raise _TooBig(f"YAML nested more than {MAX_DEPTH} levels deep", event.start_mark,
                          "a spec nests a few levels; check the brackets")
        self.depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1


class _TooBig(Exception):
    def __init__(self, message: str, mark: Any, hint: str) -> None:
        super().__init__(message)
        self.message, self.mark, self.hint = message, mark, hint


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
                            f"must be a mapping (key: value lines), got {node_kind(node)}",
                            "write key: value pairs, indented under the key, or {key: value}")
        allowed = self.sections[section]
        out: dict[str, yaml.Node] = {}
        for knode, vnode in node.value:
            key = knode.value if isinstance(knode, yaml.ScalarNode) else None
            kpath = join_path(path, str(key))
            if not isinstance(key, str) or key not in allowed:
                shown = str(key) if len(str(key)) <= 40 else str(key)[:40] + "..."
                close = difflib.get_close_matches(shown, allowed, n=1, cutoff=0.6)
                hint = f"did you mean '{close[0]}'?" if close else (
                    "allowed keys: " + ", ".join(allowed))
                if not isinstance(key, str):
                    hint = "a key is a plain word; " + hint
                raise self.fail(knode, join_path(path, shown), f"unknown key '{shown}'", hint)
            if key in out:
                raise self.fail(knode, kpath, "duplicate key", "remove one of them")
            out[key] = vnode
            self.locs[kpath] = (vnode.start_mark.line + 1, vnode.start_mark.column + 1)
        for key in self.required.get(section, ()):
            if key not in out:
                raise self.fail(node, join_path(path, key), "missing required key",
                                f"add {key}: (see docs/spec-reference.md)")
        return out

    def scalar(self, node: yaml.Node, path: str) -> Any:
        if not isinstance(node, yaml.ScalarNode):
            raise self.fail(node, path, f"must be a single value, got {node_kind(node)}",
                            "write one value, not a list or a mapping")
        try:
            return self.loader.construct_object(node, deep=True)
        except (yaml.YAMLError, ValueError, OverflowError) as e:
            raise self.fail(node, path, f"cannot read value: {e}",
                            "quote it to make it text, or write a plain number") from None

    def number(self, node: yaml.Node, path: str) -> float:
        v = self.scalar(node, path)
        if isinstance(v, str) and node.style is None and _FLOAT12.fullmatch(v):
            v = float(v)  # YAML 1.2 floats such as 1e-3, which YAML 1.1 reads as text
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(node, path, f"must be a number, got {show_value(v)}",
                            "write a plain number such as 1.5, without quotes or units")
        try:
            f = float(v)
        except OverflowError:
            f = math.inf
        if not math.isfinite(f):
            raise self.fail(node, path, f"must be a finite number, got {show_value(v)[:40]}",
                            "write an ordinary number")
        return f

    def positive(self, node: yaml.Node, path: str) -> float:
        v = self.number(node, path)
        if v <= 0:
            raise self.fail(node, path, f"must be > 0, got {fmt_num(v)}", "write a positive number")
        return v

    def integer(self, node: yaml.Node, path: str, lo: int, hi: int) -> int:
        v = self.scalar(node, path)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(node, path, f"must be an integer, got {show_value(v)[:40]}",
                            "write a whole number such as 8")
        if not lo <= v <= hi:
            shown = str(v) if abs(v) < 10**30 else f"{'-' if v < 0 else ''}a {len(str(abs(v)))}-digit number"
            raise self.fail(node, path, f"must be in [{lo}, {hi}], got {shown}",
                            f"use a value from {lo} to {hi}")
        return v

    def boolean(self, node: yaml.Node, path: str) -> bool:
        v = self.scalar(node, path)
        if not isinstance(v, bool):
            raise self.fail(node, path, f"must be true or false, got {show_value(v)}",
                            "write true or false")
        return v

    def string(self, node: yaml.Node, path: str) -> str:
        v = self.scalar(node, path)
        if not isinstance(v, str):
            raise self.fail(node, path, f"must be a string, got {show_value(v)}",
                            "quote it, e.g. \"text\"")
        return v

    def choice(self, node: yaml.Node, path: str, choices: tuple[str, ...]) -> str:
        v = self.scalar(node, path)
        if not isinstance(v, str) or v not in choices:
            close = difflib.get_close_matches(str(v), choices, n=1, cutoff=0.6)
            hint = f"did you mean '{close[0]}'?" if close else f"write one of them, e.g. {choices[0]}"
            raise self.fail(node, path, f"must be one of {', '.join(choices)}; got {show_value(v)}",
                            hint)
        return v

    def color(self, node: yaml.Node, path: str) -> str:
        v = self.scalar(node, path)
        if v is None:
            raise self.fail(node, path, "missing colour",
                            "quote it, e.g. \"#ff0000\": an unquoted # starts a YAML comment")
        if not isinstance(v, str) or not HEX_RE.fullmatch(v):
            raise self.fail(node, path, f"must be a hex colour \"#rrggbb\", got {show_value(v)}",
                            "write a quoted colour such as \"#ff8800\"")
        h = v[1:].lower()
        return "#" + (h if len(h) == 6 else "".join(ch * 2 for ch in h))

    def sequence(self, node: yaml.Node, path: str, n: int | None = None) -> list[yaml.Node]:
        if not isinstance(node, yaml.SequenceNode):
            what = f"a list of {n}" if n else "a list"
            raise self.fail(node, path, f"must be {what}, got {node_kind(node)}",
                            "write [a, b]" if n == 2 else "write [a, b, ...] or one '- item' per line")
        if n is not None and len(node.value) != n:
            raise self.fail(node, path, f"must be a list of {n} values, got {len(node.value)}",
                            "write [a, b]" if n == 2 else None)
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
    text = str(getattr(node, "value", ""))
    return f"'{text[:40]}...'" if len(text) > 40 else f"'{text}'"


def show_value(v: Any) -> str:
    """A read value as YAML users write it (null, true, 'text', 1.5)."""
    if v is None:
        return "nothing (null)"
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, str):
        return repr(v) if len(v) <= 40 else repr(v[:40]) + "..."
    text = f"{v}" if not isinstance(v, int) or abs(v) < 10**30 else f"a {len(str(abs(v)))}-digit number"
    return text if len(text) <= 60 else text[:60] + "..."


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
        loader = _Bounded(text)
    except yaml.reader.ReaderError as e:
        raise _reader_error(e, text, file) from None
    try:
        try:
            root = loader.get_single_node()
        except yaml.reader.ReaderError as e:
            raise _reader_error(e, text, file) from None
        except _TooBig as e:
            raise SpecError(e.message, file=file, line=e.mark.line + 1,
                            column=e.mark.column + 1, hint=e.hint) from None
        except yaml.MarkedYAMLError as e:
            mark = e.problem_mark or e.context_mark
            msg = f"YAML syntax error: {e.problem or e.context}"
            hashed = flow_comment(text)
            if hashed is not None:  # the likeliest cause: an unquoted colour in {...} or [...]
                raise SpecError(msg, file=file, line=hashed[0], column=hashed[1],
                                hint="' #' starts a YAML comment, which cuts this {...} or [...] short: "
                                     "quote the colour, e.g. color: \"#ff0000\"") from None
            raise SpecError(msg, file=file, line=mark.line + 1 if mark else 1,
                            column=mark.column + 1 if mark else 1,
                            hint=_syntax_hint(e.problem or e.context or "")) from None
        except yaml.YAMLError as e:
            raise SpecError(f"YAML error: {e}", file=file, line=1, column=1) from None
        if root is None:
            raise SpecError(empty, file=file, line=1, column=1,
                            hint="start from specs/paper-bw.yaml")
        return read(NodeReader(file, loader, sections, required), root)
    finally:
        loader.dispose()


def flow_comment(text: str) -> tuple[int, int] | None:
    """(line, column), 1-based, of the first ``#`` that starts a comment inside a flow
    collection (``{...}`` or ``[...]`` left open on its line), or None.  Quotes are skipped."""
    for i, line in enumerate(text.splitlines()):
        depth, quote = 0, ""
        for j, ch in enumerate(line):
            if quote:
                quote = "" if ch == quote else quote
            elif ch in "'\"" and (j == 0 or line[j - 1] in " ,[{:"):
                quote = ch
            elif ch in "{[":
                depth += 1
            elif ch in "}]":
                depth = max(0, depth - 1)
            elif ch == "#" and (j == 0 or line[j - 1] in " \t"):
                if depth:
                    return i + 1, j + 1
                break
    return None


def _syntax_hint(problem: str) -> str | None:
    """A suggestion for PyYAML's commonest complaints."""
    if "tab" in problem:
        return "indent with spaces, not tabs"
    if "mapping values are not allowed" in problem:
        return "put a space after ':' and quote values that contain ': '"
    if "expected ',' or ']'" in problem or "expected ',' or '}'" in problem:
        return "close the bracket, or quote a value that contains a bracket"
    if "could not find expected ':'" in problem:
        return "write key: value, one per line"
    if "found undefined alias" in problem or "found character" in problem:
        return "quote the value ('*' and '&' start YAML aliases and anchors, '@' and '`' are reserved)"
    if "while scanning a quoted scalar" in problem or "found unexpected end of stream" in problem:
        return "close the quote"
    return "check the indentation and brackets near here"


def _reader_error(e: yaml.reader.ReaderError, text: str, file: str) -> SpecError:
    before = text[: e.position]
    line = before.count("\n") + 1
    col = e.position - (before.rfind("\n") + 1) + 1
    ch = f"U+{e.character:04X}" if isinstance(e.character, int) else repr(e.character)
    return SpecError(f"character {ch} is not allowed in YAML", file=file,
                     line=line, column=col, hint="remove control characters")
