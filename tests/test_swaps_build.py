"""A layer-swap spec (tests/data/swap-fdm.yaml, ``printer.changes: layer``) built end to end at
effort draft: design.json keeps ``changes: layer``, the bands are one filament per layer over the
plate (swaps.plate_runs accepts them, check_design passes), print.md lists runs - 1 changes, and
(marker ``prusaslicer``, skipped without prusa-slicer) PrusaSlicer slices the project as it opens
with an M600 at each height print.md lists and nowhere else, and no tool change.

No reference files; nothing to regenerate.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest
from test_slicer import _run

from compiler.__main__ import main
from compiler.emit.threemf.swaps import plate_runs
from compiler.model.design import Design, check_design

SPEC = Path(__file__).parent / "data" / "swap-fdm.yaml"


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    from conftest import write_images

    d = tmp_path_factory.mktemp("swap")
    write_images(d)
    (d / "swap-fdm.yaml").write_text(SPEC.read_text())
    assert main(["build", str(d / "swap-fdm.yaml"), "--out", str(d / "out"), "-q"]) == 0
    return d / "out" / "swap-fdm"


def _listed(folder: Path) -> list[tuple[float, int]]:
    text = (folder / "print.md").read_text()
    table = text.split("## Filament changes (single extruder)")[1].split("## ")[0]
    return [(float(z), int(n)) for z, n in
            re.findall(r"^\| \d+ \| ([\d.]+) \| (\d+) \| `#[0-9A-F]{6}` \|", table, re.M)]


def test_layer_swap_spec_builds_one_filament_per_layer(built: Path) -> None:
    d = Design.from_json((built / "design.json").read_text())
    assert d.spec["printer"]["changes"] == "layer"
    check_design(d, 0.4, 3.0)
    runs = plate_runs(d)
    listed = _listed(built)
    assert len(listed) == len(runs) - 1 >= 1, (listed, runs)
    assert [z for z, _ in listed] == [pytest.approx(z0 + 0.2) for z0, _, _ in runs[1:]]


@pytest.mark.prusaslicer
@pytest.mark.skipif(shutil.which("prusa-slicer") is None, reason="prusa-slicer not installed")
def test_prusaslicer_m600_at_each_listed_height(built: Path, tmp_path: Path) -> None:
    out = tmp_path / "swap.gcode"
    res = _run(["--export-gcode", "-o", str(out), str(built / "swap-fdm.3mf")], tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    z, at = None, []
    gcode = out.read_text()
    for line in gcode.splitlines():
        if line.startswith(";Z:"):
            z = round(float(line[3:]), 4)
        elif line.startswith("M600") and z is not None:
            at.append(z)
    assert at == [pytest.approx(zz, abs=1e-4) for zz, _ in _listed(built)], at
    assert not re.findall(r"^T[1-9]\s*$", gcode, re.M)
