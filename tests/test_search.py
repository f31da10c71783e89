"""The effort ladder and the floor guard (compiler/optimize/search.py, issue 14).

- more effort is never worse: best <= normal <= draft in the exact loss of the scoring set,
  on several small cases (the ladder's construction, checked);
- a symmetric start is not a stationary point: four solid colours seen from four sides with a
  repeating unit (every bar alike at the start) end well above the flat plate;
- the floor guard runs its rescue searches exactly when the best candidate fails the floor,
  and floor_failures reads per-term losses correctly;
- a build reports views below their floor in metrics.json and, with quality.below_floor:
  fail, exits 1.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY

from compiler.build.metrics import psnr
from compiler.model.geometry import Grid
from compiler.model.problem import OptimizeConfig, Problem, ViewTarget
from compiler.model.viewing import Viewing
from compiler.optimize import optimize
from compiler.optimize import search as search_mod


def _problem(kind: str, n: int = 8, viewing: Viewing | None = None) -> Problem:
    rng = np.random.default_rng({"solid": 1, "random": 2, "stripes": 3}[kind])
    g = Grid(float(n), float(n), n, n, 1.0)
    views = []
    for i, (az, el) in enumerate([(0.0, 45.0), (180.0, 45.0)]):
        if kind == "solid":
            rgb = np.broadcast_to(np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]][i]), (n, n, 3)).copy()
        elif kind == "random":
            rgb = rng.uniform(0, 1, (n, n, 3))
        else:
            rgb = np.repeat(((np.arange(n) // 2 + i) % 2)[None, :, None], n, 0).repeat(3, 2).astype(float)
        views.append(ViewTarget.of(f"v{i}", az, el, rgb, np.ones((n, n))))
    return Problem(g, 0.2, 3.0, tuple(views), viewing=viewing or Viewing())


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["solid", "random", "stripes"])
def test_more_effort_is_never_worse(kind):
    p = _problem(kind)
    score = {e: optimize(p, OptimizeConfig(0, e, 600.0, {})).stats["score"] for e in ("draft", "normal", "best")}
    assert score["best"] <= score["normal"] <= score["draft"], score


def test_the_ladder_contains_the_levels_below():
    for lower, upper in (("draft", "normal"), ("normal", "best")):
        assert search_mod.ladder(upper)[: len(search_mod.ladder(lower))] == search_mod.ladder(lower)


def test_a_symmetric_start_is_not_where_it_ends():
    """Issue 14's first case, smaller: four solid colours at azimuths 0/90/180/270, elevation
    30, a repeating unit; every bar starts alike, which used to be a stationary point (the flat
    plate's MSE in every view)."""
    n = 16
    g = Grid(float(n), float(n), n, n, 1.0)
    cols = {"cyan": (0.0, 0.68, 0.94), "magenta": (0.93, 0.0, 0.55), "yellow": (1.0, 0.95, 0.0),
            "black": (0.0, 0.0, 0.0)}
    views = tuple(ViewTarget.of(name, az, 30.0, np.broadcast_to(np.array(c), (n, n, 3)).copy(), np.ones((n, n)))
                  for (name, c), az in zip(cols.items(), (0.0, 90.0, 180.0, 270.0), strict=True))
    p = Problem(g, 0.2, 4.0, views, repeat=(8, 8))
    out = optimize(p, OptimizeConfig(0, "draft", 600.0, {"segments": False}))
    assert np.ptp(out.heights) > 0.5, "heights never left the symmetric start"
    mean = np.mean([np.array(c) for c in cols.values()], axis=0)
    flat_mse = float(np.mean([np.mean((mean - np.array(c)) ** 2) for c in cols.values()]))
    assert psnr(out.stats["score"]) > psnr(flat_mse) + 1.0  # it was exactly the flat plate (+0 dB)


def test_rescues_run_exactly_when_the_floor_is_not_beaten(monkeypatch):
    p = _problem("random", viewing=Viewing(0.0, math.inf, "none"))
    cfg = OptimizeConfig(0, "draft", 600.0, {"segments": False})
    plain = optimize(p, cfg).stats["searches"]
    assert [s["name"] for s in plain] == ["c2f:spec"]
    # nothing beats a floor by 100 dB
    for where in ("run", "portfolio"):  # the floor guard (portfolio) and the record (run)
        monkeypatch.setattr(f"compiler.optimize.{where}.floor_failures",
                            lambda a, b, c: search_mod.floor_failures(a, b, c, 100.0))
    rescued = optimize(p, cfg).stats
    assert [s["name"] for s in rescued["searches"]] == ["c2f:spec", "c2f:criss-cross"]
    assert rescued["below_floor_scoring"], "the floor guard should still report the failure"
    off = optimize(p, OptimizeConfig(0, "draft", 600.0, {"segments": False, "floor_guard": False}))
    assert [s["name"] for s in off.stats["searches"]] == ["c2f:spec"]


def test_floor_failures_reads_views_and_kinds():
    kinds = [(0, "ideal"), (0, "cone"), (0, "cone"), (0, "lit"), (1, "ideal"), (1, "lit")]
    floor = [0.1] * 6
    per = [0.01, 0.2, 0.2, 0.095, 0.5, 0.001]  # view 0 lit only 0.2 dB better; view 1 ideal worse
    fails = search_mod.floor_failures(per, floor, kinds)
    assert [(v, k) for v, k, _, _ in fails] == [(0, "lit"), (1, "ideal")]
    assert search_mod.floor_failures([0.001] * 6, floor, kinds) == []


@pytest.mark.slow
def test_a_build_names_what_is_below_its_floor(spec_dir: Path, tmp_path: Path) -> None:
    """One view straight from above: the floor (the flat plate painted with the target) is
    perfect, so no design beats it by 1 dB: metrics.json lists the view, the build still
    succeeds, and with quality.below_floor: fail it exits 1."""
    from compiler.__main__ import main

    text = (TINY.replace("  - name: back\n    azimuth: 90\n    elevation: 45\n    color: \"#000000\"\n", "")
            .replace("azimuth: 270\n    elevation: 45", "azimuth: 0\n    elevation: 90")
            .replace("repeat:\n  unit: [4, 4]\n", ""))
    (spec_dir / "f.yaml").write_text(text)
    assert main(["build", str(spec_dir / "f.yaml"), "--out", str(tmp_path / "a"), "-q"]) == 0
    m = json.loads((tmp_path / "a" / "tiny" / "metrics.json").read_text())
    assert m["floor_margin_db"] == 1.0
    assert {(b["view"], b["figure"]) for b in m["below_floor"]} == {("front", "ideal"), ("front", "lit")}
    for b in m["below_floor"]:
        v = m["views"][b["view"]]
        assert v[f"psnr_{b['figure']}"] < v[f"psnr_floor_{b['figure']}"] + 1.0
    (spec_dir / "g.yaml").write_text(text + "quality: {below_floor: fail}\n")
    assert main(["build", str(spec_dir / "g.yaml"), "--out", str(tmp_path / "b"), "-q"]) == 1


def _cmyk_repeat(n: int = 16, unit: int = 4) -> Problem:
    cols = [(0.0, 0.68, 0.94), (0.93, 0.0, 0.55), (1.0, 0.95, 0.0), (0.0, 0.0, 0.0)]
    views = tuple(ViewTarget.of(f"v{i}", az, 30.0, np.broadcast_to(np.array(c), (n, n, 3)).copy(),
                                np.ones((n, n)))
                  for i, (az, c) in enumerate(zip((0.0, 90.0, 180.0, 270.0), cols, strict=True)))
    return Problem(Grid(n * 1.25, n * 1.25, n, n, 1.0), 0.3, 2.0, views, repeat=(unit, unit),
                   viewing=Viewing())


def test_the_border_strip_of_a_repeating_design_is_optimised_with_the_plate():
    """A repeating unit's periodic solution is wrong within a ray's reach of the plate's edge:
    the border pass re-optimises that strip on the whole plate, keeps the interior as tiled,
    and is kept only when the whole plate's exact loss drops; the independent ideal figure
    (another seed) agrees that the plate got better.  Without the option nothing changes."""
    from compiler.build.metrics import figures_of
    from compiler.optimize.border import border_width
    from compiler.render.figures import BarField

    p = _cmyk_repeat()
    plain = optimize(p, OptimizeConfig(0, "draft", 600.0, {}))
    bordered = optimize(p, OptimizeConfig(0, "draft", 600.0, border_pass=True))
    assert "border" not in plain.stats
    top = bordered.by_level["draft"]  # the highest level run is the result, border pass included
    np.testing.assert_array_equal(top[0], bordered.heights)
    np.testing.assert_array_equal(top[1], bordered.colors)
    rec = bordered.stats["border"]
    assert rec["kept"] and rec["after"] < rec["before"], rec
    b = border_width(p)
    assert b == rec["width"] and 0 < b < 8
    inner = (slice(b, 16 - b), slice(b, 16 - b))
    np.testing.assert_array_equal(bordered.heights[inner], plain.heights[inner])
    np.testing.assert_array_equal(bordered.colors[inner], plain.colors[inner])
    assert not np.array_equal(bordered.heights, plain.heights) or \
        not np.array_equal(bordered.colors, plain.colors)

    def ideal(out) -> float:
        surf = BarField(p.grid, out.heights, out.colors, out.segments)
        return float(np.mean([figures_of(surf, t, p.viewing, 7, k)[0]["mse_ideal"]
                              for k, t in enumerate(p.views)]))

    assert ideal(bordered) < ideal(plain)


def test_the_border_pass_is_asked_for_when_the_whole_plate_fits(spec_dir: Path) -> None:
    from compiler.build.problem import to_problem
    from compiler.spec import load_spec, load_targets
    from compiler.spec.resources import full_plate_cells, ray_counts

    spec = load_spec(spec_dir / "tiny.yaml")
    assert to_problem(spec, load_targets(spec)).config.border_pass is True
    unit, full = ray_counts(spec)[0], full_plate_cells(spec)
    assert unit < full
    (spec_dir / "small.yaml").write_text(TINY + f"limits: {{ray_cells: {(unit + full) // 2}}}\n")
    small = load_spec(spec_dir / "small.yaml")
    assert to_problem(small, load_targets(small)).config.border_pass is False
    (spec_dir / "flat.yaml").write_text(TINY.replace("repeat:\n  unit: [4, 4]\n", ""))
    flat = load_spec(spec_dir / "flat.yaml")
    assert to_problem(flat, load_targets(flat)).config.border_pass is None  # no repeating unit


def test_the_border_pass_keeps_the_units_filaments(monkeypatch):
    """An FDM design limited to K filaments of a longer list: the border pass bands the border
    with the filaments the tiled unit uses (it never chooses filaments for the whole plate), so
    the plate uses at most K."""
    from compiler.optimize import finish as run_mod

    chosen_on = []
    real = run_mod.choose_filaments

    def spy(h, *a, **k):
        chosen_on.append(h.shape)
        return real(h, *a, **k)

    monkeypatch.setattr(run_mod, "choose_filaments", spy)
    p = _cmyk_repeat()
    pal = np.array([(0.0, 0.68, 0.94), (0.93, 0.0, 0.55), (1.0, 0.95, 0.0), (0.0, 0.0, 0.0),
                    (1.0, 1.0, 1.0), (0.5, 0.5, 0.5)])
    from dataclasses import replace

    from compiler.fdm.bands import BandRules

    p = replace(p, palette=pal, layer_mm=0.2, h_min=0.4)
    fdm = {"process": "fdm", "palette": ["#" + "".join(f"{int(v * 255):02x}" for v in c) for c in pal],
           "layer_mm": 0.2, "palette_max": 2}
    out = optimize(p, OptimizeConfig(0, "draft", 600.0, border_pass=True, bands=BandRules.from_dict(fdm)))
    assert "border" in out.stats
    assert chosen_on and (16, 16) not in chosen_on, chosen_on
    used = set(np.unique(out.palette_index)) | {s.palette_index for s in out.segments if s.palette_index >= 0}
    assert len(used) <= 2, used


def test_one_effort_table_means_the_same_tiled_and_untiled():
    """Every reader of ``effort`` takes it from compiler/model/effort.py: the spec's choices,
    the untiled ladder and rescues, and the tiled refine budget, which is each level's lead
    search (before: ``best`` refined tiles at 80 iterations while its searches ran 60/40/40)."""
    from compiler.model import effort
    from compiler.optimize.options import EFFORT
    from compiler.optimize.tiled.solve import tile_options
    from compiler.spec import keys as language

    assert language.EFFORTS == effort.EFFORTS == tuple(EFFORT) == search_mod.ORDER
    for level in effort.LEVELS:
        assert search_mod.LADDER[level.name] == level.searches and search_mod.RESCUES[level.name] == level.rescues
        opts, _ = tile_options(OptimizeConfig(0, level.name, 600.0))
        lead = level.lead
        assert (opts.iters, opts.phases, opts.anneal_sweeps) == (lead.iters, lead.phases, lead.anneal_sweeps)
        assert search_mod.ladder(level.name)[-len(level.searches)] == (level.name, lead)
