"""Generate every image in specs/images/ deterministically (no downloads).

    .venv/bin/python specs/make_images.py            # rewrites specs/images/*
    .venv/bin/python specs/make_images.py --out DIR  # writes them elsewhere (tests)

The "photos" are procedural pictures (gradients, value noise from a seeded generator and
shapes drawn with Pillow), not photographs: Parallax bundles no photo data set and
downloads nothing.  The ArUco markers come from OpenCV's DICT_4X4_50 dictionary.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFilter

OUT = Path(__file__).resolve().parent / "images"
BLACK, WHITE = (0, 0, 0), (255, 255, 255)


def _save(img: Image.Image, name: str, out: Path) -> None:
    path = out / name
    if name.endswith(".jpg"):
        img.convert("RGB").save(path, "JPEG", quality=92, optimize=False, progressive=False)
    else:
        img.save(path, "PNG", optimize=False)
    print(f"wrote {path} {img.size[0]}x{img.size[1]}")


def sun() -> Image.Image:
    """Black sun with rays on white (paper's two-view case, view 1)."""
    s = 256
    img = Image.new("RGB", (s, s), WHITE)
    d = ImageDraw.Draw(img)
    c = s / 2
    d.ellipse([c - 52, c - 52, c + 52, c + 52], fill=BLACK)
    for k in range(12):
        a = np.pi * 2 * k / 12
        d.line([(c + 70 * np.cos(a), c + 70 * np.sin(a)),
                (c + 118 * np.cos(a), c + 118 * np.sin(a))], fill=BLACK, width=14)
    return img


def moon() -> Image.Image:
    """Black crescent and two stars on white (paper's two-view case, view 2)."""
    s = 256
    img = Image.new("L", (s, s), 255)
    d = ImageDraw.Draw(img)
    d.ellipse([30, 30, 226, 226], fill=0)
    d.ellipse([80, 10, 250, 200], fill=255)
    for cx, cy, r in ((200, 190, 22), (170, 70, 14)):
        pts = [(cx + (r if k % 2 == 0 else r / 2.5) * np.cos(np.pi * k / 5 - np.pi / 2),
                cy + (r if k % 2 == 0 else r / 2.5) * np.sin(np.pi * k / 5 - np.pi / 2))
               for k in range(10)]
        d.polygon(pts, fill=0)
    return img.convert("RGB")


def _value_noise(rng: np.random.Generator, shape: tuple[int, int], cells: int) -> np.ndarray:
    coarse = rng.random((cells + 1, cells + 1))
    img = Image.fromarray((coarse * 255).astype(np.uint8), "L")
    return np.asarray(img.resize(shape[::-1], Image.Resampling.BICUBIC), np.float64) / 255.0


def landscape() -> Image.Image:
    """Procedural 'photo': sky gradient, sun, two mountain ridges, a lake (640 x 480)."""
    w, h = 640, 480
    rng = np.random.default_rng(1)
    y = np.linspace(0, 1, h)[:, None, None]
    sky = (1 - y) * np.array([70, 130, 220]) + y * np.array([250, 200, 150])
    img = np.broadcast_to(sky, (h, w, 3)).copy()
    xx, yy = np.meshgrid(np.arange(w), np.arange(h))
    sun_mask = (xx - 470) ** 2 + (yy - 150) ** 2 < 55**2
    img[sun_mask] = (255, 230, 120)
    n1 = _value_noise(rng, (1, w), 12)[0]
    n2 = _value_noise(rng, (1, w), 20)[0]
    ridge1 = 230 + 90 * n1
    ridge2 = 300 + 60 * n2
    img[yy > ridge1[None, :]] = (90, 90, 120)
    img[yy > ridge2[None, :]] = (40, 110, 50)
    lake = yy > 390
    img[lake] = img[lake] * 0.3 + np.array([40, 90, 170]) * 0.7
    tex = _value_noise(rng, (h, w), 60)[..., None]
    img = np.clip(img * (0.85 + 0.3 * tex), 0, 255)
    pic = Image.fromarray(img.astype(np.uint8), "RGB")
    return pic.filter(ImageFilter.GaussianBlur(1.5))


def fruit() -> Image.Image:
    """Procedural 'photo': a still life of three fruits on a table (480 x 640, portrait)."""
    w, h = 480, 640
    rng = np.random.default_rng(2)
    img = Image.new("RGB", (w, h), (60, 50, 70))
    d = ImageDraw.Draw(img)
    d.rectangle([0, 400, w, h], fill=(150, 100, 60))
    for (cx, cy, r), col in (((150, 380, 90), (220, 40, 30)), ((320, 400, 80), (250, 160, 20)),
                             ((240, 300, 70), (120, 190, 40))):
        d.ellipse([cx - r, cy - r, cx + r, cy + r], fill=col)
        d.ellipse([cx - r / 2, cy - r / 1.6, cx - r / 6, cy - r / 3],
                  fill=tuple(min(255, c + 70) for c in col))
    arr = np.asarray(img, np.float64)
    tex = _value_noise(rng, (h, w), 40)[..., None]
    arr = np.clip(arr * (0.85 + 0.3 * tex), 0, 255)
    return Image.fromarray(arr.astype(np.uint8), "RGB").filter(ImageFilter.GaussianBlur(1.2))


def digit(k: int) -> Image.Image:
    """Bold seven-segment digit k in black on white, with alpha 0 outside a rounded frame."""
    s = 200
    img = Image.new("RGBA", (s, s), (255, 255, 255, 255))
    d = ImageDraw.Draw(img)
    segs = {  # a b c d e f g
        1: "bc", 2: "abged", 3: "abgcd", 4: "fgbc", 5: "afgcd",
    }[k]
    t, x0, x1, y0, y1, y2 = 22, 55, 145, 30, 100, 170
    boxes = {
        "a": (x0, y0 - t / 2, x1, y0 + t / 2), "g": (x0, y1 - t / 2, x1, y1 + t / 2),
        "d": (x0, y2 - t / 2, x1, y2 + t / 2), "f": (x0 - t / 2, y0, x0 + t / 2, y1),
        "b": (x1 - t / 2, y0, x1 + t / 2, y1), "e": (x0 - t / 2, y1, x0 + t / 2, y2),
        "c": (x1 - t / 2, y1, x1 + t / 2, y2),
    }
    for sgm in segs:
        d.rectangle(boxes[sgm], fill=(0, 0, 0, 255))
    # corners transparent: those pixels do not count in the loss
    mask = Image.new("L", (s, s), 0)
    ImageDraw.Draw(mask).rounded_rectangle([4, 4, s - 5, s - 5], radius=40, fill=255)
    img.putalpha(mask)
    return img


def heart(color: tuple[int, int, int]) -> Image.Image:
    """A heart in one filament colour on white."""
    s = 240
    img = Image.new("RGB", (s, s), WHITE)
    d = ImageDraw.Draw(img)
    d.ellipse([40, 50, 125, 135], fill=color)
    d.ellipse([115, 50, 200, 135], fill=color)
    d.polygon([(44, 110), (196, 110), (120, 205)], fill=color)
    return img


def star(color: tuple[int, int, int]) -> Image.Image:
    """A five-pointed star in one filament colour on white."""
    s = 240
    img = Image.new("RGB", (s, s), WHITE)
    d = ImageDraw.Draw(img)
    c, ro, ri = 120, 105, 42
    pts = [(c + (ro if k % 2 == 0 else ri) * np.cos(np.pi * k / 5 - np.pi / 2),
            c + (ro if k % 2 == 0 else ri) * np.sin(np.pi * k / 5 - np.pi / 2) + 8)
           for k in range(10)]
    d.polygon(pts, fill=color)
    return img


def aruco(marker_id: int) -> Image.Image:
    """ArUco DICT_4X4_50 marker with a one-cell white quiet zone: 8 x 8 cells of 40 px."""
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    cell = 40
    marker = cv2.aruco.generateImageMarker(dictionary, marker_id, 6 * cell, borderBits=1)
    img = np.full((8 * cell, 8 * cell), 255, np.uint8)
    img[cell:7 * cell, cell:7 * cell] = marker
    return Image.fromarray(img, "L").convert("RGB")


def images() -> dict[str, Image.Image]:
    """Every image of specs/images/ by file name."""
    out = {"sun.png": sun(), "moon.png": moon(), "landscape.jpg": landscape(),
           "fruit.jpg": fruit()}
    for k in range(1, 6):
        out[f"digit-{k}.png"] = digit(k)
    out["heart-red.png"] = heart((224, 32, 32))
    out["star-blue.png"] = star((32, 96, 224))
    out["aruco-7.png"] = aruco(7)
    out["aruco-23.png"] = aruco(23)
    return out


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=OUT, help="folder to write (default specs/images)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name, img in images().items():
        _save(img, name, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
