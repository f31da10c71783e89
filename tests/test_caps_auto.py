"""surface.shape: auto (issue 22): the build makes the candidates that fit the views (bars always,
ridges when the spec allows them) and keeps the better one in the gated figure, scored on samples
the metrics never use; metrics.json's ``shape`` records both candidates and why one was kept, and
the report says it.  A four-view spec and a palette spec keep bars with the reason recorded;
check accepts auto for every one of them; two builds write the same bytes.  The targets are
seeded random PNGs written by the test; nothing to regenerate.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from compiler.build import pipeline
from compiler.build.metrics import figure_rng
from compiler.build.shapechoice import SCORE_SALT
from compiler.model.pngio import save_png
from compiler.spec import load_spec

SPEC = """\
name: auto
surface: {{size_mm: [16, 16], bars: [8, 8], height_mm: [0.3, 4.0], base_mm: 1.0, shape: auto}}
views:
{views}
optimize: {{seed: 3, effort: draft}}
outputs: [3mf]
{extra}"""

TWO = [("front", 270), ("back", 90)]
FOUR = [("a", 0), ("b", 90), ("c", 180), ("d", 270)]


def _spec(tmp_path: Path, views=TWO, extra: str = "", name: str = "s.yaml") -> Path:
    rng = np.random.default_rng(22)
    lines = []
    for v, az in views:
        if not (tmp_path / f"{v}.png").exists():
            save_png(tmp_path / f"{v}.png", rng.random((8, 8, 3)))
        lines.append(f"  - {{name: {v}, azimuth: {az}, elevation: 40, image: {v}.png}}")
    p = tmp_path / name
    p.write_text(SPEC.format(views="\n".join(lines), extra=extra))
    return p


def _build(spec: Path, out: Path) -> tuple[dict, Path]:
    build = pipeline.compile_spec(spec, out)
    return build.metrics, out / "auto"


def test_check_accepts_auto_for_any_views(tmp_path):
    assert load_spec(_spec(tmp_path)).surface.shape == "auto"
    assert load_spec(_spec(tmp_path, FOUR, name="f.yaml")).surface.shape == "auto"
    pal = "printer: {palette: ['#ffffff', '#000000']}\n"
    assert load_spec(_spec(tmp_path, extra=pal, name="p.yaml")).surface.shape == "auto"
    assert load_spec(_spec(tmp_path, name="r.yaml")).to_dict()["surface"]["shape"] == "auto"


def test_scoring_samples_are_not_the_metrics():
    ours = np.random.default_rng([SCORE_SALT, 3, 0, 3]).random(4)
    theirs = figure_rng(3, 0, "lit").random(4)
    assert not np.allclose(ours, theirs)


def test_two_views_keep_ridges_and_record_both(tmp_path):
    m, out = _build(_spec(tmp_path), tmp_path / "o")
    shape = m["shape"]
    assert shape["kept"] == "ridges" and shape["requested"] == "auto" and shape["figure"] == "lit"
    cands = shape["candidates"]
    assert set(cands) == {"bars", "ridges"}
    for c in cands.values():
        assert set(c["psnr_lit"]) == {"front", "back"}
    assert cands["ridges"]["worst_margin_db"] > cands["bars"]["worst_margin_db"]
    assert "ridges" in shape["why"]
    # the kept design is capped, and its metrics' lit figures are the ridges' (different samples)
    assert json.loads((out / "design.json").read_text())["caps"] is not None
    for v in ("front", "back"):
        assert abs(m["views"][v]["psnr_lit"] - cands["ridges"]["psnr_lit"][v]) < 1.5
    assert "ridges kept:" in (out / "report.html").read_text()


def test_four_views_keep_bars_with_the_reason(tmp_path):
    m, out = _build(_spec(tmp_path, FOUR), tmp_path / "o")
    shape = m["shape"]
    assert shape["kept"] == "bars" and shape["candidates"]["ridges"]["built"] is False
    assert "two opposite azimuth groups" in shape["why"]
    assert json.loads((out / "design.json").read_text()).get("caps") is None
    assert "bars kept:" in (out / "report.html").read_text()


def test_palette_keeps_bars_with_the_reason(tmp_path):
    pal = "printer: {palette: ['#ffffff', '#000000', '#ff0000', '#0000ff']}\n"
    m, _ = _build(_spec(tmp_path, extra=pal), tmp_path / "o")
    assert m["shape"]["kept"] == "bars" and "printer.palette" in m["shape"]["why"]


def test_auto_builds_are_byte_identical(tmp_path):
    spec = _spec(tmp_path)
    _, a = _build(spec, tmp_path / "a")
    _, b = _build(spec, tmp_path / "b")
    for f in ("metrics.json", "design.json", "auto.3mf"):
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


def test_choice_keeps_the_larger_worst_margin_bars_on_a_tie(tmp_path, monkeypatch):
    """The comparison itself, with the figures given: the worst view's PSNR less its min_psnr."""
    from dataclasses import dataclass

    from compiler.build import shapechoice

    @dataclass(frozen=True)
    class Opt:
        name: str
        notes: tuple = ()
        shape: dict | None = None

    spec = load_spec(_spec(tmp_path, extra="quality: {min_psnr: 10}\n"))
    for bars, ridges, kept in (((20, 30), (25, 22), "ridges"), ((20, 30), (19, 40), "bars"),
                               ((20, 30), (20, 20), "bars")):
        given = {k: {"front": f[0], "back": f[1]} for k, f in (("bars", bars), ("ridges", ridges))}
        monkeypatch.setattr(shapechoice, "gated_figures", lambda spec, d, targets, given=given: given[d])
        got = shapechoice.choose_shape(spec, (), lambda: Opt("bars"), lambda: Opt("ridges"), lambda s, o: o.name)
        assert got.name == kept and got.shape["kept"] == kept, (bars, ridges)
        assert got.shape["candidates"]["bars"]["worst_margin_db"] == min(bars) - 10
        assert got.notes and kept in got.notes[-1]
