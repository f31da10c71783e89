"""Independent check of a design: POV-Ray renders the emitted scene, we compare.

For each view the scene ``<name>.pov`` is rendered by Debian's POV-Ray 3.7 with the
validation camera (emit/pov.py) in two figures of ../shared/viewing.md: ideal (orthographic,
``s`` x ``s`` rays per target pixel, without anti-aliasing, box-averaged in NumPy, on a
lattice shifted off the exact renderer's by ``LATTICE_SHIFT``) and lit (the near eye under
the overcast sky as 48 shadowed parallel lights).  Both are compared with the target and with
the exact renders of the same figures (docs/validation.md).  Photo renders (perspective,
area light, table) and a sweep GIF are optional extras for people.

POV-Ray runs through compiler/validate/povrun.py (`PovRunner`: a subprocess with a timeout, a private
HOME, restricted file I/O, and every scene checked by ``check_scene`` first).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import time
from collections.abc import Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import BuildError
from ..model.design import Design
from ..model.geometry import pixel_anchors
from ..model.outputs import RENDERS, SWEEP_GIF, view_render
from ..model.pngio import save_png
from ..model.quality import agreement, psnr, weighted_mse
from .povrun import PovRunner

#: defaults of the ``options`` dict (spec ``validate:`` section or pipeline options)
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

#: lit rays per pixel side at least, for a capped design (issue 22).  A cap's slope facing
#: away from the eye can be seen nearly edge-on (ridges about as steep as the view's
#: elevation), as a sliver a few hundredths of a bar wide; a regular lattice of s / 2 rays
#: per side lands on it in every bar or in none (two-photos ridged, draft: 4 a side put
#: fruit's rows 1-4 18/255 too bright, psnr_pov_lit 27.25 vs the exact 28.22 dB; 8: 27.85,
#: 16: 28.06, 24: 28.16).  Bars have no such faces and keep s / 2.
CAPPED_LIT_SUPERSAMPLE = 16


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


def lit_supersample(design: Design, s: int) -> int:
    """POV-Ray rays per pixel side of the lit figure: s / 2 for bars, at least
    ``CAPPED_LIT_SUPERSAMPLE`` (and at least s) for a capped design."""
    if getattr(design, "caps", None) is not None:
        return max(s, CAPPED_LIT_SUPERSAMPLE)
    return max(1, s // 2)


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
    targets : tuple of compiler.model.problem.ViewTarget (rgb (H, W, 3), alpha (H, W)), in the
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
    s_lit = lit_supersample(design, s)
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
    from ..emit.pov import render_scene, scene_geometry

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


