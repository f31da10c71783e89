"""One filament per layer over the whole plate (``printer.changes: layer``, issue 23).

A single-extruder printer prints every layer in one filament and the maker swaps the filament
at given heights.  Such a design is a *plate plan*: layer j (z from j * layer_mm to (j + 1) *
layer_mm above the anchor plane) is filament ``f[j]`` on every bar that reaches it, in runs of
at least ``min_band_layers`` layers.  A bar of L layers is then banded by the plan's runs cut
at L (its top band may be thinner than a run: it is a piece of one), and its top colour is
``f[L - 1]``.

* ``plate_cost``: a cost per (bar, layer, filament) and per (bar, top filament) summed over
  the plate into a cost per (layer, filament): exact, since a bar's layer j shows ``f[j]`` and
  its top ``f[L - 1]``;
* ``optimal_plan``: the cheapest plan, exactly (bands.optimal_bands on one bar the plate's
  height);
* ``bar_runs`` / ``plan_bands``: a plan as every bar's runs / Bands;
* ``plan_of_bands``: the plan nearest some bands (per layer, the filament most bars show
  there, as a plan of valid runs): the identity on bands that already follow a plan;
* ``plate_runs`` / ``swap_plan``: the plate's runs read off a design's bands (the base plate
  included) and the filament changes a maker makes, for the projects and print.md.

Heights are mm above the anchor plane (geometry.md).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..model.color import hex_to_rgb
from .bands import Bands, bands_of_runs, layer_counts, optimal_bands

Runs = list[tuple[int, int]]


def plate_cost(cost: np.ndarray, layers: np.ndarray, top_cost: np.ndarray | None = None) -> np.ndarray:
    """(D, P): the plate's cost of filament p at layer j.

    Parameters
    ----------
    cost : (n, D, P) per bar, layer and filament (layers at or above a bar's count unused).
    layers : (n,) int, every bar's layer count, 1..D.
    top_cost : (n, P) or None, per bar and top filament (charged at layer ``layers - 1``).
    """
    cost = np.asarray(cost, np.float64)
    depth = cost.shape[1]
    layers = np.asarray(layers, np.int64).reshape(-1)
    below = np.arange(depth)[None, :] < layers[:, None]
    out = np.where(below[..., None], cost, 0.0).sum(axis=0)
    if top_cost is not None:
        np.add.at(out, layers - 1, np.asarray(top_cost, np.float64))
    return out


def optimal_plan(cost: np.ndarray, min_layers: int, allowed: np.ndarray | None = None,
                 run_cost: float = 0.0) -> tuple[Runs, float]:
    """The cheapest plate plan of a (D, P) cost: [(end layer, filament), ...] bottom to top
    (ends exclusive, runs of at least ``min_layers`` layers, or one run when D < 2 min_layers),
    and its cost."""
    cost = np.asarray(cost, np.float64)
    runs, total = optimal_bands(cost[None], np.array([cost.shape[0]]), min_layers,
                                allowed=allowed, run_cost=run_cost)
    return runs[0], float(total[0])


def bar_runs(plan: Runs, layers: np.ndarray) -> list[Runs]:
    """Every bar's runs: the plan cut at the bar's layer count."""
    out: list[Runs] = []
    for n in np.asarray(layers, np.int64).reshape(-1).tolist():
        bar: Runs = []
        for end, k in plan:
            bar.append((min(end, n), k))
            if end >= n:
                break
        out.append(bar)
    return out


def plan_bands(plan: Runs, heights: np.ndarray, layer_mm: float) -> Bands:
    """The Bands of every bar of ``heights`` (mm, on the layer grid) under a plan."""
    h = np.asarray(heights, np.float64)
    assert plan and plan[-1][0] >= int(layer_counts(h, layer_mm).max()), "the plan is lower than a bar"
    return bands_of_runs(h.shape, bar_runs(plan, layer_counts(h, layer_mm)), h, layer_mm)


def layer_labels(bands: Bands, layer_mm: float, depth: int, n_palette: int) -> np.ndarray:
    """(depth, P) int64: how many bars show filament p at layer j."""
    j0 = np.rint(bands.bottom / layer_mm).astype(np.int64)
    j1 = np.maximum(np.rint(bands.top / layer_mm).astype(np.int64), j0 + 1)
    mark = np.zeros((depth + 1, n_palette), np.int64)
    np.add.at(mark, (np.minimum(j0, depth), bands.index), 1)
    np.add.at(mark, (np.minimum(j1, depth), bands.index), -1)
    return np.cumsum(mark, axis=0)[:depth]


def plan_of_bands(bands: Bands, heights: np.ndarray, layer_mm: float, min_layers: int,
                  n_palette: int) -> Runs:
    """The plan whose bars disagree least with ``bands`` (per layer, the bars whose band there
    is another filament), ties to fewer runs."""
    depth = int(layer_counts(heights, layer_mm).max())
    count = layer_labels(bands, layer_mm, depth, n_palette)
    return optimal_plan(count.sum(axis=1, keepdims=True) - count, min_layers,
                        allowed=count.sum(axis=0) > 0, run_cost=1e-9)[0]


@dataclass(frozen=True)
class Swap:
    """A filament change: before the layer whose top is ``print_z`` (mm above the plate's
    bottom), load palette entry ``index`` (colour ``color``, #RRGGBB)."""

    print_z: float
    index: int
    color: str


def single_extruder(design: Any) -> bool:
    """Whether a design is printed with layer swaps (``printer.changes: layer``)."""
    printer = (design.spec or {}).get("printer") or {}
    return design.bands is not None and printer.get("changes") == "layer"


def base_filament(design: Any) -> int:
    """Palette index of the base plate's filament (the palette colour nearest base_color)."""
    pal = np.array([hex_to_rgb(p) for p in design.palette])
    return int(np.argmin(((pal - np.asarray(design.base_color)) ** 2).sum(axis=1)))


def plate_runs(design: Any) -> list[tuple[float, float, int]]:
    """(z0, z1, palette index) of the plate's runs of one filament, bottom to top, absolute
    mm (the base plate included).  ValueError when some height holds two filaments."""
    g, b = design.grid, design.bands
    z0 = np.concatenate([[0.0], g.base + b.bottom])
    z1 = np.concatenate([[g.base], g.base + b.top])
    ks = np.concatenate([[base_filament(design)], b.index]).astype(np.int64)
    cuts = np.unique(np.round(np.concatenate([z0, z1]), 9))
    runs: list[tuple[float, float, int]] = []
    for lo, hi in itertools.pairwise(cuts.tolist()):
        mid = 0.5 * (lo + hi)
        here = set(ks[(z0 < mid) & (mid < z1)].tolist())
        if len(here) > 1:
            raise ValueError(f"{design.name}: z {lo:g}..{hi:g} mm holds filaments {sorted(here)}, "
                             "not one per layer")
        if not here:
            continue
        k = here.pop()
        if runs and runs[-1][2] == k and abs(runs[-1][1] - lo) < 1e-9:
            runs[-1] = (runs[-1][0], hi, k)
        else:
            runs.append((lo, hi, k))
    return runs


def swap_plan(design: Any, layer_mm: float) -> list[Swap]:
    """The changes of a layer-swap design: one per run after the first, at the top of the
    run's first layer."""
    return [Swap(round(z0 + layer_mm, 6), k, design.palette[k].upper())
            for z0, _, k in plate_runs(design)[1:]]
