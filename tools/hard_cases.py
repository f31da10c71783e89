"""Hard specs for the floor study of tools/experiments.py (issue 14): designs against their floors.

Each case is a Problem with the person's viewing model of ../shared/viewing.md (cone 5 deg,
eye at 350 mm, overcast sky), chosen to be hard: solid colours with and without repeating
units, 2 to 8 views, palettes of 2 to 8 colours, photos, logos, text, a QR code and ArUco
markers, thin stripes, views 20 to 180 degrees apart.  Grids are 24 x 24 bars of 1.25 mm so
that the whole table (three efforts per case) runs in minutes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from compiler.model.color import hex_to_rgb
from compiler.model.geometry import Grid
from compiler.model.problem import Problem, ViewTarget
from compiler.model.viewing import Viewing

N = 24
IMAGES = Path(__file__).resolve().parent.parent / "specs" / "images"


def _photo(name: str, n: int = N) -> tuple[np.ndarray, np.ndarray]:
    from PIL import Image

    from compiler.spec.images import box_resample

    with Image.open(IMAGES / name) as im:
        rgba = np.asarray(im.convert("RGBA"), np.float32) / 255.0
    return box_resample(rgba, (n, n), 1.0)


def _solid(hexc: str, n: int = N) -> tuple[np.ndarray, np.ndarray]:
    return np.broadcast_to(np.array(hex_to_rgb(hexc)), (n, n, 3)).copy(), np.ones((n, n))


def _text(word: str, n: int = N) -> tuple[np.ndarray, np.ndarray]:
    """Black text on white, Pillow's built-in bitmap font, scaled to fill the plate's width."""
    from PIL import Image, ImageDraw, ImageFont

    font = ImageFont.load_default()
    box = ImageDraw.Draw(Image.new("L", (1, 1))).textbbox((0, 0), word, font=font)
    im = Image.new("L", (box[2] - box[0] + 4, box[3] - box[1] + 4), 255)
    ImageDraw.Draw(im).text((2 - box[0], 2 - box[1]), word, fill=0, font=font)
    side = max(im.size)
    sq = Image.new("L", (side, side), 255)
    sq.paste(im, (0, (side - im.size[1]) // 2))
    g = np.asarray(sq.resize((n, n), Image.Resampling.BOX), np.float64) / 255.0
    return np.repeat(g[..., None], 3, axis=2), np.ones((n, n))


def _qr(text: str, n: int = N) -> tuple[np.ndarray, np.ndarray]:
    """A QR code (OpenCV's encoder) with its quiet zone, nearest-resampled to n x n."""
    import cv2

    code = cv2.QRCodeEncoder.create().encode(text)  # version 1: 21 modules
    code = np.pad(code, 2, constant_values=255).astype(np.float64) / 255.0
    idx = (np.arange(n) * code.shape[0] / n).astype(int)
    g = code[np.ix_(idx, idx)]
    return np.repeat(g[..., None], 3, axis=2), np.ones((n, n))


def _stripes(period: int, axis: int, n: int = N) -> tuple[np.ndarray, np.ndarray]:
    k = (np.arange(n) // period) % 2
    g = np.broadcast_to(k[None, :] if axis == 1 else k[:, None], (n, n)).astype(np.float64)
    return np.repeat(g[..., None], 3, axis=2), np.ones((n, n))


def _problem(views: list[tuple[float, float, tuple[np.ndarray, np.ndarray]]], palette=None, repeat=None,
             h_max: float = 4.0) -> Problem:
    w = 1.25
    g = Grid(N * w, N * w, N, N, 1.0)
    vts = tuple(ViewTarget.of(f"v{i}", az, el, rgb, alpha) for i, (az, el, (rgb, alpha)) in enumerate(views))
    pal = None if palette is None else np.array([hex_to_rgb(c) for c in palette])
    return Problem(g, 0.3, h_max, vts, palette=pal, repeat=repeat, viewing=Viewing())


CMYK = ("#00aeef", "#ec008c", "#fff200", "#000000")


def cases() -> list[tuple[str, Problem]]:
    """(name, problem) of every hard case."""
    cmyk = [(az, 30.0, _solid(c)) for az, c in zip((0.0, 90.0, 180.0, 270.0), CMYK, strict=True)]
    many = ["digit-1.png", "digit-2.png", "digit-3.png", "digit-4.png", "digit-5.png", "heart-red.png",
            "star-blue.png", "moon.png"]
    return [
        ("solid black/white, 2 views 180 apart", _problem([(0, 45, _solid("#000000")), (180, 45, _solid("#ffffff"))])),
        ("solid CMYK, 4 views, repeat 8x8", _problem(cmyk, repeat=(8, 8))),
        ("solid CMYK, 4 views, no repeat", _problem(cmyk)),
        ("photos, 2 views 180 apart", _problem([(270, 40, _photo("landscape.jpg")), (90, 40, _photo("fruit.jpg"))])),
        ("photos, 3 views 120 apart", _problem([(270, 40, _photo("landscape.jpg")), (30, 40, _photo("fruit.jpg")),
                                                (150, 40, _photo("sun.png"))])),
        ("logo vs silhouette, 2-colour palette", _problem([(270, 45, _photo("heart-red.png")),
                                                           (90, 45, _photo("star-blue.png"))],
                                                          palette=("#ffffff", "#000000"))),
        ("logo vs silhouette, 4-colour palette", _problem([(270, 45, _photo("heart-red.png")),
                                                           (90, 45, _photo("moon.png"))],
                                                          palette=("#ffffff", "#000000", "#e02020", "#2060e0"))),
        ("photos, 8-colour palette", _problem([(270, 40, _photo("landscape.jpg")), (90, 40, _photo("fruit.jpg"))],
                                              palette=("#000000", "#ffffff", "#e02020", "#20a040", "#2040e0",
                                                       "#00ffff", "#ff00ff", "#ffff00"))),
        ("text vs text, 2 views 90 apart", _problem([(270, 45, _text("PLX")), (0, 45, _text("3D"))])),
        ("QR code vs ArUco marker", _problem([(270, 50, _qr("parallax")), (90, 50, _photo("aruco-23.png"))])),
        ("thin stripes, 1-bar vs 2-bar, crossed", _problem([(270, 45, _stripes(1, 1)), (90, 45, _stripes(2, 0))])),
        ("views 20 apart", _problem([(260, 45, _photo("sun.png")), (280, 45, _photo("moon.png"))])),
        ("5 views 72 apart, digits", _problem([(72.0 * i, 55, _photo(many[i])) for i in range(5)], h_max=3.0)),
        ("8 views 45 apart", _problem([(45.0 * i, 45, _photo(many[i])) for i in range(8)])),
    ]
