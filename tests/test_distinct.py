"""viewing.md section 5, "distinct": each view's ideal and lit renders look most like its own
target among all views' targets (compiler/build/metrics.py looks_like / distinct_of), and
metrics.json, the summary and the report say it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from compiler.build.metrics import distinct_by, distinct_of, looks_like, not_distinct
from compiler.model.problem import ViewTarget


def _target(name: str, rgb: np.ndarray, alpha: np.ndarray | None = None) -> ViewTarget:
    return ViewTarget.of(name, 0.0, 45.0, rgb, np.ones(rgb.shape[:2]) if alpha is None else alpha)


def _three(seed: int = 1) -> tuple[ViewTarget, ...]:
    rng = np.random.default_rng(seed)
    return tuple(_target(n, rng.random((12, 10, 3))) for n in "ABC")


def test_render_equal_to_b_looks_like_b() -> None:
    a, b, c = _three()
    got = looks_like(b.rgb, (a, b, c), "B")
    assert got["by"] == "correlation"
    assert got["looks_like"] == "B" and got["distinct"]
    assert got["scores"]["B"] == pytest.approx(1.0)
    assert got["scores"]["A"] < 0.5 and got["scores"]["C"] < 0.5


def test_negative_control_render_of_b_in_view_a_is_not_distinct() -> None:
    a, b, c = _three()
    # view A shows B's picture (dimmed and offset: correlation ignores gain and offset)
    got = looks_like(0.2 + 0.5 * b.rgb, (a, b, c), "A")
    assert got["looks_like"] == "B" and not got["distinct"]
    d = distinct_of({"A": {"ideal": b.rgb, "lit": a.rgb}, "B": {"ideal": b.rgb, "lit": b.rgb},
                     "C": {"ideal": c.rgb, "lit": a.rgb}}, (a, b, c))
    assert not_distinct(d) == [["A", "ideal", "B"], ["C", "lit", "A"]]


def test_mixture_looks_like_its_strongest_part() -> None:
    a, b, c = _three()
    mix = 0.2 * a.rgb + 0.6 * b.rgb + 0.2 * c.rgb
    assert looks_like(mix, (a, b, c), "B")["distinct"]
    assert looks_like(mix, (a, b, c), "C")["looks_like"] == "B"


def test_flat_target_uses_least_mse() -> None:
    rng = np.random.default_rng(3)
    flat = _target("F", np.full((8, 8, 3), 0.7))
    pic = _target("P", rng.random((8, 8, 3)))
    assert distinct_by((flat, pic)) == "mse"
    # a near-flat render at 0.69: correlation with a flat target is 0 (undefined), MSE says F
    near = np.full((8, 8, 3), 0.69) + 0.001 * rng.random((8, 8, 3))
    got = looks_like(near, (flat, pic), "F")
    assert got["by"] == "mse" and got["looks_like"] == "F" and got["distinct"]
    assert got["scores"]["F"] < 1e-3 < got["scores"]["P"]
    # negative control: the picture rendered in F's view is not distinct
    assert looks_like(pic.rgb, (flat, pic), "F")["looks_like"] == "P"


def test_transparent_target_weighs_its_own_opaque_part() -> None:
    rng = np.random.default_rng(4)
    a, b = rng.random((8, 8, 3)), rng.random((8, 8, 3))
    alpha = np.zeros((8, 8))
    alpha[:4] = 1.0
    ta, tb = _target("A", a, alpha), _target("B", b)
    render = b.copy()
    render[:4] = a[:4]  # A's opaque half exactly, B's picture elsewhere
    got = looks_like(render, (ta, tb), "A")
    assert got["by"] == "mse" and got["scores"]["A"] == pytest.approx(0.0) and got["distinct"]


def test_two_views_of_one_target_tie_and_are_distinct() -> None:
    rng = np.random.default_rng(5)
    pic = rng.random((6, 6, 3))
    t = (_target("A", pic), _target("B", pic.copy()))
    assert looks_like(pic, t, "A")["distinct"] and looks_like(pic, t, "B")["distinct"]


def test_one_view_is_trivially_distinct() -> None:
    (a,) = _three()[:1]
    flat_render = np.full(a.rgb.shape, 0.5)  # correlation 0 with its one target: still distinct
    d = distinct_of({"A": {"ideal": flat_render, "lit": a.rgb}}, (a,))
    assert d["A"]["ideal"]["distinct"] and d["A"]["ideal"]["looks_like"] == "A"
    assert not_distinct(d) == []


# ----------------------------------------------------------------------------- builds

SPEC = """\
name: {name}
surface: {{size_mm: [16, 16], bars: [8, 8], height_mm: [0.3, 4.0], base_mm: 1.0{shape}}}
views:
{views}
optimize: {{seed: 3, effort: draft}}
outputs: [obj]
"""
VIEWS = ("  - {name: front, azimuth: 270, elevation: 40, image: a.png}",
         "  - {name: back, azimuth: 90, elevation: 40, image: b.png}")


def _build(tmp_path, n_views: int, shape: str = "", name: str = "tiny") -> tuple[dict, object]:
    from compiler.build import pipeline
    from compiler.model.pngio import save_png

    rng = np.random.default_rng(22)
    for png in ("a.png", "b.png"):
        save_png(tmp_path / png, rng.random((8, 8, 3)))
    spec = tmp_path / f"{name}.yaml"
    spec.write_text(SPEC.format(name=name, shape=f", shape: {shape}" if shape else "",
                                views="\n".join(VIEWS[:n_views])))
    res = pipeline.compile_spec(spec, tmp_path / "out", quiet=True)
    return res.metrics, tmp_path / "out" / name


def _png(path) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"), dtype=np.float64) / 255.0


def _check_from_renders(metrics: dict, folder, names: list[str]) -> None:
    """metrics.json's distinct is the rule applied to the written exact renders (8-bit PNGs of
    the same arrays): the same winner, scores within the PNG's rounding."""
    from compiler.model.outputs import view_render

    targets = tuple(_target(n, _png(folder / view_render(n, "target"))) for n in names)
    written = json.loads((folder / "metrics.json").read_text())
    assert written["not_distinct"] == metrics["not_distinct"]
    for n in names:
        for fig in ("ideal", "lit"):
            d = written["views"][n]["distinct"][fig]
            again = looks_like(_png(folder / view_render(n, fig)), targets, n)
            assert set(d["scores"]) == set(names) and d["by"] == "correlation"
            assert d["looks_like"] == again["looks_like"] and d["distinct"] == again["distinct"]
            for k in names:
                assert d["scores"][k] == pytest.approx(again["scores"][k], abs=0.02)
            assert ([n, fig, d["looks_like"]] in written["not_distinct"]) == (not d["distinct"])


def test_two_view_build_carries_distinct(tmp_path):
    metrics, folder = _build(tmp_path, 2)
    _check_from_renders(metrics, folder, ["front", "back"])


def test_one_view_build_is_trivially_distinct(tmp_path):
    metrics, folder = _build(tmp_path, 1)
    _check_from_renders(metrics, folder, ["front"])
    assert metrics["not_distinct"] == []
    assert metrics["views"]["front"]["distinct"]["ideal"]["looks_like"] == "front"
    assert metrics["views"]["front"]["distinct"]["lit"]["distinct"] is True


def test_ridged_build_is_measured_on_its_capped_renders(tmp_path):
    metrics, folder = _build(tmp_path, 2, shape="ridges", name="ridged")
    assert metrics["shape"]["kept"] == "ridges"
    _check_from_renders(metrics, folder, ["front", "back"])
    # painted faces turned toward each view: each view shows its own picture
    assert metrics["not_distinct"] == []
