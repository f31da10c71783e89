"""The spec language's key tables and constants (../shared/spec.md, docs/spec-reference.md).

Every mapping of the language and its keys (``SECTIONS``, which schema.json is tested
against), the allowed values of the enumerated keys, and the bounds of the numeric ones.
No reading here: ``reading.py`` reads a document against these tables.
"""

from __future__ import annotations

import re

from ..model.budget import AUTO_TILE as AUTO_TILE  # re-exported: the spec package's public names
from ..model.budget import AUTO_TILE_BARS as AUTO_TILE_BARS
from ..model.effort import EFFORTS as EFFORTS  # the effort table's levels (re-exported)
from ..model.names import NAME_RE as NAME_RE  # the name rule (model/names.py)
from .yamlnodes import HEX_RE as HEX_RE  # re-exported: part of the language's interface

OUTPUTS = ("scad", "step", "3mf", "stl", "obj", "pov")
#: optimize: keys passed through to OptimizeConfig.options, with their allowed values
OPTION_CHOICES: dict[str, tuple[str, ...]] = {
    "solver": ("lbfgs", "adam"),
    "heaviside": ("tanh", "erfc", "circle", "circle-distance", "log"),
    "init": ("flat", "wall-x", "wall-y", "criss-cross", "random"),
}
OPTION_BOOLS = ("coarse_to_fine", "block_coordinate", "anneal", "segments", "dither")
#: largest grid side, bars: a 1.3 m poster at 300 dpi (tiled, see AUTO_TILE_BARS)
MAX_BARS = 16384
MAX_RESOLUTION = 2048
#: lengths (size_mm, height_mm, base_mm, layer_mm, k_mm) above this are refused: 100 m is no
#: print, and products of such numbers overflow (1e308 mm plates gave inf volumes)
MAX_LENGTH_MM = 1e5
#: dpi above this is refused (a feature of 25.4 nm)
MAX_DPI = 1e5
#: views and palette colours of one spec (each view is a target, a ray set and renders)
MAX_VIEWS = 100
MAX_PALETTE = 256
#: a spec file is read only up to this many bytes (the most limits.spec_bytes may allow)
SPEC_BYTES_CEILING = 16 << 20
#: the longest name limits.name_chars may allow: the temporary folder
#: ``.tmp-<name>-<pid>-<8 hex>`` and ``<name>-<k>-<rrggbb>.stl`` stay below NAME_MAX (255)
NAME_CHARS_CEILING = 200
TOP_KEYS = ("name", "surface", "printer", "views", "repeat", "optimize", "outputs",
            "base_color", "render", "quality", "validate", "viewing", "limits", "allow_outside")
SURFACE_KEYS = ("size_mm", "bars", "height_mm", "base_mm", "shape")
#: surface.shape: flat bars (the paper's), bars capped by ridges, or auto: the better of the
#: candidates that fit the views in the gated figure (issue 22; build/shapechoice.py)
SHAPES = ("bars", "ridges", "auto")
#: outputs not yet written for a capped shape (check refuses them)
CAPPED_REFUSED_OUTPUTS = ("scad", "step")
#: the most bars of a capped shape: mesh.stream.MESH_STREAM_BARS (capped meshes are not streamed)
CAPPED_MAX_BARS = 256 * 256
PRINTER_KEYS = ("dpi", "palette", "layer_mm", "process", "first_layer_mm", "nozzle_mm",
                "min_band_layers", "translucency", "purge_mm3", "changes")
#: printer.process: filament bands (multi-filament FDM) or per-face colours (PolyJet)
PROCESSES = ("fdm", "polyjet")
#: printer: keys that only a banded (fdm) print has
FDM_KEYS = ("first_layer_mm", "nozzle_mm", "min_band_layers", "translucency", "purge_mm3", "changes")
#: printer.changes: a filament changer's tool changes, or one filament per layer over the plate
#: (a single-extruder print, the filament swapped at heights)
CHANGES = ("tool", "layer")
#: keys of ``palette: {from: FILE, max: K}`` (a filament list and how many of it to use)
PALETTE_SOURCE_KEYS = ("from", "max")
#: FDM defaults (docs/spec-reference.md)
FDM_LAYER_MM = 0.2
MAX_BAND_LAYERS = 1000
VIEW_KEYS = ("name", "azimuth", "elevation", "image", "color", "weight", "resolution", "min_psnr")
REPEAT_KEYS = ("unit",)
#: tiling tuning keys (integers, passed through to compiler.tilesolve.TILE_DEFAULTS)
TILE_TUNING = ("tile_sweeps", "tile_refine_phases", "tile_anneal_sweeps")
MAX_TILE_TUNING = 100
TILE_KEYS = ("tile", "workers", "scheduler", *TILE_TUNING)
OPTIMIZE_KEYS = ("seed", "effort", "time_limit_s", "k_mm", *OPTION_CHOICES, *OPTION_BOOLS, *TILE_KEYS)
#: a Dask scheduler address: tcp:// or tls://, host name or address, port
SCHEDULER_RE = re.compile(r"(tcp|tls)://[A-Za-z0-9.\-]+:[0-9]{1,5}")
RENDER_KEYS = ("supersample", "metrics_supersample")
QUALITY_KEYS = ("min_psnr", "figure", "below_floor")
#: what a build does when a view does not beat its floor (viewing.md) in ideal or lit
FLOOR_GATES = ("warn", "fail")
VIEWING_KEYS = ("cone_deg", "distance_mm", "light")
#: largest cone half-angle, degrees (a person a few degrees off the view, not another view)
MAX_CONE_DEG = 30.0
VALIDATE_KEYS = ("photo", "sweep", "timeout_s", "pov_geometry")
POV_GEOMETRIES = ("boxes", "mesh")
#: limits: key -> (smallest, largest value a spec may set)
LIMIT_RANGES: dict[str, tuple[int, int]] = {
    "spec_bytes": (1, SPEC_BYTES_CEILING),
    "image_pixels": (1, 1 << 32),
    "bars": (1, MAX_BARS * MAX_BARS),
    "ray_cells": (1, 1 << 40),
    "render_rays": (1, 1 << 40),
    "workers": (0, 4096),
    "name_chars": (1, NAME_CHARS_CEILING),
}
LIMIT_KEYS = tuple(LIMIT_RANGES)
#: every mapping of the language and its keys (schema.json is tested against this table)
SECTIONS: dict[str, tuple[str, ...]] = {
    "": TOP_KEYS, "surface": SURFACE_KEYS, "printer": PRINTER_KEYS, "views[]": VIEW_KEYS,
    "repeat": REPEAT_KEYS, "optimize": OPTIMIZE_KEYS, "render": RENDER_KEYS,
    "quality": QUALITY_KEYS, "validate": VALIDATE_KEYS, "viewing": VIEWING_KEYS,
    "limits": LIMIT_KEYS,
}
REQUIRED = {"": ("surface", "views"), "surface": ("size_mm", "bars", "height_mm", "base_mm"),
            "views[]": ("azimuth", "elevation"),
            "repeat": ("unit",)}

#: optimize.time_limit_s when the spec gives none: 600 s per 65536 bars (256 x 256), and at
#: least 600 s.  It is a safety cap (spec.md), so it grows with the work: a tiled 512 x 512
#: build at effort draft takes 10 to 20 minutes on 2 cores, and a flat 600 s would cut it.
DEFAULT_TIME_LIMIT_S = 600.0


def default_time_limit_s(bars: int) -> float:
    """The default safety cap of a grid of ``bars`` bars, seconds."""
    return DEFAULT_TIME_LIMIT_S * max(1.0, bars / 65536.0)
