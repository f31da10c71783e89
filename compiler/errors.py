"""The one error type for user mistakes; ``__main__`` turns it into exit status 2.

``printable`` escapes what a terminal would act on (C0/C1 control characters, DEL, bidi
overrides such as U+202E, zero-width characters): every message the program prints goes
through it, so a file name or an unknown key cannot clear the screen or reverse the text.
"""

from __future__ import annotations


def printable(text: str) -> str:
    """``text`` with every non-printable character escaped (``\\x1b``, ``\\u202e``, ``\\n``).

    Spaces stay; everything ``str.isprintable`` rejects (control, format, separator, surrogate
    and unassigned characters) is written as a Python escape, so the result is one line.
    """
    if text.isprintable():
        return text
    out = []
    for ch in text:
        if ch.isprintable() or ch == " ":
            out.append(ch)
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ch == "\r":
            out.append("\\r")
        elif ord(ch) < 0x100:
            out.append(f"\\x{ord(ch):02x}")
        elif ord(ch) < 0x10000:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(f"\\U{ord(ch):08x}")
    return "".join(out)


class SpecError(Exception):
    """A user mistake in a spec or its inputs.

    Rendered as ``file:line:col: key.path: message (hint)`` on one line, with terminal control
    characters escaped (parts that are unknown are left out).
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        key_path: str | None = None,
        line: int | None = None,
        column: int | None = None,
        hint: str | None = None,
    ) -> None:
        self.message = message
        self.file = file
        self.key_path = key_path
        self.line = line
        self.column = column
        self.hint = hint
        super().__init__(str(self))

    def __str__(self) -> str:
        loc = self.file or "<spec>"
        if self.line is not None:
            loc += f":{self.line}"
            if self.column is not None:
                loc += f":{self.column}"
        text = f"{loc}: "
        if self.key_path:
            text += f"{self.key_path}: "
        text += self.message
        if self.hint:
            text += f" ({self.hint})"
        return printable(text)


class BuildError(Exception):
    """A build that failed for a reason other than bad input (exit status 1)."""


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived: the build stops, removes its temporary folder and the
    program exits with 128 + the signal number (130, 143)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum

    @property
    def status(self) -> int:
        """The exit status, 128 + the signal number."""
        return 128 + self.signum


#: signals received so far (``on_signal`` appends); stages check it after they return, so an
#: interrupt a library turned into another exception (a C extension's import fails with
#: "ImportError: initialization failed" when Ctrl-C lands in it) is still an interrupt
_RECEIVED: list[int] = []


def on_signal(signum: int, frame: object) -> None:
    """Signal handler for SIGINT and SIGTERM: record it and raise Interrupted."""
    _RECEIVED.append(signum)
    raise Interrupted(signum)


def interrupted() -> Interrupted | None:
    """Interrupted for the last signal received by ``on_signal``, or None."""
    return Interrupted(_RECEIVED[-1]) if _RECEIVED else None


def reset_interrupts() -> None:
    """Forget the signals received (a new command starts)."""
    _RECEIVED.clear()
