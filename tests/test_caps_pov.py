"""POV-Ray's lit validation of capped designs (issue 22, compiler/validate/views.py).

A ridge about as steep as the view's elevation shows its far slope nearly edge-on: a sliver
a few hundredths of a bar wide.  The bars' lit lattice (s / 2 regular rays a side, the same
phase in every bar) lands on it in every bar of a row or in none, so the build's POV-Ray lit
figure of two-photos (ridged, draft) sat 0.45-1.0 dB off the exact one (rows 1-4 of fruit
18/255 too bright).  A capped design's lit figure is rendered with at least
``CAPPED_LIT_SUPERSAMPLE`` rays a side; bars keep s / 2 (their outputs keep their bytes).
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from compiler.emit.pov import write_scene
from compiler.model.design import Caps, Design
from compiler.model.geometry import Grid
from compiler.model.problem import View, ViewTarget
from compiler.model.quality import psnr, weighted_mse
from compiler.model.surface import surface_of
from compiler.model.viewing import Viewing
from compiler.render.capfigures import capped_figure_images
from compiler.validate.views import CAPPED_LIT_SUPERSAMPLE, lit_supersample
from compiler.validate.views import validate as validate_scene

needs_povray = pytest.mark.skipif(shutil.which("povray") is None, reason="POV-Ray not installed")


def ridged(n: int = 12, cap: float = 0.52, views=((90.0, 40.0),)) -> Design:
    """two-photos' geometry in small: 1.25 mm bars 1.05 mm high, ridges along x of 0.52 mm
    (slopes of 39.8 degrees), the two slopes in very different colours."""
    g = Grid(1.25 * n, 1.25 * n, n, n, 1.0)
    rng = np.random.default_rng(7)
    colors = np.zeros((n, n, 2, 3))
    colors[..., 0, :] = (0.3, 0.55, 0.95)  # face 0 looks -y: the far, grazing slope
    colors[..., 1, :] = rng.uniform(0.1, 0.3, (n, n, 3))
    caps = Caps("ridges", "x", np.full((n, n), cap), colors)
    vs = tuple(View(f"v{k}", az, el) for k, (az, el) in enumerate(views))
    return Design("ridged", g, np.full((n, n), 1.05), colors[..., 1, :].copy(), views=vs,
                  base_color=(0.5, 0.5, 0.5), caps=caps)


def test_lit_lattice_is_dense_for_caps_only():
    bars = Design("flat", Grid(10.0, 10.0, 4, 4, 1.0), np.ones((4, 4)), np.zeros((4, 4, 3)))
    assert [lit_supersample(bars, s) for s in (1, 2, 3, 8)] == [1, 1, 1, 4]
    d = ridged(4)
    assert lit_supersample(d, 3) == CAPPED_LIT_SUPERSAMPLE
    assert lit_supersample(d, CAPPED_LIT_SUPERSAMPLE + 4) == CAPPED_LIT_SUPERSAMPLE + 4


@pytest.mark.povray
@needs_povray
def test_pov_lit_of_grazing_ridges_agrees_with_the_exact_lit(tmp_path):
    d = ridged()
    rng = np.random.default_rng(3)
    n = d.grid.nx
    targets = tuple(ViewTarget.of(v.name, v.azimuth, v.elevation, rng.uniform(0, 1, (n, n, 3)),
                                  np.ones((n, n))) for v in d.views)
    surf = surface_of(d)
    viewing = Viewing(5.0, 350.0, "overcast")
    exact = {}
    for t in targets:
        im = {f: capped_figure_images(surf, t.azimuth, t.elevation, n, n, 16, f, viewing,
                                      np.random.default_rng(11))[0] for f in ("ideal", "lit")}
        exact[t.name] = im
    write_scene(d, tmp_path, geometry="mesh")
    m = validate_scene(d, targets, tmp_path / "ridged.pov", exact,
                       {"photo": False, "sweep": False, "supersample": 8})
    assert m["povray"]["supersample_lit"] == CAPPED_LIT_SUPERSAMPLE
    for t in targets:
        v = m["views"][t.name]
        lit = psnr(weighted_mse(exact[t.name]["lit"], t.rgb, t.alpha))
        assert abs(v["psnr_pov_lit"] - lit) <= 0.25, (t.name, v["psnr_pov_lit"], lit)
        assert v["agree_db_lit"] >= 35.0, v
