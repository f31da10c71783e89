"""Hostile inputs (issue 25, items 3, 8, 10 and card.md of 9): files that are not regular
files, images whose header promises a huge decode, filament lists that are not plain CSV or
JSON, and filament names that a Markdown or HTML viewer or a terminal would act on.

Command-line cases run ``python -m compiler`` in a subprocess with a timeout (a FIFO that
blocks fails by timeout, not by hanging the suite) and, for images, under RLIMIT_AS.
No reference files: nothing to regenerate.
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from compiler.model.safe_open import FileRefused, open_regular, read_bytes, read_text

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str, cwd: Path, timeout: float = 60, rlimit_as: int | None = None
            ) -> subprocess.CompletedProcess:
    """``python -m compiler ARGS`` in ``cwd``; optionally under an address-space limit."""
    pre = None
    if rlimit_as is not None:
        def pre() -> None:
            import resource

            resource.setrlimit(resource.RLIMIT_AS, (rlimit_as, rlimit_as))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "compiler", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout, preexec_fn=pre,
                          check=False)


# ---- safe_open -------------------------------------------------------------------------

def test_safe_open_reads_regular_files(tmp_path: Path) -> None:
    p = tmp_path / "a.txt"
    p.write_bytes(b"ab\r\ncd\n")
    assert read_bytes(p, 100) == b"ab\r\ncd\n"
    assert read_text(p, 100) == "ab\r\ncd\n"
    with open_regular(p) as fh:
        assert fh.read() == b"ab\r\ncd\n"


def test_safe_open_refuses_fifo_device_socket_folder(tmp_path: Path) -> None:
    fifo = tmp_path / "ff"
    os.mkfifo(fifo)
    sock_path = tmp_path / "s.sock"
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(sock_path))
    try:
        cases = {fifo: "FIFO", Path("/dev/zero"): "character device", sock_path: "socket",
                 tmp_path: "folder"}
        for path, kind in cases.items():
            with pytest.raises(FileRefused, match=kind) as info:
                read_bytes(path, 100)
            assert info.value.reason == "not_regular"
        link = tmp_path / "link.csv"
        link.symlink_to(fifo)
        with pytest.raises(FileRefused, match="FIFO"):
            open_regular(link)
    finally:
        sock.close()


def test_safe_open_bounds_size(tmp_path: Path) -> None:
    p = tmp_path / "big"
    p.write_bytes(b"x" * 101)
    with pytest.raises(FileRefused, match="101 bytes, more than 100") as info:
        read_bytes(p, 100)
    assert info.value.reason == "too_large"
    assert read_bytes(p, 101) == b"x" * 101


# ---- card.md: filament names escaped (issue 25 item 9) ------------------------------------

HOSTILE_NAMES = ["<script>alert(1)</script>", "![x](http://evil.example/p.png)", "\x1b[2J red",
                 "\u202eLP", "nul\x00here", "a | b", "[link](javascript:x)", "**bold** `code`",
                 "# heading", "- item", "1. first", "&amp; &lt;", "line\u2028break"]


def _unescape(md: str) -> str:
    """What a CommonMark renderer shows for inline text made of backslash escapes and the
    three entities (the only markup `escape` writes)."""
    import re

    md = re.sub(r"\\([!-/:-@\[-`{-~])", r"\1", md)
    return md.replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&")


@pytest.mark.parametrize("name", HOSTILE_NAMES)
def test_markdown_escape_is_inert_and_shows_the_text(name: str) -> None:
    import re

    from compiler.errors import printable
    from compiler.fdm.markdown import escape

    md = escape(name)
    assert md.isprintable() and "<" not in md and ">" not in md
    # no markup character is left unescaped (a backslash before each, or an entity)
    assert not re.search(r"(?<!\\)[|\[\]()!`*_~#]", md.replace("\\\\", "")), md
    assert not re.match(r"\s*([+\-=]|\d+[.)])", md)
    assert _unescape(md) == printable(name)


def test_card_md_escapes_filament_names(tmp_path: Path) -> None:
    from compiler.build.card import card_design, card_md
    from compiler.fdm.filaments import Filament

    fils = tuple(Filament(color=f"#{k:02x}{k:02x}{k:02x}", brand="B|r", name=name)
                 for k, name in enumerate(HOSTILE_NAMES[:6]))
    d = card_design(fils, "card-t", steps=1, under_layers=1)
    text = card_md(d, fils, 1, 1)
    for bad in ("<script>", "![x](", "\x1b", "\u202e", "\x00", "a | b", "B|r"):
        assert bad not in text, bad
    rows = [ln for ln in text.splitlines() if ln.startswith("| ") and ln[2].isdigit()]
    assert len(rows) == len(fils) ** 2
    for ln in rows:  # every table row keeps its 6 cells: no name adds a column
        assert len(re.split(r"(?<!\\)\|", ln)) == 6 + 2, ln


# ---- reading never blocks (issue 25 item 8) and says what a path is (item 10) ------------

def test_filament_list_that_is_a_device_or_fifo(tmp_path: Path) -> None:
    from compiler.errors import SpecError
    from compiler.fdm.filaments import read_filaments

    with pytest.raises(SpecError, match="character device"):
        read_filaments("/dev/zero")
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    with pytest.raises(SpecError, match="FIFO"):
        read_filaments(fifo)


def test_card_of_a_fifo_exits_2_promptly(tmp_path: Path) -> None:
    os.mkfifo(tmp_path / "fifo.csv")
    r = run_cli("card", "fifo.csv", "--out", "o", cwd=tmp_path, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "FIFO" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "o").exists()


def test_check_of_a_fifo_spec_exits_2_promptly(tmp_path: Path) -> None:
    os.mkfifo(tmp_path / "ff.yaml")
    r = run_cli("check", "ff.yaml", cwd=tmp_path, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "FIFO" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


# ---- images: memory bounded by what decoding and resampling really cost (item 3) ---------

def write_png(path: Path, width: int, height: int, color_type: int = 0,
              max_rows: int | None = None) -> None:
    """A valid black 8-bit PNG (grey: colour type 0, opaque RGBA: 6) of any size, streamed
    through zlib so that the test never holds the pixels (a 1 x 40,000,000 one is ~40 KB)."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    pixel = {0: b"\0", 6: b"\0\0\0\xff"}[color_type]  # black, opaque
    z = zlib.compressobj(9)
    row = b"\0" + pixel * width
    parts = []
    block = row * max(1, (1 << 22) // len(row))
    rows_per_block = len(block) // len(row)
    left = height if max_rows is None else min(height, max_rows)  # fewer: a truncated file
    while left > 0:
        n = min(left, rows_per_block)
        parts.append(z.compress(block[:n * len(row)]))
        left -= n
    parts.append(z.flush())
    ihdr = struct.pack(">IIBBBBB", width, height, 8, color_type, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
                     + chunk(b"IDAT", b"".join(parts)) + chunk(b"IEND", b""))


IMAGE_SPEC = """\
name: big
surface: {{size_mm: [8, 8], bars: [8, 8], height_mm: [0.2, 2.0], base_mm: 1.0}}
printer: {{dpi: 254}}
views:
  - {{name: a, azimuth: 0, elevation: 45, image: img.png{res}}}
outputs: []
{limits}"""

#: the address-space cap of the image subprocesses (the interpreter, numpy and Pillow take
#: about 0.3 GB of it before any image)
CHECK_AS = 1536 << 20


def check_image(tmp_path: Path, width: int, height: int, limits: str = "", res: str = "",
                color_type: int = 0, max_rows: int | None = None) -> subprocess.CompletedProcess:
    """``check`` of a one-view spec of a zero PNG of width x height; ``limits`` (YAML
    mapping text) raises limits through ``--limits FILE`` (a spec may only lower them)."""
    write_png(tmp_path / "img.png", width, height, color_type, max_rows)
    (tmp_path / "s.yaml").write_text(IMAGE_SPEC.format(limits="", res=res))
    flags = []
    if limits:
        (tmp_path / "limits.yaml").write_text(limits)
        flags = ["--limits", "limits.yaml"]
    return run_cli("check", *flags, "s.yaml", cwd=tmp_path, timeout=300, rlimit_as=CHECK_AS)


@pytest.mark.parametrize(("width", "height"), [(40_000_000, 1), (1, 40_000_000)],
                         ids=["thin", "tall"])
def test_thin_and_tall_images_refused_from_the_header(tmp_path: Path, width: int,
                                                      height: int) -> None:
    """A 1 x 40,000,000 PNG (~40 KB) took 5.5 GB in check under the default limits."""
    r = check_image(tmp_path, width, height)
    assert r.returncode == 2, r.stderr[-2000:]
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr[-2000:]
    assert "views[0].image" in r.stderr and "65536" in r.stderr and "side" in r.stderr, r.stderr


def test_long_legal_image_resamples_in_bounded_memory(tmp_path: Path) -> None:
    """Within the limits, a 65536 x 600 RGBA image onto a 2048-wide view grid is read and
    resampled under the cap (the dense overlap matrices alone were 1 GB)."""
    r = check_image(tmp_path, 65536, 600, res=", resolution: [2048, 256]", color_type=6,
                    limits="ray_cells: 1099511627776\nrender_rays: 1099511627776\n")
    assert r.returncode == 0, r.stderr[-2000:]


def test_decoder_out_of_memory_names_the_limit(tmp_path: Path) -> None:
    """With limits.image_pixels raised, an image the machine cannot decode is exit 2 naming
    the limit, not "file may be truncated or damaged"."""
    r = check_image(tmp_path, 20000, 20000, limits="image_pixels: 400000000\n")
    assert r.returncode == 2, r.stderr[-2000:]
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr[-2000:]
    assert "limits.image_pixels" in r.stderr and "damaged" not in r.stderr, r.stderr


@pytest.mark.parametrize(("h", "w", "shape"), [(37, 1500, (5, 300)), (1300, 40, (64, 3)),
                                               (700, 900, (13, 17))])
def test_block_resampling_equals_the_dense_one(h: int, w: int, shape: tuple[int, int]) -> None:
    from compiler.spec import images

    rng = np.random.default_rng(1)
    rgba = rng.integers(0, 256, (h, w, 4), dtype=np.uint8)
    rgba[: h // 3, :, 3] = 0  # transparent rows: alpha-weighted means
    dense = images.box_resample(rgba, shape, 1.3)
    crop = images.crop_box(h, w, 1.3)
    blocks = images._box_resample_blocks(rgba, shape, crop)
    for a, b in zip(dense, blocks, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_huge_header_names_the_pixel_limit(tmp_path: Path) -> None:
    """A header promising 60000 x 60000 pixels (more than twice Pillow's own bomb limit) is
    refused by limits.image_pixels, not by Pillow's message that names no limit."""
    r = check_image(tmp_path, 60000, 60000, max_rows=16)
    assert r.returncode == 2, r.stderr[-2000:]
    assert "limits.image_pixels = 50000000" in r.stderr and "3600000000 pixels" in r.stderr, r.stderr


@pytest.mark.parametrize(("target", "kind"), [("/dev/zero", "a character device"),
                                              ("fifo", "a FIFO")])
def test_spec_palette_from_a_device_or_fifo_says_what_it_is(tmp_path: Path, target: str,
                                                            kind: str) -> None:
    """``palette: {from: /dev/zero}`` or a FIFO read "filament list not found"."""
    if target == "fifo":
        os.mkfifo(tmp_path / "fifo.csv")
        target = "fifo.csv"
    write_png(tmp_path / "img.png", 8, 8)
    (tmp_path / "s.yaml").write_text(IMAGE_SPEC.format(limits="", res="").replace(
        "printer: {dpi: 254}", f"printer: {{dpi: 254, palette: {{from: {target}}}}}"))
    r = run_cli("check", "--allow-outside", "s.yaml", cwd=tmp_path, timeout=60)
    assert r.returncode == 2, r.stderr
    assert kind in r.stderr and "not found" not in r.stderr, r.stderr
    assert "printer.palette.from" in r.stderr and len(r.stderr.strip().splitlines()) == 1
