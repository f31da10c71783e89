"""The trust boundary: what the command line allows a spec (issue 25, item 6).

A spec may come from someone else (a pull request), so it may only *lower* what the person
running the compiler allows: its ``limits:`` may not exceed the command line's (the defaults
of ``records.Limits``, or a ``--limits FILE`` of limit keys), and ``allow_outside: true`` is
refused unless the command line says ``--allow-outside``.  The command line sets `GRANT` once
for every spec it loads (``compiler/__main__.py``); a library caller that trusts its specs
sets it with `granted`.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterator
from dataclasses import dataclass

import yaml

from ..errors import SpecError
from .keys import LIMIT_RANGES
from .records import Limits
from .safe_open import FileRefused, read_text
from .yamlnodes import NodeReader, read_document

#: a --limits file is read only up to this many bytes
LIMITS_FILE_BYTES = 64 << 10


@dataclass(frozen=True)
class Grant:
    """What the command line allows every spec it loads.

    allow_outside : bool, files outside a spec's folder may be read (``--allow-outside``).
    limits_file : str or None, a YAML / JSON file of ``limits:`` keys that raise (or lower)
        the defaults for every spec (``--limits FILE``).
    """

    allow_outside: bool = False
    limits_file: str | None = None


#: the grant of the specs loaded in this context (the command line's, or the strict default)
GRANT: contextvars.ContextVar[Grant] = contextvars.ContextVar("grant", default=Grant())  # noqa: B039 (frozen)


@contextlib.contextmanager
def granted(allow_outside: bool = False, limits_file: str | None = None) -> Iterator[Grant]:
    """Load specs within this block as if the command line gave these flags."""
    grant = Grant(allow_outside, None if limits_file is None else str(limits_file))
    token = GRANT.set(grant)
    try:
        yield grant
    finally:
        GRANT.reset(token)


def allowed_limits() -> Limits:
    """The ceilings of every ``limits:`` key: Limits' defaults, or those of the grant's
    ``--limits FILE`` (its keys recorded as given: they shape the build, e.g. the border pass)."""
    file = GRANT.get().limits_file
    if file is None:
        return Limits()
    try:
        text = read_text(file, LIMITS_FILE_BYTES)
    except FileRefused as e:
        raise SpecError(e.message, file=file, key_path="--limits",
                        hint="name a small YAML file of limit keys, e.g. ray_cells: 4194304") from None
    except FileNotFoundError:
        raise SpecError("limits file not found", file=file, key_path="--limits",
                        hint="check the path given to --limits") from None
    except UnicodeDecodeError:
        raise SpecError("limits file is not UTF-8 text", file=file, key_path="--limits",
                        hint="write it as YAML or JSON") from None
    except OSError as e:
        raise SpecError(f"cannot read limits file: {e.strerror}", file=file, key_path="--limits",
                        hint="check the file's permissions") from None
    return read_document(text, file, _read_limits_file, sections={"": tuple(LIMIT_RANGES)}, required={},
                         empty="empty limits file: expected limit keys such as ray_cells: 4194304")


def _read_limits_file(rd: NodeReader, root: yaml.Node) -> Limits:
    m = rd.mapping(root, "", "")
    values = {k: rd.integer(v, k, *LIMIT_RANGES[k]) for k, v in m.items()}
    return Limits(**values, given=tuple(sorted(values)))


def lowered(rd: NodeReader, m: dict[str, yaml.Node]) -> Limits:
    """A spec's ``limits:`` mapping (key -> node) within the command line's ceilings: each key
    at most what the command line allows, the others the command line's."""
    ceiling = allowed_limits()
    values = {}
    for k, node in m.items():
        v = rd.integer(node, f"limits.{k}", *LIMIT_RANGES[k])
        top = ceiling.max_workers if k == "workers" else getattr(ceiling, k)
        if v > top:
            raise rd.fail(node, f"limits.{k}", f"{v} is more than the command line allows ({top}): a spec "
                          "may only lower its limits", f"lower it, or raise it for this run with --limits FILE "
                          f"(a YAML file with {k}: {v})")
        values[k] = v
    given = tuple(sorted(set(values) | set(ceiling.given)))
    base = {k: getattr(ceiling, k) for k in ceiling.given}
    return Limits(**{**base, **values}, given=given)


def outside_allowed(rd: NodeReader, node: yaml.Node | None) -> tuple[bool, bool]:
    """(the spec's ``allow_outside``, whether files outside its folder may be read): a spec's
    ``true`` needs the command line's ``--allow-outside``; its ``false`` lowers it."""
    flag = GRANT.get().allow_outside
    if node is None:
        return False, flag
    asked = rd.boolean(node, "allow_outside")
    if asked and not flag:
        raise rd.fail(node, "allow_outside", "a spec cannot allow itself to read files outside its folder",
                      "pass --allow-outside on the command line if you trust this spec, or move the files "
                      "beside it")
    return asked, flag and asked
