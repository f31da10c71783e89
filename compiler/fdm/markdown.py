"""A user's text (filament names, brands, types) as inert Markdown: the one escaping function
of card.md and print.md.

A filament list is the user's file, or someone else's downloaded one: its names can hold
HTML (``<script>``, ``<img src=...>``), Markdown that loads or links something remote
(``![x](http://...)``), a ``|`` that breaks a table row, terminal escapes (ESC[2J), direction
overrides (U+202E) and NULs.  `escape` turns any string into one line of Markdown text that
every renderer (CommonMark, GitHub, a terminal pager) shows as the characters it holds:

- what a terminal or a bidi algorithm would act on (everything ``str.isprintable`` rejects:
  C0/C1 controls, DEL, U+2028, bidi controls, zero-width characters) is written as a visible
  Python escape (``\\x1b``, ``\\u202e``), by the same `compiler.errors.printable` that every
  terminal message goes through;
- ``<``, ``>`` and ``&`` become HTML entities (no tag, no entity of the user's survives);
- the other characters Markdown reads inline (``\\ ` * _ { } [ ] ( ) ! | ~ : #``) are
  backslash-escaped (CommonMark: a backslash before ASCII punctuation is that character;
  ``:`` so that no ``http://`` becomes an autolink, ``|`` so that a table cell stays one);
- a leading ``+ - = .`` or ``1.`` / ``1)`` (a list, heading or rule at a line's start) is
  escaped too.
"""

from __future__ import annotations

import re

from ..errors import printable

_ENTITIES = {"&": "&amp;", "<": "&lt;", ">": "&gt;"}
_INLINE = re.compile(r"([\\`*_{}\[\]()!|~:#])|([&<>])")
_LEADING = re.compile(r"^(\s*)([+\-=.]|\d+[.)])")


def escape(text: object) -> str:
    """``text`` (any object, ``str()``-ed) as one line of inert Markdown inline text.

    Examples
    --------
    >>> escape("Red | <b>PLA</b>")
    'Red \\\\| &lt;b&gt;PLA&lt;/b&gt;'
    >>> escape("\\x1b[2J")
    '\\\\\\\\x1b\\\\[2J\\\\]'
    """
    s = printable(str(text))

    def one(m: re.Match[str]) -> str:
        return "\\" + m.group(1) if m.group(1) is not None else _ENTITIES[m.group(2)]

    s = _INLINE.sub(one, s)
    lead = _LEADING.match(s)
    if lead:
        s = s[:lead.end() - 1] + "\\" + s[lead.end() - 1:]
    return s
