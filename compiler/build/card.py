"""``compiler card``: a calibration print of the user's filaments, each over each other.

The card is a banded design (compiler/fdm/bands.py) without optimisation: one square bar per
swatch.  Row i (from the far edge) has filament i on top; its columns go through every
filament j underneath and, for each, top bands of 1 .. ``steps`` layers over an under band
``under_layers`` thick.  Printed, the swatches show how each filament looks over every other
at every thickness: the user measures them (a phone photo in daylight, or a colorimeter)
and enters corrected colours or TDs in the filament list.  ``card.md`` lists every swatch
with the colour the Beer-Lambert model of bands.blend_over predicts from the list's TDs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SpecError
from ..fdm.bands import BandRules, Bands, blend_over
from ..fdm.markdown import escape
from ..model.color import hex_to_rgb

#: most filaments on one card (32 rows of 32 x steps swatches: at most 32 x 512 bars, well
#: within what the banded mesher and the slicer projects take; the shipped 24-filament list
#: fits, and --swatch-mm sizes the card to the bed)
MAX_CARD_FILAMENTS = 32


def card_design(filaments: tuple, name: str, swatch_mm: float = 8.0, steps: int = 4,
                under_layers: int = 4, rules: BandRules | None = None) -> Any:
    """The card as a banded Design (see the module docstring).

    Parameters
    ----------
    filaments : tuple of compiler.fdm.filaments.Filament (at most MAX_CARD_FILAMENTS).
    name : the design's name ([a-z0-9_-]+).
    swatch_mm : side of a swatch (one bar), mm; at least two nozzle widths.
    steps : top bands of 1 .. steps layers.
    under_layers : layers of the filament underneath.
    rules : BandRules (layer and first layer, nozzle); min_band_layers is 1 on a card.
    """
    from dataclasses import replace

    from ..fdm.project import banded
    from ..model.design import Design
    from ..model.geometry import Grid

    rules = replace(rules or BandRules(), min_band_layers=1, palette_max=None,
                    translucency=False)
    n = len(filaments)
    lm = rules.layer_mm
    ny, nx = n, n * steps
    bars = []
    heights = np.zeros((ny, nx))
    for i in range(n):
        for j in range(n):
            for t in range(1, steps + 1):
                layers = under_layers + t
                h = float(layers) * lm
                c = j * steps + (t - 1)
                heights[i, c] = h
                bars.append([(float(under_layers) * lm, j), (h, i)] if i != j else [(h, i)])
    bands = Bands.from_flat((ny, nx), bars)
    palette = tuple(f.color for f in filaments)
    pal = np.array([hex_to_rgb(p) for p in palette])
    base = rules.first_layer_mm + 2 * lm
    spec = {"name": name, "printer": {
        "process": "fdm", "palette": list(palette), "layer_mm": lm,
        "first_layer_mm": rules.first_layer_mm, "nozzle_mm": rules.nozzle_mm,
        "min_band_layers": 1, "translucency": False, "purge_mm3": rules.purge_mm3,
        "filaments": [f.to_dict() for f in filaments]}, "outputs": ["3mf"]}
    d = Design(name, Grid(nx * swatch_mm, ny * swatch_mm, nx, ny, base), heights,
               pal[bands.top_index()], palette=palette, palette_index=bands.top_index(),
               base_color=tuple(pal[0]), spec=spec, bands=bands)
    return banded(d, BandRules.of_spec(spec))


def card_md(design: Any, filaments: tuple, steps: int, under_layers: int) -> str:
    """``card.md``: where every swatch is and what the TD model predicts for it (filament
    names escaped by `compiler.fdm.markdown.escape`: they are the user's file's text)."""
    lm = BandRules.of_spec(design.spec).layer_mm
    n = len(filaments)
    lines = [f"# Calibration card {design.name}", "",
             f"{n} filaments, {design.grid.size_x:g} x {design.grid.size_y:g} mm, swatches of "
             f"{design.grid.w:g} mm. Row i (counted from the far edge, the top of the card as "
             "it lies on the bed seen from the front) has filament i on top; along the row, "
             f"each filament j underneath ({under_layers} layers) in turn, under top bands of "
             f"1 to {steps} layers ({lm:g} mm each). Print it with print.md, photograph it "
             "in daylight, and correct each filament's Color (its thick, opaque look) and TD "
             "(how fast the colour beneath fades) in your filament list.", "",
             "| row | top filament | TD (mm) | over | layers | predicted |", "|---|---|---|---|---|---|"]
    pal = np.array([hex_to_rgb(f.color) for f in filaments])
    for i, top in enumerate(filaments):
        for j, under in enumerate(filaments):
            for t in range(1, steps + 1):
                if top.td_mm is not None and i != j:
                    rgb = blend_over(pal[i], pal[j], np.array(t * lm), np.array(top.td_mm))
                    pred = "#" + "".join(f"{round(float(v) * 255):02x}" for v in rgb)
                else:
                    pred = top.color if i == j or top.td_mm is None else "-"
                td = f"{top.td_mm:g}" if top.td_mm is not None else "-"
                lines.append(f"| {i + 1} | {escape(top.label)} | {td} | {escape(under.label)} | {t} | "
                             f"`{pred}` |")
    return "\n".join(lines) + "\n"


def write_card(filaments_file: str, out_root: str | Path, name: str | None = None,
               swatch_mm: float = 8.0, steps: int = 4, under_layers: int = 4,
               rules: BandRules | None = None) -> list[Path]:
    """Read a filament list and write the card into ``out_root/<name>/``: the slicer
    projects, STLs and print.md of compiler.emit.threemf.emit_banded, design.json and card.md.
    SpecError for a bad list, a bad name or too many filaments."""
    import re

    from ..emit.registry import EmitContext
    from ..emit.threemf import emit_banded
    from ..fdm.filaments import read_filaments

    fils = read_filaments(filaments_file)
    if len(fils) > MAX_CARD_FILAMENTS:
        raise SpecError(f"{len(fils)} filaments, more than the {MAX_CARD_FILAMENTS} one card "
                        "holds", file=filaments_file, hint="split the list into several files")
    stem = re.sub(r"[^a-z0-9_-]+", "-", Path(filaments_file).stem.lower()).strip("-") or "card"
    name = name or f"card-{stem}"
    if not re.fullmatch(r"[a-z0-9_-]+", name) or len(name) > 64:
        raise SpecError(f"card name must match [a-z0-9_-]+ (64 characters at most), got "
                        f"{name!r}", key_path="--name", hint="use lowercase letters and digits")
    r = rules or BandRules()
    if swatch_mm < 2 * r.nozzle_mm:
        raise SpecError(f"a swatch of {swatch_mm:g} mm is narrower than two nozzle widths",
                        key_path="--swatch-mm", hint=f"use at least {2 * r.nozzle_mm:g}")
    d = card_design(fils, name, swatch_mm, steps, under_layers, r)
    out = Path(out_root) / name
    out.mkdir(parents=True, exist_ok=True)
    paths = emit_banded(EmitContext(design=d, out_dir=out))
    (out / "design.json").write_text(d.to_json(), encoding="utf-8")
    (out / "card.md").write_text(card_md(d, fils, steps, under_layers), encoding="utf-8")
    return [*paths, out / "design.json", out / "card.md"]
