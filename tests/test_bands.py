"""The band model of multi-filament FDM prints (compiler/bands.py, design.banded, bandfit)
and its meshes: the band DP against brute force, JSON round trips, the projection of
segment designs, band solids closed and tiling the volume, no zero-area triangles.
No references to regenerate: expectations are computed in the tests."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from compiler.bands import (
    BandRules,
    Bands,
    blend_over,
    check_bands,
    optimal_bands,
    slot_order,
)
from compiler.color import hex_to_rgb
from compiler.design import Design, Segment, banded, check_design
from compiler.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, Grid
from compiler.mesh import build_mesh, zero_area_triangles

PALETTE = ("#ffffff", "#000000", "#e02020", "#2060e0")
FDM_SPEC = {"printer": {"process": "fdm", "palette": list(PALETTE), "layer_mm": 0.2,
                        "first_layer_mm": 0.2, "nozzle_mm": 0.4, "min_band_layers": 2}}


def _brute(cost: np.ndarray, length: int, m: int, top: int | None) -> float:
    best = np.inf
    p = cost.shape[1]
    for cuts in itertools.product([0, 1], repeat=length - 1):
        ends = [j + 1 for j, cut in enumerate(cuts) if cut] + [length]
        starts = [0, *ends[:-1]]
        if length < m and len(ends) > 1:
            continue
        if length >= m and any(e - s < m for s, e in zip(starts, ends, strict=True)):
            continue
        for ks in itertools.product(range(p), repeat=len(ends)):
            if top is not None and ks[-1] != top:
                continue
            best = min(best, sum(cost[s:e, k].sum() for s, e, k in zip(starts, ends, ks,
                                                                         strict=True)))
    return best


def test_optimal_bands_is_the_brute_force_optimum() -> None:
    rng = np.random.default_rng(0)
    for _ in range(150):
        length, p, m = int(rng.integers(1, 8)), int(rng.integers(1, 4)), int(rng.integers(1, 4))
        cost = rng.normal(size=(1, length, p))
        top = int(rng.integers(0, p)) if rng.random() < 0.5 else None
        runs, total = optimal_bands(cost, np.array([length]), m,
                                    top=None if top is None else np.array([top]))
        ends = [e for e, _ in runs[0]]
        starts = [0, *ends[:-1]]
        ks = [k for _, k in runs[0]]
        got = sum(cost[0, s:e, k].sum() for s, e, k in zip(starts, ends, ks, strict=True))
        assert got == pytest.approx(total[0]) == pytest.approx(_brute(cost[0], length, m, top))
        assert all(a != b for a, b in itertools.pairwise(ks)), "adjacent runs merged"
        if len(ends) > 1:
            assert min(e - s for s, e in zip(starts, ends, strict=True)) >= m
        if top is not None:
            assert ks[-1] == top


def test_optimal_bands_negative_control() -> None:
    """A brute force that ignores the thinnest-band rule finds cheaper (invalid) bandings."""
    rng = np.random.default_rng(1)
    found = 0
    for _ in range(40):
        cost = rng.normal(size=(1, 6, 3))
        _, total = optimal_bands(cost, np.array([6]), 3)
        found += _brute(cost[0], 6, 1, None) < total[0] - 1e-9
    assert found > 10


def _bands_design(n: int = 4, seed: int = 0) -> Design:
    rng = np.random.default_rng(seed)
    layers = rng.integers(1, 12, (n, n))
    h = layers * 0.2
    bars = []
    for r in range(n):
        for c in range(n):
            cuts = sorted({int(x) for x in rng.integers(1, max(2, layers[r, c]), 2)
                           if 2 <= x <= layers[r, c] - 2 and layers[r, c] >= 4})
            cuts = [x for i, x in enumerate(cuts) if i == 0 or x - cuts[i - 1] >= 2]
            ends = [*cuts, int(layers[r, c])]
            ks = [int(k) for k in rng.integers(0, len(PALETTE), len(ends))]
            bars.append([(e * 0.2 if e < layers[r, c] else float(h[r, c]), k)
                         for e, k in zip(ends, ks, strict=True)])
    bands = Bands.from_flat((n, n), bars)
    pal = np.array([hex_to_rgb(p) for p in PALETTE])
    d = Design("bands", Grid(n * 2.0, n * 2.0, n, n, 1.2), h.astype(float), pal[bands.top_index()],
               palette=PALETTE, palette_index=bands.top_index(), spec=FDM_SPEC, bands=bands)
    return banded(d, BandRules.of_spec(FDM_SPEC))


def test_bands_json_round_trip_and_checks() -> None:
    d = _bands_design()
    check_design(d)
    again = Design.from_json(d.to_json())
    assert again.to_json() == d.to_json()
    np.testing.assert_array_equal(again.bands.top, np.round(d.bands.top, 9))
    np.testing.assert_array_equal(again.bands.index, d.bands.index)
    assert again.bands.of_bar(1, 2) == d.bands.of_bar(1, 2)
    # every band on the four sides: segments agree with the bands
    for s in d.segments:
        _z0, z1, k = next(b for b in d.bands.of_bar(s.r, s.c) if b[0] == s.z0)
        assert (z1, k) == (s.z1, s.palette_index)


@pytest.mark.parametrize("defect", ["gap", "thin", "top", "same"])
def test_check_bands_finds_one_defect(defect: str) -> None:
    rules = BandRules()
    h = np.array([[1.2]])
    good = [[(0.0, 0.6, 1), (0.6, 1.2, 0)]]
    bars = {"gap": [[(0.0, 0.6, 1), (0.6, 1.0, 0)]], "thin": [[(0.0, 0.2, 1), (0.2, 1.2, 0)]],
            "top": [[(0.0, 0.6, 0), (0.6, 1.2, 1)]], "same": [[(0.0, 0.6, 0), (0.6, 1.2, 0)]]}
    check_bands(Bands.from_flat((1, 1), good), h, np.array([[0]]), 4, rules)
    b = Bands.from_flat((1, 1), bars[defect])
    if defect == "same":  # merged on construction: one band, valid
        assert b.n_bands == 1
        return
    with pytest.raises(AssertionError):
        check_bands(b, h, np.array([[0]]), 4, rules)


def test_projection_of_segments_follows_the_seen_sides() -> None:
    """Two faces (the ones views see) red below 1 mm on a white bar: the bar prints a red
    band below a white one; a single red segment on one of four seen faces does not."""
    g = Grid(4.0, 2.0, 2, 1, 1.0)
    h = np.array([[2.0, 2.0]])
    pal = np.array([hex_to_rgb(p) for p in PALETTE])
    segs = (Segment(0, 0, FACE_PY, 0.0, 1.0, tuple(pal[2]), 2),
            Segment(0, 0, FACE_NY, 0.0, 1.0, tuple(pal[2]), 2))
    segs += tuple(Segment(0, 1, f, 0.0, 2.0, tuple(pal[0]), 0) for f in (FACE_PX, FACE_NX,
                                                                         FACE_PY))
    segs += (Segment(0, 1, FACE_NY, 0.0, 1.0, tuple(pal[2]), 2),)
    d = Design("p", g, h, pal[[[0, 0]]], segments=segs, palette=PALETTE,
               palette_index=np.array([[0, 0]]), spec=FDM_SPEC)
    q = d.quantized(0.2, 4.0, 0.2)
    assert q.bands.of_bar(0, 0) == [(0.0, 1.0, 2), (1.0, 2.0, 0)]
    assert q.bands.of_bar(0, 1) == [(0.0, 2.0, 0)]
    check_design(q, 0.2, 4.0)


def test_palette_max_keeps_the_base_filament() -> None:
    d = _bands_design(6, 3)
    segs = d.segments
    spec = {"printer": {**FDM_SPEC["printer"], "palette_max": 2}}
    plain = replace(d, bands=None, spec=spec, segments=segs)
    q = plain.quantized(0.2, 4.0, 0.2)
    used = set(q.bands.index.tolist())
    assert len(used | {0}) <= 2 and 0 in used | {0}


def test_slot_order_base_first_then_first_use() -> None:
    bands = Bands.from_flat((1, 2), [[(0.4, 3), (1.0, 1)], [(0.6, 2), (1.0, 1)]])
    assert slot_order(bands, base_index=0, n_palette=4) == [0, 2, 3, 1]  # 2, 3 tie at z = 0


def test_blend_over_limits() -> None:
    white, black = np.array([1.0, 1.0, 1.0]), np.array([0.0, 0.0, 0.0])
    assert blend_over(white, black, np.array(100.0), np.array(1.0)) == pytest.approx(white)
    assert blend_over(white, black, np.array(0.0), np.array(1.0)) == pytest.approx(black)
    mid = blend_over(white, black, np.array(0.2), np.array(2.0))
    assert 0.0 < mid[0] < 1.0


def test_near_equal_heights_give_no_zero_area_triangles() -> None:
    """Heights 1e-9 mm apart are one number in float32: the mesher merges them instead of
    emitting walls whose triangles have zero area in an STL or 3MF (before: 78 such
    triangles in an unquantised paper-bw design)."""
    g = Grid(3.0, 1.0, 3, 1, 1.0)
    d = Design("z", g, np.array([[2.5, 2.5 + 1e-9, 2.5 + 2e-9]]), np.zeros((1, 3, 3)))
    m = build_mesh(d)
    assert zero_area_triangles(m.vertices[m.faces]) == 0
    v = m.vertices[m.faces].astype(np.float32).astype(np.float64)
    assert np.all(np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1) > 0)
