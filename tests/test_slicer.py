"""PrusaSlicer client check (marker ``prusaslicer``): the 3MF is what a slicer can print.

Debian's PrusaSlicer 2.5, headless, with its own ``--datadir`` and HOME in a temporary
folder (nothing written to the real home):

* a 16 x 16 full-colour design: ``--info`` reports a manifold model of the design's size
  and volume, and ``--export-gcode`` at 0.1 mm layers (bar heights are multiples of 0.1 mm)
  slices it without errors, with a layer at every bar-top height;
* both from the lib3mf writer and from the streamed one (compiler.mesh.stream);
* a 16 x 16 four-colour palette design as one multi-part object (one part per filament,
  extruder k + 1 from ``Metadata/Slic3r_PE_model.config``, as PrusaSlicer's own
  ``--export-3mf`` of it shows), sliced with a wipe tower and ``--use-relative-e-distances``:
  the G-code selects every extruder T0..T3.

Designs are small so CI stays fast (each slice takes a few seconds).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from test_mesh import PALETTE

from compiler.emit import EMITTERS, EmitContext
from compiler.mesh import design_volume
from compiler.model.color import hex_to_rgb
from compiler.model.design import Design
from compiler.model.geometry import Grid

pytestmark = [
    pytest.mark.prusaslicer,
    pytest.mark.skipif(shutil.which("prusa-slicer") is None, reason="prusa-slicer not installed"),
]

LAYER = 0.1


def _design(palette: bool, n: int = 16, seed: int = 0) -> Design:
    rng = np.random.default_rng(seed)
    # heights on multiples of the layer height, with checkerboard corners and equal runs
    h = rng.integers(3, 25, (n, n)) * LAYER
    h[::2, ::2] = 3.0
    h[1::2, 1::2] = 3.0
    grid = Grid(float(n), float(n), n, n, 1.0)
    if palette:
        pidx = rng.integers(0, len(PALETTE), (n, n)).astype(np.int64)
        pidx[0, :4] = [0, 1, 2, 3]  # every filament occurs
        colors = np.array([hex_to_rgb(p) for p in PALETTE])[pidx]
        return Design("slice-pal", grid, h, colors, palette=PALETTE, palette_index=pidx,
                      base_color=hex_to_rgb(PALETTE[0]))
    return Design("slice-full", grid, h, rng.random((n, n, 3)))


def _run(args: list[str], tmp: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, HOME=str(tmp), XDG_CONFIG_HOME=str(tmp / ".config"),
               XDG_CACHE_HOME=str(tmp / ".cache"))
    cmd = ["prusa-slicer", "--loglevel", "1", "--datadir", str(tmp / "datadir"), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env,
                          cwd=tmp)


def _info(path: Path, tmp: Path) -> dict[str, str]:
    res = _run(["--info", str(path)], tmp)
    assert res.returncode == 0, res.stderr[-2000:]
    return dict(re.findall(r"^(\w+) = +(\S+)", res.stdout, re.M))


def _layers(gcode: str) -> list[float]:
    return [float(z) for z in re.findall(r"^;Z:([0-9.]+)", gcode, re.M)]


#: the emitter's two 3MF writers: lib3mf (whole mesh) and the streamed one (bands of 5 rows)
WRITERS = {"lib3mf": {}, "stream": {"mesh_stream_bars": 0, "mesh_band_rows": 5}}


@pytest.mark.parametrize("writer", WRITERS)
def test_full_colour_3mf_slices(tmp_path, writer):
    d = _design(palette=False)
    path = EMITTERS["3mf"](EmitContext(d, tmp_path, options=WRITERS[writer]))[0]
    info = _info(path, tmp_path)
    assert info["manifold"] == "yes"
    assert float(info["size_x"]) == pytest.approx(d.grid.size_x, abs=1e-4)
    assert float(info["size_z"]) == pytest.approx(d.grid.base + d.heights.max(), abs=1e-4)
    assert float(info["volume"]) == pytest.approx(design_volume(d), rel=1e-4)
    out = tmp_path / "full.gcode"
    res = _run(["--export-gcode", "--layer-height", str(LAYER), "--first-layer-height", "0.2",
                "-o", str(out), str(path)], tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "error" not in res.stderr.lower(), res.stderr[-2000:]
    layers = _layers(out.read_text())
    assert max(layers) == pytest.approx(d.grid.base + d.heights.max(), abs=1e-6)
    tops = np.unique(np.round(d.grid.base + d.heights, 6))
    missing = [z for z in tops if not np.any(np.abs(np.asarray(layers) - z) < 1e-6)]
    assert not missing, f"bar tops without a layer: {missing}"


@pytest.mark.parametrize("writer", WRITERS)
def test_palette_3mf_uses_every_extruder(tmp_path, writer):
    d = _design(palette=True)
    path = EMITTERS["3mf"](EmitContext(d, tmp_path, options=WRITERS[writer]))[0]
    info = _info(path, tmp_path)
    assert info["manifold"] == "yes"
    assert float(info["volume"]) == pytest.approx(design_volume(d), rel=1e-4)
    k = len(PALETTE)
    # PrusaSlicer's own re-export shows how it understood the file: one object, one volume
    # (part) per filament, on extruder k + 1
    again = tmp_path / "again.3mf"
    res = _run(["--export-3mf", "-o", str(again), str(path)], tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    with zipfile.ZipFile(again) as z:
        config = z.read("Metadata/Slic3r_PE_model.config").decode()
    assert config.count("<object ") == 1
    volumes = [(re.search(r'key="name" value="([^"]+)"', block).group(1),
                re.search(r'key="extruder" value="(\d+)"', block).group(1))
               for block in re.findall(r"<volume .*?</volume>", config, re.S)]
    assert volumes == [(f"{d.name}-{i}-{PALETTE[i].lstrip('#')}", str(i + 1))
                       for i in range(k)], config
    out = tmp_path / "pal.gcode"
    res = _run(["--export-gcode", "--layer-height", str(LAYER), "--first-layer-height", "0.2",
                "--nozzle-diameter", ",".join(["0.4"] * k),
                "--temperature", ",".join(["210"] * k),
                "--first-layer-temperature", ",".join(["210"] * k),
                "--wipe-tower", "--use-relative-e-distances",
                "-o", str(out), str(path)], tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    gcode = out.read_text()
    tools = set(re.findall(r"^T(\d+)\s*$", gcode, re.M))
    assert tools == {str(i) for i in range(k)}, f"extruders used: {sorted(tools)}"
    assert ";TYPE:Wipe tower" in gcode


# ----------------------------------------------------------------------------- banded designs


def _banded(n: int = 16, seed: int = 0) -> Design:
    """A banded 4-filament design (bars as stacks of filament bands, 0.2 mm layers)."""
    from compiler.fdm.bands import BandRules, Bands
    from compiler.fdm.project import banded

    rng = np.random.default_rng(seed)
    layers = rng.integers(2, 16, (n, n))
    bars = []
    for r in range(n):
        for c in range(n):
            ends, z = [], 0
            while z < layers[r, c]:
                z = min(int(layers[r, c]), z + int(rng.integers(2, 6)))
                if layers[r, c] - z == 1:
                    z = int(layers[r, c])
                ends.append(z)
            ks = rng.integers(0, len(PALETTE), len(ends))
            bars.append([(e * 0.2, int(k)) for e, k in zip(ends, ks, strict=True)])
    bars[0] = [(0.4, 1), (0.8, 2), (1.2, 3)]  # every filament occurs
    bands = Bands.from_flat((n, n), bars)
    spec = {"printer": {"process": "fdm", "palette": list(PALETTE), "layer_mm": 0.2,
                        "first_layer_mm": 0.2, "nozzle_mm": 0.4, "min_band_layers": 2}}
    pal = np.array([hex_to_rgb(p) for p in PALETTE])
    d = Design("slice-bands", Grid(float(n), float(n), n, n, 1.0), bands.heights(),
               pal[bands.top_index()], palette=PALETTE, palette_index=bands.top_index(),
               base_color=hex_to_rgb(PALETTE[0]), spec=spec, bands=bands)
    return banded(d, BandRules.of_spec(spec))


def _tools_per_layer(gcode: str) -> tuple[dict[float, list[int]], int | None]:
    per: dict[float, list[int]] = {}
    layer, first = None, None
    for line in gcode.splitlines():
        if line.startswith(";Z:"):
            layer = round(float(line[3:]), 4)
            per.setdefault(layer, [])
        m = re.match(r"^T(\d+)\s*$", line)
        if m:
            if layer is None:
                first = int(m.group(1))
            else:
                per[layer].append(int(m.group(1)))
    return per, first


@pytest.mark.parametrize("writer", WRITERS)
def test_banded_project_slices_as_it_opens(tmp_path, writer):
    """The PrusaSlicer project carries its print settings: sliced with no option but -o, the
    G-code changes tools on every layer exactly as the bands say (printing.layer_tools: the
    slots of the layer, starting with the layer below's last), with all four extruders."""
    from compiler.fdm.bands import BandRules
    from compiler.fdm.printing import layer_tools

    d = _banded()
    path = EMITTERS["3mf"](EmitContext(d, tmp_path, options=WRITERS[writer]))[0]
    assert path.name == "slice-bands.3mf"
    info = _info(path, tmp_path)
    assert info["manifold"] == "yes"
    assert float(info["volume"]) == pytest.approx(design_volume(d), rel=1e-4)
    out = tmp_path / "bands.gcode"
    res = _run(["--export-gcode", "-o", str(out), str(path)], tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "error" not in res.stderr.lower(), res.stderr[-2000:]
    gcode = out.read_text()
    assert "; layer_height = 0.2" in gcode and "; single_extruder_multi_material = 1" in gcode
    per, prev = _tools_per_layer(gcode)  # prev: the tool the start G-code selects
    lay = layer_tools(d, BandRules.of_spec(d.spec))
    assert sorted(per) == [round(float(z), 4) for z in lay.top]
    for top, tools, changes in zip(lay.top, lay.tools, lay.changes, strict=True):
        got = per[round(float(top), 4)]
        assert len(got) == changes, (top, got, tools)
        assert set(got) | ({prev} if prev in tools else set()) == set(tools), (top, got, tools)
        prev = got[-1] if got else prev
    assert set(re.findall(r"^T(\d+)\s*$", gcode, re.M)) == {"0", "1", "2", "3"}
    assert ";TYPE:Wipe tower" in gcode


def test_calibration_card_slices(tmp_path):
    from compiler.build.card import write_card

    f = tmp_path / "mine.csv"
    f.write_text("Brand,Color,TD\nA,#ffffff,5\nB,#000000,1.5\nC,#e02020,3\n")
    paths = write_card(str(f), tmp_path / "out", steps=2)
    res = _run(["--export-gcode", "-o", str(tmp_path / "card.gcode"), str(paths[0])], tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    tools = set(re.findall(r"^T(\d+)\s*$", (tmp_path / "card.gcode").read_text(), re.M))
    assert tools == {"0", "1", "2"}
