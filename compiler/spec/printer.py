"""``printer:``: resolution, palette (colours or a filament list) and the FDM band rules,
each rule its own exit-2 message (docs/spec-reference.md)."""

from __future__ import annotations

import difflib
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml

from .files import resolve_file
from .keys import (
    CHANGES,
    FDM_KEYS,
    FDM_LAYER_MM,
    MAX_BAND_LAYERS,
    MAX_DPI,
    MAX_LENGTH_MM,
    MAX_PALETTE,
    PALETTE_SOURCE_KEYS,
    PROCESSES,
)
from .records import Printer, Surface
from .yamlnodes import NodeReader, fmt_num


def read_length(rd: NodeReader, node: yaml.Node, path: str) -> float:
    """A length in mm: > 0 and at most MAX_LENGTH_MM."""
    v = rd.positive(node, path)
    if v > MAX_LENGTH_MM:
        raise rd.fail(node, path, f"must be at most {fmt_num(MAX_LENGTH_MM)} mm, got {fmt_num(v)}",
                      "lengths are millimetres")
    return v


def _read_palette(rd: NodeReader, node: yaml.Node) -> tuple[str, ...]:
    nodes = rd.sequence(node, "printer.palette")
    if not nodes:
        raise rd.fail(node, "printer.palette", "must list at least one colour",
                      'e.g. palette: ["#ffffff", "#000000"], or leave it out for full colour')
    if len(nodes) > MAX_PALETTE:
        raise rd.fail(node, "printer.palette",
                      f"lists {len(nodes)} colours, more than the {MAX_PALETTE} allowed",
                      "leave palette out for full colour")
    cols: list[str] = []
    for i, n in enumerate(nodes):
        c = rd.color(n, f"printer.palette[{i}]")
        if c in cols:
            raise rd.fail(n, f"printer.palette[{i}]", f"colour {c} is listed twice",
                          "remove one of them")
        cols.append(c)
    return tuple(cols)


def read_printer(rd: NodeReader, node: yaml.Node | None, surface: Surface,
                  base_dir: Path = Path("."), allow_outside: bool = False) -> Printer:
    if node is None:
        printer = Printer()
        m: dict[str, yaml.Node] = {}
    else:
        m = rd.mapping(node, "printer", "printer")
        dpi = rd.positive(m["dpi"], "printer.dpi") if "dpi" in m else 300.0
        if dpi > MAX_DPI:
            raise rd.fail(m["dpi"], "printer.dpi", f"must be at most {fmt_num(MAX_DPI)}, got "
                          f"{fmt_num(dpi)}", "FDM printers have about 250 to 600 dpi")
        printer = Printer(dpi=dpi)
        if "palette" in m:
            printer = _read_palette_entry(rd, m["palette"], printer, base_dir, allow_outside)
        layer = None
        if "layer_mm" in m:
            layer = rd.positive(m["layer_mm"], "printer.layer_mm")
            if layer > surface.height_mm[1]:
                raise rd.fail(m["layer_mm"], "printer.layer_mm",
                              f"layer {fmt_num(layer)} mm is taller than h_max "
                              f"{fmt_num(surface.height_mm[1])} mm",
                              "layers are typically 0.05 to 0.3 mm")
        printer = replace(printer, layer_mm=layer)
        printer = _read_fdm(rd, m, printer)
    w = surface.size_mm[0] / surface.bars[0]
    if w < printer.min_feature_mm * (1 - 1e-9):
        at = m.get("dpi")
        raise rd.fail(at, "printer.dpi" if at is not None else "surface.bars",
                      f"bar width {fmt_num(w)} mm is narrower than the printer's smallest feature "
                      f"25.4/{fmt_num(printer.dpi)} = {printer.min_feature_mm:.4g} mm",
                      "use fewer bars or a larger size_mm")
    if printer.fdm:
        _check_fdm(rd, m, printer, surface)
    return printer


def _read_palette_entry(rd: NodeReader, node: yaml.Node, printer: Printer, base_dir: Path,
                        allow_outside: bool) -> Printer:
    """``palette:``: a list of colours, a filament list file, or ``{from: FILE, max: K}``."""
    if isinstance(node, yaml.SequenceNode):
        return replace(printer, palette=_read_palette(rd, node))
    k_max = None
    if isinstance(node, yaml.MappingNode):
        m = _mapping_of(rd, node, "printer.palette", PALETTE_SOURCE_KEYS,
                        'palette: {from: filaments.csv, max: 4}')
        if "from" not in m:
            raise rd.fail(node, "printer.palette.from", "missing required key",
                          "name the filament list: palette: {from: filaments.csv, max: 4}")
        path, fnode = "printer.palette.from", m["from"]
        if "max" in m:
            k_max = rd.integer(m["max"], "printer.palette.max", 1, MAX_PALETTE)
    elif isinstance(node, yaml.ScalarNode) and isinstance(rd.scalar(node, "printer.palette"), str):
        path, fnode = "printer.palette", node
    else:
        raise rd.fail(node, "printer.palette", "must be a list of colours, a filament list file "
                      "or {from: FILE, max: K}",
                      'e.g. palette: ["#ffffff", "#000000"] or palette: {from: mine.csv, max: 4}')
    from ..fdm.filaments import read_filaments

    text = rd.string(fnode, path)
    f = resolve_file(rd, fnode, path, text, base_dir, allow_outside, "filament list")
    fils = read_filaments(f)
    if len(fils) > MAX_PALETTE:
        raise rd.fail(fnode, path, f"the filament list has {len(fils)} colours, more than the "
                      f"{MAX_PALETTE} allowed", "keep the filaments you own")
    return replace(printer, palette=tuple(x.color for x in fils), palette_max=k_max,
                   palette_file=f, palette_text=text, filaments=fils)


def _mapping_of(rd: NodeReader, node: yaml.MappingNode, path: str, keys: tuple[str, ...],
                example: str) -> dict[str, yaml.Node]:
    """Keys -> value nodes of a small mapping of the language that is not a SECTIONS entry."""
    out: dict[str, yaml.Node] = {}
    for knode, vnode in node.value:
        key = knode.value if isinstance(knode, yaml.ScalarNode) else None
        if not isinstance(key, str) or key not in keys:
            close = difflib.get_close_matches(str(key), keys, n=1, cutoff=0.6)
            raise rd.fail(knode, f"{path}.{key}", f"unknown key '{key}'",
                          f"did you mean '{close[0]}'?" if close else f"write {example}")
        if key in out:
            raise rd.fail(knode, f"{path}.{key}", "duplicate key", "remove one of them")
        out[key] = vnode
        rd.locs[f"{path}.{key}"] = (vnode.start_mark.line + 1, vnode.start_mark.column + 1)
    return out


def _read_fdm(rd: NodeReader, m: dict[str, yaml.Node], printer: Printer) -> Printer:
    """``printer.process`` and the FDM keys (defaults: fdm with a palette, 0.2 mm layers)."""
    if "process" in m:
        process = rd.choice(m["process"], "printer.process", PROCESSES)
        if process == "fdm" and not printer.palette:
            raise rd.fail(m["process"], "printer.process", "process: fdm needs a palette (the "
                          "filaments)", 'add palette: ["#ffffff", "#000000"] or a filament list')
    else:
        process = "fdm" if printer.palette else "polyjet"
    if process != "fdm":
        for key in FDM_KEYS:
            if key in m:
                raise rd.fail(m[key], f"printer.{key}", "is a setting of filament bands, "
                              "which only process: fdm prints",
                              "remove it, or set process: fdm")
        return replace(printer, process=process)
    vals: dict[str, Any] = {"process": process}
    if printer.layer_mm is None:
        vals["layer_mm"] = FDM_LAYER_MM
    for key in ("first_layer_mm", "nozzle_mm"):
        if key in m:
            vals[key] = read_length(rd, m[key], f"printer.{key}")
    if "min_band_layers" in m:
        vals["min_band_layers"] = rd.integer(m["min_band_layers"], "printer.min_band_layers", 1,
                                             MAX_BAND_LAYERS)
    if "translucency" in m:
        vals["translucency"] = rd.boolean(m["translucency"], "printer.translucency")
    if "purge_mm3" in m:
        v = rd.number(m["purge_mm3"], "printer.purge_mm3")
        if not 0 <= v <= 1e5:
            raise rd.fail(m["purge_mm3"], "printer.purge_mm3",
                          f"must be in [0, 100000] mm^3, got {fmt_num(v)}",
                          "the price of one colour change in the band fit, e.g. 70 mm^3 (PrusaSlicer wipes 140)")
        vals["purge_mm3"] = v
    if "changes" in m:
        vals["changes"] = rd.choice(m["changes"], "printer.changes", CHANGES)
    return replace(printer, **vals)


def _check_fdm(rd: NodeReader, m: dict[str, yaml.Node], p: Printer, surface: Surface) -> None:
    """The rules of a banded print (each its own exit-2 message, docs/spec-reference.md)."""
    w = surface.size_mm[0] / surface.bars[0]
    layer = float(p.layer_mm or FDM_LAYER_MM)
    if w < 2 * p.nozzle_mm * (1 - 1e-9):
        raise rd.fail(m.get("nozzle_mm"), "printer.nozzle_mm" if "nozzle_mm" in m else
                      "surface.bars", f"bar width {fmt_num(w)} mm is narrower than two nozzle "
                      f"widths (2 x {fmt_num(p.nozzle_mm)} mm): an FDM nozzle cannot print "
                      "thinner bars", "use fewer bars, a larger size_mm or a finer nozzle")
    h_min, h_max = surface.height_mm
    k0, k1 = math.ceil(h_min / layer - 1e-9), math.floor(h_max / layer + 1e-9)
    if k1 < max(k0, 1):
        raise rd.fail(m.get("layer_mm"), "surface.height_mm" if "layer_mm" not in m else
                      "printer.layer_mm", f"no bar height on the layer grid: no multiple of "
                      f"{fmt_num(layer)} mm lies in [{fmt_num(h_min)}, {fmt_num(h_max)}]",
                      "widen height_mm or use thinner layers")
    base, first = surface.base_mm, p.first_layer_mm
    n = (base - first) / layer
    if first > base + 1e-9 or abs(n - round(n)) > 1e-6:
        good = [first + k * layer for k in (math.floor(n), math.ceil(n)) if k >= 0]
        raise rd.fail(m.get("first_layer_mm"), "printer.first_layer_mm" if "first_layer_mm" in m
                      else "surface.base_mm", f"base {fmt_num(base)} mm is not the first layer "
                      f"({fmt_num(first)} mm) plus whole layers of {fmt_num(layer)} mm, so band "
                      "edges would fall between the printer's layers",
                      "use base_mm: " + " or ".join(f"{g:.4g}" for g in good) if good else
                      "make the base at least one first layer thick")
    band = p.min_band_layers * layer
    if band > h_max + 1e-9:
        raise rd.fail(m.get("min_band_layers"), "printer.min_band_layers",
                      f"a band of {p.min_band_layers} layers ({fmt_num(band)} mm) is taller than "
                      f"h_max {fmt_num(h_max)} mm", "use fewer layers per band")
    if p.translucency and p.td_mm is None:
        missing = next((f for f in p.filaments or () if f.td_mm is None), None)
        raise rd.fail(m.get("translucency"), "printer.translucency",
                      "needs every filament's transmission distance (TD)" +
                      (f"; {missing.label} has none" if missing else ""),
                      "give the palette as a filament list with a TD column, or turn it off")
