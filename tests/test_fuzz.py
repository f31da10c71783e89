"""Fuzzing spec text, target images and design.json together for a time budget (issue 18):
no input may give a traceback (only SpecError, exit 2), and the process's peak resident
memory stays under 2 GB.

Slow: runs for ``PARALLAX_FUZZ_SECONDS`` (default 60; the issue's run used 600)::

    PARALLAX_FUZZ_SECONDS=600 .venv/bin/python -m pytest -q -m slow tests/test_fuzz.py -s

and prints the number of cases of each kind and the peak.  The strategies are the ones of
tests/test_spec.py (mutated and valued specs) and tests/test_info.py (mutated designs), plus
mutated PNG and JPEG files (bytes flipped, truncated, chunks reordered, IHDR sizes up to
2^31 with valid CRCs, zlib bombs, EXIF orientations, 16-bit, palette and grey modes).
"""

from __future__ import annotations

import io
import json
import os
import resource
import struct
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY, write_images
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image
from test_info import good_design, mutated_design
from test_spec import mutated, valued

from compiler.build.pipeline import prepare
from compiler.errors import SpecError
from compiler.spec.designcheck import read_design, summary

SECONDS = float(os.environ.get("PARALLAX_FUZZ_SECONDS", "60"))
PEAK_MB = 2048


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _png(w: int, h: int, raw: bytes, depth: int = 8, colour: int = 6) -> bytes:
    ihdr = struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", zlib.compress(raw, 9)) \
        + _chunk(b"IEND", b"")


def _seed_images() -> list[bytes]:
    rng = np.random.default_rng(0)
    out = []
    for mode, shape in (("RGBA", (16, 12, 4)), ("RGB", (9, 7, 3)), ("L", (5, 8)), ("P", (6, 6))):
        a = (rng.random(shape) * 255).astype(np.uint8)
        im = Image.fromarray(a, "L" if mode == "P" else mode)
        if mode == "P":
            im = im.convert("P")
        buf = io.BytesIO()
        im.save(buf, "PNG")
        out.append(buf.getvalue())
    buf = io.BytesIO()
    Image.fromarray((rng.random((10, 10)) * 65535).astype(np.uint16)).save(buf, "PNG")
    out.append(buf.getvalue())
    for orientation in (1, 6, 8):
        buf = io.BytesIO()
        exif = Image.Exif()
        exif[0x0112] = orientation
        Image.fromarray((rng.random((8, 12, 3)) * 255).astype(np.uint8)).save(buf, "JPEG", exif=exif)
        out.append(buf.getvalue())
    return out


SEEDS = _seed_images()


@st.composite
def images(draw: st.DrawFn) -> bytes:
    kind = draw(st.sampled_from(["flip", "truncate", "header", "bomb", "random", "splice"]))
    data = bytearray(draw(st.sampled_from(SEEDS)))
    if kind == "flip":
        for _ in range(draw(st.integers(1, 8))):
            i = draw(st.integers(0, len(data) - 1))
            data[i] = draw(st.integers(0, 255))
    elif kind == "truncate":
        data = data[: draw(st.integers(0, len(data)))]
    elif kind == "header":  # a PNG that claims a size, with a valid CRC, and little data
        w = draw(st.sampled_from([0, 1, 7000, 9400, 46341, 2**16, 2**31 - 1]))
        h = draw(st.sampled_from([0, 1, 7000, 9400, 46341, 2**16, 2**31 - 1]))
        return _png(w, h, b"\0" * draw(st.integers(0, 4096)), draw(st.sampled_from([1, 8, 16])),
                    draw(st.sampled_from([0, 2, 3, 4, 6])))
    elif kind == "bomb":  # zeros that inflate to w * h * 4 bytes (capped by the pixel limit)
        side = draw(st.sampled_from([64, 2000, 7000, 7100]))
        return _png(side, side, b"\0" * ((side * 4 + 1) * min(side, 64)))
    elif kind == "random":
        return draw(st.binary(max_size=256))
    else:
        other = draw(st.sampled_from(SEEDS))
        cut = draw(st.integers(0, min(len(data), len(other))))
        data = data[:cut] + other[cut:]
    return bytes(data)


_COUNTS = {"spec": 0, "values": 0, "image": 0, "design": 0, "spec-error": 0}


def _check(f: Path) -> None:
    try:
        prepare(f)
    except SpecError as e:
        _COUNTS["spec-error"] += 1
        assert "\n" not in str(e) and str(e).startswith(str(f)), str(e)


_FUZZ = settings(max_examples=25, deadline=None, database=None,
                 suppress_health_check=list(HealthCheck))


def _runs(folder: Path, good_design: dict):
    @_FUZZ
    @given(text=mutated())
    def spec_text(text: str) -> None:
        f = folder / "fuzz.yaml"
        f.write_text(text, encoding="utf-8")
        _COUNTS["spec"] += 1
        _check(f)

    @_FUZZ
    @given(text=valued())
    def spec_values(text: str) -> None:
        f = folder / "values.yaml"
        f.write_text(text, encoding="utf-8")
        _COUNTS["values"] += 1
        _check(f)

    @_FUZZ
    @given(data=images(), ext=st.sampled_from(["png", "jpg"]))
    def image(data: bytes, ext: str) -> None:
        (folder / f"fuzz.{ext}").write_bytes(data)
        f = folder / "image.yaml"
        f.write_text(TINY.replace("image: img.png", f"image: fuzz.{ext}"), encoding="utf-8")
        _COUNTS["image"] += 1
        _check(f)

    @_FUZZ
    @given(data=st.data())
    def design(data: st.DataObject) -> None:
        d = folder / "design"
        d.mkdir(exist_ok=True)
        (d / "design.json").write_text(data.draw(mutated_design(good_design)), encoding="utf-8")
        _COUNTS["design"] += 1
        try:
            summary(read_design(d), d)
        except SpecError as e:
            assert "\n" not in str(e)

    return (spec_text, spec_values, image, design)


@pytest.mark.slow
def test_fuzz_spec_images_and_design_json(tmp_path: Path) -> None:
    folder = tmp_path / "specs"
    folder.mkdir()
    write_images(folder)
    runs = _runs(folder, good_design())
    end = time.monotonic() + SECONDS
    rounds = 0
    while time.monotonic() < end:
        for run in runs:
            run()
        rounds += 1
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    report = {**_COUNTS, "rounds": rounds, "seconds": SECONDS, "peak_rss_mb": round(peak_mb)}
    print("fuzz:", json.dumps(report))
    assert peak_mb < PEAK_MB, report
