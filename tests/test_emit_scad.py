"""OpenSCAD emitter: golden text, tiling of segment bars, and Debian's OpenSCAD as client.

- ``test_golden_tiny`` compares the ``.scad`` of ``tests/golden/regenerate_scad.py``'s
  fixed design with ``tests/golden/tiny.scad`` byte for byte; on failure the actual text is
  written to ``tests/golden/tiny.scad.actual`` and the diff is shown.  Regenerate with
  ``.venv/bin/python tests/golden/regenerate_scad.py`` and review the git diff.
- Tests marked ``openscad`` run the real program (2021.01 on Debian): a preview PNG under
  ``xvfb-run`` (it segfaults without X) that is not blank, and STL exports whose bounding
  box and volume match the design, for all parts and for one filament (``-D part=K``).
"""

from __future__ import annotations

import difflib
import importlib.util
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from compiler.emit import EmitContext
from compiler.emit.scad import bar_pieces, emit, fmt, render_scad
from compiler.model.design import Design, Segment
from compiler.model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, Grid

GOLDEN_DIR = Path(__file__).resolve().parent / "golden"
HAVE_OPENSCAD = shutil.which("openscad") is not None and shutil.which("xvfb-run") is not None
needs_openscad = pytest.mark.skipif(not HAVE_OPENSCAD,
                                    reason="openscad and xvfb-run are not installed")


def _golden_module():
    spec = importlib.util.spec_from_file_location("regenerate_scad",
                                                  GOLDEN_DIR / "regenerate_scad.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def random_design(n: int, seed: int = 0, palette: bool = False, segments: int = 0) -> Design:
    """An n x n design of 1 mm bars on a 1 mm base, heights in [0.5, 3] mm."""
    rng = np.random.default_rng(seed)
    grid = Grid(float(n), float(n), n, n, 1.0)
    heights = np.round(rng.uniform(0.5, 3.0, (n, n)), 3)
    pal, pidx = None, None
    if palette:
        pal = ("#ff0000", "#00ff00", "#0000ff", "#ffffff")
        rgb = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], dtype=np.float64)
        pidx = rng.integers(0, 4, (n, n))
        colors = rgb[pidx]
    else:
        colors = rng.uniform(0, 1, (n, n, 3))
    segs = []
    for _ in range(segments):
        r, c = (int(v) for v in rng.integers(0, n, 2))
        z0 = float(rng.uniform(0, heights[r, c] / 2))
        k = int(rng.integers(0, 4)) if palette else -1
        color = tuple(rgb[k]) if palette else tuple(rng.uniform(0, 1, 3))
        face = int(rng.choice([FACE_PX, FACE_NX, FACE_PY, FACE_NY]))
        segs.append(Segment(r, c, face, z0, z0 + heights[r, c] / 3, color, k))
    return Design("rand", grid, heights, colors, segments=tuple(segs), palette=pal,
                  palette_index=pidx, base_color=(1.0, 1.0, 1.0))


def expected_volume(d: Design, mask: np.ndarray | None = None, base: bool = True) -> float:
    """size_x * size_y * base + w^2 * sum(h) over the bars in mask (all by default)."""
    g = d.grid
    h = d.heights if mask is None else d.heights[mask]
    return (g.size_x * g.size_y * g.base if base else 0.0) + g.w**2 * float(np.sum(h))


# ----------------------------------------------------------------------------- no OpenSCAD


def test_golden_tiny() -> None:
    mod = _golden_module()
    actual = render_scad(mod.tiny_design())
    expected = mod.GOLDEN.read_text()
    if actual != expected:
        (GOLDEN_DIR / "tiny.scad.actual").write_text(actual)
        diff = "".join(difflib.unified_diff(expected.splitlines(True), actual.splitlines(True),
                                            "tiny.scad", "actual"))
        pytest.fail(f"tiny.scad differs (regenerate with tests/golden/regenerate_scad.py):\n{diff}")


def test_emit_writes_name_scad_and_is_deterministic(tmp_path: Path) -> None:
    d = random_design(6, palette=True, segments=4)
    (path,) = emit(EmitContext(design=d, out_dir=tmp_path, mesh=None, options={}))
    assert path == tmp_path / "rand.scad"
    first = path.read_bytes()
    emit(EmitContext(design=d, out_dir=tmp_path, mesh=None, options={}))
    assert path.read_bytes() == first
    text = first.decode("ascii")
    assert "module bar(r, c, h, k)" in text and "part = -1; // [-1:all, -2:base, -3:bars, 0:" in text


@pytest.mark.parametrize(
    ("x", "text"),
    [(0.5, "0.5"), (2.0, "2"), (-0.0, "0"), (-1e-7, "0"), (1 / 3, "0.3333"), (12.34567, "12.3457")],
)
def test_fmt_fixed_and_canonical(x: float, text: str) -> None:
    assert fmt(x) == text


@pytest.mark.parametrize(
    ("patch", "match"),
    [
        ({"name": "x); cube(1000); //"}, "design name"),
        ({"name": "Upper"}, "design name"),
        ({"palette": ("#ff0000", "#00ff00", "#0000ff", "red]; cube(9")}, r"palette\[3\]"),
    ],
)
def test_injection_is_rejected(patch: dict, match: str) -> None:
    import dataclasses

    d = dataclasses.replace(random_design(3, palette=True), **patch)
    with pytest.raises(ValueError, match=match):
        render_scad(d)


def test_non_finite_height_is_rejected() -> None:
    import dataclasses

    d = random_design(3)
    h = d.heights.copy()
    h[1, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        render_scad(dataclasses.replace(d, heights=h))


def test_bar_pieces_tile_the_bar() -> None:
    segs = [
        (Segment(0, 0, FACE_PX, 0.5, 1.5, (1, 0, 0)), 7),
        (Segment(0, 0, FACE_NY, 1.0, 2.0, (0, 0, 1)), 8),
        (Segment(0, 0, FACE_PX, 1.2, 1.4, (0, 1, 0)), 9),
    ]
    h, skin = 2.5, 0.05
    pieces = bar_pieces(h, 3, segs, skin)
    vol = sum((u1 - u0) * (v1 - v0) * (z1 - z0) for u0, v0, u1, v1, z0, z1, _ in pieces)
    assert vol == pytest.approx(h, abs=1e-12)
    # disjoint interiors: sample points, each inside exactly one piece
    rng = np.random.default_rng(1)
    for u, v, z in rng.uniform([0, 0, 0], [1, 1, h], (2000, 3)):
        inside = [p for p in pieces if p[0] < u < p[2] and p[1] < v < p[3] and p[4] < z < p[5]]
        assert len(inside) == 1
    # the +x face shows colour 9 at z = 1.3, 7 at z = 0.7, bar colour elsewhere
    def face_color(u: float, v: float, z: float) -> int:
        return next(p[6] for p in pieces if p[0] <= u <= p[2] and p[1] <= v <= p[3]
                    and p[4] <= z <= p[5])
    assert face_color(0.999, 0.5, 1.3) == 9
    assert face_color(0.999, 0.5, 0.7) == 7
    assert face_color(0.999, 0.5, 2.2) == 3
    assert face_color(0.5, 0.001, 1.7) == 8
    assert face_color(0.5, 0.5, 2.5) == 3


# ----------------------------------------------------------------------------- OpenSCAD


def run_openscad(tmp_path: Path, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """Debian's OpenSCAD under xvfb-run (PNG needs X); Mesa/OpenSCAD caches go to tmp_path."""
    env = dict(os.environ, HOME=str(tmp_path), XDG_CACHE_HOME=str(tmp_path / ".cache"))
    proc = subprocess.run(["xvfb-run", "-a", "openscad", *args], capture_output=True, text=True,
                          env=env, timeout=timeout, check=False, cwd=tmp_path)
    assert proc.returncode == 0, f"openscad {args} failed:\n{proc.stderr[-2000:]}"
    return proc


def read_stl(path: Path) -> np.ndarray:
    """Triangles of an ASCII or binary STL, shape (T, 3, 3) float64 mm."""
    data = path.read_bytes()
    if data[:5] == b"solid" and b"facet" in data[:1000]:
        rows = [line.split()[1:4] for line in data.decode("ascii").splitlines()
                if line.strip().startswith("vertex")]
        return np.asarray(rows, dtype=np.float64).reshape(-1, 3, 3)
    n = int(np.frombuffer(data, "<u4", 1, 80)[0])
    rec = np.frombuffer(data, np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]),
                        n, 84)
    return rec["v"].astype(np.float64)


def stl_volume(tris: np.ndarray) -> float:
    """Signed volume (divergence theorem); positive for outward-oriented closed surfaces."""
    return float(np.einsum("ij,ij->i", tris[:, 0], np.cross(tris[:, 1], tris[:, 2])).sum() / 6)


@pytest.mark.openscad
@needs_openscad
def test_preview_png_renders(tmp_path: Path) -> None:
    d = random_design(32, palette=False, segments=8)
    (scad,) = emit(EmitContext(design=d, out_dir=tmp_path, mesh=None, options={}))
    run_openscad(tmp_path, "-o", "preview.png", "--imgsize=320,240", "--autocenter",
                 "--viewall", str(scad))
    img = np.asarray(Image.open(tmp_path / "preview.png").convert("RGB"), dtype=np.float64)
    assert img.shape == (240, 320, 3)
    assert img.std(axis=(0, 1)).max() > 10.0, "preview PNG is blank"
    # many distinct colours: the bars are coloured, not one grey object
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 100


def _stl_check(tmp_path: Path, d: Design, out: str, extra: tuple[str, ...] = ()) -> np.ndarray:
    (scad,) = emit(EmitContext(design=d, out_dir=tmp_path, mesh=None, options={}))
    run_openscad(tmp_path, *extra, "-o", out, str(scad))
    return read_stl(tmp_path / out)


@pytest.mark.openscad
@needs_openscad
def test_stl_bbox_and_volume_16x16(tmp_path: Path) -> None:
    d = random_design(16, segments=6)
    tris = _stl_check(tmp_path, d, "all.stl")
    g = d.grid
    lo, hi = tris.reshape(-1, 3).min(axis=0), tris.reshape(-1, 3).max(axis=0)
    np.testing.assert_allclose(lo, [0, 0, 0], atol=1e-4)
    np.testing.assert_allclose(hi, [g.size_x, g.size_y, g.base + d.heights.max()], atol=1e-4)
    assert stl_volume(tris) == pytest.approx(expected_volume(d), rel=1e-5)


@pytest.mark.openscad
@needs_openscad
def test_stl_of_one_filament(tmp_path: Path) -> None:
    d = random_design(8, palette=True)
    k = 2  # blue: not the base colour, so the base is not part of it
    tris = _stl_check(tmp_path, d, "part2.stl", ("-D", f"part={k}"))
    mask = d.palette_index == k
    assert stl_volume(tris) == pytest.approx(expected_volume(d, mask, base=False), rel=1e-5)
    lo = tris.reshape(-1, 3).min(axis=0)
    assert lo[2] == pytest.approx(d.grid.base, abs=1e-4), "a filament part holds bars only"
    # the white filament (3) is the base colour: its part includes the base plate
    tris3 = _stl_check(tmp_path, d, "part3.stl", ("-D", "part=3"))
    assert stl_volume(tris3) == pytest.approx(
        expected_volume(d, d.palette_index == 3, base=True), rel=1e-5)


@pytest.mark.openscad
@needs_openscad
def test_height_scale_and_base_parameters(tmp_path: Path) -> None:
    d = random_design(4)
    tris = _stl_check(tmp_path, d, "s.stl", ("-D", "height_scale=2", "-D", "base_thickness=2"))
    g = d.grid
    expected = g.size_x * g.size_y * 2.0 + g.w**2 * 2.0 * float(d.heights.sum())
    assert stl_volume(tris) == pytest.approx(expected, rel=1e-5)
    assert tris[..., 2].max() == pytest.approx(2.0 + 2.0 * d.heights.max(), abs=1e-4)


@pytest.mark.openscad
@needs_openscad
@pytest.mark.parametrize("part", ["-1", "-3", "0", "3"])
def test_export_is_one_manifold_polyhedron(tmp_path: Path, part: str) -> None:
    """Issue 23, finding 7: ``openscad -o x.stl`` exports each part as one closed 2-manifold
    polyhedron (no CGAL union of cubes, so no "may not be a valid 2-manifold" warning), with
    the design's volume, checkerboard corners included."""
    import dataclasses

    d = random_design(8, palette=True)
    h = d.heights.copy()
    h[::2, ::2], h[1::2, 1::2] = 3.0, 3.0  # checkerboard corners: the pinch edges of a union
    d = dataclasses.replace(d, heights=h)
    (scad,) = emit(EmitContext(design=d, out_dir=tmp_path, mesh=None, options={}))
    proc = run_openscad(tmp_path, "-D", f"part={part}", "-o", "x.stl", str(scad))
    log = proc.stdout + proc.stderr
    assert "2-manifold" not in log, log[-2000:]
    assert "CGAL Polyhedrons in cache: 0" in log, "export went through a CGAL boolean"
    tris = read_stl(tmp_path / "x.stl")
    k = int(part)
    mask = None if k in (-1, -3) else d.palette_index == k
    assert stl_volume(tris) == pytest.approx(expected_volume(d, mask, base=k in (-1, 3)), rel=1e-5)
