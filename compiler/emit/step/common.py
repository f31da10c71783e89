"""What both STEP writers share: the fixed header timestamp, the solid count and its limit,
and the colour of a side face at a height."""

from __future__ import annotations

from ...model.design import Design, Segment

#: default for ``options["step_max_solids"]``: about 110 KB of memory and 7 KB of file per
#: solid were measured (OCCT writer), so 20000 solids is 2.2 GB and 140 MB; 128 x 128 fits.
DEFAULT_MAX_SOLIDS = 20000
TIMESTAMP = "1970-01-01T00:00:00"


def solid_count(design: Design) -> int:
    """Number of solids the STEP file of ``design`` holds (bars + base)."""
    if design.caps is not None:
        return 1  # one closed solid of planar faces (step/capped.py)
    ny, nx = design.grid.shape
    return nx * ny + 1


def segment_color(segs: list[Segment], face: int, z: float) -> tuple[float, float, float] | None:
    """Colour of side ``face`` at height z (mm above the anchor plane); later segments win."""
    found = None
    for s in segs:
        if s.face == face and s.z0 <= z <= s.z1:
            found = tuple(s.color)
    return found
