"""The one table of output paths (compiler/model/outputs.py) covers every file a build writes.

- The table itself: a banded design (``printer.process: fdm``) adds its Bambu / Orca and
  full-colour 3MFs and print.md, and names its filament STLs by slot; the viewer's three files
  are listed; none of them can collide with a view's renders.
- Real builds (the tiny spec of conftest: full colour, a PolyJet palette, an FDM palette whose
  slot order differs from the palette order; and, marked slow, specs/palette-fdm.yaml at
  draft effort): every file under ``out/<name>/`` is a path of ``outputs.build_outputs`` for
  the design that was built (its name, views, outputs, palette and slots, read back from its
  design.json).  A file written but not in the table fails; the negative controls show that
  ``unlisted`` does find a stray file and a filament STL named by palette index where the
  table names it by slot.
- The viewer's files are among them whenever three.js is installed.

No references to regenerate: the expectations are the table's.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from conftest import REPO, TINY

from compiler.__main__ import main
from compiler.fdm.printing import slots
from compiler.model import outputs
from compiler.model.design import Design
from compiler.report.viewer import find_three

#: every format but step (build123d is optional, and its table entry is one fixed name)
FORMATS = "[scad, 3mf, stl, obj, pov]"
#: the tiny spec, one variant per colour model; fdm's base is its palette's second entry, so
#: slot order (base first) is not palette order
VARIANTS = {
    "full-colour": TINY,
    "polyjet": TINY.replace("  dpi: 254\n", '  dpi: 254\n  palette: ["#ffffff", "#000000"]\n'
                            "  process: polyjet\n"),
    "fdm": TINY.replace("  dpi: 254\n", '  dpi: 254\n  palette: ["#000000", "#ffffff"]\n')
               .replace("views:\n", 'base_color: "#ffffff"\nviews:\n'),
}


def table_of(folder: Path) -> set[str]:
    """The table's paths for the design built into ``folder`` (from its design.json)."""
    d = Design.from_json((folder / outputs.DESIGN_JSON).read_text())
    fdm = d.bands is not None
    return {p for p, _ in outputs.build_outputs(
        d.name, [v.name for v in d.views], d.spec["outputs"], d.palette, fdm=fdm,
        slots=slots(d) if fdm else None)}


def written(folder: Path) -> set[str]:
    """Every file under ``folder``, relative, with '/' separators."""
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}


def unlisted(folder: Path) -> list[str]:
    """Files a build wrote that the table does not name."""
    return sorted(written(folder) - table_of(folder))


def _build(spec_dir: Path, tmp_path: Path, variant: str) -> Path:
    f = spec_dir / f"{variant}.yaml"
    f.write_text(VARIANTS[variant].replace("outputs: []", f"outputs: {FORMATS}"))
    out = tmp_path / "out"
    assert main(["build", str(f), "--out", str(out), "-q"]) == 0
    return out / "tiny"


# ----------------------------------------------------------------------------- the table


def test_fdm_files_and_slot_named_stls_are_in_the_table() -> None:
    pal = ["#000000", "#ffffff", "#e02020"]
    plain = dict(outputs.build_outputs("cat", ["a"], palette=pal))
    banded = dict(outputs.build_outputs("cat", ["a"], palette=pal, fdm=True, slots=[1, 2, 0]))
    fdm_only = {"cat-bambu.3mf", "cat-cura.3mf", "cat-color.3mf", "print.md"}
    assert not fdm_only & set(plain) and fdm_only <= set(banded)
    assert {"cat-0-000000.stl", "cat-1-ffffff.stl", "cat-2-e02020.stl"} <= set(plain)
    stls = {p for p in banded if p.endswith(".stl") and p != "cat.stl"}
    assert stls == {"cat-0-ffffff.stl", "cat-1-e02020.stl", "cat-2-000000.stl"}, "named by slot"
    assert outputs.family_files("cat") == {"PrusaSlicer": "cat.3mf",
                                           "Bambu Studio / OrcaSlicer": "cat-bambu.3mf",
                                           "Cura": "cat-cura.3mf",
                                           "full colour (PolyJet, viewers)": "cat-color.3mf"}
    # only the 3mf emitter writes the projects; the stl one writes print.md without them
    only_stl = {p for p, _ in outputs.build_outputs("cat", [], ["stl"], pal, fdm=True)}
    assert "print.md" in only_stl and "cat-bambu.3mf" not in only_stl
    assert not {p for p, _ in outputs.build_outputs("cat", [], ["scad"], pal, fdm=True)} & fdm_only
    assert not outputs.collisions("cat", ["a", "b"], palette=pal, fdm=True)


def test_viewer_files_are_in_the_table() -> None:
    paths = [p for p, _ in outputs.build_outputs("cat", ["viewer", "data"])]
    assert {"viewer/three.min.js", "viewer/viewer.js", "viewer/data.js"} <= set(paths)
    assert len(paths) == len(set(paths)), "views named like the viewer's files do not collide"


# ----------------------------------------------------------------------------- real builds


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_a_build_writes_only_files_of_the_table(spec_dir: Path, tmp_path: Path,
                                               variant: str) -> None:
    folder = _build(spec_dir, tmp_path, variant)
    assert unlisted(folder) == []
    files = written(folder)
    if find_three() is not None:
        assert set(outputs.VIEWER_FILES) <= files
    d = Design.from_json((folder / outputs.DESIGN_JSON).read_text())
    if variant == "fdm":
        assert d.bands is not None
        order = slots(d)
        assert order[0] == 1, "the base's filament (white, palette entry 1) is slot 0"
        assert {"tiny-bambu.3mf", "tiny-color.3mf", "print.md"} <= files
        assert outputs.filament_stl("tiny", 0, "#ffffff") in files
    else:
        assert d.bands is None and "print.md" not in files


def test_unlisted_finds_what_the_table_does_not_name(spec_dir: Path, tmp_path: Path) -> None:
    """Negative controls: a stray file, and slot STLs renamed by palette index."""
    folder = _build(spec_dir, tmp_path, "fdm")
    (folder / "renders" / "stray.png").write_bytes(b"x")
    assert unlisted(folder) == ["renders/stray.png"]
    (folder / "renders" / "stray.png").unlink()
    d = Design.from_json((folder / outputs.DESIGN_JSON).read_text())
    by_slot = {k: outputs.filament_stl(d.name, t, d.palette[k]) for t, k in enumerate(slots(d))
               if (folder / outputs.filament_stl(d.name, t, d.palette[k])).is_file()}
    by_index = {k: outputs.filament_stl(d.name, k, d.palette[k]) for k in by_slot}
    assert len(by_slot) == 2 and by_slot != by_index
    for k in by_slot:  # in two steps: one filament's new name may be another's old one
        (folder / by_slot[k]).rename(folder / f"{by_index[k]}.new")
    for k in by_slot:
        (folder / f"{by_index[k]}.new").rename(folder / by_index[k])
    assert unlisted(folder) == sorted(set(by_index.values()) - set(by_slot.values()))


@pytest.mark.slow
def test_palette_fdm_example_writes_only_files_of_the_table(tmp_path: Path) -> None:
    """specs/palette-fdm.yaml (printer.process fdm by default: a palette), at draft effort
    and with the stl output added: every file it writes is in the table."""
    spec = REPO / "specs" / "palette-fdm.yaml"
    text = spec.read_text()
    assert "palette:" in text and "process: polyjet" not in text
    d = tmp_path / "specs"
    shutil.copytree(REPO / "specs" / "images", d / "images")
    text = text.replace("effort: normal", "effort: draft").replace(
        "outputs: [scad, 3mf, obj, pov]", "outputs: [scad, 3mf, stl, obj, pov]")
    assert "effort: draft" in text and "stl, obj" in text
    (d / "palette-fdm.yaml").write_text(text)
    out = tmp_path / "out"
    assert main(["build", str(d / "palette-fdm.yaml"), "--out", str(out), "-q"]) == 0
    folder = out / "palette-fdm"
    assert unlisted(folder) == []
    files = written(folder)
    assert {"palette-fdm-bambu.3mf", "palette-fdm-color.3mf", "print.md"} <= files
    if find_three() is not None:
        assert set(outputs.VIEWER_FILES) <= files
