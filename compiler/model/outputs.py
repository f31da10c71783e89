"""The one table of every file a build writes into ``out/<name>/``, relative to that folder.

Every derived output path is named here: the fixed files (design.json, metrics.json,
timings.json, report.html, the maps and the sweep), the report's 3D viewer
(``viewer/three.min.js``, ``viewer/viewer.js``, ``viewer/data.js``), one file (or two) per
output format, the per-filament STLs, a banded design's slicer projects and ``print.md``
(docs/outputs-fdm.md) and, per view, its renders (``renders/<view>.png`` and
``renders/<view>-<kind>.png``).  View names are free text within ``[a-z0-9_-]+``, so two of
them can derive the same path (a view ``sun-exact`` next to ``sun``, or a view ``heightmap``);
``collisions`` finds every such pair and the spec loader refuses the spec naming both.  Only
renders are named after views, and they all live in ``renders/``: the viewer's files and the
design-named files at the top level cannot collide with them.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

DESIGN_JSON = "design.json"
METRICS_JSON = "metrics.json"
TIMINGS_JSON = "timings.json"
REPORT_HTML = "report.html"
RENDERS = "renders"
HEIGHTMAP_PNG = f"{RENDERS}/heightmap.png"
COLORMAP_PNG = f"{RENDERS}/colormap.png"
SWEEP_GIF = f"{RENDERS}/sweep.gif"
#: written into every build folder: only a folder holding it (or, from before the marker,
#: this program's design.json and timings.json) is replaced by the next build of its name
BUILD_MARKER = ".parallax-build"
BUILD_MARKER_TEXT = ("This folder is a Parallax build (python -m compiler build): the next build of "
                     "this design replaces all of it.\n")

#: every fixed file of a build -> what it is (for messages)
FIXED: dict[str, str] = {
    DESIGN_JSON: "the design",
    METRICS_JSON: "the metrics",
    TIMINGS_JSON: "the timings",
    REPORT_HTML: "the report",
    HEIGHTMAP_PNG: "the height map",
    COLORMAP_PNG: "the colour map",
    SWEEP_GIF: "the sweep animation",
    BUILD_MARKER: "the build marker",
}

#: the report's 3D viewer (compiler/report/viewer.py): written when three.js is installed and the
#: design has a view
VIEWER = "viewer"
THREE_JS = f"{VIEWER}/three.min.js"
VIEWER_JS = f"{VIEWER}/viewer.js"
VIEWER_DATA_JS = f"{VIEWER}/data.js"
VIEWER_FILES: dict[str, str] = {
    THREE_JS: "the viewer's copy of three.js",
    VIEWER_JS: "the viewer's script",
    VIEWER_DATA_JS: "the viewer's data",
}

#: per-view renders: kind -> file name pattern inside renders/ ("pov" is POV-Ray's render)
VIEW_RENDERS: dict[str, str] = {
    "pov": "{view}.png",
    "exact": "{view}-exact.png",
    "target": "{view}-target.png",
    "photo": "{view}-photo.png",
    "ideal": "{view}-ideal.png",
    "persp": "{view}-persp.png",
    "lit": "{view}-lit.png",
    "cone": "{view}-cone.png",
    "pov-lit": "{view}-pov-lit.png",
}

#: what each render kind is, for messages
VIEW_RENDER_TITLES: dict[str, str] = {
    "pov": "POV-Ray render", "exact": "exact render", "target": "target image",
    "photo": "photo render", "ideal": "ideal render", "persp": "perspective render",
    "lit": "lit render", "cone": "cone render", "pov-lit": "POV-Ray lit render",
}

#: files of each output format (``{name}`` is the design's name)
FORMAT_FILES: dict[str, tuple[str, ...]] = {
    "scad": ("{name}.scad",),
    "step": ("{name}.step",),
    "3mf": ("{name}.3mf",),
    "stl": ("{name}.stl",),
    "obj": ("{name}.obj", "{name}.mtl"),
    "pov": ("{name}.pov",),
}

#: one closed solid per filament with a palette (hex = "rrggbb"; k = palette index, or for a
#: banded design, printer.process fdm, the filament's slot t: printing.slots, extruder T t)
FILAMENT_STL = "{name}-{k}-{hex}.stl"
#: formats that also write the per-filament STLs
FILAMENT_FORMATS = ("3mf", "stl")

#: a banded design's 3MF per slicer family (emit.threemf.emit_banded); the PrusaSlicer
#: project is FORMAT_FILES["3mf"]'s file
FAMILY_FILES: dict[str, str] = {
    "PrusaSlicer": "{name}.3mf",
    "Bambu Studio / OrcaSlicer": "{name}-bambu.3mf",
    "Cura": "{name}-cura.3mf",
    "full colour (PolyJet, viewers)": "{name}-color.3mf",
}
#: a banded design's print sheet (compiler/fdm/printing.py), written by the 3mf emitter or, when
#: only stl is asked for, the stl one
PRINT_MD = "print.md"
#: formats whose emitters write a banded design's FAMILY_FILES ...
FAMILY_FORMATS = ("3mf",)
#: ... and print.md
PRINT_FORMATS = ("3mf", "stl")


def view_render(view: str, kind: str = "pov") -> str:
    """Path of one of a view's renders, relative to the build folder
    (``renders/sun.png``, ``renders/sun-exact.png``)."""
    return f"{RENDERS}/{VIEW_RENDERS[kind].format(view=view)}"


def format_files(name: str, fmt: str) -> tuple[str, ...]:
    """Files of output format ``fmt`` of design ``name`` (``cat.obj``, ``cat.mtl``)."""
    return tuple(p.format(name=name) for p in FORMAT_FILES[fmt])


def filament_stl(name: str, k: int, hex_colour: str) -> str:
    """The STL of filament ``k`` (palette index, or a banded design's slot) of colour
    ``hex_colour`` ("#rrggbb" or "rrggbb")."""
    return FILAMENT_STL.format(name=name, k=int(k), hex=hex_colour.lstrip("#").lower())


def family_files(name: str) -> dict[str, str]:
    """A banded design's 3MF per slicer family ("PrusaSlicer" -> ``cat.3mf``, ...)."""
    return {fam: p.format(name=name) for fam, p in FAMILY_FILES.items()}


def build_outputs(name: str, views: Iterable[str], outputs: Iterable[str] = tuple(FORMAT_FILES),
                  palette: Sequence[str] | None = None, fdm: bool = False,
                  slots: Sequence[int] | None = None) -> list[tuple[str, str]]:
    """Every (path, owner) a build may write, in table order; owners are phrases for
    messages ("the exact render of view 'sun'").  Paths may repeat: see ``collisions``.

    ``fdm``: the design is banded (``printer.process: fdm`` with a palette): its 3MF per
    slicer family and print.md, and its filament STLs named by slot.  ``slots``: palette
    indices in slot order (``printing.slots`` of the design); without them, palette order
    stands in (the same number of names: a build knows its slots only once designed).
    """
    out = list(FIXED.items()) + list(VIEWER_FILES.items())
    for v in views:
        out += [(view_render(v, kind), f"the {VIEW_RENDER_TITLES[kind]} of view '{v}'")
                for kind in VIEW_RENDERS]
    outputs = tuple(outputs)
    for fmt in outputs:
        out += [(p, f"the {fmt} output") for p in format_files(name, fmt)]
    banded = fdm and palette is not None
    if banded and any(f in FAMILY_FORMATS for f in outputs):
        out += [(p, f"the {fam} project") for fam, p in family_files(name).items()
                if p not in format_files(name, "3mf")]
    if banded and any(f in PRINT_FORMATS for f in outputs):
        out.append((PRINT_MD, "the print sheet"))
    if palette is not None and any(f in FILAMENT_FORMATS for f in outputs):
        if banded:
            order = list(range(len(palette))) if slots is None else list(slots)
            out += [(filament_stl(name, t, palette[k]), f"slot {t}'s STL")
                    for t, k in enumerate(order)]
        else:
            out += [(filament_stl(name, k, c), f"filament {k}'s STL") for k, c in enumerate(palette)]
    return out


def collisions(name: str, views: Iterable[str], outputs: Iterable[str] = tuple(FORMAT_FILES),
               palette: Sequence[str] | None = None, fdm: bool = False) -> list[tuple[str, str, str]]:
    """(path, first owner, second owner) for every path two outputs of a build would share.

    Every format and every render kind counts, whether or not this build writes it, so that
    adding an output to a spec never turns a valid set of view names into a clash.
    """
    seen: dict[str, str] = {}
    found = []
    for path, owner in build_outputs(name, views, outputs, palette, fdm):
        if path in seen:
            found.append((path, seen[path], owner))
        else:
            seen[path] = owner
    return found


# ----------------------------------------------------------------------------- paths in make

#: characters GNU make cannot read in a depfile name however they are escaped (checked with
#: GNU make 4.3 by tests/test_hostile.py: ';' starts a recipe, '=' an assignment, a newline
#: ends the rule, tab and CR are taken as whitespace, a backslash escapes what follows)
MAKE_UNSAFE = {"\n": "a newline", "\r": "a carriage return", "\t": "a tab", ";": "a ';'",
               "=": "an '='", "\\": "a backslash"}
#: ... and at the end of a name (a trailing escaped space is dropped, '&:' is a grouped target)
MAKE_UNSAFE_LAST = {" ": "a trailing space", "&": "a trailing '&'"}


def make_problem(path: str) -> str | None:
    """What makes ``path`` unreadable for make in a depfile ("a ';'"), or None."""
    for ch, what in MAKE_UNSAFE.items():
        if ch in path:
            return what
    bad = [ch for ch in path if not ch.isprintable() and ch != " "]
    if bad:
        return f"the control character U+{ord(bad[0]):04X}"
    if path and path[-1] in MAKE_UNSAFE_LAST:
        return MAKE_UNSAFE_LAST[path[-1]]
    return None


def make_escape(path: str, target: bool = False) -> str:
    """``path`` as a word of a make rule: a prerequisite, or (``target``) a rule's target.

    '$' is doubled; space, '#', ':', and the wildcards '*', '?', '[' take a backslash; '%' takes
    one only in a target (where it would make a pattern rule) and '|' only in a prerequisite
    (where it would start the order-only list); a leading '~' becomes './~' (tilde expansion).
    ``make_problem(path)`` must be None.
    """
    out = []
    for ch in path:
        if ch == "$":
            out.append("$$")
        elif ch in " #:*?[" or (ch == "%" and target) or (ch == "|" and not target):
            out.append("\\" + ch)
        else:
            out.append(ch)
    text = "".join(out)
    return "./" + text if text.startswith("~") else text
