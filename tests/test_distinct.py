"""viewing.md section 5, "distinct": each view's ideal and lit renders look most like its own
target among all views' targets (compiler/build/metrics.py looks_like / distinct_of), and
metrics.json, the summary and the report say it."""

from __future__ import annotations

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
