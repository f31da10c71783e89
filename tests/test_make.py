"""make and the example specs.

Fast: every specs/*.yaml passes ``check``; specs/make_images.py regenerates the committed
images.  Slow: a temporary copy of the repository's Makefile over three tiny specs (two share
an image) shows that a second ``make`` builds nothing and touching one image rebuilds exactly
the specs that use it; the ArUco example really is readable by OpenCV from both sides.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, TINY, run_cli, write_images
from PIL import Image

SPECS = sorted((REPO / "specs").glob("*.yaml"))


@pytest.mark.parametrize("spec", SPECS, ids=[s.stem for s in SPECS])
def test_example_specs_check(spec: Path) -> None:
    r = run_cli("check", str(spec))
    assert r.returncode == 0, r.stderr


def test_example_set_covers_the_issue() -> None:
    assert len(SPECS) >= 6
    from compiler.spec import load_spec

    specs = {s.stem: load_spec(s) for s in SPECS}
    assert any(s.repeat and len(s.views) == 4 for s in specs.values()), "CMYK with a unit"
    assert any(len(s.views) == 5 for s in specs.values())
    assert any(s.printer.palette and len(s.printer.palette) == 4 for s in specs.values())
    bw = specs["paper-bw"]
    assert bw.surface.bars == (32, 32) and bw.grid.w == 1.0
    assert [v.azimuth for v in bw.views] == [0.0, 180.0] and bw.views[0].elevation == 45
    assert bw.surface.height_mm == (0.1, 4.0) and bw.surface.base_mm == 1.0
    names = [s.name for s in specs.values()]
    assert len(set(names)) == len(names), "two specs may not share an output folder"


def test_make_images_reproduces_committed_images(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, str(REPO / "specs" / "make_images.py"), "--out",
                        str(tmp_path)], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    made = sorted(p.name for p in tmp_path.iterdir())
    assert made == sorted(p.name for p in (REPO / "specs" / "images").iterdir())
    for name in made:
        a = np.asarray(Image.open(tmp_path / name).convert("RGBA"), np.float64)
        b = np.asarray(Image.open(REPO / "specs" / "images" / name).convert("RGBA"), np.float64)
        assert a.shape == b.shape and np.abs(a - b).mean() < 1.0, name


# ----------------------------------------------------------------------------- make


def _make(root: Path, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run(
        ["make", "--no-print-directory", f"PY={sys.executable}", f"STAMP={root / '.installed'}",
         *args], cwd=root, capture_output=True, text=True, env=env, timeout=600, check=False)


@pytest.fixture
def make_tree(tmp_path: Path) -> Path:
    """A copy of the Makefile over specs a (img.png), b (img2.png), c (img.png)."""
    root = tmp_path / "repo"
    (root / "specs").mkdir(parents=True)
    shutil.copy(REPO / "Makefile", root / "Makefile")
    shutil.copy(REPO / "pyproject.toml", root / "pyproject.toml")
    write_images(root / "specs")
    shutil.copy(root / "specs" / "img.png", root / "specs" / "img2.png")
    for stem, image in (("a", "img.png"), ("b", "img2.png"), ("c", "img.png")):
        text = TINY.replace("name: tiny", f"name: design-{stem}").replace("img.png", image)
        (root / "specs" / f"{stem}.yaml").write_text(text)
    (root / ".installed").touch()
    return root


def _stamps(root: Path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in (root / "out" / ".stamps").iterdir()}


def _bump(p: Path) -> None:
    time.sleep(0.01)
    os.utime(p)  # now: newer than every stamp, older than the stamps a rebuild writes


def _planned(root: Path) -> list[str]:
    r = _make(root, "-n")
    assert r.returncode == 0, r.stderr
    return sorted(line.split(" build ")[1].split()[0] for line in r.stdout.splitlines()
                  if " -m compiler build " in line)


@pytest.mark.slow
def test_make_twice_and_touching_an_image(make_tree: Path) -> None:
    root = make_tree
    r = _make(root, "-j2")
    assert r.returncode == 0, r.stdout + r.stderr
    assert sorted((root / "out").iterdir()) == sorted(
        [root / "out" / n for n in (".deps", ".stamps", "design-a", "design-b", "design-c")])
    dep = (root / "out" / ".deps" / "b.mk").read_text()
    assert "specs/b.yaml" in dep and "specs/img2.png" in dep and "templates/" in dep
    # a second make does nothing
    assert _make(root, "-q").returncode == 0
    assert _planned(root) == []
    r = _make(root)
    assert r.returncode == 0 and " -m compiler build " not in r.stdout
    # touching the image of b rebuilds b only; the shared image rebuilds a and c
    _bump(root / "specs" / "img2.png")
    assert _planned(root) == ["specs/b.yaml"]
    _bump(root / "specs" / "img.png")
    assert _planned(root) == ["specs/a.yaml", "specs/b.yaml", "specs/c.yaml"]
    before = _stamps(root)
    os.utime(root / "specs" / "img.png", (before["a"] / 1e9 - 10,) * 2)
    r = _make(root, "-j2")
    assert r.returncode == 0, r.stderr
    after = _stamps(root)
    assert after["b"] != before["b"] and after["a"] == before["a"] and after["c"] == before["c"]
    assert _planned(root) == []


@pytest.mark.slow
def test_make_bad_spec_writes_nothing(make_tree: Path) -> None:
    root = make_tree
    assert _make(root, "-j2").returncode == 0
    before = {p: p.stat().st_mtime_ns for p in (root / "out").rglob("*")}
    (root / "specs" / "bad.yaml").write_text(TINY.replace("elevation: 45", "elevation: 95", 1))
    r = _make(root)
    assert r.returncode != 0
    assert "bad.yaml:12:" in r.stderr and "views[0].elevation" in r.stderr
    assert {p: p.stat().st_mtime_ns for p in (root / "out").rglob("*")} == before


@pytest.mark.slow
def test_aruco_markers_readable_from_both_sides(tmp_path: Path) -> None:
    import cv2

    src = (REPO / "specs" / "aruco-markers.yaml").read_text()
    shutil.copytree(REPO / "specs" / "images", tmp_path / "images")
    text = re.sub(r"^outputs:.*$", "outputs: []", src, flags=re.M)
    (tmp_path / "aruco-markers.yaml").write_text(text)
    r = run_cli("build", str(tmp_path / "aruco-markers.yaml"), "--out", str(tmp_path / "out"),
                "-q")
    assert r.returncode == 0, r.stderr
    detector = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    for view, want, figure in (("id7", 7, "ideal"), ("id23", 23, "ideal"), ("id7", 7, "lit"),
                               ("id23", 23, "lit")):
        img = Image.open(tmp_path / "out" / "aruco-markers" / "renders" / f"{view}-{figure}.png")
        big = np.asarray(img.convert("L").resize((320, 320), Image.Resampling.NEAREST))
        big = np.pad(big, 40, constant_values=255)
        _, ids, _ = detector.detectMarkers(big)
        assert ids is not None and want in ids.ravel().tolist(), (view, figure, ids)


def test_make_refuses_two_specs_with_one_name_before_building(make_tree: Path) -> None:
    """Issue 25: every spec is checked (design names unique across specs/) before any build,
    so `make -j2` cannot publish one and then fail, and `make -q` never says up to date."""
    root = make_tree
    b = root / "specs" / "b.yaml"
    b.write_text(b.read_text().replace("name: design-b", "name: design-a"))
    r = _make(root, "-j2")
    assert r.returncode != 0
    assert "specs/b.yaml:1:7: name: design name 'design-a' is also the name of specs/a.yaml" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    out = root / "out"
    assert not out.exists() or not [p for p in out.iterdir() if p.name.startswith("design-")]
    assert _make(root, "-q").returncode != 0
    b.write_text(b.read_text().replace("name: design-a", "name: design-b"))
    assert _make(root, "-n").returncode == 0
