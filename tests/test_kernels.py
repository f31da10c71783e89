"""The compiled smooth renderers (compiler/render/smooth_nb.py) against their NumPy reference.

render_smooth / render_faces (and their VJPs) run the numba kernel unless PARALLAX_KERNEL=numpy;
these tests run both on random small problems and compare:

- images and gradients for every deterministic Heaviside, both renderers, with and without
  gains, over views at multiples of 90 degrees and arbitrary azimuths, elevations up to 90,
  periodic rays, s = 1..3, one adjoint chunk and several (CHUNK_PIXELS made small);
  rtol RTOL where the kernel sums in another order (or tanh / erfc differ in the last bit:
  NumPy's SIMD tanh and scipy's erfc are not libm's), bit for bit where the arithmetic is the
  same (circle's colour gradients, and every output of a straight-down view);
- determinism: two runs, and one thread against two, give identical bytes;
- the kernel's own adjoint by finite differences (it is new code, not the reference's):
  directional derivative, dot-product test and every coordinate of a tiny field, plus negative
  controls (a 1% error in one coordinate, a gradient without the gains) that the checker must
  reject.

- numba's on-disk cache: a second process loads the kernels a first one compiled into an empty
  NUMBA_CACHE_DIR, compiles nothing and gets the same bytes; the cache folder is the user's
  ($XDG_CACHE_HOME/parallax/numba, compiler/render/kernel.py) unless NUMBA_CACHE_DIR is set.

No reference files; the first run compiles the kernels (tens of seconds with an empty numba
cache; `make setup` fills it with tools/warm_kernels.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import pytest

from compiler.model.geometry import Grid
from compiler.render import faces, smooth, smooth_nb, smooth_ray_nb
from compiler.render.rays import trace_view
from compiler.render.smooth import DETERMINISTIC


@dataclass(frozen=True)
class Config:
    """Tolerances and finite-difference settings, in one place."""

    rtol: float = 1e-10  # kernel vs reference, different summation order
    atol_rel: float = 1e-12  # absolute tolerance as a fraction of the reference's largest entry
    eps: float = 1e-6  # central-difference step (mm, colour units)
    fd_rtol: float = 1e-5
    fd_atol: float = 1e-8


CFG = Config()

#: (azimuth, elevation, s, periodic, k mm): multiples of 90, arbitrary azimuths, straight down
VIEWS = [
    (0.0, 45.0, 1, False, 0.3),
    (90.0, 30.0, 2, False, 0.03),
    (180.0, 60.0, 3, False, 0.3),
    (270.0, 35.0, 2, False, 0.3),
    (250.0, 30.0, 2, False, 0.05),
    (37.0, 55.0, 3, False, 0.3),
    (123.0, 20.0, 1, False, 0.1),
    (0.0, 90.0, 2, False, 0.3),
    (137.0, 40.0, 2, True, 0.3),
    (300.0, 25.0, 3, True, 0.05),
    (200.0, 90.0, 1, True, 0.3),
]
VIEW_IDS = [f"az{a:g}-el{e:g}-s{s}{'-periodic' if p else ''}-k{k:g}" for a, e, s, p, k in VIEWS]


@dataclass(frozen=True)
class Problem:
    heights: np.ndarray
    colors: np.ndarray
    faces: np.ndarray
    rays: object
    d_img: np.ndarray
    gain: np.ndarray
    gain_side: np.ndarray
    k: float


def make_problem(az, el, s, periodic, k, n=6, seed=0, size=None, dtype=np.float64) -> Problem:
    """Random heights (0.3..4 bar widths), colours, face colours, adjoint image and gains."""
    rng = np.random.default_rng(seed)
    grid = Grid(float(n), float(n), n, n)
    hw = size or n
    rays = trace_view(grid, az, el, 4.0, hw, hw, s=s, periodic=periodic, dtype=dtype)
    return Problem(
        heights=rng.uniform(0.3, 4.0, (n, n)), colors=rng.uniform(0.0, 1.0, (n, n, 3)),
        faces=rng.uniform(0.0, 1.0, (n, n, 5, 3)), rays=rays,
        d_img=rng.normal(size=(rays.height, rays.width, 3)),
        gain=rng.uniform(0.3, 1.0, rays.cell.shape), gain_side=rng.uniform(0.2, 0.7, rays.cell.shape),
        k=k,
    )


@pytest.fixture
def numpy_kernel(monkeypatch):
    """Run a callable with the NumPy reference selected."""

    def run(fn, *args, **kwargs):
        with monkeypatch.context() as mp:
            mp.setenv("PARALLAX_KERNEL", "numpy")
            return fn(*args, **kwargs)

    return run


def smooth_pair(p: Problem, kind: str, gained: bool):
    """(image, d_heights, d_colors) of the smooth renderer for the current kernel setting."""
    img, cache = smooth.render_smooth(p.heights, p.colors, p.rays, p.k, kind,
                                      gain=p.gain if gained else None)
    return (img, *smooth.render_smooth_vjp(cache, p.d_img))


def faces_pair(p: Problem, kind: str, gained: bool):
    """(image, d_heights, d_faces) of the per-face renderer."""
    gt, gs = (p.gain, p.gain_side) if gained else (None, None)
    img, cache = faces.render_faces(p.heights, p.faces, p.rays, p.k, kind, gt, gs)
    return (img, *faces.render_faces_vjp(cache, p.d_img))


def assert_close(got, want):
    for g, w in zip(got, want, strict=True):
        assert g.shape == w.shape
        np.testing.assert_allclose(g, w, rtol=CFG.rtol, atol=CFG.atol_rel * max(np.abs(w).max(), 1e-300))


# --- kernel vs NumPy reference ----------------------------------------------------------------------


@pytest.mark.parametrize("gained", [False, True], ids=["plain", "gain"])
@pytest.mark.parametrize("view", VIEWS, ids=VIEW_IDS)
@pytest.mark.parametrize("kind", DETERMINISTIC)
def test_smooth_matches_reference(kind, view, gained, numpy_kernel):
    p = make_problem(*view, seed=1)
    got = smooth_pair(p, kind, gained)
    want = numpy_kernel(smooth_pair, p, kind, gained)
    assert_close(got, want)
    if kind == "circle":  # the same products, summed per bar in the same order as bincount
        np.testing.assert_array_equal(got[2], want[2])
    if view[1] == 90.0:  # one slot per ray: every output is the same arithmetic
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)
        assert not got[1].any()  # heights cannot matter seen from straight above


@pytest.mark.parametrize("gained", [False, True], ids=["plain", "gain"])
@pytest.mark.parametrize("view", VIEWS, ids=VIEW_IDS)
@pytest.mark.parametrize("kind", DETERMINISTIC)
def test_faces_matches_reference(kind, view, gained, numpy_kernel):
    p = make_problem(*view, seed=2)
    got = faces_pair(p, kind, gained)
    want = numpy_kernel(faces_pair, p, kind, gained)
    assert_close(got, want)
    if kind == "circle" or view[1] == 90.0:
        np.testing.assert_array_equal(got[2], want[2])
    if view[1] == 90.0:
        np.testing.assert_array_equal(got[0], want[0])


@pytest.mark.parametrize("el", [3.0, 6.0], ids=["108-slots", "55-slots"])
@pytest.mark.parametrize("kind", DETERMINISTIC)
def test_long_and_short_rays_keep_their_events(kind, el, numpy_kernel):
    """Rays of more than MASK_SLOTS slots keep their first event slot and the adjoint walks
    them again; shorter ones keep their events as bits: both agree with the reference."""
    p = make_problem(37.0, el, 1, True, 0.3, seed=2, size=12)
    assert (p.rays.cell.shape[1] > smooth_ray_nb.MASK_SLOTS) == (el == 3.0)
    assert_close(smooth_pair(p, kind, True), numpy_kernel(smooth_pair, p, kind, True))
    assert_close(faces_pair(p, kind, True), numpy_kernel(faces_pair, p, kind, True))


@pytest.mark.parametrize("kind", DETERMINISTIC)
@pytest.mark.parametrize("view", [VIEWS[4], VIEWS[8], VIEWS[9]], ids=[VIEW_IDS[4], VIEW_IDS[8], VIEW_IDS[9]])
def test_several_chunks_match_reference(kind, view, numpy_kernel, monkeypatch):
    """A 24 x 24 image of a 6 x 6 grid in chunks of FWD_BLOCK pixels (9 chunks whose bands
    overlap, all of the unit when periodic), and with chunks forced to merge (a tiny buffer cap)."""
    p = make_problem(*view, seed=3, size=24)
    want_s = numpy_kernel(smooth_pair, p, kind, True)
    want_f = numpy_kernel(faces_pair, p, kind, True)
    monkeypatch.setattr(smooth_nb, "CHUNK_PIXELS", smooth_nb.FWD_BLOCK)
    monkeypatch.setattr(smooth_nb, "REDUCE_PARALLEL", 0)  # the parallel twins' parallel reduction
    for parallel_slots in (1 << 40, 0):  # the serial drivers, then the parallel ones
        monkeypatch.setattr(smooth_nb, "PARALLEL_SLOTS", parallel_slots)
        assert_close(smooth_pair(p, kind, True), want_s)
        assert_close(faces_pair(p, kind, True), want_f)
    monkeypatch.setattr(smooth_nb, "_BUF_MIN", 0)
    monkeypatch.setattr(smooth_nb, "_BUF_FACTOR", 1)
    assert_close(smooth_pair(p, kind, True), want_s)
    assert_close(faces_pair(p, kind, True), want_f)


def test_plan_chunks_bands_and_merging(monkeypatch):
    """Chunk bands are the union of their blocks' bands; over the cap, neighbours merge; a
    view with few blocks gets smaller chunks (MIN_CHUNKS of them at most one block each)."""
    monkeypatch.setattr(smooth_nb, "CHUNK_PIXELS", 2 * smooth_nb.FWD_BLOCK)
    lo = np.array([0, 3, 10, 12, 64], np.int64)
    hi = np.array([4, 8, 11, 20, -1], np.int64)  # the last block touches no bar
    chunk, c_lo, c_hi, span = smooth_nb.plan_chunks(lo, hi, 64, 4)
    assert chunk == smooth_nb.FWD_BLOCK and c_lo.size == 5  # 5 blocks < MIN_CHUNKS: one each
    np.testing.assert_array_equal(span, [0, 20, 44, 52, 88, 88])
    monkeypatch.setattr(smooth_nb, "MIN_CHUNKS", 1)
    chunk, c_lo, c_hi, span = smooth_nb.plan_chunks(lo, hi, 64, 4)
    assert chunk == 2 * smooth_nb.FWD_BLOCK
    np.testing.assert_array_equal(c_lo, [0, 10, 64])
    np.testing.assert_array_equal(c_hi, [8, 20, -1])
    np.testing.assert_array_equal(span, [0, 36, 80, 80])
    # wrapping rays: every block touches the whole unit; a cap of one value per output merges
    monkeypatch.setattr(smooth_nb, "_BUF_MIN", 0)
    monkeypatch.setattr(smooth_nb, "_BUF_FACTOR", 1)
    chunk, c_lo, c_hi, span = smooth_nb.plan_chunks(np.zeros(4, np.int64), np.full(4, 20), 21, 1)
    assert chunk == 4 * smooth_nb.FWD_BLOCK
    np.testing.assert_array_equal(span, [0, 21])


def test_parallel_twins_restore_the_callers_chunk_size(monkeypatch):
    """The parallel drivers run under numba's chunk size _PAR_CHUNK and give the caller's back,
    also when a driver raises."""
    monkeypatch.setattr(smooth_nb, "PARALLEL_SLOTS", 0)
    p = make_problem(250.0, 30.0, 2, False, 0.05, seed=5, size=16)
    saved = numba.set_parallel_chunksize(7)
    try:
        smooth_pair(p, "tanh", True)
        faces_pair(p, "tanh", True)
        assert numba.get_parallel_chunksize() == 7
        with pytest.raises(ZeroDivisionError), smooth_nb._scheduled(True):
            assert numba.get_parallel_chunksize() == smooth_nb._PAR_CHUNK
            _ = 1 / 0
        assert numba.get_parallel_chunksize() == 7
    finally:
        numba.set_parallel_chunksize(saved)


def test_float32_rays_match_reference(numpy_kernel):
    p = make_problem(250.0, 30.0, 2, False, 0.3, seed=4, dtype=np.float32)
    assert_close(smooth_pair(p, "tanh", True), numpy_kernel(smooth_pair, p, "tanh", True))
    assert_close(faces_pair(p, "erfc", True), numpy_kernel(faces_pair, p, "erfc", True))


# --- dispatch -----------------------------------------------------------------------------------


def test_dispatch_and_caches(numpy_kernel):
    """The kernel runs by default for the deterministic kinds; PARALLAX_KERNEL=numpy selects the
    reference; each VJP accepts whatever its forward returned; the stochastic kinds stay NumPy."""
    p = make_problem(250.0, 30.0, 2, False, 0.3, seed=5)
    _, cache = smooth.render_smooth(p.heights, p.colors, p.rays, p.k, "tanh")
    assert isinstance(cache, smooth_nb.SmoothKernelCache)
    _, ref_cache = numpy_kernel(smooth.render_smooth, p.heights, p.colors, p.rays, p.k, "tanh")
    assert isinstance(ref_cache, smooth.SmoothCache)
    # a reference cache goes to the reference VJP even with the kernel selected
    for g, w in zip(smooth.render_smooth_vjp(ref_cache, p.d_img),
                    numpy_kernel(smooth.render_smooth_vjp, ref_cache, p.d_img), strict=True):
        np.testing.assert_array_equal(g, w)
    _, fcache = faces.render_faces(p.heights, p.faces, p.rays, p.k)
    assert isinstance(fcache, smooth_nb.FacesKernelCache)
    _, fref = numpy_kernel(faces.render_faces, p.heights, p.faces, p.rays, p.k)
    assert isinstance(fref, faces.FacesCache)
    _, st = smooth.render_smooth(p.heights, p.colors, p.rays, p.k, "log", rng=np.random.default_rng(0))
    assert isinstance(st, smooth.SmoothCache)


def test_cache_is_not_aliased_to_the_inputs():
    """Editing the caller's arrays after the forward does not change the gradient."""
    p = make_problem(123.0, 40.0, 2, False, 0.3, seed=6)
    h, c = p.heights.copy(), p.colors.copy()
    _, cache = smooth.render_smooth(h, c, p.rays, p.k, "tanh")
    want = smooth.render_smooth_vjp(cache, p.d_img)
    h += 1.0
    c *= 0.5
    for g, w in zip(smooth.render_smooth_vjp(cache, p.d_img), want, strict=True):
        np.testing.assert_array_equal(g, w)


# --- determinism ----------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", DETERMINISTIC)
def test_deterministic_runs_and_thread_counts(kind, monkeypatch):
    """Same bytes from two parallel runs, one thread, the serial drivers, and the parallel ones
    with the reduction serial or parallel (fixed chunks, fixed order of the sums)."""
    monkeypatch.setattr(smooth_nb, "CHUNK_PIXELS", smooth_nb.FWD_BLOCK)
    p = make_problem(300.0, 25.0, 3, True, 0.05, seed=7, size=24)
    before = numba.get_num_threads()
    runs = []
    try:
        for threads, parallel_slots, reduce_parallel in ((0, 0, 0), (0, 0, 0), (1, 0, 0),
                                                         (0, 1 << 40, 0), (0, 0, 1 << 40)):
            numba.set_num_threads(threads or numba.config.NUMBA_NUM_THREADS)
            monkeypatch.setattr(smooth_nb, "PARALLEL_SLOTS", parallel_slots)
            monkeypatch.setattr(smooth_nb, "REDUCE_PARALLEL", reduce_parallel)
            runs.append((*smooth_pair(p, kind, True), *faces_pair(p, kind, True)))
    finally:
        numba.set_num_threads(before)
    for other in runs[1:]:
        for a, b in zip(runs[0], other, strict=True):
            assert a.tobytes() == b.tobytes()


# --- the kernel's own adjoint, by finite differences -------------------------------------------------


def _objective(render, p: Problem, kind: str, gained: bool):
    """f(heights, colours-or-faces) = <image, d_img> with the kernel."""
    if render == "smooth":
        def f(h, c):
            g = p.gain if gained else None
            return float(np.sum(smooth.render_smooth(h, c, p.rays, p.k, kind, gain=g)[0] * p.d_img))
        return f

    def f(h, fc):
        gt, gs = (p.gain, p.gain_side) if gained else (None, None)
        return float(np.sum(faces.render_faces(h, fc, p.rays, p.k, kind, gt, gs)[0] * p.d_img))
    return f


def _gradient(render, p: Problem, kind: str, gained: bool):
    return (smooth_pair if render == "smooth" else faces_pair)(p, kind, gained)[1:]


def directional_ok(f, grads, point, rng) -> tuple[bool, float, float]:
    """The checker: central-difference derivative of f along a random direction vs the gradient."""
    vs = [rng.normal(size=x.shape) for x in point]
    e = CFG.eps
    fd = (f(*[x + e * v for x, v in zip(point, vs, strict=True)])
          - f(*[x - e * v for x, v in zip(point, vs, strict=True)])) / (2 * e)
    an = float(sum(np.sum(g * v) for g, v in zip(grads, vs, strict=True)))
    return bool(np.isclose(an, fd, rtol=CFG.fd_rtol, atol=CFG.fd_atol)), an, fd


@pytest.mark.parametrize("render", ["smooth", "faces"])
@pytest.mark.parametrize("view", [VIEWS[0], VIEWS[4], VIEWS[5], VIEWS[8]],
                         ids=[VIEW_IDS[0], VIEW_IDS[4], VIEW_IDS[5], VIEW_IDS[8]])
@pytest.mark.parametrize("kind", DETERMINISTIC)
def test_kernel_directional_derivative(kind, view, render):
    """k >= 0.3 mm (k of the view if larger) so that no running-max kink lies within eps."""
    az, el, s, periodic, k = view
    p = make_problem(az, el, s, periodic, max(k, 0.3), seed=8)
    rng = np.random.default_rng(9)
    point = (p.heights, p.colors if render == "smooth" else p.faces)
    for gained in (False, True):
        grads = _gradient(render, p, kind, gained)
        ok, an, fd = directional_ok(_objective(render, p, kind, gained), grads, point, rng)
        assert ok, (gained, an, fd)
    assert np.abs(grads[0]).max() > 1e-3  # the heights really matter here


@pytest.mark.parametrize("render", ["smooth", "faces"])
@pytest.mark.parametrize("kind", DETERMINISTIC)
def test_kernel_gradient_every_coordinate(kind, render):
    """Central differences on every height and colour of a 4 x 4 field, several chunks."""
    p = make_problem(300.0, 35.0, 2, False, 0.3, n=4, seed=10, size=12)
    f = _objective(render, p, kind, True)
    g_h, g_c = _gradient(render, p, kind, True)
    cols = p.colors if render == "smooth" else p.faces
    for x, g, fx in ((p.heights, g_h, lambda z: f(z, cols)), (cols, g_c, lambda z: f(p.heights, z))):
        fd = np.zeros_like(x)
        for i in range(x.size):
            xp, xm = x.copy(), x.copy()
            xp.flat[i] += CFG.eps
            xm.flat[i] -= CFG.eps
            fd.flat[i] = (fx(xp) - fx(xm)) / (2 * CFG.eps)
        np.testing.assert_allclose(g, fd, rtol=CFG.fd_rtol, atol=CFG.fd_atol)


@pytest.mark.parametrize("kind", DETERMINISTIC)
def test_kernel_dot_product(kind):
    """<J v, w> = <v, J^T w> for several cotangents w, J v by central differences."""
    p = make_problem(137.0, 40.0, 2, True, 0.3, seed=11)
    rng = np.random.default_rng(12)
    v_h, v_c = rng.normal(size=p.heights.shape), rng.normal(size=p.colors.shape)
    e = CFG.eps
    plus = smooth.render_smooth(p.heights + e * v_h, p.colors + e * v_c, p.rays, p.k, kind)[0]
    minus = smooth.render_smooth(p.heights - e * v_h, p.colors - e * v_c, p.rays, p.k, kind)[0]
    jv = (plus - minus) / (2 * e)
    cache = smooth.render_smooth(p.heights, p.colors, p.rays, p.k, kind)[1]
    for _ in range(3):
        w = rng.normal(size=jv.shape)
        jt_h, jt_c = smooth.render_smooth_vjp(cache, w)
        lhs, rhs = float(np.sum(jv * w)), float(np.sum(v_h * jt_h) + np.sum(v_c * jt_c))
        assert np.isclose(lhs, rhs, rtol=CFG.fd_rtol, atol=CFG.fd_atol), (lhs, rhs)


@pytest.mark.parametrize("render", ["smooth", "faces"])
def test_checker_rejects_wrong_kernel_gradients(render):
    """Negative controls: the same checker fails on a 1% error in one height, and on the
    gradient computed without the gains."""
    p = make_problem(250.0, 30.0, 2, False, 0.3, seed=8)
    point = (p.heights, p.colors if render == "smooth" else p.faces)
    f = _objective(render, p, "tanh", True)
    g_h, g_c = _gradient(render, p, "tanh", True)
    assert directional_ok(f, (g_h, g_c), point, np.random.default_rng(13))[0]
    bad = g_h.copy()
    i = int(np.argmax(np.abs(g_h)))
    bad.flat[i] *= 1.01
    assert not directional_ok(f, (bad, g_c), point, np.random.default_rng(13))[0]
    assert not directional_ok(f, _gradient(render, p, "tanh", False), point,
                              np.random.default_rng(13))[0]


# --- numba's on-disk cache (issue 24) ----------------------------------------------------------------

#: a fresh process: the trace / sky kernels and the serial tanh smooth kernel on a small design;
#: prints the results' hash and the cache hits / misses of those dispatchers
_CACHE_CHILD = """
import hashlib, json, sys
import numpy as np
from compiler.model.geometry import Grid
from compiler.render import kernel, smooth, smooth_nb, trace_nb
from compiler.render.figures import BarField, render_rays
from compiler.render.rays import trace_view
rng = np.random.default_rng(3)
g = Grid(10.0, 8.0, 5, 4, 1.0)
h = rng.uniform(0.3, 3.0, g.shape)
c = rng.uniform(0.0, 1.0, (*g.shape, 3))
rays = trace_view(g, 37.0, 40.0, 3.0, 4, 5, 2, False)
smooth_nb.PARALLEL_SLOTS = sys.maxsize
img, cache = smooth.render_smooth(h, c, rays, 0.3, "tanh")
out = [img, *smooth.render_smooth_vjp(cache, np.ones_like(img)),
       render_rays(BarField(g, h, c), 37.0, 40.0, 4, 5, 2, distance_mm=200.0, lit=True)]
used = [trace_nb.trace_hits_nb, trace_nb.irradiance_nb, smooth_nb.smooth_forward_serial,
        smooth_nb.smooth_adjoint_serial, smooth_nb.reduce_bands_serial]
print(json.dumps({"sha": hashlib.sha256(b"".join(a.tobytes() for a in out)).hexdigest(),
                  "hits": sum(sum(f.stats.cache_hits.values()) for f in used),
                  "misses": sum(sum(f.stats.cache_misses.values()) for f in used),
                  "cache_dir": str(kernel.cache_dir())}))
"""


def _child(code: str, env: dict[str, str]) -> dict:
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    full = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    proc = subprocess.run([sys.executable, "-c", code], cwd=root, env={**full, **env},
                          capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_cached_kernels_are_bit_for_bit_the_compiled_ones(tmp_path):
    """A first process compiles into an empty NUMBA_CACHE_DIR (cache misses), a second loads
    the machine code from it (hits, no compilation) and gets the same bytes; so does this
    process, whatever its cache held."""
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    first = _child(_CACHE_CHILD, env)
    second = _child(_CACHE_CHILD, env)
    assert first["misses"] > 0 and first["hits"] == 0  # negative control: an empty cache compiles
    assert second["misses"] == 0 and second["hits"] >= 5
    assert first["sha"] == second["sha"]
    assert first["cache_dir"] == str(tmp_path / "cache")


_DIR_CHILD = "import json, numba.core.config as c, compiler.render; print(json.dumps({'dir': c.CACHE_DIR}))"


def test_cache_dir_is_the_users_unless_set(tmp_path):
    """Without NUMBA_CACHE_DIR the kernels cache under $XDG_CACHE_HOME/parallax/numba (which
    survives between processes and checkouts); a NUMBA_CACHE_DIR the user set is kept."""
    assert _child(_DIR_CHILD, {"XDG_CACHE_HOME": str(tmp_path)})["dir"] == str(tmp_path / "parallax" / "numba")
    assert _child(_DIR_CHILD, {"XDG_CACHE_HOME": str(tmp_path), "NUMBA_CACHE_DIR": str(tmp_path / "mine")})["dir"] \
        == str(tmp_path / "mine")
    # numba imported first (as a test or a notebook might): the folder is still ours
    code = "import numba; " + _DIR_CHILD
    assert _child(code, {"XDG_CACHE_HOME": str(tmp_path)})["dir"] == str(tmp_path / "parallax" / "numba")
