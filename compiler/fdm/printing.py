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

import itertools
import math
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..model.color import hex_to_rgb
from ..model.outputs import PRINT_MD
from .bands import BandRules, slot_order
from .markdown import escape
from .plate import single_extruder, swap_plan
from .usage import SlotUse, Wipe, filament_use, model_volumes, read_project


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
    switches : tuple of (layer, from slot, to slot), every colour change in print order.
    """

    top: np.ndarray
    tools: list[list[int]]
    changes: np.ndarray
    total: int
    switches: tuple[tuple[int, int, int], ...] = ()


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
    switches: list[tuple[int, int, int]] = []
    last = None
    for i, t in enumerate(tools):
        if not t:
            continue
        order = ([last] if last in t else []) + [x for x in t if x != last]
        for a, b in itertools.pairwise(([last] if last is not None else []) + order):
            if a != b:
                switches.append((i, a, b))
        changes[i] = len(t) - 1 + (1 if last is not None and last not in t else 0)
        last = order[-1]
    assert len(switches) == int(changes.sum()), (len(switches), int(changes.sum()))
    return Layers(top, tools, changes, int(changes.sum()), tuple(switches))


def usage(design: Any, rules: BandRules, project: dict[str, str] | None = None
          ) -> tuple[list[SlotUse], float, Wipe]:
    """Filament per slot (model and purge) and the wipe tower (mm^3) of a banded print,
    with the wipe settings of ``project`` (the PrusaSlicer project's keys,
    ``usage.read_project``; PrusaSlicer's defaults for what it does not set)."""
    lay = layer_tools(design, rules)
    slot = slot_of(design)
    dens = filament_densities(design)
    order = slots(design)
    # the purge is the slicer project's (its wiping volumes, else PrusaSlicer's defaults):
    # what the G-code will do, not the spec's printer.purge_mm3, which no project carries
    wipe = Wipe.of(project or {}, len(order), [dens.get(design.palette[k]) for k in order])
    model = model_volumes(design, slot, base_index(design))
    if single_extruder(design):  # swapped by hand at the printer (M600): no wipe tower, no purge
        lay = replace(lay, switches=())
    uses, tower = filament_use(model, lay, rules.layer_mm, rules.nozzle_mm, wipe)
    return uses, tower, wipe


def summary(design: Any, rules: BandRules, project: dict[str, str] | None = None
            ) -> dict[str, Any]:
    """Figures of a banded print (JSON-able): slots with their filament (cm^3, m, g), layers,
    colour changes, the wipe tower (``purge_mm3``, ``purge_g``: the waste)."""
    lay = layer_tools(design, rules)
    uses, tower, wipe = usage(design, rules, project)
    waste_g = sum(u.purge_mm3 / 1000.0 * u.density for u in uses)
    swaps = single_extruder(design)  # one extruder: every slot's filament goes through T0
    return {
        "slots": [{"slot": i + 1, "tool": "T0" if swaps else f"T{i}", "palette_index": k, "color": design.palette[k],
                   "model_cm3": round(u.model_mm3 / 1000, 3), "purge_cm3": round(u.purge_mm3 / 1000, 3),
                   "cm3": round(u.total_mm3 / 1000, 2), "m": round(u.metres, 2),
                   "g": round(u.grams, 2), "density": u.density, "purge_heavy": u.purge_heavy}
                  for (i, k), u in zip(enumerate(slots(design)), uses, strict=True)],
        "layer_mm": rules.layer_mm, "first_layer_mm": rules.first_layer_mm,
        "layers": len(lay.tools),
        "layers_with_changes": int(np.count_nonzero(lay.changes)),
        "max_changes_per_layer": int(lay.changes.max(initial=0)),
        "colour_changes": lay.total,
        "purge_mm3": round(tower, 1),
        "purge_g": round(waste_g, 2),
        "purge_per_change_mm3": float(wipe.matrix.max(initial=0.0)),
        "ramming_mm3": round(wipe.ramming_mm3, 1),
        "purge_source": wipe.source,
        "total_cm3": round(sum(u.total_mm3 for u in uses) / 1000, 2),
        "total_m": round(sum(u.metres for u in uses), 2),
        "total_g": round(sum(u.grams for u in uses), 2),
        "bands": int(design.bands.n_bands),
    }


def filament_densities(design: Any) -> dict[str, float]:
    """Colour "#rrggbb" -> g / cm^3 of every filament whose list gives a ``density``."""
    fils = ((design.spec or {}).get("printer") or {}).get("filaments") or []
    out = {}
    for f in fils:
        try:
            d = float(f.get("density") or 0)
        except (TypeError, ValueError):
            continue
        if math.isfinite(d) and d > 0:
            out[f["color"]] = d
    return out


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


_UNSAFE = re.compile("[\x00-\x1f\x7f-\x9f\u200e\u200f\u202a-\u202e\u2066-\u2069\u2028\u2029]")
_MD_SPECIAL = re.compile(r"([\\`*_\[\]!|<>&~])")


def _md(text: str) -> str:
    """A user's text (filament names) as inert Markdown table-cell text: control and
    direction characters dropped, Markdown/HTML punctuation backslash-escaped."""
    return _MD_SPECIAL.sub(r"\\\1", _UNSAFE.sub("", str(text)))


def _slot_lines(design: Any, s: dict[str, Any], files: dict[str, str]) -> list[str]:
    names = filament_names(design)
    lines = ["| slot | extruder | filament | colour | model (cm^3) | purge (cm^3) | in all (cm^3) "
             "| 1.75 mm (m) | g | Cura STL |", "|---|---|---|---|---|---|---|---|---|---|"]
    warn = []
    for row in s["slots"]:
        i = row["slot"] - 1
        name = _md(names.get(row["color"], row["color"]))
        lines.append(f"| {row['slot']} | {row['tool']} | {name} | `{row['color']}` | "
                     f"{row['model_cm3']:.3f} | {row['purge_cm3']:.2f} | {row['cm3']:.2f} | "
                     f"{row['m']:.2f} | {row['g']:.2f} | {files.get(f'slot:{i}', '-')} |")
        if row["purge_heavy"]:
            warn.append(f"- **Slot {row['slot']} ({name}) purges {row['purge_cm3']:.2f} cm^3 for "
                        f"{row['model_cm3']:.3f} cm^3 of model**, more than 10 times: a filament "
                        "used for almost nothing. Consider a palette without it (fewer changes, "
                        "less waste) if its views look as good.")
    return lines + (["", *warn] if warn else [])


def _project_lines(files: dict[str, str], project: dict[str, str], swaps: bool = False) -> list[str]:
    lines = ["## Slicer projects", ""]
    for fam in ("PrusaSlicer", "Bambu Studio / OrcaSlicer", "full colour (PolyJet, viewers)"):
        if fam in files:
            lines.append(f"- {fam}: `{files[fam]}`")
    if swaps:
        return [*lines, "", "Every part is on extruder 1. PrusaSlicer: open the project and choose "
                "your single-extruder printer profile; the colour changes above are on the layer "
                "slider (M600 each). Bambu Studio / OrcaSlicer: the project carries a pause at each "
                "height; load the next filament there.", ""]
    lines += ["- Cura: the STLs above, one per filament; load them together (they are aligned) "
              "and give each its slot's extruder", ""]
    if "PrusaSlicer" in files:
        printer = _md(project.get("printer_settings_id") or "a generic printer")
        lines += [f"The PrusaSlicer project slices as it opens, on {printer}. To print on your "
                  "own printer: open the project, choose your printer profile (a single-nozzle "
                  "changer with as many extruders as slots, or a multi-extruder printer), and "
                  "keep the extruder colours: each extruder k must hold slot k's filament, "
                  "colour as above (the parts are already assigned to their extruders). "
                  "Your profile's wiping volumes then set the purge.", ""]
    return lines


def _waste_line(design: Any, s: dict[str, Any], source: str) -> str:
    if single_extruder(design):
        return ("- estimated waste: no wipe tower; what you purge at the nozzle at each of the "
                f"{s['colour_changes']} changes")
    return (f"- estimated waste (the wipe tower): {s['purge_mm3'] / 1000:.2f} cm^3, "
            f"{s['purge_g']:.2f} g: {s['purge_per_change_mm3']:g} mm^3 per change ({source}) "
            f"and {s['ramming_mm3']:g} mm^3 of ramming, and the tower's outline on every layer "
            "up to the last change")


def swap_rows(design: Any, rules: BandRules) -> list[dict[str, Any]]:
    """The filament changes of a layer-swap design (``printer.changes: layer``), bottom to top:
    ``z`` (mm above the bed, the top of the first layer in the new filament), ``layer`` (its
    1-based number), ``color`` (#RRGGBB), ``name`` (the filament list's name, else "")."""
    names = filament_names(design)
    first, lm = rules.first_layer_mm, rules.layer_mm
    return [{"z": s.print_z, "layer": 1 + round((s.print_z - first) / lm), "color": s.color,
             "name": names.get(design.palette[s.index], "")} for s in swap_plan(design, lm)]


def _swap_lines(design: Any, rules: BandRules) -> list[str]:
    rows = swap_rows(design, rules)
    first = design.palette[base_index(design)]
    lines = ["## Filament changes (single extruder)", "",
             f"One filament per layer over the whole plate: {len(rows)} changes ({len(rows) + 1} runs "
             "of one filament), no wipe tower. Start with "
             f"`{first.upper()}` {escape(filament_names(design).get(first, ''))}".rstrip() + "; at each "
             "height below the printer stops (M600, or a pause on Bambu / Orca): load the filament "
             "listed, purge at the nozzle until the colour runs clean, resume.", "",
             "| change | height (mm) | layer | colour | filament |", "|---|---|---|---|---|"]
    lines += [f"| {i + 1} | {r['z']:g} | {r['layer']} | `{r['color']}` | {escape(r['name']) or '-'} |"
              for i, r in enumerate(rows)]
    return [*lines, ""]


def print_md(design: Any, rules: BandRules, files: dict[str, str],
             project: dict[str, str] | None = None) -> str:
    """The text of ``print.md``: what to load where and what the print will cost.

    Parameters
    ----------
    design : a banded Design.
    rules : its BandRules.
    files : slicer family -> file name ("PrusaSlicer" -> "cat.3mf", ...), and per slot
        index "slot:<i>" -> its STL (Cura).
    project : the PrusaSlicer project's settings (``usage.read_project``), or None.
    """
    project = project or {}
    s = summary(design, rules, project)
    lay = layer_tools(design, rules)
    g = design.grid
    source = {"project": "the project's wiping volumes",
              "PrusaSlicer defaults": "PrusaSlicer's default wiping volume",
              "printer.purge_mm3": "the spec's printer.purge_mm3"}[s["purge_source"]]
    lines = [f"# Printing {design.name}", "",
             f"A {len(s['slots'])}-filament print in {s['bands']} bands on {g.nx} x {g.ny} bars "
             f"({g.size_x:g} x {g.size_y:g} mm, base {g.base:g} mm). Load the filaments into "
             "these slots:", "", *_slot_lines(design, s, files), "",
             "Model: the solid volume of the slot's bands (the base in slot 1's filament; the "
             "slicer's infill makes it a little less). Purge: the slot's share of the wipe tower. "
             "Grams at each filament's density (PLA 1.24 g/cm^3 when the list gives none).", "",
             "## Totals", "",
             f"- colour changes: {s['colour_changes']} in all, on {s['layers_with_changes']} "
             f"layers, at most {s['max_changes_per_layer']} on one layer",
             f"- filament: {s['total_cm3']:.2f} cm^3 in all ({s['total_m']:.2f} m of 1.75 mm "
             f"filament, {s['total_g']:.2f} g)",
             _waste_line(design, s, source), "",
             *(_swap_lines(design, rules) if single_extruder(design) else ()),
             *_project_lines(files, project, single_extruder(design)),
             "## Layers", "",
             f"- layer height {rules.layer_mm:g} mm, first layer {rules.first_layer_mm:g} mm, "
             f"nozzle {rules.nozzle_mm:g} mm; {s['layers']} layers to {float(lay.top[-1]):.4g} mm",
             f"- bands at least {rules.min_band_layers} layers ({rules.min_band_mm:g} mm) thick",
             "", "Colour changes per layer (from the bed up):", "",
             "| layers | top (mm) | slots printed | changes |", "|---|---|---|---|"]
    for run in layer_runs(lay):
        lines.append(f"| {run['layers']} | {run['top']} | {run['slots']} | {run['changes']}"
                     + (" each" if run["each"] else "") + " |")
    if rules.translucency:
        lines += ["", "Tops are designed as seen through their top band (translucency on): "
                  "print with the filaments whose TD the palette file gives."]
    return "\n".join(lines) + "\n"


def write_print_md(design: Any, out_dir: Path, files: dict[str, str]) -> Path | None:
    """Write ``print.md`` of a banded design into ``out_dir`` (None for other designs); the
    wipe settings are read from the PrusaSlicer project written there (``files``)."""
    rules = BandRules.of_spec(design.spec)
    if design.bands is None or rules is None:
        return None
    project = read_project(Path(out_dir) / files["PrusaSlicer"]) if "PrusaSlicer" in files else {}
    path = Path(out_dir) / PRINT_MD
    path.write_text(print_md(design, rules, files, project), encoding="utf-8")
    return path
