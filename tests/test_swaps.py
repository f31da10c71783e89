"""Single-extruder layer swaps (``printer: {changes: layer}``, issue 23): a banded design whose
every layer is one filament over the whole plate.

* ``swaps.plate_runs`` reads the plate's runs off the bands and refuses two filaments at one
  height;
* the PrusaSlicer project carries Prusa_Slicer_custom_gcode_per_print_z.xml (ColorChange,
  extruder 1) and the Bambu / Orca one custom_gcode_per_layer.xml (a pause), one entry per
  change, every volume / part on extruder 1;
* (marker ``prusaslicer``) PrusaSlicer 2.5 slices the project as it opens and its G-code has
  the profile's colour change (M600) at each listed height and nowhere else, with no tool
  change.

No reference files; nothing to regenerate.
"""

from __future__ import annotations

import re
import shutil
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import replace

import numpy as np
import pytest
from test_mesh import PALETTE
from test_slicer import _banded, _run

from compiler.emit import EMITTERS, EmitContext
from compiler.emit.threemf.swaps import BAMBU_SWAPS, PRUSA_SWAPS, plate_runs, swap_plan
from compiler.fdm.bands import Bands
from compiler.model.color import hex_to_rgb
from compiler.model.design import Design
from compiler.model.geometry import Grid

#: the plate's plan: band tops (layers of 0.2 mm above the plate) and filaments
PLAN = [(2, 1), (5, 2), (7, 3), (10, 1)]


def _swap_design(n: int = 6, seed: int = 0) -> Design:
    """Bars of random heights cut from one plate plan (every layer one filament)."""
    rng = np.random.default_rng(seed)
    layers = rng.integers(1, 11, (n, n))
    layers[0, 0] = 10
    bars = []
    for h in layers.ravel().tolist():
        bands = []
        for top, k in PLAN:
            bands.append((min(top, h) * 0.2, k))
            if top >= h:
                break
        bars.append(bands)
    bands = Bands.from_flat((n, n), bars)
    spec = {"printer": {"process": "fdm", "palette": list(PALETTE), "layer_mm": 0.2,
                        "first_layer_mm": 0.2, "nozzle_mm": 0.4, "min_band_layers": 1,
                        "changes": "layer"}}
    pal = np.array([hex_to_rgb(p) for p in PALETTE])
    return Design("swaps", Grid(float(n) * 2, float(n) * 2, n, n, 1.0), bands.heights(),
                  pal[bands.top_index()], palette=PALETTE, palette_index=bands.top_index(),
                  base_color=hex_to_rgb(PALETTE[0]), spec=spec, bands=bands)


#: the changes: before the first layer of each run after the base's (plate bottom z)
WANT = [(1.0 + 0.2, 1), (1.0 + 0.4 + 0.2, 2), (1.0 + 1.0 + 0.2, 3), (1.0 + 1.4 + 0.2, 1)]


def test_plate_runs_and_swaps():
    d = _swap_design()
    runs = plate_runs(d)
    assert [(round(a, 6), round(b, 6), k) for a, b, k in runs] == [
        (0.0, 1.0, 0), (1.0, 1.4, 1), (1.4, 2.0, 2), (2.0, 2.4, 3), (2.4, 3.0, 1)]
    assert [(s.print_z, s.index) for s in swap_plan(d, 0.2)] == [
        (pytest.approx(z), k) for z, k in WANT]
    with pytest.raises(ValueError, match="not one per layer"):
        plate_runs(_banded(n=4))  # bands of different filaments at one height


def test_projects_carry_the_changes(tmp_path):
    d = _swap_design()
    paths = {p.name: p for p in EMITTERS["3mf"](EmitContext(d, tmp_path))}
    with zipfile.ZipFile(paths["swaps.3mf"]) as z:
        codes = ET.fromstring(z.read(PRUSA_SWAPS))
        model_config = z.read("Metadata/Slic3r_PE_model.config").decode()
    got = [(float(c.get("print_z")), c.get("type"), c.get("extruder"), c.get("color"))
           for c in codes.iter("code")]
    assert got == [(pytest.approx(z), "0", "1", PALETTE[k].upper()) for z, k in WANT]
    assert codes.find("mode").get("value") == "SingleExtruder"
    assert set(re.findall(r'key="extruder" value="(\d+)"', model_config)) == {"1"}
    with zipfile.ZipFile(paths["swaps-bambu.3mf"]) as z:
        layers = ET.fromstring(z.read(BAMBU_SWAPS))
        bambu = z.read("Metadata/model_settings.config").decode()
    plate = layers.find("plate")
    assert plate.find("plate_info").get("id") == "1"
    assert [(float(x.get("top_z")), x.get("type")) for x in plate.iter("layer")] == [
        (pytest.approx(z), "1") for z, _ in WANT]
    assert set(re.findall(r'key="extruder" value="(\d+)"', bambu)) == {"1"}
    # negative control: a multi-extruder banded design carries no swaps
    tool = replace(d, spec={"printer": {**d.spec["printer"], "changes": "tool"}})
    other = tmp_path / "tool"
    other.mkdir()
    EMITTERS["3mf"](EmitContext(tool, other))
    with zipfile.ZipFile(other / "swaps.3mf") as z:
        assert PRUSA_SWAPS not in z.namelist()


@pytest.mark.prusaslicer
@pytest.mark.skipif(shutil.which("prusa-slicer") is None, reason="prusa-slicer not installed")
def test_prusaslicer_changes_colour_at_each_height(tmp_path):
    d = _swap_design()
    path = EMITTERS["3mf"](EmitContext(d, tmp_path))[0]
    out = tmp_path / "swaps.gcode"
    res = _run(["--export-gcode", "-o", str(out), str(path)], tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    z, at = None, []
    for line in out.read_text().splitlines():
        if line.startswith(";Z:"):
            z = round(float(line[3:]), 4)
        elif line.startswith("M600") and z is not None:
            at.append(z)
    # M600 in the new run's first layer (print_z its top), before anything is printed there
    assert at == [pytest.approx(zz, abs=1e-4) for zz, _ in WANT], at
    assert not re.findall(r"^T[1-9]\s*$", out.read_text(), re.M)


def test_print_md_lists_the_changes():
    """print.md of a layer-swap design: one row per change (height, layer, colour, filament
    name escaped), changes = runs - 1, no wipe tower; a tool-change design has no such list."""
    from compiler.fdm.bands import BandRules
    from compiler.fdm.printing import print_md, summary, swap_rows

    d = _swap_design()
    fils = [{"color": PALETTE[2], "brand": "Acme", "name": "Red | <b>PLA</b>", "type": "PLA"}]
    d = replace(d, spec={"printer": {**d.spec["printer"], "filaments": fils}})
    rules = BandRules.of_spec(d.spec)
    rows = swap_rows(d, rules)
    assert [(r["z"], r["color"]) for r in rows] == [
        (pytest.approx(z), PALETTE[k].upper()) for z, k in WANT]
    # layers: the first 0.2 mm, base 1.0 mm = 5 layers, then 0.2 mm each
    assert [r["layer"] for r in rows] == [6, 8, 11, 13]
    s = summary(d, rules)
    assert s["colour_changes"] == len(plate_runs(d)) - 1 == 4
    assert s["purge_mm3"] == 0 and all(row["purge_cm3"] == 0 for row in s["slots"])
    assert {row["tool"] for row in s["slots"]} == {"T0"}
    text = print_md(d, rules, {"PrusaSlicer": "swaps.3mf"})
    table = text.split("## Filament changes (single extruder)")[1].split("## ")[0]
    got = re.findall(r"^\| (\d+) \| ([\d.]+) \| (\d+) \| `(#[0-9A-F]{6})` \| (.*) \|$", table, re.M)
    assert [(float(z), int(n), c) for _, z, n, c, _ in got] == [
        (pytest.approx(r["z"]), r["layer"], r["color"]) for r in rows]
    assert r"Acme Red \| &lt;b&gt;PLA&lt;/b&gt; \(PLA\)" in table
    assert "<b>" not in text and "wipe tower)" not in text
    tool = replace(d, spec={"printer": {**d.spec["printer"], "changes": "tool"}})
    assert "Filament changes" not in print_md(tool, rules, {})
