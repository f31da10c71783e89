"""Publishing a build: its temporary folder, the atomic swap into ``out_root/<name>/``, the
repair of what killed builds left behind, and the files ``make`` reads (depfile, stamp).

A build writes into ``out_root/.tmp-<name>-<pid>-<random>/`` (``make_workspace``) and is
published by an atomic directory exchange (``renameat2(RENAME_EXCHANGE)``; where that is
unavailable, by two renames that the next build repairs), so a build killed at any moment
leaves either the old or the new complete ``out_root/<name>/``.  ``recover`` removes the
temporary folders of dead builds of the same name and restores a folder moved aside.

Only a previous build is ever replaced (``replace_problem``): a folder holding the build
marker (``outputs.BUILD_MARKER``), or this program's design.json and timings.json from before
the marker.  Anything else at ``out_root/<name>`` (a folder of the user's, a file, a FIFO, a
symlink) is a SpecError before anything is written, and again just before the swap.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import json
import os
import re
import secrets
import shutil
import stat
from collections.abc import Callable
from pathlib import Path

from ..errors import SpecError
from ..model import outputs
from ..model.outputs import make_escape, make_problem
from ..spec.records import Spec

TEMPLATES = Path(__file__).resolve().parents[2] / "templates"


def make_workspace(root: Path, name: str) -> Path:
    """A fresh temporary folder for a build of ``name`` beside ``root/<name>`` (``root`` is
    created; stale folders of crashed builds of ``name`` are removed first)."""
    if root.exists() and not root.is_dir():
        raise SpecError("--out must be a directory, not a file", file=str(root),
                        hint="name a folder, e.g. --out out")
    check_replaceable(root / name)
    root.mkdir(parents=True, exist_ok=True)
    recover(root, name)
    tmp = root / f".tmp-{name}-{os.getpid()}-{secrets.token_hex(4)}"
    tmp.mkdir()
    (tmp / outputs.BUILD_MARKER).write_text(outputs.BUILD_MARKER_TEXT, encoding="utf-8")
    return tmp


def replace_problem(final: Path) -> str | None:
    """Why a build may not replace ``final`` ("is a symlink"), or None: nothing is there, or a
    previous build of this program (its marker, or its design.json and timings.json)."""
    try:
        st = os.lstat(final)
    except FileNotFoundError:
        return None
    if stat.S_ISLNK(st.st_mode):
        return "is a symlink, not a build folder"
    if not stat.S_ISDIR(st.st_mode):
        return f"is {file_kind(st.st_mode)}, not a build folder"
    if _small_file(final / outputs.BUILD_MARKER) == outputs.BUILD_MARKER_TEXT:
        return None
    timings = _small_file(final / outputs.TIMINGS_JSON)
    design = final / outputs.DESIGN_JSON
    if timings is not None and design.is_file() and not design.is_symlink():
        try:
            t = json.loads(timings)
        except ValueError:
            t = None
        if isinstance(t, dict) and {"stages_s", "total_s"} <= t.keys():
            return None
    return f"is a folder that holds no previous build ({outputs.BUILD_MARKER} missing)"


def check_replaceable(final: Path) -> None:
    """SpecError unless a build may replace ``final`` (``replace_problem``)."""
    problem = replace_problem(final)
    if problem:
        raise SpecError(f"the output folder {problem}: a build replaces only a previous build",
                        file=str(final), hint="move it away, or name another --out")


def file_kind(mode: int) -> str:
    """What a non-regular file is, for messages ("a FIFO")."""
    for test, what in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISLNK, "a symlink"),
                       (stat.S_ISREG, "a file")):
        if test(mode):
            return what
    return "a special file"


def _small_file(p: Path, limit: int = 1 << 16) -> str | None:
    """The text of ``p`` if it is a regular file (not a symlink) of at most ``limit`` bytes."""
    try:
        st = os.lstat(p)
        if not stat.S_ISREG(st.st_mode) or st.st_size > limit:
            return None
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOFOLLOW", 0))
        with os.fdopen(fd, "rb") as f:
            return f.read(limit + 1).decode("utf-8", errors="replace")
    except OSError:
        return None


def publish(tmp: Path, final: Path,
            exchange: Callable[[Path, Path], bool] | None = None) -> None:
    """Make ``tmp`` be ``final``; whatever moment this is killed at, one complete folder is
    ``final`` or (two-rename fallback only) is recoverable by ``recover``.

    ``exchange(a, b)`` swaps two folders atomically or returns False where it cannot
    (default ``exchange_dirs``).
    """
    check_replaceable(final)  # again: the user may have put something there meanwhile
    if not final.exists() and not final.is_symlink():
        os.rename(tmp, final)
        return
    if (exchange or exchange_dirs)(tmp, final):
        remove(tmp)  # tmp now holds the old build
        return
    old = final.parent / f".old-{final.name}-{os.getpid()}-{secrets.token_hex(4)}"
    os.rename(final, old)
    os.rename(tmp, final)
    remove(old)


def remove(p: Path) -> None:
    """Remove a build folder, or the symlink (not its target) that stood in for one."""
    if p.is_symlink() or (p.exists() and not p.is_dir()):
        p.unlink(missing_ok=True)
    else:
        shutil.rmtree(p, ignore_errors=True)


def recover(root: Path, name: str) -> None:
    """Repair what a killed build of ``name`` left in ``root``: restore an old folder moved
    aside by an interrupted two-rename publish, remove temporary folders of dead builds."""
    final = root / name
    for p in sorted(root.glob(f".old-{name}-*")):
        if _owner(p, ".old-", name) is None:
            continue
        if not final.exists() and not final.is_symlink():
            os.rename(p, final)
        else:
            remove(p)
    for p in sorted(root.glob(f".tmp-{name}-*")):
        pid = _owner(p, ".tmp-", name)
        if pid is not None and not _alive(pid):
            remove(p)


def own_workspaces(root: Path, name: str) -> list[Path]:
    """This process's temporary folders for ``name`` in ``root``."""
    return [p for p in sorted(root.glob(f".tmp-{name}-*")) if _owner(p, ".tmp-", name) == os.getpid()]


def _owner(p: Path, prefix: str, name: str) -> int | None:
    """pid of a '<prefix><name>-<pid>-<hex>' folder, None if the name is another design's."""
    parts = p.name[len(prefix):].rsplit("-", 2)
    if len(parts) != 3 or parts[0] != name or not parts[1].isdigit():
        return None
    return int(parts[1])


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def exchange_dirs(a: Path, b: Path) -> bool:
    """Atomically swap two directories (Linux renameat2); False if not supported here."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EXDEV):
        return False
    raise OSError(err, os.strerror(err), str(b))


def fsync_tree(root: Path) -> None:
    """fsync every file under ``root`` (before publishing it)."""
    for p in sorted(root.rglob("*")):
        if p.is_file():
            with open(p, "rb") as f:
                os.fsync(f.fileno())


# ----------------------------------------------------------------------------- make support


def dependencies(spec: Spec) -> tuple[Path, ...]:
    """Files a build depends on: the spec, its images, the filament list its palette comes
    from (``palette: FILE`` or ``{from: FILE, max: K}``), the templates, and the machine's
    three.js that the report's viewer copies (so upgrading it rebuilds the reports)."""
    from ..report.viewer import find_three

    deps = [Path(spec.file)] + [v.image for v in spec.views if v.image is not None]
    if spec.printer.palette_file is not None:
        deps.append(Path(spec.printer.palette_file))
    if TEMPLATES.is_dir():
        deps += sorted(p for p in TEMPLATES.iterdir() if p.is_file())
    three = find_three()
    if three is not None:
        deps.append(three)
    seen: dict[str, Path] = {}
    for d in deps:
        seen.setdefault(str(d), d)
    return tuple(seen.values())


#: the first line of every depfile this program writes (how the next build knows it may
#: replace the file); a stamp holds STAMP_TEXT (or nothing: stamps from before the text)
DEPFILE_HEADER = "# make dependencies written by parallax (python -m compiler build --depfile)\n"
STAMP_TEXT = "parallax build stamp (python -m compiler build --stamp)\n"
_OLD_DEPFILE = re.compile(r"[^\n]*: \\\n(  [^\n]* \\\n)*  [^\n]*\n\n([^\n]*:\n)*")


def out_problem(out: str | Path) -> str | None:
    """Why ``out`` cannot be an output folder (an existing part of it is a file), or None."""
    p = Path(out)
    for q in (p, *p.parents):
        if os.path.lexists(q):
            try:
                st = os.stat(q)
            except OSError as e:
                return f"{q} cannot be read: {e.strerror}"
            if not stat.S_ISDIR(st.st_mode):
                return f"{q} is {file_kind(st.st_mode)}, not a folder"
            return None
    return None


def make_file_problem(path: str | Path, kind: str, inputs: tuple[Path, ...], out_dir: Path) -> str | None:
    """Why the build may not write its ``kind`` ("depfile" or "stamp") at ``path``, or None.

    Refused: a path that is an input of the build (``inputs``: the spec, its images, its
    filament list, the templates) or inside ``out_dir`` (the folder the build replaces), a
    symlink or any non-regular file (a FIFO, /dev/full), and an existing file that is not a
    ``kind`` this program wrote.
    """
    p = Path(path)
    real = os.path.realpath(p)
    for d in inputs:
        if os.path.realpath(d) == real:
            return f"is an input of the build ({d})"
    top = os.path.realpath(out_dir)
    if real == top or real.startswith(top + os.sep):
        return f"is inside the output folder {out_dir}, which the build replaces"
    above = out_problem(p.parent)
    if above:
        return f"cannot be written: {above}"
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        return None
    except OSError as e:
        return f"cannot be read: {e.strerror}"
    if not stat.S_ISREG(st.st_mode):
        return f"is {file_kind(st.st_mode)}, not a {kind} this program wrote"
    text = _small_file(p, 1 << 24)
    if text is None or not (_is_depfile(text) if kind == "depfile" else text in ("", STAMP_TEXT)):
        return f"is a file that is not a {kind} this program wrote"
    return None


def _is_depfile(text: str) -> bool:
    return text.startswith(DEPFILE_HEADER) or _OLD_DEPFILE.fullmatch(text) is not None


def write_depfile(depfile: str | Path, target: str, deps: tuple[Path, ...]) -> None:
    """gcc -MD -MP style make rule ``target: deps`` plus an empty rule per dependency
    (a deleted image then triggers a rebuild instead of a make error), after DEPFILE_HEADER.

    Every name is escaped for make (``outputs.make_escape``); a name make cannot read at all
    (``outputs.make_problem``: newline, ';', ...) is a SpecError, and the spec loader refuses
    such spec and image paths before anything is built.
    """
    rels = [_rel(d) for d in deps]
    for name in (target, *rels):
        problem = make_problem(name)
        if problem:
            raise SpecError(f"has {problem}, which make cannot read in a depfile", file=name,
                            hint="rename it")
    lines = [f"{make_escape(target, target=True)}: \\"] + \
        [f"  {make_escape(n)} \\" for n in rels[:-1]] + [f"  {make_escape(rels[-1])}"]
    text = "\n".join(lines) + "\n\n" + "".join(f"{make_escape(n, target=True)}:\n" for n in rels)
    _atomic_write(Path(depfile), DEPFILE_HEADER + text)


def prepare_stamp(stamp: str | Path) -> None:
    """Make sure the stamp can be touched without writing data: create it (STAMP_TEXT, dated
    1970, so make still sees the target out of date) if it does not exist."""
    p = Path(stamp)
    if os.path.lexists(p):
        if not os.access(p, os.W_OK):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(p))
        return
    _atomic_write(p, STAMP_TEXT)
    os.utime(p, (0, 0))


def touch_stamp(stamp: str | Path) -> None:
    """Create or update the make stamp file (``prepare_stamp`` first: this then only dates it)."""
    p = Path(stamp)
    if not os.path.lexists(p):
        _atomic_write(p, STAMP_TEXT)
    os.utime(p)


def _rel(p: Path) -> str:
    r = os.path.relpath(os.path.abspath(p))
    return r if not r.startswith("..") else os.path.abspath(p)


def _atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file beside it (removed on failure)."""
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a directory", str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise

