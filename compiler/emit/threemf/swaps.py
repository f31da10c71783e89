"""Single-extruder colour swaps (``printer: {changes: layer}``, issue 23): a banded design
whose every layer is one filament over the whole plate, printed on any one-nozzle printer
by swapping the filament at given heights.

``fdm.plate.swap_plan`` reads the plan off the bands: the plate's runs of one filament, bottom to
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

from xml.sax.saxutils import quoteattr

from ...fdm.plate import Swap, plate_runs, single_extruder, swap_plan

__all__ = ["BAMBU_SWAPS", "PRUSA_SWAPS", "Swap", "bambu_swaps_xml", "plate_runs", "prusa_swaps_xml",
           "single_extruder", "swap_plan"]

PRUSA_SWAPS = "Metadata/Prusa_Slicer_custom_gcode_per_print_z.xml"
BAMBU_SWAPS = "Metadata/custom_gcode_per_layer.xml"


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
