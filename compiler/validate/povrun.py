"""Running POV-Ray safely: one scene in one folder, restricted I/O, checked scenes.

POV-Ray runs as a subprocess with a timeout, in the scene's folder, with a private HOME (so no
user ``povray.ini``/``povray.conf`` is read and nothing is written to the real HOME) whose
``povray.conf`` asks for restricted file I/O and forbids shell-outs.  Because Debian's
POV-Ray 3.7.0.10 does not enforce the file I/O restriction on ``#fopen``, every scene is
also checked before rendering (``check_scene``): no string literal, no file or string
keyword.  `PovRunner.render_frames` renders many declare sets as the frames of one process.
"""

from __future__ import annotations

import itertools
import math
import os
import re
import shutil
import subprocess
import tempfile
import threading
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from ..errors import BuildError

#: identifiers that could name, read or write a file (every file name is a string, and these
#: are the ways to make one without a quote) or print; an emitted scene has none of them
_BANNED_WORDS = frozenset({
    "fopen", "fclose", "read", "write", "include", "debug", "warning", "error", "render",
    "statistics", "chr", "concat", "str", "vstr", "substr", "strlwr", "strupr", "datetime",
    "file_exists", "image_map", "height_map", "bump_map", "material_map", "density_file",
    "df3", "ttf", "text", "iff", "gif", "tga", "png", "ppm", "pgm", "jpeg", "tiff", "exr",
    "hdr", "sys",
})

_POVRAY_CONF = """[File I/O Security]
restricted
[Shellout Security]
forbidden
[Permitted Paths]
read* = /usr/share/povray-3.7/include
read+write = .
"""

#: POV-Ray anti-aliasing switches: none (validation: one ray per pixel centre of a supersampled
#: render), adaptive (photos)
_AA = {False: "-A", True: "+A0.3 +R2"}

def _povray() -> str:
    exe = shutil.which("povray")
    if exe is None:
        raise BuildError(
            "POV-Ray is not installed: validation renders need the 'povray' program "
            "(Debian: apt-get install povray), or leave 'pov' out of the spec's outputs"
        )
    return exe


def check_scene(path: Path) -> None:
    """Refuse a scene that could touch files: any string literal or file/string keyword.

    Debian's POV-Ray 3.7.0.10 does not enforce ``povray.conf``'s file I/O restrictions on
    ``#fopen`` (measured: a scene wrote outside every permitted path), so this check, on
    the file actually rendered, is what keeps a tampered ``.pov`` from reading or writing.
    It reads the scene line by line (a large design's scene is hundreds of MB).  Comments
    are taken as not nested, so anything POV-Ray (which nests ``/* */``) parses as code is
    checked as code here too.
    """
    import re

    word = re.compile(r"[A-Za-z_][A-Za-z_0-9]*")
    words: set[str] = set()
    with open(path, encoding="utf-8", errors="replace") as fh:
        for code in _code_parts(fh):
            if '"' in code:
                raise BuildError(f"refusing to render {Path(path).name}: it contains a string "
                                 "literal (emitted scenes hold numbers only)")
            words.update(word.findall(code))
    bad = sorted(words & _BANNED_WORDS)
    if bad:
        raise BuildError(f"refusing to render {Path(path).name}: it uses {', '.join(bad)} "
                         "(emitted scenes hold numbers only)")


def _code_parts(lines: Iterable[str]) -> Iterator[str]:
    """The text of a POV-Ray scene outside ``//`` and ``/* */`` comments, piece by piece."""
    in_block = False
    for line in lines:
        i, n = 0, len(line)
        while i < n:
            if in_block:
                j = line.find("*/", i)
                if j < 0:
                    break
                in_block, i = False, j + 2
                continue
            a, b = line.find("//", i), line.find("/*", i)
            if a < 0 and b < 0:
                yield line[i:]
                break
            if b < 0 or 0 <= a < b:
                yield line[i:a]
                break
            yield line[i:b]
            in_block, i = True, b + 2


class PovRunner:
    """Runs POV-Ray on one scene in one folder with restricted I/O.

    Thread-safe: several threads may render at once (one POV-Ray process each; every render
    writes its own hidden files).  Debian's POV-Ray 3.7 spends about 0.5 s of every process
    idle (its front end polls its back end at 20 Hz while starting and stopping), so
    `render_frames` renders many declare sets as the frames of one animation, one process.

    Parameters
    ----------
    scene : Path of the ``.pov`` file; POV-Ray runs in its folder.
    timeout_s : float, per POV-Ray process (per frame for `render_frames`).
    threads : int, render threads per process (``+WT``; 0 = POV-Ray's default, all cores).
    """

    #: largest resident set (MB) of any POV-Ray process run by this Python process, sampled
    #: every 50 ms from /proc (``getrusage`` cannot tell: a child exec'd from a large parent
    #: inherits the parent's peak)
    max_rss_mb: float = 0.0
    _lock = threading.Lock()
    _serial = itertools.count()

    def __init__(self, scene: Path, timeout_s: float = 300.0, threads: int = 0) -> None:
        self.exe = _povray()
        self.scene = Path(scene).resolve()
        check_scene(self.scene)
        self.cwd = self.scene.parent
        self.timeout_s = float(timeout_s)
        self.threads = int(threads)
        self._home = tempfile.TemporaryDirectory(prefix="parallax-povray-")
        conf = Path(self._home.name) / ".povray" / "3.7"
        conf.mkdir(parents=True)
        (conf / "povray.conf").write_text(_POVRAY_CONF)
        self.seconds = 0.0
        self.processes = 0

    def version(self) -> str:
        """POV-Ray's version string, e.g. "3.7.0.10.unofficial" ("" if it cannot be read)."""
        env = {**os.environ, "HOME": self._home.name}
        try:
            proc = subprocess.run([self.exe, "--version"], capture_output=True, text=True,
                                  timeout=30, env=env, check=False)
        except (OSError, subprocess.TimeoutExpired):
            return ""
        for line in (proc.stdout + proc.stderr).splitlines():
            if line.startswith("POV-Ray "):
                return line.split()[1]
        return ""

    def close(self) -> None:
        """Remove the private HOME."""
        self._home.cleanup()

    def __enter__(self) -> PovRunner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def render(
        self, out_rel: str, width: int, height: int, declares: dict[str, float],
        aa: bool = False, raw: bool = False,
    ) -> np.ndarray:
        """Render the scene with POV-Ray.

        Parameters
        ----------
        out_rel : str, output PNG path relative to the scene's folder.
        width, height : int, image size in pixels.
        declares : dict of identifier -> number, passed as ``Declare=K=V`` (numbers only).
        aa : False (one ray per pixel centre: validation) or True (adaptive anti-aliasing:
            photos).
        raw : return the 8-bit values (uint8) instead of floats (an 8th of the memory for the
            large supersampled validation renders; ``box_average`` takes either).

        Returns
        -------
        ndarray of shape (height, width, 3), float64, sRGB in [0, 1] (8-bit values / 255),
        or uint8 with ``raw``.
        """
        args = self._args(self.scene.name, out_rel, width, height, aa)
        args += [f"Declare={k}={_num(v)}" for k, v in sorted(declares.items())]
        self._run(args, f"{width}x{height}, {declares}", self.timeout_s)
        return _read_png(self.cwd / out_rel, raw)

    def render_temp(self, width: int, height: int, declares: dict[str, float],
                    aa: bool = False, raw: bool = False) -> np.ndarray:
        """Like render, to a hidden file in the scene's folder that is always removed."""
        rel = f".parallax-render-{os.getpid()}-{next(self._serial)}.png"
        try:
            return self.render(rel, width, height, declares, aa, raw)
        finally:
            (self.cwd / rel).unlink(missing_ok=True)

    def render_frames(self, width: int, height: int, frames: list[dict[str, float]],
                      aa: bool = False, raw: bool = False) -> list[np.ndarray]:
        """Render one image per declare set, all in one POV-Ray process.

        The frames of a POV-Ray animation (``+KFI1 +KFF<n>``) of a hidden wrapper scene that
        declares frame k's numbers and includes the scene: POV-Ray parses the scene once per
        frame as it would for separate renders (the images are the same bytes), but starts
        once.  The wrapper holds numbers and the scene's checked file name only.

        Parameters
        ----------
        width, height, aa, raw : as for `render`, the same for every frame.
        frames : list of dicts of identifier -> number, one per image.

        Returns
        -------
        list of ndarray, one per frame, as `render` returns them.
        """
        if len(frames) == 1 or not _FILE_NAME.fullmatch(self.scene.name):
            return [self.render_temp(width, height, f, aa, raw) for f in frames]
        tag = f".parallax-frames-{os.getpid()}-{next(self._serial)}"
        wrapper = self.cwd / f"{tag}.pov"
        lines = [f"// {len(frames)} frames of one POV-Ray run (compiler/validate/views.py)",
                 "#switch (frame_number)"]
        for k, f in enumerate(frames, start=1):
            lines.append(f"#case ({k})")
            for name, v in sorted(f.items()):
                assert _IDENTIFIER.fullmatch(name), f"declare name {name!r}"
                lines.append(f"  #declare {name} = {_num(v)};")
            lines.append("#break")
        lines += ["#end", f'#include "{self.scene.name}"', ""]
        digits = len(str(len(frames)))
        outs = [self.cwd / f"{tag}-{k:0{digits}d}.png" for k in range(1, len(frames) + 1)]
        try:
            wrapper.write_text("\n".join(lines), encoding="ascii")
            args = self._args(wrapper.name, f"{tag}-.png", width, height, aa)
            args += ["+KFI1", f"+KFF{len(frames)}"]
            self._run(args, f"{width}x{height}, {len(frames)} frames from {frames[0]}",
                      self.timeout_s * len(frames))
            return [_read_png(out, raw) for out in outs]
        finally:
            wrapper.unlink(missing_ok=True)
            for out in outs:
                out.unlink(missing_ok=True)

    def _args(self, scene_name: str, out_rel: str, width: int, height: int, aa: bool) -> list[str]:
        args = [
            self.exe, "-D", "-V", "-GA", "+FN8", f"+W{int(width)}", f"+H{int(height)}",
            f"+I{scene_name}", f"+O{out_rel}", _AA[aa],
        ]
        args = [a for part in args for a in part.split(" ")]
        if self.threads > 0:
            args.append(f"+WT{self.threads}")
        return args

    def _run(self, args: list[str], what: str, timeout_s: float) -> None:
        """Run one POV-Ray process; BuildError when it fails or outlives ``timeout_s``."""
        env = {k: v for k, v in os.environ.items() if k not in ("POVINI", "POVRAYOPT")}
        env["HOME"] = self._home.name
        t0 = time.perf_counter()
        peak_kb = 0
        with tempfile.TemporaryFile() as err:
            proc = subprocess.Popen(args, cwd=self.cwd, env=env, stdin=subprocess.DEVNULL,
                                    stdout=subprocess.DEVNULL, stderr=err)
            try:
                while True:
                    peak_kb = max(peak_kb, _vm_hwm_kb(proc.pid))
                    try:
                        proc.wait(timeout=0.05)
                        break
                    except subprocess.TimeoutExpired:
                        if time.perf_counter() - t0 > timeout_s:
                            raise BuildError(
                                f"POV-Ray timed out after {timeout_s:g} s rendering "
                                f"{self.scene.name} ({what})") from None
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
            err.seek(0)
            stderr = err.read().decode("utf-8", "replace")
        with self._lock:
            self.seconds += time.perf_counter() - t0
            self.processes += 1
            PovRunner.max_rss_mb = max(PovRunner.max_rss_mb, peak_kb / 1024)
        if proc.returncode != 0:
            tail = "\n".join(stderr.strip().splitlines()[-8:])
            raise BuildError(
                f"POV-Ray failed on {self.scene.name} (exit {proc.returncode}, {what}):\n{tail}"
            )


#: file names a generated wrapper scene may include, identifiers it may declare
_FILE_NAME = re.compile(r"[A-Za-z0-9_.-]+\.pov")
_IDENTIFIER = re.compile(r"[A-Z][A-Z0-9_]*")


def _vm_hwm_kb(pid: int) -> int:
    """Peak resident set (kB) of a running process, 0 when it cannot be read."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return 0


def _read_png(path: Path, raw: bool) -> np.ndarray:
    """A POV-Ray output image (H, W, 3): uint8 with ``raw``, else float64 in [0, 1]."""
    from PIL import Image

    if not path.exists():
        raise BuildError(f"POV-Ray wrote no image {path.name}")
    with Image.open(path) as im:
        data = np.asarray(im.convert("RGB"))
    return data if raw else data.astype(np.float64) / 255.0


def _num(v: float) -> str:
    s = format(float(v), ".10g")
    assert math.isfinite(float(v)), f"non-finite declare {v}"
    return s
