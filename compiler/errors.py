"""The one error type for user mistakes; ``__main__`` turns it into exit status 2."""

from __future__ import annotations


class SpecError(Exception):
    """A user mistake in a spec or its inputs.

    Rendered as ``file:line:col: key.path: message`` (parts that are unknown are left out).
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
        return text


class BuildError(Exception):
    """A build that failed for a reason other than bad input (exit status 1)."""
