"""Issue 22's target for ridges: the two-view ArUco pair (specs/aruco-markers.yaml's markers and
views) built with ``surface.shape: ridges`` at effort draft decodes both markers with OpenCV's
ArUco detector in the ideal, persp (near eye) and lit renders of each view, from the exact renderer
and from POV-Ray's render of the emitted mesh (the build's renders/ PNGs)."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, run_cli
from PIL import Image


def _decodes(path: Path, want: int) -> list[int]:
    import cv2

    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    img = Image.open(path).convert("L")
    big = np.asarray(img.resize((320, 320), Image.Resampling.NEAREST))
    big = np.pad(big, 40, constant_values=255)
    _, ids, _ = detector.detectMarkers(big)
    return [] if ids is None else ids.ravel().tolist()


@pytest.mark.slow
@pytest.mark.povray
@pytest.mark.skipif(shutil.which("povray") is None, reason="POV-Ray not installed")
def test_ridged_aruco_pair_decodes_in_every_render(tmp_path: Path) -> None:
    src = (REPO / "specs" / "aruco-markers.yaml").read_text()
    shutil.copytree(REPO / "specs" / "images", tmp_path / "images")
    text = re.sub(r"^outputs:.*$", "outputs: [3mf, pov]", src, flags=re.M)
    if "shape: ridges" not in text:  # the example spec may already be ridged
        text = text.replace("  base_mm: 1.0\n", "  base_mm: 1.0\n  shape: ridges\n", 1)
    text = re.sub(r"effort: \w+", "effort: draft", text)
    text = re.sub(r"^  segments: true\n", "", text, flags=re.M)
    assert "shape: ridges" in text and "effort: draft" in text
    (tmp_path / "aruco-markers.yaml").write_text(text)
    r = run_cli("build", str(tmp_path / "aruco-markers.yaml"), "--out", str(tmp_path / "out"), "-q")
    assert r.returncode == 0, r.stderr
    renders = tmp_path / "out" / "aruco-markers" / "renders"
    names = sorted(p.name for p in renders.glob("*.png"))
    found = {}
    for view, want in (("id7", 7), ("id23", 23)):
        for figure in ("ideal", "persp", "lit", "pov-ideal", "pov-lit"):
            path = renders / (f"{view}.png" if figure == "pov-ideal" else f"{view}-{figure}.png")
            assert path.exists(), (path.name, names)
            found[(view, figure)] = _decodes(path, want)
    # each view shows its own marker and not the other view's (a view that showed both
    # sides' content would decode both ids)
    missed = {k: v for k, v in found.items() if v != [7 if k[0] == "id7" else 23]}
    assert not missed, (missed, found)
