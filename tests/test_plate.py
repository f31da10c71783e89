"""One filament per layer over the plate (``printer.changes: layer``, issue 23): compiler/fdm/plate.py,
bandopt.fit_plate_pixel and the spec key.

- ``printer.changes: layer`` reaches the design's spec dict and BandRules; ``tool`` (the default)
  keeps design.json's printer dict as it was;
- optimal_plan is the brute-force optimum over every plan of a tiny plate (runs >= min_band_layers);
- plate_cost sums a per-bar cost exactly (a plan's plate cost = the sum of its bars' costs);
- fit_plate_pixel's bands follow one plan (every bar's bands are the plan cut at its height, what
  swaps.plate_runs accepts), keep the band rules, its pixel loss is the exact renderer's, never
  rises, and beats the naive plans (the single best filament; the layers split evenly among the
  filaments) on that loss;
- fdm.project.banded turns any bands of a layer-swap design into one plan (identity on a plan);
- negative control: per-bar bands (changes: tool) are refused by plate_runs and by check_bands
  with per-layer rules.

No reference files; nothing to regenerate.
"""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest
from test_bandopt import _banded_loss, _setup

from compiler.fdm.bands import BandRules, Bands, check_bands, layer_counts
from compiler.fdm.plate import bar_runs, optimal_plan, plan_bands, plate_cost, plate_runs
from compiler.model.design import Design
from compiler.model.geometry import Grid
from compiler.optimize.bandopt import fit_bands_pixel, fit_plate_pixel, plate_pixel_loss
from compiler.spec import parse_spec

RULES = BandRules(layer_mm=0.2, min_band_layers=2, changes="layer")
PAL = np.array([[1, 1, 1], [0, 0, 0], [0.9, 0.1, 0.1], [0.1, 0.3, 0.9]], float)

SPEC = """\
name: swap
surface: {size_mm: [8, 8], bars: [8, 8], height_mm: [0.2, 2.0], base_mm: 1.0}
printer:
  dpi: 254
  palette: ["#ffffff", "#000000"]
views:
  - {azimuth: 0, elevation: 45, color: "#ffffff"}
"""


def test_changes_layer_reaches_the_spec_dict_and_the_rules() -> None:
    s = parse_spec(SPEC.replace("  dpi: 254\n", "  dpi: 254\n  changes: layer\n"), stem="t")
    assert s.printer.changes == "layer"
    d = s.to_dict()
    assert d["printer"]["changes"] == "layer"
    rules = BandRules.of_spec(d)
    assert rules is not None and rules.per_layer
    default = parse_spec(SPEC, stem="t").to_dict()
    assert "changes" not in default["printer"]  # design.json of tool-change designs unchanged
    assert not BandRules.of_spec(default).per_layer


def _all_plans(depth: int, p: int, m: int):
    """Every plan of ``depth`` layers: runs >= m (one run when depth < 2 m), merged."""
    for labels in itertools.product(range(p), repeat=depth):
        runs = [(j + 1, k) for j, k in enumerate(labels)
                if j + 1 == depth or labels[j + 1] != k]
        lens = np.diff([0, *[e for e, _ in runs]])
        if len(runs) == 1 or (depth >= 2 * m and lens.min() >= m):
            yield runs


@pytest.mark.parametrize(("depth", "m"), [(6, 2), (7, 3), (3, 2), (5, 1)])
def test_optimal_plan_is_the_brute_force_optimum(depth: int, m: int) -> None:
    rng = np.random.default_rng(depth * 10 + m)
    cost = rng.uniform(0, 1, (depth, 3))
    plan, c = optimal_plan(cost, m)

    def total(runs):
        return sum(cost[j, k] for j0, (e, k) in zip([0, *[e for e, _ in runs]], runs, strict=False)
                   for j in range(j0, e))

    best = min(_all_plans(depth, 3, m), key=total)
    assert c == pytest.approx(total(best))
    assert total(plan) == pytest.approx(total(best))
    assert plan in list(_all_plans(depth, 3, m))


def test_plate_cost_is_the_sum_of_the_bars() -> None:
    rng = np.random.default_rng(5)
    n, depth, p = 7, 6, 3
    cost, top = rng.uniform(0, 1, (n, depth, p)), rng.uniform(0, 1, (n, p))
    layers = rng.integers(1, depth + 1, n)
    layers[0] = depth
    pc = plate_cost(cost, layers, top)
    for plan in [[(2, 0), (4, 1), (6, 2)], [(6, 1)], [(3, 2), (6, 0)]]:
        per_bar = 0.0
        for b, runs in enumerate(bar_runs(plan, layers)):
            j0 = 0
            for e, k in runs:
                per_bar += cost[b, j0:e, k].sum()
                j0 = e
            per_bar += top[b, runs[-1][1]]
        labels = np.concatenate([[k] * (e - j0) for j0, (e, k) in
                                 zip([0, *[e for e, _ in plan]], plan, strict=False)])
        assert pc[np.arange(depth), labels].sum() == pytest.approx(per_bar)


def _design(h: np.ndarray, bands: Bands, pal: np.ndarray, rules: BandRules = RULES) -> Design:
    g = Grid(float(h.shape[1]), float(h.shape[0]), h.shape[1], h.shape[0], 1.0)
    top = bands.top_index()
    palette = tuple("#" + "".join(f"{round(255 * x):02x}" for x in c) for c in pal)
    printer = {"process": "fdm", "palette": list(palette), "layer_mm": rules.layer_mm,
               "min_band_layers": rules.min_band_layers, "changes": rules.changes}
    return Design("swap", g, h, pal[top.reshape(-1)].reshape(*h.shape, 3), bands=bands,
                  palette=palette, palette_index=top, base_color=(1.0, 1.0, 1.0),
                  spec={"printer": printer})


def _naive_plans(depth: int, p: int) -> list[list[tuple[int, int]]]:
    single = [[(depth, k)] for k in range(p)]
    even = [(round(depth * (i + 1) / p), i) for i in range(p)]
    return [*single, [r for r in even if r[0] > 0]]


def test_fit_plate_pixel_one_plan_exact_loss_beats_naive_plans() -> None:
    rng = np.random.default_rng(11)
    g, h, terms = _setup(rng.uniform(0, 1, (8, 8, 3)), rng.uniform(0, 1, (8, 8, 3)))
    bands, info = fit_plate_pixel(h, g, terms, PAL, RULES)
    check_bands(bands, h, bands.top_index(), len(PAL), RULES)
    plan = info["plan"]
    layers = layer_counts(h, RULES.layer_mm).reshape(-1)
    for b, runs in enumerate(bar_runs(plan, layers)):  # every bar: the plan cut at its height
        assert [(e, k) for e, k in runs] == [(round(z1 / 0.2), k) for _, z1, k in
                                               bands.of_bar(*divmod(b, 8))]
    runs = plate_runs(_design(h, bands, PAL))
    assert len(runs) >= 2
    loss = info["loss"][-1]
    assert _banded_loss(h, g, terms, bands, PAL) == pytest.approx(loss, rel=1e-5)
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(info["losses"]))
    assert plate_pixel_loss(h, g, terms, PAL, RULES, plan) == pytest.approx(loss, rel=1e-9)
    depth = int(layers.max())
    naive = [plate_pixel_loss(h, g, terms, PAL, RULES, p) for p in _naive_plans(depth, len(PAL))]
    assert loss < min(naive), (loss, naive)
    # a plate is a constraint: here the per-bar bands do better (seeded, measured)
    _, free_info = fit_bands_pixel(h, g, terms, PAL, replace(RULES, changes="tool"))
    assert free_info["loss"][-1] <= loss + 1e-9


def test_plate_step_white_target_is_one_run() -> None:
    """An all-white target: one white run over the plate, no change."""
    white = np.ones((8, 8, 3))
    g, h, terms = _setup(white, white)
    _, info = fit_plate_pixel(h, g, terms, PAL, RULES)
    assert info["plan"] == [(int(layer_counts(h, 0.2).max()), 0)]


def test_per_bar_bands_are_not_a_plan() -> None:
    """Negative control: per-bar (changes: tool) bands of a random target hold two filaments at
    some height; plate_runs and check_bands with per-layer rules refuse them."""
    rng = np.random.default_rng(11)
    g, h, terms = _setup(rng.uniform(0, 1, (8, 8, 3)), rng.uniform(0, 1, (8, 8, 3)))
    tool = replace(RULES, changes="tool")
    bands, _ = fit_bands_pixel(h, g, terms, PAL, tool)
    check_bands(bands, h, bands.top_index(), len(PAL), tool)
    with pytest.raises(ValueError, match="not one per layer"):
        plate_runs(_design(h, bands, PAL))
    with pytest.raises(AssertionError, match="two filaments"):
        check_bands(bands, h, bands.top_index(), len(PAL), RULES)


def test_banded_projects_any_bands_onto_one_plan() -> None:
    from compiler.fdm.project import banded

    rng = np.random.default_rng(11)
    g, h, terms = _setup(rng.uniform(0, 1, (8, 8, 3)), rng.uniform(0, 1, (8, 8, 3)))
    free, _ = fit_bands_pixel(h, g, terms, PAL, replace(RULES, changes="tool"))
    d = banded(_design(h, free, PAL), RULES)
    check_bands(d.bands, h, d.palette_index, len(PAL), RULES)
    assert len(plate_runs(d)) >= 1
    planned, info = fit_plate_pixel(h, g, terms, PAL, RULES)
    again = banded(_design(h, planned, PAL), RULES).bands
    assert np.array_equal(again.top, planned.top) and np.array_equal(again.index, planned.index)
    assert np.array_equal(again.start, plan_bands(info["plan"], h, 0.2).start)
