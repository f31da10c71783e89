"""report.html: complete, self-contained, and it loads in a browser.

Checks compiler/report.py and templates/report.html.tmpl on a random small design with
synthetic renders (so only the ``chromium`` test needs an external program):

- every view has target | exact | POV-Ray | photo with MSE/PSNR, the curves are inline SVG,
  the height and colour maps, grid facts, triangle counts and the file list are present;
- every ``src``/``href`` is a relative link to a file that exists (no network, nothing
  outside the build folder), and names are HTML-escaped;
- (marker ``chromium``) headless Debian Chromium opens the page, every <img> completes
  with a non-zero natural size (the page's own load handler counts them into
  ``data-images`` / ``data-broken``), and the console stays silent.

No reference files.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import urllib.parse
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from compiler.design import Design
from compiler.geometry import Grid
from compiler.problem import View, ViewTarget
from compiler.report import curve_plot, height_image, write_report

CHROMIUM = "/usr/bin/chromium"


def make_build(tmp: Path, photo: bool = True) -> tuple[Design, tuple, dict, list]:
    rng = np.random.default_rng(3)
    g = Grid(32.0, 24.0, 8, 6, 1.2)
    views = (View("front", 270.0, 45.0), View("top", 0.0, 90.0),
             View("odd", 137.5, 25.0))
    d = Design("rep", g, rng.uniform(0.5, 6.0, g.shape), rng.uniform(0, 1, (*g.shape, 3)),
               views=views)
    targets = tuple(ViewTarget.of(v.name, v.azimuth, v.elevation, rng.uniform(0, 1, (6, 8, 3)),
                               rng.uniform(0, 1, (6, 8))) for v in views)
    renders = tmp / "renders"
    renders.mkdir(parents=True)
    metrics: dict = {"views": {}, "povray": {"seconds": 1.25, "supersample": 4,
                                             "version": "3.7.0.10"},
                     "mesh": {"triangles": 1234, "vertices": 620}}
    for v in views:
        for suffix in ("", "-ideal", "-persp", "-lit", "-cone", "-pov-lit") + (("-photo",) if photo else ()):
            a = rng.integers(0, 256, (6, 8, 3) if suffix != "-photo" else (48, 64, 3))
            Image.fromarray(a.astype(np.uint8), "RGB").save(renders / f"{v.name}{suffix}.png")
        metrics["views"][v.name] = {"mse_ideal": 0.0123, "psnr_ideal": 19.1, "mse_pov": 0.0124,
                                    "psnr_pov": 19.07, "agree_mad": 0.001, "agree_psnr": 41.0,
                                    "agree_frac_4_255": 0.999, "agree_psnr_lit": 39.5,
                                    "agree_frac_4_255_lit": 0.98, "mse_lit": 0.02, "psnr_lit": 16.99,
                                    "mse_persp": 0.013, "psnr_persp": 18.86, "mse_cone": 0.015,
                                    "psnr_cone": 18.24, "mse_cone_worst": 0.02, "psnr_cone_worst": 16.99,
                                    "psnr_floor_ideal": 12.0, "psnr_floor_cone": 12.0,
                                    "psnr_floor_persp": 12.0, "psnr_floor_lit": 12.0}
    frames = [Image.fromarray(rng.integers(0, 256, (20, 30, 3)).astype(np.uint8), "RGB")
              for _ in range(3)]
    frames[0].save(renders / "sweep.gif", save_all=True, append_images=frames[1:], loop=0)
    (tmp / "rep.pov").write_text("// scene\n")
    history = [{"step": i, "loss": 0.3 * 0.9 ** i, "exact_mse": 0.35 * 0.92 ** i}
               for i in range(40)]
    return d, targets, metrics, history


def links(html: str) -> list[str]:
    return re.findall(r'(?:src|href)="([^"]*)"', html)


def test_report_contents(tmp_path):
    d, targets, metrics, history = make_build(tmp_path)
    path = write_report(d, targets, metrics, history, tmp_path)
    assert path == tmp_path / "report.html"
    html = path.read_text()
    for v in d.views:
        for suffix in ("-target", "-ideal", "-persp", "-lit", "-cone", "", "-pov-lit", "-photo"):
            assert f'src="renders/{v.name}{suffix}.png"' in html
    assert html.count("MSE 0.01230, PSNR 19.10 dB") == 3
    assert html.count("MSE 0.01240, PSNR 19.07 dB") == 3
    assert html.count("lit: MSE 0.02000, PSNR 16.99 dB") == 3
    assert html.count("cone mean 18.24 dB, worst 16.99 dB") == 3
    assert "floor (best flat plate): ideal 12.00, cone 12.00, persp 12.00, lit 12.00 dB" in html
    assert "ideal 41.0 dB, lit 39.5 dB apart (99.9% / 98.0% of pixels within 4/255" in html
    assert html.count("<polyline") == 2 and "<svg" in html
    assert 'src="renders/heightmap.png"' in html and 'src="renders/colormap.png"' in html
    assert "8 x 6 bars" in html and "4 mm" in html  # grid, bar width
    assert re.search(r"triangles</td><td>[\d,]+</td>", html)
    assert "rep.pov" in html and "renders/sweep.gif" in html
    assert "POV-Ray 3.7.0.10, 4x4 samples per pixel, 1.2 s" in html
    for link in links(html):
        assert not re.match(r"^[a-z]+:", link), link  # relative: no http:, file:, data:
        target = tmp_path / urllib.parse.unquote(link)
        assert target.is_file(), link
        assert tmp_path in target.resolve().parents
    with Image.open(tmp_path / "renders" / "front-target.png") as im:
        assert im.mode == "RGBA" and im.size == (8, 6)


def test_report_without_photos_history_or_metrics(tmp_path):
    d, targets, _, _ = make_build(tmp_path, photo=False)
    html = write_report(d, targets, {}, [], tmp_path).read_text()
    assert "not rendered" in html and "No optimisation history" in html
    assert "-photo.png" not in html.split("<h2>Files</h2>")[0]


def test_names_are_escaped(tmp_path):
    d, targets, metrics, history = make_build(tmp_path)
    (tmp_path / "a<b>.txt").write_text("x")
    html = write_report(d, targets, metrics, history, tmp_path).read_text()
    assert "a<b>.txt" not in html and "a&lt;b&gt;.txt" in html


def test_curve_plot_scales():
    p = curve_plot([{"step": 0, "loss": 1.0}, {"step": 1, "loss": 0.01, "exact_mse": 0.02}])
    assert p["log"] and [s["name"] for s in p["series"]] == ["loss", "exact_mse"]
    ys = [float(xy.split(",")[1]) for xy in p["series"][0]["points"].split()]
    assert ys[0] == p["pad_t"] and ys[1] == pytest.approx(p["pad_t"] + p["inner_h"])
    assert not curve_plot([{"step": 0, "loss": 0.0}, {"step": 1, "loss": -1.0}])["log"]
    assert curve_plot([])["series"] == []


def test_height_image_ramp():
    img = height_image(np.array([[0.0, 1.0, 2.0]]))
    assert img.shape == (1, 3, 3) and np.all((img >= 0) & (img <= 1))
    assert img[0, 2, 0] > img[0, 0, 0]  # yellow at the top


@pytest.mark.chromium
@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="chromium not installed")
def test_report_loads_in_headless_chromium(tmp_path):
    out = tmp_path / "build"
    d, targets, metrics, history = make_build(out)
    path = write_report(d, targets, metrics, history, out)
    n_img = path.read_text().count("<img ")
    profile = tmp_path / "profile"
    proc = subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--no-first-run", f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0",
         "--virtual-time-budget=5000", "--dump-dom", path.as_uri()],
        capture_output=True, text=True, timeout=120, check=False,
        env={"HOME": str(tmp_path), "PATH": "/usr/bin:/bin"},
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    body = re.search(r"<body([^>]*)>", proc.stdout)
    assert body, proc.stdout[:2000]
    assert f'data-images="{n_img}"' in body.group(1), body.group(1)
    assert 'data-broken="0"' in body.group(1), body.group(1)
    console = [ln for ln in proc.stderr.splitlines() if ":CONSOLE" in ln]
    assert not console, console
    shutil.rmtree(profile, ignore_errors=True)
