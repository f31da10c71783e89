"""The user's filament lists (compiler/fdm/filaments.py) and palettes drawn from them: HueForge /
AutoForge CSV and JSON read with their field names, owned-only filtering, duplicates; a
table of bad files, one defect each, exit status 2 naming the file, line, column and field;
``palette: FILE`` and ``palette: {from: FILE, max: K}`` in specs; ``compiler card``.
No references to regenerate: the expectations are in the tables."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import TINY

from compiler.__main__ import main
from compiler.errors import SpecError
from compiler.fdm.filaments import read_filaments
from compiler.spec import parse_spec

CSV = """\
Brand, Type, Color, Name, TD, Owned, Uuid
Jayo,PLA,#000000,Black,1.7,true,{54f35108}
Geeetech,PLA,#1074bb,Blue,2.7,true,{f4734b09}
Sunlu Meta,PLA,#FFFFFF,White,5.5,TRUE,{4097523d}
Jayo,PLA,#d9e0e9,White,2.2,false,{f75ff860}
Sunlu Meta,PLA,#000000,Black,4,true,{40e7e873}
"""

HUEFORGE = {"Filaments": [
    {"Brand": "Jayo", "Name": "Black", "Color": "#000000", "Transmissivity": 1.7,
     "Type": "PLA", "Owned": True},
    {"Brand": "Geeetech", "Name": "Red", "Color": "#ff381e", "Transmissivity": 3.2,
     "Type": "PLA", "Owned": True},
    {"Brand": "Elegoo", "Name": "White", "Color": "#ffffff", "Transmissivity": 7,
     "Type": "PLA+", "Owned": False},
]}


def test_csv_owned_only_duplicates_joined(tmp_path: Path) -> None:
    f = tmp_path / "mine.csv"
    f.write_text(CSV)
    fils = read_filaments(f)
    # Jayo White is not owned; the second black is the same colour as the first
    assert [x.color for x in fils] == ["#000000", "#1074bb", "#ffffff"]
    assert fils[0].label == "Jayo Black (PLA)" and fils[0].td_mm == 1.7
    assert fils[2].line == 4
    assert len(read_filaments(f, owned_only=False)) == 4


def test_hueforge_json_and_a_plain_list(tmp_path: Path) -> None:
    f = tmp_path / "lib.json"
    f.write_text(json.dumps(HUEFORGE, indent=2))
    fils = read_filaments(f)
    assert [(x.color, x.td_mm, x.type) for x in fils] == [("#000000", 1.7, "PLA"),
                                                          ("#ff381e", 3.2, "PLA")]
    g = tmp_path / "list.json"
    g.write_text(json.dumps([{"hex color": "00aeef", "td": "2.5"}]))
    assert [(x.color, x.td_mm) for x in read_filaments(g)] == [("#00aeef", 2.5)]


# (id, file name, text, line, column, field, message fragment); one defect each
BAD_FILES = [
    ("csv-bad-colour", "a.csv", "Brand,Color,TD\nJayo,red,1.7\n", 2, 6, "Color", "hex colour"),
    ("csv-td-negative", "a.csv", "Brand,Color,TD\nJayo,#000000,-2\n", 2, 14, "TD", "> 0"),
    ("csv-td-text", "a.csv", "Brand,Color,TD\nJayo,#000000,thin\n", 2, 14, "TD",
     "transmission distance"),
    ("csv-owned-maybe", "a.csv", "Color,Owned\n#000000,maybe\n", 2, 9, "Owned", "true or false"),
    ("csv-no-colour-column", "a.csv", "Brand,Name,TD\nJayo,Black,1.7\n", 1, 1, None,
     "no colour column"),
    ("csv-empty", "a.csv", "\n\n", 1, 1, None, "empty filament file"),
    ("csv-none-owned", "a.csv", "Color,Owned\n#000000,false\n", 1, 1, "Owned",
     "no filament is marked Owned"),
    ("csv-header-only", "a.csv", "Brand,Color\n", 1, 1, None, "lists no filament"),
    ("json-syntax", "a.json", '{"Filaments": [\n  {"Color": "#000000",}\n]}\n', 2, 23, None,
     "not JSON"),
    ("json-bad-colour", "a.json", '{"Filaments": [\n  {"Color": "#00000g"}\n]}\n', 2, 13,
     "Filaments[0].Color", "hex colour"),
    ("json-td-zero", "a.json", '[\n {"Color": "#000000",\n  "Transmissivity": 0}\n]\n', 3, 21,
     "[0].Transmissivity", "> 0"),
    ("json-item-not-object", "a.json", '{"Filaments": [\n  "#000000"\n]}\n', 2, 3,
     "Filaments[0]", "must be an object"),
    ("json-no-colour", "a.json", '[\n  {"Brand": "Jayo"}\n]\n', 2, 3, "[0]", "without a colour"),
    ("json-not-a-list", "a.json", '{"Filaments": {"Color": "#000000"}}\n', 1, 15, "Filaments",
     "must be a list"),
    ("json-other-object", "a.json", '{"colours": []}\n', 1, 1, None, "list of filaments"),
    ("json-brand-number", "a.json", '[{"Color": "#000000", "Brand": [1]}]\n', 1, 32,
     "[0].Brand", "must be text"),
    # issue 25 item 10: standard CSV, duplicates refused, row and column named
    ("csv-dup-column", "a.csv", "Color,Name,Color\n#000000,Black,#ffffff\n", 1, 12, "Color",
     "duplicate column"),
    ("csv-dup-alias", "a.csv", "Color, Hex\n#000000,#ffffff\n", 1, 8, "Hex",
     "duplicate column"),
    ("csv-dup-ignored", "a.csv", "Color,Uuid,uuid\n#000000,a,b\n", 1, 12, "uuid",
     "duplicate column"),
    ("csv-quote-inside", "a.csv", 'Name,Color\n"Bl"ack,#000000\n', 2, 5, None,
     "quoted field"),
    ("csv-quote-open", "a.csv", 'Name,Color\n"Black,#000000\n', 2, 1, None, "never closed"),
    ("csv-after-quoted-newline", "a.csv", 'Name,Color\n"Deep\nBlack",red\n', 3, 8, "Color",
     "hex colour"),
    ("csv-too-many-fields", "a.csv", "Name,Color\nBlack,#000000,1.7\n", 2, 15, None,
     "3 fields"),
    ("json-dup-key", "a.json", '[{"Color": "#000000",\n  "Color": "#ffffff"}]\n', 2, 3,
     "[0].Color", "duplicate key"),
    ("json-dup-alias", "a.json", '[{"Color": "#000000", "Hex": "#ffffff"}]\n', 1, 23, "[0].Hex",
     "duplicate"),
]


@pytest.mark.parametrize(("case", "fname", "text", "line", "col", "field", "fragment"),
                         BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_bad_filament_file_exit_2(spec_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture,
                                  case: str, fname: str, text: str, line: int, col: int,
                                  field: str | None, fragment: str) -> None:
    (spec_dir / fname).write_text(text)
    f = spec_dir / f"{case}.yaml"
    f.write_text(TINY.replace("  dpi: 254\n", f"  dpi: 254\n  palette: {fname}\n"))
    out = tmp_path / "out"
    code = main(["build", str(f), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"error: {spec_dir / fname}:{line}:{col}: "), err
    if field is not None:
        assert f":{col}: {field}: " in err, err
    assert fragment in err, err
    assert "Traceback" not in err
    assert not out.exists()


def test_bad_file_table_is_distinct() -> None:
    assert len({b[0] for b in BAD_FILES}) == len(BAD_FILES) >= 15


def test_csv_is_standard_csv(tmp_path: Path) -> None:
    """Quoted commas, quotes and newlines are field text; U+2028 (which str.splitlines splits
    at) is text too; CRLF ends rows; line numbers count physical lines (a filament's is its colour's)."""
    f = tmp_path / "q.csv"
    f.write_bytes('Brand,Name,Color\r\nJayo,"Deep\r\nBlack, ""matte""",#000000\r\n'
                  'X,Red\u2028Pink,#ff0000\r\n\r\nY,White,#ffffff\r\n'.encode())
    fils = read_filaments(f)
    assert [(x.name, x.line) for x in fils] == [('Deep\r\nBlack, "matte"', 3),
                                                 ("Red\u2028Pink", 4), ("White", 6)]


def test_unreadable_filament_files(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match="not found"):
        read_filaments(tmp_path / "none.csv")
    with pytest.raises(SpecError, match="directory"):
        read_filaments(tmp_path)
    (tmp_path / "bin.csv").write_bytes(b"Color\n\xff\xfe")
    with pytest.raises(SpecError, match="UTF-8"):
        read_filaments(tmp_path / "bin.csv")


def test_spec_palette_from_a_file(spec_dir: Path) -> None:
    (spec_dir / "mine.csv").write_text(CSV)
    s = parse_spec(TINY.replace("  dpi: 254\n", "  dpi: 254\n  palette: {from: mine.csv, max: 2}"
                                "\n  translucency: true\n"), file=str(spec_dir / "t.yaml"),
                   base_dir=spec_dir, stem="t")
    p = s.printer
    assert p.fdm and p.palette == ("#000000", "#1074bb", "#ffffff") and p.palette_max == 2
    assert p.td_mm == (1.7, 2.7, 5.5) and p.layer_mm == 0.2
    d = s.to_dict()["printer"]
    assert d["palette_from"] == "mine.csv" and d["palette_max"] == 2
    assert [f["name"] for f in d["filaments"]] == ["Black", "Blue", "White"]
    json.dumps(s.to_dict())


def test_palette_file_outside_the_spec_folder_needs_allow_outside(spec_dir: Path,
                                                                   tmp_path: Path) -> None:
    (tmp_path / "far.csv").write_text(CSV)
    text = TINY.replace("  dpi: 254\n", "  dpi: 254\n  palette: ../far.csv\n")
    with pytest.raises(SpecError, match="outside the spec's folder"):
        parse_spec(text, file=str(spec_dir / "t.yaml"), base_dir=spec_dir, stem="t")
    from compiler.spec.trust import granted

    with granted(allow_outside=True):  # the command line's --allow-outside
        s = parse_spec(text + "allow_outside: true\n", file=str(spec_dir / "t.yaml"),
                       base_dir=spec_dir, stem="t")
    assert len(s.printer.palette) == 3


def test_card_cli_writes_a_banded_calibration_print(tmp_path: Path, capsys) -> None:
    from compiler.model.design import Design, check_design

    f = tmp_path / "mine.csv"
    f.write_text(CSV)
    out = tmp_path / "out"
    assert main(["card", str(f), "--out", str(out), "--steps", "3"]) == 0
    folder = out / "card-mine"
    names = sorted(p.name for p in folder.iterdir())
    assert {"card-mine.3mf", "card-mine-bambu.3mf", "card-mine-color.3mf", "print.md",
            "card.md", "design.json", "card-mine-0-000000.stl"} <= set(names)
    d = Design.from_json((folder / "design.json").read_text())
    check_design(d)
    assert d.grid.shape == (3, 9) and d.bands.n_bands == 3 * 9 * 2 - 3 * 3
    md = (folder / "card.md").read_text()
    assert md.count("\n| ") == 1 + 3 * 3 * 3
    assert main(["card", str(f), "--out", str(out), "--name", "Bad Name"]) == 2
    assert main(["card", str(tmp_path / "none.csv"), "--out", str(out)]) == 2
    assert "not found" in capsys.readouterr().err


def test_translucent_build_from_a_filament_list(spec_dir: Path, tmp_path: Path) -> None:
    """palette: FILE with translucency: tops are the Beer-Lambert blend of their top band
    over the band beneath (not palette colours), sides and bands are filaments of the list."""
    import numpy as np

    from compiler.fdm.bands import BandRules, seen_top_colors
    from compiler.model.color import hex_to_rgb
    from compiler.model.design import Design, check_design

    (spec_dir / "mine.csv").write_text(CSV)
    f = spec_dir / "tr.yaml"
    f.write_text(TINY.replace("  dpi: 254\n", "  dpi: 254\n  palette: mine.csv\n"
                              "  translucency: true\n"))
    out = tmp_path / "out"
    assert main(["build", str(f), "--out", str(out), "-q"]) == 0
    d = Design.from_json((out / "tiny" / "design.json").read_text())
    check_design(d)
    rules = BandRules.of_spec(d.spec)
    assert rules.translucency and rules.td_mm == (1.7, 2.7, 5.5)
    pal = np.array([hex_to_rgb(p) for p in d.palette])
    want = seen_top_colors(d.bands, pal, np.array(rules.td_mm), 2)  # base: the white
    np.testing.assert_allclose(d.colors, np.round(want * 255) / 255, atol=1e-9)
    assert not np.allclose(d.colors, pal[d.palette_index])


@pytest.mark.parametrize("palette", ["mine.csv", "{from: mine.csv, max: 2}"])
def test_the_filament_list_is_a_make_dependency(spec_dir: Path, tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch,
                                                palette: str) -> None:
    """The depfile names the filament list, so editing it rebuilds (GNU make, when installed:
    up to date after the build, out of date once the list changes); a spec without one
    lists no filament file (negative control)."""
    import os
    import shutil
    import subprocess
    import time

    from compiler.build.publish import dependencies, write_depfile
    from compiler.spec import load_spec

    (spec_dir / "mine.csv").write_text(CSV)
    f = spec_dir / "p.yaml"
    f.write_text(TINY.replace("  dpi: 254\n", f"  dpi: 254\n  palette: {palette}\n"))
    deps = dependencies(load_spec(f))
    assert (spec_dir / "mine.csv").resolve() in {d.resolve() for d in deps}
    plain = dependencies(load_spec(spec_dir / "tiny.yaml"))
    assert not [d for d in plain if d.name == "mine.csv"]
    # the three.js the viewer copies is a prerequisite too (and only when there is one)
    three = tmp_path / "three.min.js"
    three.write_text("// three\n")
    monkeypatch.setenv("PARALLAX_THREE_JS", str(three))
    assert three.resolve() in dependencies(load_spec(f))
    monkeypatch.setenv("PARALLAX_THREE_JS", str(tmp_path / "missing.js"))
    assert not [d for d in dependencies(load_spec(f)) if d.name in ("three.min.js", "missing.js")]
    monkeypatch.chdir(tmp_path)
    write_depfile("dep.mk", "stamp", deps)
    text = Path("dep.mk").read_text()
    rel = os.path.relpath(spec_dir / "mine.csv")
    assert f"  {rel}" in text and f"\n{rel}:\n" in text, text
    if shutil.which("make") is None:
        return
    Path("Makefile").write_text("stamp:\n\ttouch stamp\n-include dep.mk\n")

    def make(*a: str) -> int:
        return subprocess.run(["make", "--no-print-directory", *a], capture_output=True,
                              check=False).returncode

    assert make() == 0 and make("-q") == 0, "up to date after the build"
    t = time.time() + 5
    os.utime(spec_dir / "mine.csv", (t, t))
    assert make("-q") == 1, "the edited filament list is seen"
