"""Independent check of a design: POV-Ray renders the emitted scene, we compare.

For each view the scene ``<name>.pov`` is rendered by Debian's POV-Ray 3.7 with the
validation camera (emit/pov.py) at ``s`` times the view's sample grid, without
anti-aliasing, and box-averaged down in NumPy: the ``s x s`` samples of pixel (i, j) are
exactly the stratified rays ``render.rays.trace_view(..., s=s)`` shoots, so POV-Ray and
the exact renderer see the same rays and must agree to quantisation (8-bit PNG) unless one
of them is wrong.  Photo renders (perspective, area light, table) and a sweep GIF are
optional extras for people.

POV-Ray runs as a subprocess with a timeout, in the output folder, with a private HOME (so no
user ``povray.ini``/``povray.conf`` is read and nothing is written to the real HOME) whose
``povray.conf`` asks for restricted file I/O and forbids shell-outs.  Because Debian's
POV-Ray 3.7.0.10 does not enforce the file I/O restriction on ``#fopen``, every scene is
also checked before rendering (``check_scene``): no string literal, no file or string
keyword.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import re
import shutil
import subprocess
import tempfile
import threading
import time
from collections.abc import Iterable, Iterator, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from .design import Design
from .errors import BuildError
from .geometry import pixel_anchors
from .metrics import agreement, psnr, weighted_mse
from .outputs import RENDERS, SWEEP_GIF, view_render
from .pngio import save_png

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

#: defaults of the ``options`` dict (spec ``validate:`` section or pipeline options)
#: POV-Ray anti-aliasing switches: none (validation: one ray per pixel centre of a supersampled
#: render), adaptive (photos)
_AA = {False: "-A", True: "+A0.3 +R2"}
#: the validation lattice's offset from the pixel-centre lattice, in POV-Ray pixels (x, rows)
LATTICE_SHIFT = (0.317, 0.211)

DEFAULTS: dict[str, Any] = {
    "supersample": 3,
    "timeout_s": 300.0,
    "photo": True,
    "sweep": True,
    "photo_size": (480, 360),
    "sweep_size": (200, 150),
    "sweep_frames": 16,
    "sweep_ms": 120,
    "threads": 0,
    "jobs": 0,
}

#: above this scene size (bytes) POV-Ray runs one process at a time (see `_jobs`)
JOBS_MAX_SCENE_BYTES = 32 * 2**20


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
        lines = [f"// {len(frames)} frames of one POV-Ray run (compiler/validate.py)",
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


def box_average(image: np.ndarray, s: int) -> np.ndarray:
    """Average s x s blocks: (H*s, W*s, 3) -> (H, W, 3) float64.  An 8-bit image (uint8) is
    summed in integers and scaled by 1/255 (never converted to floats whole)."""
    hs, ws, ch = image.shape
    blocks = image.reshape(hs // s, s, ws // s, s, ch)
    if image.dtype == np.uint8:
        return blocks.sum(axis=(1, 3), dtype=np.uint32) / (255.0 * s * s)
    return blocks.mean(axis=(1, 3))


def sample_shift(grid: Any, height: int, width: int, s: int) -> tuple[float, float]:
    """Offset (mm) of the exact renderer's s x s sample grid from POV-Ray's pixel centres.

    POV-Ray samples the centres of a regular (height*s, width*s) image; the exact renderer
    samples ``geometry.pixel_anchors(grid, height, width, s)``.  When those form the same
    regular lattice moved by a constant offset (e.g. to keep sub-rays off bar edges and grid
    corners), the validation camera is moved by that offset; any other layout cannot be
    reproduced by one POV-Ray image and is an error.
    """
    px, py = pixel_anchors(grid, height, width, s)
    fx = (np.arange(width * s) + 0.5) * grid.size_x / (width * s)
    fy = grid.size_y - (np.arange(height * s) + 0.5) * grid.size_y / (height * s)
    xs = px.transpose(0, 2, 1, 3).reshape(height * s, width * s)
    ys = py.transpose(0, 2, 1, 3).reshape(height * s, width * s)
    dx, dy = xs - fx[None, :], ys - fy[:, None]
    tol = 1e-9 * max(grid.size_x, grid.size_y)
    if np.ptp(dx) > tol or np.ptp(dy) > tol:
        raise BuildError("validate: the sample grid of pixel_anchors is not a shifted regular "
                         "lattice, so one POV-Ray image cannot sample the same rays")
    return float(dx.flat[0]), float(dy.flat[0])


def sweep_path(views: list[tuple[float, float]], frames: int) -> list[tuple[float, float]]:
    """Camera (azimuth, elevation) per frame on a closed path through every view.

    Consecutive views are joined by the shorter way round in azimuth and linearly in
    elevation; frames are spread evenly over the loop, frame 0 at the first view.
    """
    if len(views) == 1:
        az, el = views[0]
        return [((az - 30.0 + 60.0 * k / max(frames - 1, 1)), el) for k in range(frames)]
    legs = []
    for k in range(len(views)):
        (a0, e0), (a1, e1) = views[k], views[(k + 1) % len(views)]
        da = (a1 - a0 + 180.0) % 360.0 - 180.0
        legs.append((a0, e0, da, e1 - e0))
    out = []
    for f in range(frames):
        t = f * len(legs) / frames
        k = min(int(t), len(legs) - 1)
        u = t - k
        a0, e0, da, de = legs[k]
        out.append(((a0 + u * da) % 360.0, min(e0 + u * de, 89.0)))
    return out


def validate(design: Design, targets: tuple, scene: Path,
             exact_images: Mapping[str, Mapping[str, np.ndarray]], options: dict | None = None) -> dict:
    """Render every view of the scene with POV-Ray, densely area-sampled and independently of
    the exact renderer, in the ideal and the lit figure (viewing.md); compare with the targets
    and with the exact renders of those figures.

    Parameters
    ----------
    design : Design the scene was emitted from (its views index the scene's cameras).
    targets : tuple of compiler.problem.ViewTarget (rgb (H, W, 3), alpha (H, W)), in the
        order of design.views.
    scene : Path of ``<name>.pov`` (emit/pov.py); renders go to ``renders/`` beside it.
    exact_images : view name -> {"ideal": ..., "lit": ...} exact renders (H, W, 3) of those
        figures (the pipeline's exact-metrics stage).
    options : dict, see ``DEFAULTS`` (``supersample``: POV-Ray rays per target pixel side
        for the ideal figure, half as many for lit; ``timeout_s``, ``photo``, ``sweep``, sizes,
        ``sweep_frames``, ``threads``: ``+WT`` per POV-Ray process (0: all cores, or the
        cores shared out when several processes run), ``jobs``: POV-Ray processes at once
        (0: `_jobs` decides), ``streamed``: the design's mesh is streamed).  The renders of
        one figure and size are the frames of one POV-Ray process per job (`render_frames`),
        all submitted before any result is used; the metrics are computed in view order.

    Returns
    -------
    dict
        ``{"views": {name: {mse_pov, psnr_pov, mse_pov_lit, psnr_pov_lit, agree_db,
        agree_mad, agree_frac_4_255, agree_max, agree_db_lit, ..., width, height,
        supersample, pov_seconds}}, "povray": {"seconds", "supersample", "version",
        "photo_seconds", "sweep_seconds"}}``.  Writes ``renders/<view>.png`` (POV-Ray, ideal),
        ``renders/<view>-pov-lit.png``, ``renders/<view>-photo.png`` and
        ``renders/sweep.gif`` (when enabled).
    """
    opt = {**DEFAULTS, **(options or {})}
    scene = Path(scene)
    renders = scene.parent / RENDERS
    renders.mkdir(exist_ok=True)
    s = int(opt["supersample"])
    if s < 1:
        raise BuildError(f"validate: supersample must be >= 1, got {s}")
    names = [v.name for v in design.views]
    if [t.name for t in targets] != names:
        raise BuildError(f"validate: targets {[t.name for t in targets]} are not the design's views {names}")
    s_lit = max(1, s // 2)
    result: dict[str, Any] = {"views": {}, "povray": {"supersample": s, "supersample_lit": s_lit,
                                                      "lattice_shift": list(LATTICE_SHIFT)}}
    jobs = _jobs(opt, scene)
    # with several POV-Ray processes at once, each gets its share of the cores
    threads = int(opt["threads"]) or (max(1, (os.cpu_count() or 1) // jobs) if jobs > 1 else 0)
    with contextlib.ExitStack() as stack:
        pov = stack.enter_context(PovRunner(scene, float(opt["timeout_s"]), threads))
        result["povray"]["version"] = pov.version()
        pool = ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="povray")
        try:
            # every render is submitted first (all views of one figure and size are the frames
            # of a few POV-Ray processes), then the results are used in the views' order
            pending = _submit_views(design, targets, pov, pool, jobs, s, s_lit)
            people = (_people_submit(design, scene, opt, pool, jobs, threads, stack)
                      if opt["photo"] or opt["sweep"] else None)
            for k, t in enumerate(targets):
                result["views"][t.name] = _view_metrics(k, t, pending, exact_images[t.name],
                                                        scene.parent, s, s_lit)
            result["povray"]["seconds"] = pov.seconds
            if people is not None:
                result["povray"].update(_people_finish(design, scene, opt, people))
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
    return result


def _submit_views(design: Design, targets: tuple, pov: PovRunner, pool: ThreadPoolExecutor,
                  jobs: int, s: int, s_lit: int) -> dict[str, dict[int, _Pending]]:
    """Submit the ideal (MODE 0, s x s rays per pixel) and lit (MODE 3, s_lit) renders of every
    view: figure -> view index -> its batch.  Views of one size are frames of the same runs."""
    pending: dict[str, dict[int, _Pending]] = {"ideal": {}, "lit": {}}
    for figure, mode, ss in (("ideal", 0, s), ("lit", 3, s_lit)):
        sizes: dict[tuple[int, int], list[int]] = {}
        for k, t in enumerate(targets):
            sizes.setdefault(t.rgb.shape[:2], []).append(k)
        for (hgt, wid), ks in sizes.items():
            # a regular lattice of ss x ss rays per pixel, moved off ours by a fixed
            # fraction of a POV-Ray pixel (not POV-Ray's anti-aliasing: its averages
            # are not area averages, measured in docs/validation.md)
            shift = {"SHIFT_X": LATTICE_SHIFT[0] * design.grid.size_x / (wid * ss),
                     "SHIFT_Y": -LATTICE_SHIFT[1] * design.grid.size_y / (hgt * ss)}
            frames = [{"VIEW": k, "MODE": mode, **shift} for k in ks]
            batch = _Pending.submit(pool, jobs, pov, wid * ss, hgt * ss, frames, ks, raw=True)
            pending[figure].update(dict.fromkeys(ks, batch))
    return pending


def _view_metrics(k: int, t: Any, pending: dict[str, dict[int, _Pending]],
                  exact: Mapping[str, np.ndarray], out_dir: Path, s: int, s_lit: int) -> dict:
    """View k's POV-Ray renders (written to renders/) and figures against its target and the
    exact renders ``exact`` ({"ideal", "lit"})."""
    hgt, wid = t.rgb.shape[:2]
    m: dict[str, Any] = {"width": wid, "height": hgt, "supersample": s, "pov_seconds": 0.0}
    for figure, ss, suffix in (("ideal", s, ""), ("lit", s_lit, "_lit")):
        big, seconds = pending[figure][k].frame(k)
        img = box_average(big, ss)
        del big
        save_png(out_dir / view_render(t.name, "pov" if figure == "ideal" else "pov-lit"), img)
        mse = weighted_mse(img, t.rgb, t.alpha)
        m[f"mse_pov{suffix}"], m[f"psnr_pov{suffix}"] = mse, psnr(mse)
        m.update({f"{key}{suffix}": val for key, val in agreement(exact[figure], img).items()})
        m["pov_seconds"] += seconds
    return m


def _jobs(opt: dict, scene: Path) -> int:
    """POV-Ray processes to run at once: ``opt["jobs"]``, or 0 = two on a machine with two or
    more cores unless the scene is large (POV-Ray holds about 12 bytes per byte of a mesh
    scene, so a second process would double hundreds of MB)."""
    jobs = int(opt.get("jobs", 0))
    if jobs > 0:
        return jobs
    if (os.cpu_count() or 1) < 2 or Path(scene).stat().st_size > JOBS_MAX_SCENE_BYTES:
        return 1
    return 2


class _Pending:
    """Frames rendered by a few POV-Ray processes on a thread pool: images in order, and the
    seconds of each frame (its process's wall time over its frame count)."""

    def __init__(self, futures: list[tuple[list[int], Future]]) -> None:
        self.futures = futures

    @classmethod
    def submit(cls, pool: ThreadPoolExecutor, jobs: int, pov: PovRunner, width: int,
               height: int, frames: list[dict[str, float]], keys: list[int] | None = None,
               aa: bool = False, raw: bool = False) -> _Pending:
        """Split ``frames`` (named by ``keys``, default 0, 1, ...) into up to ``jobs``
        contiguous runs, one process each."""
        n = len(frames)
        keys = list(range(n)) if keys is None else list(keys)
        parts = min(jobs, n)
        bounds = [round(i * n / parts) for i in range(parts + 1)]
        futures = [(keys[a:b], pool.submit(_timed, pov.render_frames, width, height,
                                           frames[a:b], aa, raw))
                   for a, b in itertools.pairwise(bounds)]
        return cls(futures)

    def frame(self, key: int) -> tuple[np.ndarray, float]:
        """(image, seconds) of the frame named ``key``."""
        for keys, fut in self.futures:
            if key in keys:
                images, seconds = fut.result()
                return images[keys.index(key)], seconds / len(keys)
        raise KeyError(key)

    def all(self) -> tuple[list[np.ndarray], float]:
        """Every image in submission order and the seconds of all the processes."""
        images, total = [], 0.0
        for _, fut in self.futures:
            part, seconds = fut.result()
            images += part
            total += seconds
        return images, total


def _timed(fn: Any, *args: Any) -> tuple[Any, float]:
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def _people_submit(design: Design, main_scene: Path, opt: dict, pool: ThreadPoolExecutor,
                   jobs: int, threads: int, stack: contextlib.ExitStack) -> dict[str, _Pending]:
    """Start the photos and the sweep, from a temporary ``boxes`` scene of the same design
    (removed when ``stack`` closes, after the pool has finished).

    They only show what the print looks like, so they use the boxes form (same numbers,
    cameras and lights as ``<name>.pov``): POV-Ray parses it about twice and traces it about
    three times as fast as the mesh form at 128 x 128 bars.  A streamed design (``streamed``)
    uses ``<name>.pov`` itself when it holds the streamed mesh, whose text is never in memory.
    The scene is written while the validation renders run.
    """
    from .emit.pov import render_scene, scene_geometry

    out_dir = main_scene.parent
    if opt.get("streamed") and scene_geometry(main_scene) == "mesh":
        # a large design: the boxes scene would be built whole in memory (about 5 KB per
        # bar); the streamed mesh scene already on disk has the same cameras and lights
        scene = main_scene
    else:
        scene = out_dir / f".{design.name}-photo.pov"
        stack.callback(scene.unlink, missing_ok=True)
        scene.write_text(render_scene(design, geometry="boxes"), encoding="utf-8",
                         newline="\n")
    pov = stack.enter_context(PovRunner(scene, float(opt["timeout_s"]), threads))
    pending: dict[str, _Pending] = {}
    if opt["sweep"]:  # the longest run first
        sw, sh = opt["sweep_size"]
        path = sweep_path([(v.azimuth, v.elevation) for v in design.views], int(opt["sweep_frames"]))
        frames = [{"VIEW": 0, "MODE": 1, "PAZ": az, "PEL": el, "LIGHT_N": 3} for az, el in path]
        pending["sweep"] = _Pending.submit(pool, jobs, pov, sw, sh, frames, raw=True)
    if opt["photo"]:
        pw, ph = opt["photo_size"]
        frames = [{"VIEW": k, "MODE": 1} for k in range(len(design.views))]
        pending["photo"] = _Pending.submit(pool, jobs, pov, pw, ph, frames, aa=True)
    return pending


def _people_finish(design: Design, main_scene: Path, opt: dict,
                   pending: dict[str, _Pending]) -> dict[str, float]:
    """Write the photos and ``renders/sweep.gif``; their POV-Ray seconds."""
    out_dir = main_scene.parent
    times: dict[str, float] = {}
    if "photo" in pending:
        images, times["photo_seconds"] = pending["photo"].all()
        for v, img in zip(design.views, images, strict=True):
            # re-encoded: POV-Ray's PNG carries a render date (tIME, tEXt)
            save_png(out_dir / view_render(v.name, "photo"), img)
    if "sweep" in pending:
        images, times["sweep_seconds"] = pending["sweep"].all()
        _sweep_gif(images, out_dir / SWEEP_GIF, int(opt["sweep_ms"]))
    return times


def _sweep_gif(frames: list[np.ndarray], out: Path, ms: int) -> Path:
    """``renders/sweep.gif`` from the sweep's 8-bit frames (H, W, 3) uint8."""
    from PIL import Image

    pal = [Image.fromarray(fr, "RGB").quantize(colors=255, method=Image.Quantize.MEDIANCUT,
                                               dither=Image.Dither.NONE)
           for fr in frames]
    pal[0].save(out, save_all=True, append_images=pal[1:], duration=ms, loop=0, optimize=False)
    return out


__all__ = ["DEFAULTS", "PovRunner", "box_average", "check_scene", "sweep_path", "validate"]
