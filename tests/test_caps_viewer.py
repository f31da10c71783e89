"""The report's 3D viewer of a capped design in Chromium (issue 22): the ArUco pair built with
``surface.shape: ridges`` at effort draft, each view's canvas in the ideal, persp and lit modes
against the compiler's exact renders of the same mode, with test_viewer.py's floors."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

from conftest import REPO, run_cli
from test_viewer import (  # noqa: F401
    MIN_FLAT_DB,
    MIN_LIT_DB,
    area_average,
    browser,
    canvas_at,
    load_render,
    needs_browser,
    open_viewer,
    psnr,
)


@needs_browser
def test_ridged_canvas_matches_the_compilers_renders(browser, tmp_path: Path) -> None:  # noqa: F811
    src = (REPO / "specs" / "aruco-markers.yaml").read_text()
    shutil.copytree(REPO / "specs" / "images", tmp_path / "images")
    text = re.sub(r"^outputs:.*$", "outputs: []", src, flags=re.M)
    if "shape: ridges" not in text:  # the example spec may already be ridged
        text = text.replace("  base_mm: 1.0\n", "  base_mm: 1.0\n  shape: ridges\n", 1)
    text = re.sub(r"^  segments: true\n", "", re.sub(r"effort: \w+", "effort: draft", text), flags=re.M)
    (tmp_path / "aruco-markers.yaml").write_text(text)
    r = run_cli("build", str(tmp_path / "aruco-markers.yaml"), "--out", str(tmp_path / "out"), "-q")
    assert r.returncode == 0, r.stderr
    folder = tmp_path / "out" / "aruco-markers"
    data = json.loads((folder / "viewer" / "data.js").read_text()[len("window.PARALLAX_VIEWER = "):-2])
    assert "Capped bars" in data["notes"][0]
    open_viewer(browser, folder / "report.html")
    figures = []
    for k, v in enumerate(data["views"]):
        for kind, near, lit, floor in (("ideal", False, False, MIN_FLAT_DB),
                                       ("persp", True, False, MIN_FLAT_DB),
                                       ("lit", True, True, MIN_LIT_DB)):
            got = area_average(canvas_at(browser, k, near, lit), v["width"], v["height"])
            figures.append((v["name"], kind, round(psnr(got, load_render(folder, v["name"], kind)), 2), floor))
    print(figures)
    assert not browser.problems(), browser.problems()
    assert not [f for f in figures if f[2] < f[3]], figures
