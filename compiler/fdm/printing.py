"""What a multi-filament print needs besides its meshes: slots, layers, colour changes, waste.

* ``slots``: which filament goes in which changer slot (extruder T0, T1, ...): the base's
  filament first, then every filament by the height of its first band (bands.slot_order);
  the same design always gives the same slots.
* ``layer_tools``: the filaments printed on every layer of the printer (the first layer
  ``first_layer_mm``, then ``layer_mm`` each; the base is its filament's), from the bands.
* ``tool_changes``: the colour changes a single-nozzle changer makes, layer by layer, in
  the order PrusaSlicer prints a layer's extruders (the last one of the layer below first,
  then the others by slot), and their total.
* ``print_md``: ``print.md``, the page a user prints from (slots, colours, layers, changes,
  an estimate of the purged filament).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..model.color import hex_to_rgb
from ..model.outputs import PRINT_MD
from .bands import BandRules, slot_order

#: PLA, g / mm^3 (for the purge estimate)
PLA_DENSITY = 1.24e-3
#: 1.75 mm filament: mm^3 per mm of filament
FILAMENT_MM2 = math.pi * (1.75 / 2) ** 2


def base_index(design: Any) -> int:
    """Palette index of the base plate's filament (the palette colour nearest base_color)."""
    pal = np.array([hex_to_rgb(p) for p in design.palette])
    return int(np.argmin(((pal - np.asarray(design.base_color)) ** 2).sum(axis=1)))


def slots(design: Any) -> list[int]:
    """Palette indices in slot order (slot s + 1 is extruder T s).  Banded designs: base
    filament first, then by first use from the bottom; others: base filament first, then
    the other used filaments by palette index."""
    base = base_index(design)
    if design.bands is not None:
        return slot_order(design.bands, base, len(design.palette))
    used = set(np.asarray(design.palette_index).ravel().tolist()) if design.palette_index \
        is not None else set()
    used |= {s.palette_index for s in design.segments if s.palette_index >= 0}
    return [base, *sorted(used - {base})]


def slot_of(design: Any) -> dict[int, int]:
    """Palette index -> slot index (0-based: the extruder number T<slot>)."""
    return {k: i for i, k in enumerate(slots(design))}


@dataclass(frozen=True)
class Layers:
    """The printer's layers of a banded design and the slots each prints.

    Attributes
    ----------
    top : (L,) float64, top of every layer, mm above the bed (z = 0).
    tools : list of L sorted lists of slot indices.
    changes : (L,) int, colour changes made on every layer (into it and within it).
    total : int, all colour changes.
    """

    top: np.ndarray
    tools: list[list[int]]
    changes: np.ndarray
    total: int


def layer_tools(design: Any, rules: BandRules) -> Layers:
    """Layers, the slots they print and the colour changes (single nozzle, PrusaSlicer's
    order: a layer starts with the last slot of the layer below when it prints it)."""
    g = design.grid
    slot = slot_of(design)
    first, lm = rules.first_layer_mm, rules.layer_mm
    n_base = 1 + round((g.base - first) / lm)
    bands = design.bands
    n_above = round(float(np.max(design.heights)) / lm)
    top = np.concatenate([[first], first + lm * np.arange(1, n_base + n_above)])
    used = np.zeros((n_base + n_above, len(slot)), bool)
    used[:n_base, slot[base_index(design)]] = True
    j0 = np.rint(bands.bottom / lm).astype(np.int64)
    j1 = np.maximum(np.rint(bands.top / lm).astype(np.int64), j0 + 1)
    s_of = np.array([slot.get(int(k), 0) for k in range(len(design.palette))])[bands.index]
    mark = np.zeros((n_above + 1, len(slot)), np.int64)
    np.add.at(mark, (j0, s_of), 1)
    np.add.at(mark, (np.minimum(j1, n_above), s_of), -1)
    used[n_base:] = np.cumsum(mark, axis=0)[:n_above] > 0
    tools = [np.flatnonzero(row).tolist() for row in used]
    changes = np.zeros(len(tools), np.int64)
    last = None
    for i, t in enumerate(tools):
        if not t:
            continue
        order = ([last] if last in t else []) + [x for x in t if x != last]
        changes[i] = len(t) - 1 + (1 if last is not None and last not in t else 0)
        last = order[-1]
    return Layers(top, tools, changes, int(changes.sum()))


def summary(design: Any, rules: BandRules) -> dict[str, Any]:
    """Figures of a banded print (JSON-able): slots, layers, colour changes, purge."""
    lay = layer_tools(design, rules)
    purge = lay.total * rules.purge_mm3
    return {
        "slots": [{"slot": i + 1, "tool": f"T{i}", "palette_index": k,
                   "color": design.palette[k]} for i, k in enumerate(slots(design))],
        "layer_mm": rules.layer_mm, "first_layer_mm": rules.first_layer_mm,
        "layers": len(lay.tools),
        "layers_with_changes": int(np.count_nonzero(lay.changes)),
        "max_changes_per_layer": int(lay.changes.max(initial=0)),
        "colour_changes": lay.total,
        "purge_mm3": round(purge, 1),
        "purge_g": round(purge * PLA_DENSITY, 2),
        "bands": int(design.bands.n_bands),
    }


def filament_names(design: Any) -> dict[str, str]:
    """Colour "#rrggbb" -> "Brand Name (Type)" of every filament the palette file named (empty
    for a palette of colours).  The text is the user's file's: escape it where it is shown."""
    fils = ((design.spec or {}).get("printer") or {}).get("filaments") or []
    out = {}
    for f in fils:
        text = " ".join(p for p in (f.get("brand"), f.get("name")) if p)
        if f.get("type"):
            text = f"{text} ({f['type']})" if text else f["type"]
        out[f["color"]] = text
    return out


def layer_runs(lay: Layers) -> list[dict[str, Any]]:
    """Runs of consecutive layers that print the same slots with the same changes, from the
    bed up: ``layers`` ("1" or "3-7", 1-based), ``top`` (mm, text, of the run's last layer),
    ``slots`` (1-based slot numbers, text, "-" for none), ``changes`` (int, per layer),
    ``each`` (bool: a run of several layers with changes; ``changes`` is per layer)."""
    runs = []
    i = 0
    while i < len(lay.tools):
        j = i
        while (j + 1 < len(lay.tools) and lay.tools[j + 1] == lay.tools[i]
               and lay.changes[j + 1] == lay.changes[i]):
            j += 1
        runs.append({"layers": f"{i + 1}" if i == j else f"{i + 1}-{j + 1}",
                     "top": f"{float(lay.top[j]):.4g}",
                     "slots": ", ".join(str(t + 1) for t in lay.tools[i]) or "-",
                     "changes": int(lay.changes[i]), "each": bool(j > i and lay.changes[i])})
        i = j + 1
    return runs


def print_md(design: Any, rules: BandRules, files: dict[str, str]) -> str:
    """The text of ``print.md``: what to load where and what the print will cost.

    Parameters
    ----------
    design : a banded Design.
    rules : its BandRules.
    files : slicer family -> file name ("PrusaSlicer" -> "cat.3mf", ...), and per slot
        index "slot:<i>" -> its STL (Cura).
    """
    s = summary(design, rules)
    lay = layer_tools(design, rules)
    names = filament_names(design)
    lines = [f"# Printing {design.name}", "",
             f"A {len(s['slots'])}-filament print in {s['bands']} bands on "
             f"{design.grid.nx} x {design.grid.ny} bars "
             f"({design.grid.size_x:g} x {design.grid.size_y:g} mm, base "
             f"{design.grid.base:g} mm). Load the filaments into these slots:", "",
             "| slot | extruder | filament | colour | Cura STL |", "|---|---|---|---|---|"]
    for row in s["slots"]:
        i = row["slot"] - 1
        lines.append(f"| {row['slot']} | {row['tool']} | {names.get(row['color'], row['color'])}"
                     f" | `{row['color']}` | {files.get(f'slot:{i}', '-')} |")
    lines += ["", "## Slicer projects", ""]
    for fam in ("PrusaSlicer", "Bambu Studio / OrcaSlicer", "full colour (PolyJet, viewers)"):
        if fam in files:
            lines.append(f"- {fam}: `{files[fam]}`")
    lines += ["- Cura: the STLs above, one per filament; load them together (they are aligned) "
              "and give each its slot's extruder", "",
              "## Layers", "",
              f"- layer height {rules.layer_mm:g} mm, first layer {rules.first_layer_mm:g} mm, "
              f"nozzle {rules.nozzle_mm:g} mm; {s['layers']} layers to "
              f"{float(lay.top[-1]):.4g} mm",
              f"- bands at least {rules.min_band_layers} layers "
              f"({rules.min_band_mm:g} mm) thick",
              f"- colour changes: {s['colour_changes']} in all, on {s['layers_with_changes']} "
              f"layers, at most {s['max_changes_per_layer']} on one layer",
              f"- purge estimate: {s['colour_changes']} changes x {rules.purge_mm3:g} mm^3 = "
              f"{s['purge_mm3']:g} mm^3, about {s['purge_g']:g} g of PLA "
              f"({s['purge_mm3'] / FILAMENT_MM2 / 1000:.2f} m of 1.75 mm filament), plus the "
              "slicer's wipe tower", "", "Colour changes per layer (from the bed up):", "",
              "| layers | top (mm) | slots printed | changes |", "|---|---|---|---|"]
    for run in layer_runs(lay):
        lines.append(f"| {run['layers']} | {run['top']} | {run['slots']} | {run['changes']}"
                     + (" each" if run["each"] else "") + " |")
    if rules.translucency:
        lines += ["", "Tops are designed as seen through their top band (translucency on): "
                  "print with the filaments whose TD the palette file gives."]
    return "\n".join(lines) + "\n"


def write_print_md(design: Any, out_dir: Path, files: dict[str, str]) -> Path | None:
    """Write ``print.md`` of a banded design into ``out_dir`` (None for other designs)."""
    rules = BandRules.of_spec(design.spec)
    if design.bands is None or rules is None:
        return None
    path = Path(out_dir) / PRINT_MD
    path.write_text(print_md(design, rules, files), encoding="utf-8")
    return path
