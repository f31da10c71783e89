"""Hostile input and hostile conditions (issue 18), one finding per test or table row.

- ``HOSTILE``: a table of specs, one defect each, that ``check`` and ``build`` both refuse with
  exit status 2 and one line naming the file, line, column, key path, a suggestion, with
  terminal control characters escaped and nothing written (findings 2, 3, 4, 5, 9, 10, 12).
- Resource bounds under ``ulimit -v`` (RLIMIT_AS in a subprocess): /dev/zero as a spec, a
  9400 x 9400 PNG, too many rays, too many workers stop at ``check`` within the cap, and an
  image just under the pixel cap is read within it (finding 2).  No test measures time.
- Depfiles: GNU make reads a depfile naming a file with each character make treats
  specially, sees it change and survives its deletion; the characters it cannot read are
  refused at ``check`` (finding 4).
- Output names: the one table in compiler/model/outputs.py (finding 3).
- Quantised designs, and (slow) the same bytes under two OpenBLAS kernels (finding 11).

No references to regenerate: the expectations are in the tables.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, TINY, run_cli
from PIL import Image

from compiler.__main__ import main
from compiler.build.pipeline import write_depfile
from compiler.errors import SpecError, printable
from compiler.model import outputs
from compiler.model.design import Design, Segment, quantize
from compiler.model.geometry import FACE_PX, Grid
from compiler.spec import load_spec, parse_spec
from compiler.spec.resources import ray_counts

CONTROL = [chr(c) for c in range(0x20) if c != 0x20] + ["\x7f", "\u202e", "\u2066", "\u200b"]


def _views_block(names: list[str]) -> str:
    return "views:\n" + "".join(f"  - {{name: {n}, azimuth: {90 * i}, elevation: 45, "
                                f"color: \"#000000\"}}\n" for i, n in enumerate(names))


def _replace_views(text: str, names: list[str]) -> str:
    head, rest = text.split("views:\n", 1)
    return head + _views_block(names) + rest[rest.index("repeat:"):]


def _symlink_out(d: Path) -> str:
    outside = d.parent / "elsewhere"
    outside.mkdir(exist_ok=True)
    shutil.copy(d / "img.png", outside / "secret.png")
    (d / "link.png").symlink_to(outside / "secret.png")
    return TINY.replace("image: img.png", "image: link.png")


def _outside(d: Path) -> str:
    shutil.copy(d / "img.png", d.parent / "up.png")
    return TINY.replace("image: img.png", "image: ../up.png")


def _absolute(d: Path) -> str:
    shutil.copy(d / "img.png", d.parent / "abs.png")
    return TINY.replace("image: img.png", f"image: {d.parent / 'abs.png'}")


def _fifo(d: Path) -> str:
    os.mkfifo(d / "pipe.png")
    return TINY.replace("image: img.png", "image: pipe.png")


def _device(d: Path) -> str:
    return TINY.replace("image: img.png", "image: /dev/zero")  # refused before the folder check


def _bomb(d: Path) -> str:
    Image.new("1", (9400, 9400)).save(d / "bomb.png")  # 88 Mpx, a few KB of PNG
    return TINY.replace("image: img.png", "image: bomb.png")


def _named(d: Path, name: str) -> str:
    shutil.copy(d / "img.png", d / name)
    return TINY.replace("image: img.png", f"image: {json.dumps(name)}")


# (id, spec text or a function of the spec folder, key path, line, message fragment);
# each changes TINY once
HOSTILE = [
    # 2: resource limits, checked up front
    ("image-pixels", _bomb, "views[0].image", 13, "9400 x 9400 = 88360000 pixels, more than limits.image_pixels"),
    ("image-pixels-limit", TINY + "limits: {image_pixels: 100}\n", "views[0].image", 13,
     "more than limits.image_pixels = 100"),
    ("ray-cells", TINY.replace("image: img.png", "image: img.png\n    resolution: [2048, 2048]")
     + "render: {supersample: 8}\n", "render.supersample", 25, "more than limits.ray_cells"),
    ("render-rays", TINY.replace("image: img.png", "image: img.png\n    resolution: [1024, 1024]")
     + "render: {supersample: 1, metrics_supersample: 16}\n", "render.metrics_supersample", 25,
     "more than limits.render_rays"),
    ("workers-vs-tiles", TINY.replace("repeat:\n  unit: [4, 4]\n", "").replace(
        "effort: draft", "effort: draft\n  tile: [8, 8]\n  workers: 2"),  # a spec cannot raise limits.workers
     "optimize.workers", 22, "2 workers for 1 tiles"),
    ("workers-vs-cores", TINY.replace("effort: draft", "effort: draft\n  workers: 256"),
     "optimize.workers", 23, "more than twice the"),
    ("workers-limit", TINY.replace("effort: draft", "effort: draft\n  workers: 3")
     + "limits: {workers: 2}\n", "optimize.workers", 23, "more than limits.workers = 2"),
    ("bars-limit", TINY + "limits: {bars: 63}\n", "surface.bars", 4, "more than limits.bars = 63"),
    ("spec-bytes", TINY + "limits: {spec_bytes: 300}\n", "limits.spec_bytes", 24,
     "more than limits.spec_bytes = 300"),
    ("spec-bytes-default", TINY + "#" * (1 << 20) + "\n", None, 1, "more than limits.spec_bytes"),
    ("yaml-nodes", TINY + "validate: {photo: true}\nx: [" + "0," * 100_001 + "]\n", None, 25,
     "more than 100000 YAML values"),
    # 3: view names whose renders are another output's
    ("view-sun-exact", _replace_views(TINY, ["sun", "sun-exact"]), "views[1].name", 11,
     "renders/sun-exact.png, which is also the exact render of view 'sun'"),
    ("view-heightmap", _replace_views(TINY, ["heightmap", "b"]), "views[0].name", 10,
     "renders/heightmap.png, which is also the height map"),
    ("view-colormap", _replace_views(TINY, ["a", "colormap"]), "views[1].name", 11,
     "which is also the colour map"),
    ("view-photo", _replace_views(TINY, ["x-photo", "x"]), "views[1].name", 11,
     "the photo render of view 'x' would be renders/x-photo.png"),
    ("view-target", _replace_views(TINY, ["x", "x-target"]), "views[1].name", 11,
     "which is also the target image of view 'x'"),
    ("view-lit", _replace_views(TINY, ["x", "x-lit"]), "views[1].name", 11, "lit render"),
    # 4: paths make cannot read in a depfile
    ("depfile-semicolon", lambda d: _named(d, "a;b.png"), "views[0].image", 13, "has a ';'"),
    ("depfile-newline", lambda d: _named(d, "a\nb.png"), "views[0].image", 13, "has a newline"),
    ("depfile-equals", lambda d: _named(d, "a=b.png"), "views[0].image", 13, "has an '='"),
    # 5: what build used to fail after check passed
    ("name-too-long", TINY.replace("name: tiny", "name: " + "a" * 236), "name", 1,
     "236 characters, more than limits.name_chars = 64"),
    ("view-name-too-long", TINY.replace("name: front", "name: " + "v" * 65), "views[0].name", 10,
     "65 characters"),
    ("size-huge", TINY.replace("size_mm: [8, 8]", "size_mm: [1e308, 1e308]"),
     "surface.size_mm[0]", 3, "at most 100000 mm"),
    ("name-limit-ceiling", TINY + "limits: {name_chars: 250}\n", "limits.name_chars", 24, "[1, 200]"),
    # 9: images outside the spec's folder
    ("outside-dotdot", _outside, "views[0].image", 13, "is outside the spec's folder"),
    ("outside-absolute", _absolute, "views[0].image", 13, "is outside the spec's folder"),
    ("outside-symlink", _symlink_out, "views[0].image", 13, "resolves to"),
    # 12: messages
    ("image-fifo", _fifo, "views[0].image", 13, "is a FIFO (named pipe), not a regular file"),
    ("image-device", _device, "views[0].image", 13, "is a character device, not a regular file"),
    ("non-square-digits", TINY.replace("size_mm: [8, 8]", "size_mm: [8, 8.0000001]"), "surface.bars", 4,
     "size_x/nx = 1 mm but size_y/ny = 1.00000001 mm"),
    ("deep-nesting", TINY + "x: " + "[" * 40 + "]" * 40 + "\n", None, 24, "nested more than 32 levels"),
    ("huge-integer", TINY.replace("seed: 0", "seed: " + "9" * 400), "optimize.seed", 21,
     "a 400-digit number"),
    ("huge-float", TINY.replace("dpi: 254", "dpi: 1" + "0" * 400), "printer.dpi", 8, "finite"),
]


def _write(spec_dir: Path, case: str, text) -> Path:
    f = spec_dir / f"{case}.yaml"
    f.write_text(text(spec_dir) if callable(text) else text, encoding="utf-8")
    return f


@pytest.mark.parametrize(("case", "text", "key", "line", "fragment"), HOSTILE,
                         ids=[h[0] for h in HOSTILE])
def test_hostile_spec_exit_2_at_check_and_build(spec_dir: Path, tmp_path: Path, capsys,
                                                case: str, text, key: str | None, line: int,
                                                fragment: str) -> None:
    f = _write(spec_dir, case, text)
    for argv in (["check", str(f)], ["build", str(f), "--out", str(tmp_path / "out")]):
        code = main(argv)
        err = capsys.readouterr().err.strip()
        assert code == 2, (argv[0], err)
        assert len(err.splitlines()) == 1 and "Traceback" not in err, err
        assert err.startswith(f"error: {f}:{line}:"), err
        head = err[len(f"error: {f}:"):].split(": ", 1)[0]
        assert head.count(":") == 1 and all(p.isdigit() for p in head.split(":")), err
        if key:
            assert f": {key}: " in err, err
        assert fragment in err, err
        assert err.endswith(")"), f"a suggestion in parentheses: {err}"
        assert printable(err) == err, "control characters escaped"
    assert not (tmp_path / "out").exists(), "nothing may be written for bad input"


#: the table's rows by the finding of issue 18 each reproduces (the module docstring's list)
FINDINGS = {
    2: ("image-pixels", "image-pixels-limit", "ray-cells", "render-rays", "workers-vs-tiles", "workers-vs-cores",
        "workers-limit", "bars-limit", "spec-bytes", "spec-bytes-default", "yaml-nodes"),
    3: ("view-sun-exact", "view-heightmap", "view-colormap", "view-photo", "view-target", "view-lit"),
    4: ("depfile-semicolon", "depfile-newline", "depfile-equals"),
    5: ("name-too-long", "view-name-too-long", "size-huge", "name-limit-ceiling"),
    9: ("outside-dotdot", "outside-absolute", "outside-symlink"),
    12: ("image-fifo", "image-device", "non-square-digits", "deep-nesting", "huge-integer", "huge-float"),
}


def _claimed_findings(doc: str) -> set[int]:
    """The findings the module docstring says the HOSTILE table reproduces."""
    import re

    bullet = doc.split("- ``HOSTILE``", 1)[1].split("\n- ", 1)[0]
    return {int(n) for n in re.findall(r"\d+", bullet.split("(findings", 1)[1].split(")", 1)[0])}


def test_hostile_table_covers_every_finding() -> None:
    """Every row belongs to exactly one finding, every finding the docstring claims has rows
    (finding 10, escaping, is a property every row's message is checked for), ids are unique."""
    ids = [h[0] for h in HOSTILE]
    assert len(set(ids)) == len(ids), "duplicate row ids"
    grouped = [i for rows in FINDINGS.values() for i in rows]
    assert sorted(grouped) == sorted(ids), set(grouped) ^ set(ids)
    assert all(FINDINGS.values()), "a finding without a row"
    assert _claimed_findings(__doc__) == set(FINDINGS) | {10}


def test_finding_claims_are_read_from_the_docstring() -> None:
    """Negative control: a docstring claiming a finding with no rows is caught."""
    doc = "x\n- ``HOSTILE``: rows (findings 2, 7).\n- other (finding 3)\n"
    assert _claimed_findings(doc) == {2, 7} != set(FINDINGS) | {10}


# ----------------------------------------------------------------------------- 10: escapes


@pytest.mark.parametrize("ch", CONTROL, ids=[f"U+{ord(c):04X}" for c in CONTROL])
def test_control_characters_escaped_in_messages(spec_dir: Path, capsys, ch: str) -> None:
    # a key with the character (double-quoted YAML escapes), and a path with it
    esc = f"\\x{ord(ch):02x}" if ord(ch) < 0x100 else f"\\u{ord(ch):04x}"
    key = f'"bad{esc}key"'  # YAML double-quoted escapes
    f = spec_dir / "esc.yaml"
    f.write_text(TINY + f"{key}: 1\n", encoding="utf-8")
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err.rstrip("\n")
    assert ch not in err and "unknown key 'bad" in err and len(err.splitlines()) == 1, err
    f.write_text(TINY.replace("image: img.png", f'image: "gone{esc}.png"'), encoding="utf-8")
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err.rstrip("\n")
    assert ch not in err and len(err.splitlines()) == 1, err


def test_escape_sequences_in_file_names_and_build_errors(tmp_path: Path, capsys) -> None:
    evil = tmp_path / "x\x1b[2Jy\u202e.yaml"
    assert main(["check", str(evil)]) == 2
    err = capsys.readouterr().err
    assert "\x1b" not in err and "\u202e" not in err and "\\x1b[2J" in err and "\\u202e" in err
    assert main(["info", str(tmp_path / "no\x1b]0;title\x07")]) == 2
    err = capsys.readouterr().err
    assert "\x1b" not in err and "\x07" not in err


def test_printable_is_one_line() -> None:
    assert printable("a\nb\tc\x1b[2J\u202eé ö") == "a\\nb\\tc\\x1b[2J\\u202eé ö"
    assert printable("plain text: 1.5 mm") == "plain text: 1.5 mm"
    e = SpecError("bad\nthing", file="f\x1b.yaml", key_path="k\u202e", line=1, column=2, hint="x\ry")
    assert str(e) == "f\\x1b.yaml:1:2: k\\u202e: bad\\nthing (x\\ry)"


# ----------------------------------------------------------------------------- 12: usage


def test_usage_errors_are_one_line() -> None:
    for argv in (["build"], ["build", "x.yaml"], ["frobnicate"], ["check"], ["info"],
                 ["build", "x.yaml", "--out", "o", "--seed", "-1"], ["info", "d", "--max-mb", "0"]):
        r = run_cli(*argv)
        assert r.returncode == 2, argv
        assert len(r.stderr.strip().splitlines()) == 1, (argv, r.stderr)
        assert "--help" in r.stderr and "Traceback" not in r.stderr


def test_non_utf8_has_line_and_column(tmp_path: Path) -> None:
    f = tmp_path / "latin1.yaml"
    f.write_bytes(TINY.replace("name: front", "name: fr\xf6nt").encode("latin-1"))
    with pytest.raises(SpecError) as e:
        load_spec(f)
    assert (e.value.line, e.value.column) == (10, 13) and "save the spec as UTF-8" in str(e.value)


# ----------------------------------------------------------------------------- 2: under ulimit -v


def _capped(mb: int, *args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``python -m compiler ARGS`` with its address space capped at ``mb`` MB (ulimit -v)."""
    cap = mb << 20

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))

    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "compiler", *args], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=600, preexec_fn=limit, check=False)


#: the cap of the bound tests: a check needs about 300 MB of address space
CAP_MB = 1000


def test_dev_zero_is_refused_as_a_device() -> None:
    r = _capped(CAP_MB, "check", "/dev/zero")
    assert r.returncode == 2, r.stderr
    assert "a character device" in r.stderr and "MemoryError" not in r.stderr  # refused up front


@pytest.mark.parametrize("case", ["image-pixels", "ray-cells", "render-rays", "workers-vs-cores",
                                  "bars-limit", "spec-bytes-default", "yaml-nodes", "name-too-long"])
def test_each_bound_holds_under_ulimit(spec_dir: Path, case: str) -> None:
    """Over each limit, check stops with exit 2 inside a 1 GB address space (before the fix
    the PNG and /dev/zero ran out of it, the rest passed check and failed in build)."""
    text = next(h[1] for h in HOSTILE if h[0] == case)
    f = _write(spec_dir, case, text)
    r = _capped(CAP_MB, "check", str(f))
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and "MemoryError" not in r.stderr


def test_image_under_the_pixel_cap_is_read_within_the_cap(spec_dir: Path) -> None:
    """An 8-bit image just under limits.image_pixels (a 7000 x 7000 PNG) is checked in a 2 GB
    address space: 8-bit pixels stay 8-bit until resampled, a block of rows at a time."""
    Image.new("L", (7000, 7000), 128).save(spec_dir / "big.png")
    f = spec_dir / "big.yaml"
    f.write_text(TINY.replace("image: img.png", "image: big.png"))
    r = _capped(2000, "check", str(f))
    assert r.returncode == 0, r.stderr


@pytest.mark.slow
def test_build_within_the_ray_limit_fits_its_memory(spec_dir: Path, tmp_path: Path) -> None:
    """A build at half of limits.ray_cells (two 160 x 160 views on 8 x 8 bars, about 1 M ray
    cells) runs inside a 2.6 GB address space (about 1.2 GB resident)."""
    text = (TINY.replace("image: img.png", "image: img.png\n    resolution: [160, 160]")
            .replace('color: "#000000"', 'color: "#000000"\n    resolution: [160, 160]')
            .replace("repeat:\n  unit: [4, 4]\n", ""))
    f = spec_dir / "half.yaml"
    f.write_text(text)
    cells = ray_counts(load_spec(f))[0]
    assert 0.4 * 2**21 < cells <= 0.6 * 2**21, cells
    r = _capped(2600, "build", str(f), "--out", str(tmp_path / "out"), "-q")
    assert r.returncode == 0, r.stderr


def test_wide_image_is_resampled_in_bounded_memory(spec_dir: Path) -> None:
    """A 20000 x 500 panorama on a square plate, 2048 sample rows: the resampler's memory
    does not grow with the source's width (an (H, w) accumulator took 1.3 GB here)."""
    Image.new("RGB", (20000, 500), (200, 100, 50)).save(spec_dir / "wide.png")
    f = spec_dir / "wide.yaml"
    f.write_text(TINY.replace("image: img.png", "image: wide.png\n    resolution: [8, 2048]"))
    r = _capped(CAP_MB, "check", str(f))
    assert r.returncode == 0, r.stderr


def test_limits_raise_the_bounds(spec_dir: Path, capsys) -> None:
    """Each limit is overridable where a user may need more."""
    big = TINY.replace("image: img.png", "image: img.png\n    resolution: [2048, 2048]")
    f = spec_dir / "big.yaml"
    f.write_text(big + "render: {supersample: 8}\n")
    assert main(["check", str(f)]) == 2
    f.write_text(big + "render: {supersample: 8, metrics_supersample: 1}\n")
    (spec_dir / "lim.yaml").write_text("ray_cells: 1000000000000\nname_chars: 100\n")
    assert main(["check", "--limits", str(spec_dir / "lim.yaml"), str(f)]) == 0, capsys.readouterr().err
    from compiler.spec.trust import granted

    with granted(limits_file=str(spec_dir / "lim.yaml")):  # only the command line raises limits
        s = load_spec(f)
    assert ray_counts(s)[0] > 2**22 and s.to_dict()["limits"] == {"name_chars": 100, "ray_cells": 10**12}
    f.write_text(TINY.replace("name: tiny", "name: " + "a" * 100))
    assert main(["check", "--limits", str(spec_dir / "lim.yaml"), str(f)]) == 0


def test_spec_without_limits_records_none() -> None:
    s = parse_spec("surface: {size_mm: [4, 4], bars: [4, 4], height_mm: [0.1, 1], base_mm: 1}\n"
                   "views: [{azimuth: 0, elevation: 45, color: '#abc'}]\n", stem="m")
    assert "limits" not in s.to_dict() and "allow_outside" not in s.to_dict()


def test_workers_override_is_checked(spec_dir: Path, fake_backends, tmp_path: Path, capsys) -> None:
    # TEST DOUBLE optimiser: the check happens before it would run
    code = main(["build", str(spec_dir / "tiny.yaml"), "--out", str(tmp_path / "o"), "-q",
                 "--workers", "100000"])
    assert code == 2 and "--workers" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_allow_outside_key_and_flag(spec_dir: Path, capsys) -> None:
    f = _write(spec_dir, "out", _outside)
    assert main(["check", str(f)]) == 2
    assert main(["check", "--allow-outside", str(f)]) == 0
    f.write_text(f.read_text() + "allow_outside: true\n")
    assert main(["check", str(f)]) == 2  # a spec cannot allow itself (issue 25 item 6)
    assert main(["check", "--allow-outside", str(f)]) == 0
    from compiler.spec.trust import granted

    with granted(allow_outside=True):
        assert load_spec(f).to_dict()["allow_outside"] is True
    capsys.readouterr()
    # a symlink inside the folder to a file inside the folder is fine
    (spec_dir / "alias.png").symlink_to(spec_dir / "img.png")
    g = spec_dir / "alias.yaml"
    g.write_text(TINY.replace("image: img.png", "image: alias.png"))
    assert main(["check", str(g)]) == 0


# ----------------------------------------------------------------------------- 4: make


#: every character GNU make treats specially that a depfile can still name (escaped)
MAKE_SPECIAL = [" ", "#", "$", ":", "%", "*", "?", "[", "]", "|", "~", "&", "(", ")", "!", "\"",
                "'", "@", "^", "{", "}", "`", ",", "<", ">", "+"]


@pytest.mark.skipif(shutil.which("make") is None, reason="GNU make not installed")
@pytest.mark.parametrize("ch", MAKE_SPECIAL)
@pytest.mark.parametrize("where", ["middle", "start", "end"])
def test_make_reads_depfiles_with_special_characters(tmp_path: Path, ch: str, where: str) -> None:
    """make builds the stamp, is then up to date, rebuilds when the image changes, and
    still works when the image is deleted (the -MP empty rule)."""
    name = {"middle": f"a{ch}b.png", "start": f"{ch}b.png", "end": f"a{ch}"}[where]
    if outputs.make_problem(name):
        pytest.skip(f"{name!r} is refused: {outputs.make_problem(name)}")
    d = tmp_path / "w"
    d.mkdir()
    img = d / name
    img.write_text("x")
    (d / "Makefile").write_text("all: stamp\nstamp:\n\ttouch stamp\n-include dep.mk\n")
    cwd = Path.cwd()
    os.chdir(d)
    try:
        write_depfile("dep.mk", "stamp", (Path(name),))
    finally:
        os.chdir(cwd)

    def make(*a: str) -> subprocess.CompletedProcess:
        return subprocess.run(["make", "-C", str(d), "--no-print-directory", *a],
                              capture_output=True, text=True, check=False)

    r = make()
    assert r.returncode == 0, (r.stderr, (d / "dep.mk").read_text())
    assert make("-q").returncode == 0, "up to date after the build"
    t = time.time() + 5
    os.utime(img, (t, t))
    assert make("-q").returncode == 1, "the changed image is seen"
    make()
    img.unlink()
    r = make()
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("name", ["a;b.png", "a\nb.png", "a=b.png", "a\tb.png", "a\\b.png",
                                  "a\rb.png", "a.png ", "a&", "a\x01b.png"])
def test_names_make_cannot_read_are_refused(spec_dir: Path, tmp_path: Path, name: str) -> None:
    assert outputs.make_problem(name)
    with pytest.raises(SpecError, match="make cannot read"):
        write_depfile(tmp_path / "d.mk", "stamp", (Path(name),))
    f = spec_dir / "m.yaml"
    f.write_text(_named(spec_dir, name))
    with pytest.raises(SpecError, match="make cannot read") as e:
        load_spec(f)
    assert e.value.key_path == "views[0].image"


def test_make_escape_table() -> None:
    assert outputs.make_escape("a b#c$d:e*f?g[h") == "a\\ b\\#c$$d\\:e\\*f\\?g\\[h"
    assert outputs.make_escape("a%b|c") == "a%b\\|c"
    assert outputs.make_escape("a%b|c", target=True) == "a\\%b|c"
    assert outputs.make_escape("~x") == "./~x"


# ----------------------------------------------------------------------------- 3: the table


def test_output_table_paths() -> None:
    assert outputs.view_render("sun") == "renders/sun.png"
    assert outputs.view_render("sun", "exact") == "renders/sun-exact.png"
    assert {outputs.view_render("v", k) for k in ("ideal", "persp", "lit", "cone")} == {
        "renders/v-ideal.png", "renders/v-persp.png", "renders/v-lit.png", "renders/v-cone.png"}
    assert outputs.format_files("cat", "obj") == ("cat.obj", "cat.mtl")
    assert outputs.filament_stl("cat", 1, "#00AEEF") == "cat-1-00aeef.stl"
    paths = [p for p, _ in outputs.build_outputs("cat", ["a", "b"], palette=["#ffffff"])]
    assert len(paths) == len(set(paths))
    assert {"design.json", "metrics.json", "timings.json", "report.html", "renders/heightmap.png",
            "renders/colormap.png", "renders/sweep.gif", "cat.3mf", "cat-0-ffffff.stl"} <= set(paths)


@pytest.mark.parametrize(("views", "clash"), [
    (["sun", "sun-exact"], "renders/sun-exact.png"), (["heightmap"], "renders/heightmap.png"),
    (["colormap"], "renders/colormap.png"), (["a", "a-persp"], "renders/a-persp.png"),
    (["a-cone", "a"], "renders/a-cone.png"), (["b", "b-ideal"], "renders/b-ideal.png")])
def test_collisions_name_both(views: list[str], clash: str) -> None:
    found = outputs.collisions("d", views)
    assert [c[0] for c in found] == [clash]
    assert not outputs.collisions("d", ["sun", "moon", "sweep", "heightmap2", "sun_exact"])


def test_every_example_spec_is_collision_free() -> None:
    for f in sorted((REPO / "specs").glob("*.yaml")):
        s = load_spec(f)
        assert not outputs.collisions(s.name, [v.name for v in s.views], s.outputs,
                                      s.printer.palette), f


# ----------------------------------------------------------------------------- 11: quantised


def _design(rng: np.random.Generator, palette: bool = False) -> Design:
    g = Grid(6, 4, 6, 4, 1.0)
    h = rng.uniform(0.2, 2.0, g.shape)
    h[0, 0] = 0.2 + 1e-12  # on the bound, a hair above
    c = rng.random((*g.shape, 3))
    segs = (Segment(1, 2, FACE_PX, 0.0, float(h[1, 2]), (0.123456789, 0.5, 1.0)),
            Segment(0, 1, FACE_PX, 0.10001, 0.10004, (0.0, 0.0, 0.0)))  # collapses: dropped
    return Design("q", g, h, c, segments=segs)


def test_quantize_heights_colours_segments(rng: np.random.Generator) -> None:
    d = quantize(_design(rng), 0.2, 2.0)
    assert np.all(np.abs(d.heights * 1e4 - np.rint(d.heights * 1e4)) < 1e-6)
    assert d.heights.min() >= 0.2 and d.heights.max() <= 2.0
    np.testing.assert_array_equal(d.colors * 255, np.rint(d.colors * 255))
    assert len(d.segments) == 1 and d.segments[0].z1 == d.heights[1, 2]
    assert d.segments[0].color == (31 / 255, 128 / 255, 1.0)
    again = quantize(d, 0.2, 2.0)
    assert again.to_json() == d.to_json(), "idempotent"


def test_quantize_to_layers_and_palette(rng: np.random.Generator) -> None:
    d = quantize(_design(rng), 0.2, 2.0, layer_mm=0.1)
    k = d.heights / 0.1
    assert np.all(np.abs(k - np.rint(k)) < 1e-9) and d.heights.min() >= 0.2 - 1e-12
    pal = np.array([[1.0, 1.0, 1.0], [0.0, 174 / 255, 239 / 255]])
    p = Design("p", Grid(2, 1, 2, 1, 1.0), np.array([[1.0, 2.0]]), pal[None, :, :])
    np.testing.assert_array_equal(quantize(p, 0.2, 2.0).colors, p.colors)


def test_tiny_perturbations_give_the_same_bytes(rng: np.random.Generator) -> None:
    """What a BLAS kernel changes (last bits) does not reach design.json."""
    d = quantize(_design(rng), 0.2, 2.0)
    noisy = Design(d.name, d.grid, d.heights * (1 + 4e-14), d.colors * (1 - 3e-14),
                   segments=d.segments)
    assert quantize(noisy, 0.2, 2.0).to_json() == d.to_json()


@pytest.mark.slow
def test_two_blas_kernels_same_bytes(tmp_path: Path) -> None:
    """specs/paper-bw.yaml (draft, scad only) built with OpenBLAS forced to the Haswell and to
    the Sandybridge kernels: design.json and metrics.json are byte-identical (issue 18: before,
    heights differed by up to 4.6e-8 mm and so did every file)."""
    d = tmp_path / "specs"
    shutil.copytree(REPO / "specs" / "images", d / "images")
    text = (REPO / "specs" / "paper-bw.yaml").read_text()
    text = text.split("quality:")[0].replace("effort: normal", "effort: draft") + "outputs: [scad]\n"
    (d / "paper-bw.yaml").write_text(text)
    got = {}
    for core in ("Haswell", "Sandybridge"):
        env = dict(os.environ, PYTHONPATH=str(REPO), OPENBLAS_CORETYPE=core)
        r = subprocess.run([sys.executable, "-m", "compiler", "build", str(d / "paper-bw.yaml"),
                            "--out", str(tmp_path / core), "-q"], env=env, capture_output=True,
                           text=True, timeout=1200, check=False)
        assert r.returncode == 0, r.stderr
        got[core] = {n: (tmp_path / core / "paper-bw" / n).read_bytes()
                     for n in ("design.json", "metrics.json", "paper-bw.scad")}
    for n in got["Haswell"]:
        assert got["Haswell"][n] == got["Sandybridge"][n], n


def test_blas_kernel_is_pinned_before_numpy_loads() -> None:
    """python -m compiler sets OPENBLAS_CORETYPE (unless the user did) before NumPy loads
    OpenBLAS, and OpenBLAS runs that kernel; a user's choice is left alone."""
    import platform

    if platform.machine().lower() not in ("x86_64", "amd64", "aarch64", "arm64"):
        pytest.skip("no pinned kernel for this architecture")
    code = ("import compiler.__main__, os, numpy, scipy.linalg\n"
            "from threadpoolctl import threadpool_info\n"
            "print(os.environ.get('OPENBLAS_CORETYPE'), sorted({i.get('architecture') for i in "
            "threadpool_info() if i.get('internal_api') == 'openblas'}))\n")
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
    env["PYTHONPATH"] = str(REPO)
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       check=False)
    assert r.returncode == 0, r.stderr
    core, arch = r.stdout.split(" ", 1)
    assert core in ("Haswell", "Sandybridge", "Nehalem", "ARMV8"), r.stdout
    assert core.lower() in arch.lower(), r.stdout
    r = subprocess.run([sys.executable, "-c", code], env={**env, "OPENBLAS_CORETYPE": "Nehalem"},
                       capture_output=True, text=True, check=False)
    assert r.stdout.startswith("Nehalem") and "nehalem" in r.stdout.lower(), r.stdout


# ----------------------------------------------------------------------------- issue 25: publishing

# imported before fake_backends replaces compiler.mesh (the mesh stage imports it)
import compiler.mesh.stream  # noqa: E402, F401


def _one_line(err: str) -> str:
    """The one line of an error (a fake design's floor and distinct warnings aside)."""
    lines = [line for line in err.strip().splitlines()
             if "does not beat its floor" not in line and "not distinct (viewing.md" not in line]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_25_1_out_name_holding_user_files_is_left_alone(spec_dir: Path, tmp_path: Path,
                                                        fake_backends, capsys) -> None:
    # TEST DOUBLE optimiser (never called): o/tiny is the user's folder, not a build
    out = tmp_path / "o"
    (out / "tiny").mkdir(parents=True)
    (out / "tiny" / "important.txt").write_text("data")
    code = main(["build", str(spec_dir / "tiny.yaml"), "--out", str(out), "-q"])
    err = _one_line(capsys.readouterr().err)
    assert code == 2 and str(out / "tiny") in err and "previous build" in err, err
    assert (out / "tiny" / "important.txt").read_text() == "data"
    assert sorted(p.name for p in out.iterdir()) == ["tiny"] and fake_backends.calls["optimize"] == []


@pytest.mark.parametrize("kind", ["file", "fifo", "symlink"])
def test_25_1_out_name_not_a_build_folder_is_left_alone(spec_dir: Path, tmp_path: Path, fake_backends,
                                                        capsys, kind: str) -> None:
    # TEST DOUBLE optimiser (never called)
    out, elsewhere = tmp_path / "o", tmp_path / "elsewhere"
    out.mkdir()
    elsewhere.mkdir()
    target = out / "tiny"
    if kind == "file":
        target.write_text("data")
    elif kind == "fifo":
        os.mkfifo(target)
    else:
        target.symlink_to(elsewhere, target_is_directory=True)
    code = main(["build", str(spec_dir / "tiny.yaml"), "--out", str(out), "-q"])
    err = _one_line(capsys.readouterr().err)
    assert code == 2 and str(target) in err, err
    assert sorted(p.name for p in out.iterdir()) == ["tiny"] and fake_backends.calls["optimize"] == []
    if kind == "file":
        assert target.read_text() == "data"
    assert target.is_symlink() == (kind == "symlink")


def test_25_1_build_into_the_spec_folder_keeps_the_spec(tmp_path: Path, fake_backends, monkeypatch,
                                                        capsys) -> None:
    # TEST DOUBLE optimiser (never called): `build spec/s.yaml --out .` with name: spec
    from conftest import write_images

    monkeypatch.chdir(tmp_path)
    (tmp_path / "spec").mkdir()
    write_images(tmp_path / "spec")
    (tmp_path / "spec" / "s.yaml").write_text(TINY.replace("name: tiny", "name: spec"))
    before = sorted(p.name for p in (tmp_path / "spec").iterdir())
    code = main(["build", "spec/s.yaml", "--out", ".", "-q"])
    assert code == 2 and "spec" in _one_line(capsys.readouterr().err)
    assert sorted(p.name for p in (tmp_path / "spec").iterdir()) == before


def test_25_1_previous_builds_are_replaced(spec_dir: Path, tmp_path: Path, fake_backends) -> None:
    # TEST DOUBLE optimiser: a build's folder carries the marker; a build from before the
    # marker (design.json + timings.json of this program) is replaced too
    out = tmp_path / "o"
    f = str(spec_dir / "tiny.yaml")
    assert main(["build", f, "--out", str(out), "-q"]) == 0
    marker = out / "tiny" / outputs.BUILD_MARKER
    assert marker.read_text() == outputs.BUILD_MARKER_TEXT
    assert main(["build", f, "--out", str(out), "-q", "--seed", "3"]) == 0
    marker.unlink()
    assert main(["build", f, "--out", str(out), "-q", "--seed", "4"]) == 0
    assert json.loads((out / "tiny" / "design.json").read_text())["seed"] == 4
    (out / "tiny" / outputs.BUILD_MARKER).write_text("something else")
    (out / "tiny" / outputs.TIMINGS_JSON).write_text("{}")
    assert main(["build", f, "--out", str(out), "-q", "--seed", "5"]) == 2, "not ours any more"


def _depfile_case(spec_dir: Path, out: Path, case: str) -> tuple[str, Path | None]:
    """(path to give --depfile/--stamp, a file whose bytes must survive)."""
    if case == "spec":
        return str(spec_dir / "tiny.yaml"), spec_dir / "tiny.yaml"
    if case == "image":
        return str(spec_dir / "img.png"), spec_dir / "img.png"
    if case == "in-output":
        return str(out / "tiny" / "design.json"), None
    if case == "user-file":
        (spec_dir / "notes.txt").write_text("mine")
        return str(spec_dir / "notes.txt"), spec_dir / "notes.txt"
    if case == "fifo":
        os.mkfifo(spec_dir / "ff")
        return str(spec_dir / "ff"), None
    assert case == "device"  # a /dev/null of our own: a test without the fix replaces it
    try:
        os.mknod(spec_dir / "null", 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    except PermissionError:
        pytest.skip("mknod needs root")
    return str(spec_dir / "null"), None


@pytest.mark.parametrize("flag", ["--depfile", "--stamp"])
@pytest.mark.parametrize("case", ["spec", "image", "in-output", "user-file", "fifo", "device"])
def test_25_2_depfile_and_stamp_overwrite_nothing(spec_dir: Path, tmp_path: Path, fake_backends,
                                                  capsys, flag: str, case: str) -> None:
    # TEST DOUBLE optimiser: refused before anything is built
    out = tmp_path / "o"
    path, keep = _depfile_case(spec_dir, out, case)
    before = keep.read_bytes() if keep else None
    code = main(["build", str(spec_dir / "tiny.yaml"), "--out", str(out), "-q", flag, path])
    err = _one_line(capsys.readouterr().err)
    assert code == 2 and flag in err and path in err, err
    assert fake_backends.calls["optimize"] == [] and not out.exists()
    if keep:
        assert keep.read_bytes() == before
    if case == "device":
        assert Path(path).is_char_device() and path != "/dev/null"
    if case == "fifo":
        assert (spec_dir / "ff").is_fifo()


def test_25_2_own_depfile_and_stamp_are_rewritten(spec_dir: Path, tmp_path: Path, fake_backends) -> None:
    # TEST DOUBLE optimiser: what a build wrote, the next build may replace (empty stamps
    # and depfiles from before the header included)
    out, dep, stamp = tmp_path / "o", tmp_path / "d" / "t.mk", tmp_path / "s" / "t"
    argv = ["build", str(spec_dir / "tiny.yaml"), "--out", str(out), "-q", "--depfile", str(dep),
            "--stamp", str(stamp)]
    assert main(argv) == 0
    assert dep.read_text().startswith("#") and stamp.is_file()
    assert main(argv) == 0
    dep.write_text(dep.read_text().split("\n", 1)[1])  # a depfile from before the header
    stamp.write_text("")
    assert main(argv) == 0
    assert main([*argv[:-4], "--depfile", str(dep), "--stamp", str(dep)]) == 2, "one file for both"


def test_25_12_full_disk_at_the_depfile_publishes_nothing(spec_dir: Path, tmp_path: Path, fake_backends,
                                                          monkeypatch, capsys) -> None:
    # TEST DOUBLE optimiser; the depfile write fails as on a full disk: exit 1, the earlier
    # output as it was, no stamp, no temporary folder
    import errno

    from compiler.build import publish

    out, dep, stamp = tmp_path / "o", tmp_path / "t.mk", tmp_path / "stamp"
    f = str(spec_dir / "tiny.yaml")
    assert main(["build", f, "--out", str(out), "-q"]) == 0
    before = (out / "tiny" / "design.json").read_bytes()

    def full(path, text):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(publish, "_atomic_write", full)
    code = main(["build", f, "--out", str(out), "-q", "--seed", "7", "--depfile", str(dep),
                 "--stamp", str(stamp)])
    err = _one_line(capsys.readouterr().err)
    assert code == 1 and str(dep) in err and "No space left" in err, err
    assert (out / "tiny" / "design.json").read_bytes() == before
    assert sorted(p.name for p in out.iterdir()) == ["tiny"] and not stamp.exists()


def test_25_4_multi_spec_build_checks_every_spec_first(spec_dir: Path, tmp_path: Path, fake_backends,
                                                       capsys) -> None:
    # TEST DOUBLE optimiser (never called): d1/s.yaml and d2/s.yaml both name: tiny; a good
    # spec before a bad one
    out = tmp_path / "o"
    d1, d2 = spec_dir / "d1", spec_dir / "d2"
    for d in (d1, d2):
        d.mkdir()
        (d / "s.yaml").write_text(TINY.replace("image: img.png", "image: ../img.png")
                                  .replace("image: img2.png", "image: ../img2.png"))
    code = main(["build", str(d1 / "s.yaml"), str(d2 / "s.yaml"), "--out", str(out), "-q",
                 "--allow-outside"])
    err = _one_line(capsys.readouterr().err)
    assert code == 2 and str(d1 / "s.yaml") in err and str(d2 / "s.yaml") in err, err
    assert not out.exists() and fake_backends.calls["optimize"] == []
    code = main(["build", str(d1 / "s.yaml"), str(d1 / "s.yaml"), "--out", str(out), "-q", "--allow-outside"])
    assert code == 2 and "is given twice" in _one_line(capsys.readouterr().err)
    (spec_dir / "bad.yaml").write_text(TINY.replace("name: tiny", "name: bad")
                                       .replace("elevation: 45", "elevation: 95", 1))
    code = main(["build", str(spec_dir / "tiny.yaml"), str(spec_dir / "bad.yaml"), "--out", str(out), "-q"])
    assert code == 2 and "bad.yaml:12:" in _one_line(capsys.readouterr().err)
    assert not out.exists() and fake_backends.calls["optimize"] == []


@pytest.mark.parametrize("command", ["build", "card"])
def test_25_12_out_under_a_file_is_exit_2(spec_dir: Path, tmp_path: Path, capsys, command: str) -> None:
    (tmp_path / "file").write_text("x")
    for out in (tmp_path / "file", tmp_path / "file" / "sub"):
        args = ([str(spec_dir / "tiny.yaml")] if command == "build"
                else [str(REPO / "specs" / "filaments" / "pla-24.csv")])
        code = main([command, *args, "--out", str(out), "-q"])
        err = _one_line(capsys.readouterr().err)
        assert code == 2 and str(tmp_path / "file") in err and "--out" in err, err
    assert (tmp_path / "file").read_text() == "x"


@pytest.mark.parametrize(("flag", "value"), [("--layer-mm", "1e-9"), ("--layer-mm", "nan"), ("--layer-mm", "2"),
                                             ("--swatch-mm", "0"), ("--swatch-mm", "1000"), ("--steps", "17")])
def test_25_12_card_range_message_names_its_argument(tmp_path: Path, capsys, flag: str, value: str) -> None:
    csv = str(REPO / "specs" / "filaments" / "pla-24.csv")
    code = main(["card", csv, "--out", str(tmp_path / "o"), "-q", flag, value])
    err = _one_line(capsys.readouterr().err)
    assert code == 2 and flag in err and f"got {float(value):g} (" in err, err
    others = {"--layer-mm", "--swatch-mm", "--steps"} - {flag}
    assert not any(o in err for o in others), err
    assert not (tmp_path / "o").exists()


def test_25_12_card_takes_the_shipped_24_filament_list(tmp_path: Path, capsys) -> None:
    csv = str(REPO / "specs" / "filaments" / "pla-24.csv")
    code = main(["card", csv, "--out", str(tmp_path / "o"), "-q", "--steps", "1", "--swatch-mm", "2"])
    assert code == 0, capsys.readouterr().err
    d = json.loads((tmp_path / "o" / "card-pla-24" / "design.json").read_text())
    assert len(d["palette"]) == 24


def _sigint_after_import(root: Path, spec: Path, module: str = "compiler") -> tuple[int, str]:
    """Start ``python -X importtime -m compiler check SPEC`` and send SIGINT as soon as the
    package ``module`` is imported (its import-time line: then __main__ runs and imports
    numpy, yaml, ...); -> (exit status, stderr without the import-time lines)."""
    import signal

    env = dict(os.environ, PYTHONPATH=str(root))
    p = subprocess.Popen([sys.executable, "-X", "importtime", "-m", "compiler", "check", str(spec)],
                         env=env, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    assert p.stderr is not None
    while True:
        line = p.stderr.readline()
        assert line, "the process ended before importing the package"
        if line.startswith("import time:") and line.rsplit("|", 1)[-1].strip() == module:
            break
    p.send_signal(signal.SIGINT)
    _, rest = p.communicate(timeout=120)
    return p.returncode, "\n".join(x for x in rest.splitlines() if not x.startswith("import time:"))


@pytest.mark.parametrize("module", ["compiler.errors", "argparse", "yaml", "numpy"])
def test_25_11_sigint_in_the_first_moments_is_quiet(spec_dir: Path, module: str) -> None:
    code, err = _sigint_after_import(REPO, spec_dir / "tiny.yaml", module)
    assert code == 130 and "Traceback" not in err and err.strip() == "interrupted", (code, err)


def _tiled_spec(spec_dir: Path, workers: int) -> Path:
    """A 16 x 16 plate in 16 tiles on ``workers`` local Dask worker processes."""
    text = (TINY.replace("repeat:\n  unit: [4, 4]\n", "").replace("bars: [8, 8]", "bars: [16, 16]")
            .replace("size_mm: [8, 8]", "size_mm: [16, 16]")
            .replace("effort: draft", f"effort: draft\n  tile: [4, 4]\n  workers: {workers}"))
    f = spec_dir / f"tiled{workers}.yaml"
    f.write_text(text)
    return f


@pytest.mark.slow
def test_25_11_tiled_build_on_workers_is_quiet(spec_dir: Path, tmp_path: Path) -> None:
    """A successful build on 8 local Dask workers (2 cores here) prints nothing on stderr
    with -q (before: 38 lines, heartbeat tracebacks of workers whose scheduler closed first
    and nannies killing workers that were slow to stop)."""
    limits = tmp_path / "limits.yaml"
    limits.write_text("workers: 8\n")
    r = run_cli("build", str(_tiled_spec(spec_dir, 8)), "--out", str(tmp_path / "o"), "-q",
                "--limits", str(limits))
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr and "distributed." not in r.stderr, r.stderr


@pytest.mark.slow
def test_25_11_ctrl_c_on_a_tiled_build_is_quiet(spec_dir: Path, tmp_path: Path) -> None:
    """Ctrl-C reaches the whole process group (the workers too): exit 130, "interrupted",
    no traceback from any worker or from Dask's exit handlers, nothing left in out/."""
    import signal

    env = dict(os.environ, PYTHONPATH=str(REPO))
    out = tmp_path / "o"
    p = subprocess.Popen([sys.executable, "-m", "compiler", "build", str(_tiled_spec(spec_dir, 2)),
                          "--out", str(out), "-v"], env=env, stderr=subprocess.PIPE,
                         stdout=subprocess.DEVNULL, text=True, start_new_session=True)
    assert p.stderr is not None
    while True:
        line = p.stderr.readline()
        assert line, "the build ended before its optimise stage"
        if line.rstrip().endswith(": optimise"):
            break
    # Ctrl-C, again each second while the build runs (one while the workers start is ignored)
    for _ in range(120):
        os.killpg(p.pid, signal.SIGINT)
        try:
            p.wait(timeout=1)
            break
        except subprocess.TimeoutExpired:
            pass
    _, rest = p.communicate(timeout=300)
    assert p.returncode == 130 and rest.strip().splitlines()[-1] == "interrupted", rest
    assert "Traceback" not in rest and "KeyboardInterrupt" not in rest, rest
    assert not out.exists() or not [q for q in out.iterdir() if q.name.startswith(".tmp-")]
