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

import pytest

from compiler.spec.safe_open import FileRefused, open_regular, read_bytes, read_text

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
    from compiler.fdm.card import card_design, card_md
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
