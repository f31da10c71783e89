"""Reading a user's file without ever blocking on it: the one way every input is opened.

A path in a spec or on the command line may name a FIFO (``open`` waits for a writer
forever), a character device (``/dev/zero`` never ends, ``/dev/tty`` waits for a key), a
socket or a folder.  `open_regular` refuses all of them up front: it stats the path, opens it
with ``O_NONBLOCK`` (so even a FIFO that appears between the stat and the open cannot block)
and fstats the descriptor it got, refusing anything but a regular file; `read_bytes` and
`read_text` also bound what they read.  Used for specs, images, filament lists and design.json.

Errors are `FileRefused` (not an OSError, so that a caller's ``except OSError`` meant for a
missing file cannot turn it into "not found"); callers turn it into their SpecError with the
key and line that named the file.  A missing or unreadable file raises the usual OSError.
"""

from __future__ import annotations

import io
import os
import stat
from pathlib import Path

#: what a non-regular file is called in messages, by its stat type
_KINDS = ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"),
          (stat.S_ISDIR, "a folder"))


class FileRefused(Exception):
    """A path that is not a regular file, or a file larger than the reader allows.

    Attributes
    ----------
    path : str, the path as given.
    reason : str, ``"not_regular"`` or ``"too_large"``.
    message : str, one line: what the path is and why it is refused (no hint; callers add
        theirs).
    """

    def __init__(self, path: str | os.PathLike, reason: str, message: str) -> None:
        self.path = os.fspath(path)
        self.reason = reason
        self.message = message
        super().__init__(message)


def kind_of(mode: int) -> str:
    """What a stat mode is, in words (``"a FIFO (named pipe)"``, ``"a regular file"``...)."""
    for test, name in _KINDS:
        if test(mode):
            return name
    return "a regular file" if stat.S_ISREG(mode) else "not a regular file"


def _refuse_mode(path: str | os.PathLike, mode: int) -> None:
    if not stat.S_ISREG(mode):
        raise FileRefused(path, "not_regular",
                          f"{os.fspath(path)} is {kind_of(mode)}, not a regular file; "
                          "only regular files are read")


def check_regular(path: str | os.PathLike) -> os.stat_result:
    """``os.stat(path)`` (symlinks followed) of a regular file; `FileRefused` for anything else.

    Raises OSError (FileNotFoundError, PermissionError, ...) as ``os.stat`` does.
    """
    st = os.stat(path)
    _refuse_mode(path, st.st_mode)
    return st


def open_regular(path: str | os.PathLike, max_bytes: int | None = None) -> io.BufferedReader:
    """Open a regular file for binary reading, never blocking.

    Parameters
    ----------
    path : str or PathLike, the file (symlinks followed).
    max_bytes : int, optional; a file whose size is above it is refused (``"too_large"``)
        before anything is read.

    Returns
    -------
    io.BufferedReader positioned at the start (the caller closes it).

    Raises
    ------
    FileRefused
        The path is a FIFO, device, socket or folder, or is larger than ``max_bytes``.
    OSError
        As ``os.open`` raises it (missing file, no permission, ...).
    """
    check_regular(path)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    flags |= getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    fd = os.open(path, flags)
    try:
        st = os.fstat(fd)
        _refuse_mode(path, st.st_mode)
        if max_bytes is not None and st.st_size > max_bytes:
            raise FileRefused(path, "too_large",
                              f"{os.fspath(path)} has {st.st_size} bytes, more than {max_bytes}")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_bytes(path: str | os.PathLike, max_bytes: int) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` bytes (see `open_regular`).

    The size is checked before reading and the read is bounded too, so a file that grows
    while it is read is refused rather than read past the bound.
    """
    with open_regular(path, max_bytes) as fh:
        data = fh.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise FileRefused(path, "too_large",
                          f"{os.fspath(path)} has more than {max_bytes} bytes")
    return data


def read_text(path: str | os.PathLike, max_bytes: int, encoding: str = "utf-8") -> str:
    """The text of a regular file of at most ``max_bytes`` bytes, decoded strictly.

    Raises UnicodeDecodeError as ``bytes.decode`` does; line endings are kept as they are
    (like ``open(..., newline='')``), so a CSV reader sees them.
    """
    return read_bytes(path, max_bytes).decode(encoding)


def is_regular(path: str | os.PathLike) -> bool:
    """Whether ``path`` is an existing regular file (symlinks followed); never raises."""
    try:
        return stat.S_ISREG(os.stat(Path(path)).st_mode)
    except (OSError, ValueError):
        return False
