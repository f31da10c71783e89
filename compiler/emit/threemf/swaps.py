"""Single-extruder colour swaps (``printer: {changes: layer}``, issue 23): a banded design
whose every layer is one filament over the whole plate, printed on any one-nozzle printer
by swapping the filament at given heights.

``swap_plan`` reads the plan off the bands: the plate's runs of one filament, bottom to
top.  The projects carry a change at the first layer of every run after the first:

* PrusaSlicer: ``Metadata/Prusa_Slicer_custom_gcode_per_print_z.xml`` as its 3MF loader
  reads it (src/libslic3r/Format/3mf.cpp, ``_extract_custom_gcode_per_print_z_from_archive``):
  ``<code print_z= type="0" extruder="1" color= extra= gcode=/>`` per change (type 0 is
  CustomGCode::ColorChange, which runs the printer profile's ``color_change_gcode``, M600
  on the stock profile, before printing the layer whose top is print_z) and
  ``<mode value="SingleExtruder"/>``;
* Bambu Studio / OrcaSlicer: ``Metadata/custom_gcode_per_layer.xml``, one ``<plate>`` with
  ``<plate_info id="1"/>``, a ``<layer top_z= type="1" .../>`` pause per change (their
  single-nozzle profiles emit nothing for a colour change; a pause runs the printer's own
  ``machine_pause_gcode``) and the same mode.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

PRUSA_SWAPS = "Metadata/Prusa_Slicer_custom_gcode_per_print_z.xml"
BAMBU_SWAPS = "Metadata/custom_gcode_per_layer.xml"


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


def plate_runs(design: Any) -> list[tuple[float, float, int]]:
    """(z0, z1, palette index) of the plate's runs of one filament, bottom to top, absolute
    mm (the base plate included).  ValueError when some height holds two filaments."""
    from ...mesh.build import base_palette_index

    g, b = design.grid, design.bands
    z0 = np.concatenate([[0.0], g.base + b.bottom])
    z1 = np.concatenate([[g.base], g.base + b.top])
    ks = np.concatenate([[base_palette_index(design)], b.index]).astype(np.int64)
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


def prusa_swaps_xml(swaps: list[Swap]) -> bytes:
    """PrusaSlicer's custom G-code per print z (ColorChange on extruder 1)."""
    lines = ['<?xml version="1.0" encoding="utf-8"?>', "<custom_gcodes_per_print_z>"]
    lines += [f'<code print_z="{s.print_z:g}" type="0" extruder="1" color={quoteattr(s.color)} '
              'extra="" gcode="M600"/>' for s in swaps]
    lines += ['<mode value="SingleExtruder"/>', "</custom_gcodes_per_print_z>", ""]
    return "\n".join(lines).encode("utf-8")


def bambu_swaps_xml(swaps: list[Swap]) -> bytes:
    """Bambu Studio / OrcaSlicer's custom G-code per layer (a pause per change)."""
    lines = ['<?xml version="1.0" encoding="utf-8"?>', "<custom_gcodes_per_layer>", "<plate>",
             '<plate_info id="1"/>']
    lines += [f'<layer top_z="{s.print_z:g}" type="1" extruder="1" color={quoteattr(s.color)} '
              f'extra={quoteattr(f"load filament {s.color}")} gcode=""/>' for s in swaps]
    lines += ['<mode value="SingleExtruder"/>', "</plate>", "</custom_gcodes_per_layer>", ""]
    return "\n".join(lines).encode("utf-8")
