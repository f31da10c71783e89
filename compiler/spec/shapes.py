"""``surface.shape`` (issue 22): what a capped shape can be built from, checked up front.

``check_shape(spec)`` refuses, with one line naming the key and why, every spec that asks for
``surface.shape: ridges`` and something a ridged build cannot yet give: views that are not in
two opposite azimuth groups on the x or y axis (a ridge has two faces, each turned toward one
group), a palette or FDM bands, a repeated unit and POV-Ray's boxes scene.  Every output
format draws capped bars (3MF, STL, OBJ, POV-Ray, OpenSCAD and STEP through the capped mesh).
So ``check`` accepts exactly what ``build`` can build.

``surface.shape: auto`` is always accepted: ``ridges_refusal(spec)`` says why ridges cannot be
built for the spec (None when they can), and auto then builds bars and records that reason
(build/shapechoice.py).
"""

from __future__ import annotations

from typing import Any

from ..model.caps import ridge_axis
from .keys import CAPPED_MAX_BARS


def ridges_refusal(spec: Any) -> tuple[str, str] | None:
    """-> (why, hint) when ``surface.shape: ridges`` cannot be built for ``spec``, else None."""
    shape = "ridges"
    az = [float(v.azimuth) for v in spec.views]
    if ridge_axis(az) is None:
        shown = ", ".join(f"{a:g}" for a in az)
        return (f"{shape} needs views in two opposite azimuth groups on the x or y axis "
                f"(azimuths 90 and 270, or 0 and 180; each ridge face turns to one group), "
                f"got azimuths {shown}", "use shape: bars for these views")
    if spec.printer.palette is not None:
        return (f"printer.palette (filaments, FDM bands) is not yet built for "
                f"surface.shape: {shape}", "remove the palette (full colour)")
    if spec.repeat:
        return f"repeat is not yet built for surface.shape: {shape}", "remove repeat"
    g = spec.grid
    if g.nx * g.ny > CAPPED_MAX_BARS:
        return (f"{g.nx} x {g.ny} bars: surface.shape: {shape} is not yet built above "
                f"{CAPPED_MAX_BARS} bars (capped meshes are not streamed)", "use fewer bars")
    if spec.validate.get("pov_geometry", "mesh") != "mesh":
        return (f"validate.pov_geometry: boxes draws flat bars, not surface.shape: {shape}",
                "remove validate.pov_geometry (mesh is the default)")
    return None


def check_shape(spec: Any) -> None:
    """Raise the spec's SpecError when ``surface.shape`` asks for what a build cannot give
    (auto never: it falls back to bars)."""
    if spec.surface.shape != "ridges":
        return
    refused = ridges_refusal(spec)
    if refused is not None:
        raise spec.error("surface.shape", *refused)
