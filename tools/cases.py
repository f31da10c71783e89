"""The paper's benchmark problems (Table 3, Fig. 8, Fig. 13) as Problem objects."""

from __future__ import annotations

import numpy as np

from compiler.model.geometry import Grid
from compiler.model.problem import Problem, ViewTarget


def image(kind: str, n: int = 32) -> np.ndarray:
    """Target images at bar resolution: black, white, random (seed 1), stripes (4 bars)."""
    if kind == "black":
        return np.zeros((n, n, 3))
    if kind == "white":
        return np.ones((n, n, 3))
    if kind == "random":
        return np.random.default_rng(1).random((n, n, 3))
    if kind == "random2":
        return np.random.default_rng(2).random((n, n, 3))
    if kind == "stripes":
        col = ((np.arange(n) // 4) % 2).astype(float)
        return np.broadcast_to(col[None, :, None], (n, n, 3)).copy()
    if kind.startswith("#"):
        rgb = [int(kind[i : i + 2], 16) / 255 for i in (1, 3, 5)]
        return np.broadcast_to(np.array(rgb), (n, n, 3)).copy()
    raise ValueError(kind)


def views_problem(views, n=32, w=1.0, h=(0.1, 4.0), base=1.0, repeat=None) -> Problem:
    """views: list of (azimuth, elevation, image kind)."""
    vts = tuple(
        ViewTarget.of(f"v{i}", az, el, image(kind, n), np.ones((n, n)))
        for i, (az, el, kind) in enumerate(views)
    )
    return Problem(Grid(n * w, n * w, n, n, base), h[0], h[1], vts, repeat=repeat)


def table3(a: str, b: str, h_max: float = 4.0) -> Problem:
    """Two views at azimuth 0 and 180, elevation 45, 32 x 32 bars of 1 mm."""
    return views_problem([(0, 45, a), (180, 45, b)], h=(0.1, h_max))


def cmyk(repeat=None) -> Problem:
    """Four views at azimuths 0/90/180/270, elevation 30: cyan, magenta, yellow, black."""
    return views_problem(
        [(0, 30, "#00ffff"), (90, 30, "#ff00ff"), (180, 30, "#ffff00"), (270, 30, "#000000")],
        repeat=repeat,
    )


TABLE3 = [("black", "white"), ("random", "random2"), ("black", "random"), ("black", "stripes"),
          ("random", "stripes")]


# --- added for tools/experiments.py: photo cases and a many-view case --------------------------

def photo(name: str, n: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """specs/images/<name> centre-cropped to a square and box-averaged to n x n: (rgb, alpha)."""
    from pathlib import Path

    from PIL import Image

    from compiler.spec.images import _to_rgba, box_resample

    path = Path(__file__).resolve().parent.parent / "specs" / "images" / name
    with Image.open(path) as im:
        rgba = _to_rgba(im)
    return box_resample(rgba, (n, n), 1.0)


def photo_problem(views, n=32, size=32.0, h=(0.1, 4.0), base=1.0) -> Problem:
    """views: list of (azimuth, elevation, image file in specs/images)."""
    vts = []
    for i, (az, el, name) in enumerate(views):
        rgb, alpha = photo(name, n)
        vts.append(ViewTarget.of(f"v{i}", az, el, rgb, alpha))
    return Problem(Grid(size, size, n, n, base), h[0], h[1], tuple(vts))


def two_photos() -> Problem:
    """specs/two-photos.yaml: landscape from the front, fruit from behind, elevation 40."""
    return photo_problem([(270, 40, "landscape.jpg"), (90, 40, "fruit.jpg")], size=40.0, h=(0.3, 4.0))


MANY_VIEW_IMAGES = ("digit-1.png", "digit-2.png", "digit-3.png", "digit-4.png", "digit-5.png",
                    "heart-red.png", "star-blue.png", "moon.png")


def n_views(n: int, elevation: float = 45.0) -> Problem:
    """n views at evenly spaced azimuths, each a distinct picture, 32 x 32 bars of 1 mm."""
    return photo_problem([(360.0 * i / n, elevation, MANY_VIEW_IMAGES[i]) for i in range(n)])
