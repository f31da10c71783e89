"""How much filament a banded print uses per slot: the model's own volume plus its share of
the wipe tower, as PrusaSlicer computes them, for print.md.

PrusaSlicer (2.5, single-nozzle changer with a wipe tower) purges, at each colour change from
slot a to slot b, ``wiping_volumes_matrix[a][b]`` mm^3 of b (at least b's
``filament_minimal_purge_on_wipe_tower``) after ramming a's tip
(``filament_ramming_parameters``: volumetric speeds in mm^3/s over 0.25 s steps, about
20.6 mm^3 by default), and prints the tower's outline on every layer up to the last change.
Every figure here is read from the PrusaSlicer project the build wrote
(``Metadata/Slic3r_PE.config`` of ``<name>.3mf``); a key the project does not set takes
PrusaSlicer's own default (``PRUSA_DEFAULTS``, as its G-code lists them: 140 mm^3 per change,
a 60 mm wide tower).  Measured on palette-fdm (636 bands, 63 changes): this model gives a
10.77 cm^3 tower against the G-code's 10.83 cm^3, and per slot 10.03 / 0.49 / 3.33 / 3.06 cm^3
against ``; filament used [cm3] = 9.80, 0.50, 3.41, 3.13`` (tests/test_print_sheet.py slices
and compares).
"""

from __future__ import annotations

import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: PrusaSlicer 2.5's defaults of the keys used here (what its G-code lists when a project
#: does not set them); the matrix default is 140 mm^3 between any two extruders
PRUSA_DEFAULTS = {
    "wiping_volumes_matrix": "",  # empty: 140 off the diagonal, for any number of extruders
    "filament_minimal_purge_on_wipe_tower": "15",
    "filament_ramming_parameters": "120 100 6.6 6.8 7.2 7.6 7.9 8.2 8.7 9.4 9.9 10.0| 0.05 6.6 "
                                   "0.45 6.8 0.95 7.8 1.45 8.3 1.95 9.7 2.45 10 2.95 7.6 3.45 7.6 "
                                   "3.95 7.6 4.45 7.6 4.95 7.6",
    "wipe_tower_width": "60",
    "filament_density": "0",
    "extra_loading_move": "0",  # measured: the generic project's tower holds purge + ramming
}
#: PrusaSlicer's default purge between two extruders, mm^3
DEFAULT_PURGE_MM3 = 140.0
#: g / cm^3 of a filament whose density nobody gives (PLA)
PLA_DENSITY = 1.24
#: 1.75 mm filament: mm^3 per mm of filament
FILAMENT_MM2 = math.pi * (1.75 / 2) ** 2
#: the project's print settings inside a PrusaSlicer 3MF
PROJECT_CONFIG = "Metadata/Slic3r_PE.config"


def read_project(path: Path | None) -> dict[str, str]:
    """The ``; key = value`` settings of a PrusaSlicer project (a 3MF), {} when there is none."""
    if path is None or not Path(path).is_file():
        return {}
    try:
        with zipfile.ZipFile(path) as z:
            text = z.read(PROJECT_CONFIG).decode("utf-8", "replace")
    except (KeyError, zipfile.BadZipFile):
        return {}
    out = {}
    for line in text.splitlines():
        if line.startswith("; ") and " = " in line:
            k, v = line[2:].split(" = ", 1)
            out[k.strip()] = v.strip()
    return out


def _floats(text: str, sep: str = ",") -> list[float]:
    return [float(x) for x in text.replace(";", sep).split(sep) if x.strip()]


@dataclass(frozen=True)
class Wipe:
    """The wipe tower's settings, per slot (0-based, slot order).

    Attributes
    ----------
    matrix : (n, n) float64, mm^3 purged changing from slot a (row) to slot b (column).
    minimal_mm3 : float, least purge of a change.
    ramming_mm3 : float, the old filament's ramming before each change.
    width_mm : float, tower width.
    loading_mm3 : float (<= 0), filament of each change the slicer counts as used but leaves
        off the tower (``extra_loading_move`` of the printer: -25 mm on the MK3S MMU2S).
    density : (n,) float64, g / cm^3 of every slot's filament.
    source : str, "project" or "PrusaSlicer defaults" (where the purge came from).
    """

    matrix: np.ndarray
    minimal_mm3: float
    ramming_mm3: float
    width_mm: float
    loading_mm3: float
    density: np.ndarray
    source: str

    @staticmethod
    def of(project: dict[str, str], n: int, densities: list[float | None],
           purge_mm3: float | None = None) -> Wipe:
        """Settings of ``n`` slots from a project's keys (PrusaSlicer defaults for the rest);
        ``densities`` per slot from the filament list (None: the project's, else PLA);
        ``purge_mm3`` (the spec's ``printer.purge_mm3``) replaces the matrix when given."""
        keys = {**PRUSA_DEFAULTS, **project}
        vals = _floats(keys["wiping_volumes_matrix"])
        m = math.isqrt(len(vals))
        if purge_mm3 is not None or m < n or m * m != len(vals):
            per = DEFAULT_PURGE_MM3 if purge_mm3 is None else float(purge_mm3)
            matrix = np.full((n, n), per)
            source = "PrusaSlicer defaults" if purge_mm3 is None else "printer.purge_mm3"
        else:
            matrix = np.asarray(vals, np.float64).reshape(m, m)[:n, :n].copy()
            source = "project"
        np.fill_diagonal(matrix, 0.0)
        steps = _floats(keys["filament_ramming_parameters"].split("|")[0], " ")
        ramming = 0.25 * sum(steps[2:]) * (steps[1] / 100.0 if len(steps) > 1 else 1.0)
        proj = _floats(keys["filament_density"])
        dens = []
        for i in range(n):
            given = densities[i] if i < len(densities) else None
            p = proj[i] if i < len(proj) else 0.0
            dens.append(given if given else (p if p > 0 else PLA_DENSITY))
        return Wipe(matrix, float(_floats(keys["filament_minimal_purge_on_wipe_tower"])[0]),
                    float(ramming), float(_floats(keys["wipe_tower_width"])[0]),
                    min(0.0, _floats(keys["extra_loading_move"])[0]) * FILAMENT_MM2,
                    np.asarray(dens, np.float64), source)


@dataclass(frozen=True)
class SlotUse:
    """One slot's filament: model, purge (its share of the wipe tower) and in all.

    Attributes
    ----------
    slot : int, 0-based (extruder T<slot>).
    model_mm3, purge_mm3 : float, mm^3.
    density : float, g / cm^3.
    """

    slot: int
    model_mm3: float
    purge_mm3: float
    density: float

    @property
    def total_mm3(self) -> float:
        """Model and purge, mm^3."""
        return self.model_mm3 + self.purge_mm3

    @property
    def metres(self) -> float:
        """Length of 1.75 mm filament, m."""
        return self.total_mm3 / FILAMENT_MM2 / 1000.0

    @property
    def grams(self) -> float:
        """Mass, g."""
        return self.total_mm3 / 1000.0 * self.density

    @property
    def purge_heavy(self) -> bool:
        """Purged more than 10 times its model volume."""
        return self.purge_mm3 > 10.0 * self.model_mm3


def model_volumes(design: Any, slot_of: dict[int, int], base_k: int) -> np.ndarray:
    """mm^3 of every slot's bands, the base plate in the base's filament: shape (n_slots,)."""
    g = design.grid
    b = design.bands
    out = np.zeros(len(slot_of))
    s = np.array([slot_of.get(int(k), 0) for k in range(len(design.palette))])[b.index]
    np.add.at(out, s, (b.top - b.bottom) * g.w * g.w)
    out[slot_of[base_k]] += g.size_x * g.size_y * g.base
    return out


def filament_use(model: np.ndarray, layers: Any, layer_mm: float, nozzle_mm: float,
                 wipe: Wipe) -> tuple[list[SlotUse], float]:
    """Per slot use and the wipe tower's volume (mm^3) of a print.

    Parameters
    ----------
    model : (n,) mm^3 of every slot's model (``model_volumes``).
    layers : printing.Layers (``switches``: every change, in print order).
    layer_mm, nozzle_mm : float, mm.
    wipe : Wipe.

    Returns
    -------
    (list of SlotUse in slot order, tower mm^3).  A slot's purge is what the slicer counts
    as used (``; filament used``): the purge of every change into it and the ramming of
    every change out of it; the tower is what is left on it, less ``loading_mm3`` a change.
    The tower's outline (its width by its
    depth, the depth holding the busiest layer's purge) on every layer up to the last change
    is counted to slot 1, which prints the base.
    """
    n = len(model)
    purge = np.zeros(n)
    per_layer = np.zeros(len(layers.tools))
    for layer, a, b in layers.switches:
        v = max(float(wipe.matrix[a, b]), wipe.minimal_mm3)
        purge[b] += v
        purge[a] += wipe.ramming_mm3
        per_layer[layer] += v + wipe.ramming_mm3
    tower = float(purge.sum()) + wipe.loading_mm3 * len(layers.switches)
    if layers.switches:
        depth = float(per_layer.max()) / (wipe.width_mm * layer_mm)
        n_tower = layers.switches[-1][0] + 1
        outline = 2.0 * (wipe.width_mm + depth) * 1.125 * nozzle_mm * layer_mm * n_tower
        purge[0] += outline
        tower += outline
    uses = [SlotUse(i, float(model[i]), float(purge[i]), float(wipe.density[i])) for i in range(n)]
    return uses, tower
