"""Regenerate the byte-golden OpenSCAD reference: ``python tests/golden/regenerate_scad.py``.

``tiny_design()`` is the one fixed design that ``tests/test_emit_scad.py`` renders and
compares with ``tests/golden/tiny.scad`` byte for byte.  It is 3 x 2 bars with a palette,
a base in a palette colour and two side segments, so every branch of the template shows.
Review the diff (``git diff tests/golden/tiny.scad``) before committing a regenerated file.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
GOLDEN = HERE / "tiny.scad"


def tiny_design():
    """The golden design: 3 columns x 2 rows of 2 mm bars on a 1.5 mm base, 3 filaments."""
    from compiler.model.design import Design, Segment
    from compiler.model.geometry import FACE_NY, FACE_PX, Grid

    palette = ("#ff0000", "#00ff00", "#ffffff")
    rgb = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 1.0]])
    pidx = np.array([[0, 1, 0], [1, 1, 2]], dtype=np.int64)
    heights = np.array([[1.0, 2.5, 0.75], [3.0, 1.25, 2.0]])
    segments = (
        Segment(0, 1, FACE_NY, 0.5, 1.5, (1.0, 1.0, 1.0), 2),
        Segment(1, 0, FACE_PX, 0.0, 1.0, (1.0, 0.0, 0.0), 0),
    )
    return Design(
        name="tiny",
        grid=Grid(6.0, 4.0, 3, 2, 1.5),
        heights=heights,
        colors=rgb[pidx],
        segments=segments,
        palette=palette,
        palette_index=pidx,
        base_color=(1.0, 1.0, 1.0),
    )


def main() -> int:
    sys.path.insert(0, str(HERE.parent.parent))
    from compiler.emit.scad import render_scad

    GOLDEN.write_bytes(render_scad(tiny_design()).encode("ascii"))
    sys.stdout.write(f"wrote {GOLDEN}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
