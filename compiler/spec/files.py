"""Files a spec names (target images, filament lists): resolved against the spec's folder,
regular files only, inside the folder tree unless allowed, with paths make can read."""

from __future__ import annotations

import stat
from pathlib import Path

import yaml

from ..model.outputs import make_problem
from .yamlnodes import NodeReader


def resolve_file(rd: NodeReader, node: yaml.Node, path: str, text: str, base_dir: Path,
                  allow_outside: bool, what: str) -> Path:
    """A regular file named in the spec (relative to ``base_dir``), inside the spec's folder
    tree unless ``allow_outside``, with a path make can read."""
    if not text.strip() or "\0" in text:
        raise rd.fail(node, path, f"not a file path: {text!r}", "write a path such as mine.csv")
    f = Path(text) if Path(text).is_absolute() else base_dir / text
    problem = make_problem(str(f))
    if problem:
        raise rd.fail(node, path, f"{what} path {text!r} has {problem}, which make cannot read "
                      "in a depfile", "rename the file")
    if not f.is_file():
        if f.exists() and not f.is_dir():  # a FIFO, device or socket: say so, never open it
            raise rd.fail(node, path, f"{what} {text!r} is {file_kind(f.stat().st_mode)}, not a "
                          "regular file", "name a regular file")
        raise rd.fail(node, path, f"{what} not found: {text!r} (resolved to {f})",
                      "paths are relative to the spec file")
    if not allow_outside and not f.resolve().is_relative_to(base_dir.resolve()):
        raise rd.fail(node, path, f"{what} {text!r} is outside the spec's folder",
                      "move it beside the spec, or allow it with allow_outside: true")
    return f


def resolve_image(rd: NodeReader, node: yaml.Node, path: str, text: str, base_dir: Path,
                   allow_outside: bool) -> Path:
    """The image file at ``text`` (relative to ``base_dir``): a regular file, inside the spec's
    folder tree after resolving symlinks unless ``allow_outside``, with a path make can read."""
    if not text.strip() or "\0" in text:
        raise rd.fail(node, path, f"not a file path: {text!r}", "write a path such as images/a.png")
    f = Path(text) if Path(text).is_absolute() else base_dir / text
    problem = make_problem(str(f))
    if problem:
        raise rd.fail(node, path, f"image path {text!r} has {problem}, which make cannot read "
                      "in a depfile", "rename the file")
    try:
        mode = f.stat().st_mode  # follows symlinks
    except FileNotFoundError:
        raise rd.fail(node, path, f"image file not found: {text!r} (resolved to {f})",
                      "paths are relative to the spec file") from None
    except OSError as e:
        raise rd.fail(node, path, f"cannot access image {text!r}: {e.strerror}",
                      "check the path and its permissions") from None
    if stat.S_ISDIR(mode):
        raise rd.fail(node, path, f"is a directory, not an image: {text!r} (resolved to {f})",
                      "name a PNG or JPEG file inside it")
    if not stat.S_ISREG(mode):
        raise rd.fail(node, path, f"{text!r} is {file_kind(mode)}, not a regular file",
                      "name a PNG or JPEG file")
    if not allow_outside:
        real, root = f.resolve(), base_dir.resolve()
        if not real.is_relative_to(root):
            raise rd.fail(node, path, f"image {text!r} is outside the spec's folder "
                          f"{str(root)!r} (it resolves to {str(real)!r})",
                          "move it beside the spec, or allow it with allow_outside: true "
                          "or --allow-outside")
    return f


def file_kind(mode: int) -> str:
    for test, what in ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return what
    return "a special file"
