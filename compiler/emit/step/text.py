"""STEP as text, without OCCT: the same entities `compiler.emit.step.write_step` writes.

Every solid of a design is an axis-aligned box whose side faces may be split at some
heights, so its B-rep is a fixed pattern of planar faces (150 entities for a plain box).
The layout copies what OCCT 8 writes (AP214 ``AUTOMOTIVE_DESIGN``, one product whose
SHAPE_REPRESENTATION holds MANIFOLD_SOLID_BREPs named ``base`` and ``bar_<r>_<c>``, one
MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION of STYLED_ITEMs with sRGB
COLOUR_RGB, OVER_RIDING_STYLED_ITEMs for segment faces, millimetres).  Plain bars are
filled into a ``%``-template made once from a sentinel box, which is what makes it fast;
``tests/test_emit_step.py`` reads every file back with OCCT (validity, volume, colours,
names, units).
"""

from __future__ import annotations

import functools
import os
import re
import time
from pathlib import Path
from typing import Any

import numpy as np

from ...design import Design, Segment
from ...geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, bar_rect
from ...spec.language import NAME_RE
from .common import TIMESTAMP, segment_color

_SIDE_NORMALS = ((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0))
_SIDE_FACES = (FACE_NY, FACE_PX, FACE_PY, FACE_NX)  # side j runs from corner j to j + 1


def _real(x: float) -> str:
    """A STEP REAL: 12 significant digits, always with a decimal point, never ``-0.``."""
    s = f"{float(x) + 0.0:.12g}"
    if "e" in s:
        mant, exp = s.split("e")
        return (mant if "." in mant else mant + ".") + "E" + exp
    return s if "." in s else s + "."


def _wrap(ids: list[int]) -> str:
    refs = [f"#{i}" for i in ids]
    return ",\n    ".join(",".join(refs[k:k + 10]) for k in range(0, len(refs), 10))


class _Text:
    """Numbered entity lines of a STEP DATA section."""

    def __init__(self, first: int) -> None:
        self.lines: list[str] = []
        self.next = first

    def add(self, body: str) -> int:
        i = self.next
        self.next += 1
        self.lines.append(f"#{i} = {body};")
        return i

    def point(self, p: tuple[float, ...]) -> int:
        return self.add(f"CARTESIAN_POINT('',({_real(p[0])},{_real(p[1])},{_real(p[2])}))")

    def direction(self, d: tuple[float, ...]) -> int:
        return self.add(f"DIRECTION('',({_real(d[0])},{_real(d[1])},{_real(d[2])}))")

    def split_box(self, name: str, x0: float, y0: float, x1: float, y1: float,
                  zs: list[float]) -> tuple[int, dict[tuple[int, int], int]]:
        """MANIFOLD_SOLID_BREP of a box with side faces split at zs; (solid id, side faces).

        The side-face map is keyed by (side j, slab i) -> ADVANCED_FACE id.  Loops run
        counter-clockwise seen from outside, so every face has the sense of its plane.
        """
        corners = ((x0, y0), (x1, y0), (x1, y1), (x0, y1))
        verts = [(cx, cy, z) for z in zs for cx, cy in corners]
        vid = [self.add(f"VERTEX_POINT('',#{self.point(v)})") for v in verts]
        edges: dict[tuple[int, int], int] = {}

        def unit(a: int, b: int) -> tuple[tuple[float, ...], float]:
            vec = tuple(verts[b][k] - verts[a][k] for k in range(3))
            length = max(abs(v) for v in vec)
            return tuple(v / length for v in vec), length

        def oriented_edge(a: int, b: int) -> int:
            key = (min(a, b), max(a, b))
            e = edges.get(key)
            if e is None:
                direction, length = unit(*key)
                vec = self.add(f"VECTOR('',#{self.direction(direction)},{_real(length)})")
                line = self.add(f"LINE('',#{self.point(verts[key[0]])},#{vec})")
                e = self.add(f"EDGE_CURVE('',#{vid[key[0]]},#{vid[key[1]]},#{line},.T.)")
                edges[key] = e
            return self.add(f"ORIENTED_EDGE('',*,*,#{e},{'.T.' if a < b else '.F.'})")

        def face(loop: list[int], normal: tuple[float, ...]) -> int:
            oes = [oriented_edge(a, b) for a, b in zip(loop, loop[1:] + loop[:1], strict=True)]
            edge_loop = self.add(f"EDGE_LOOP('',({_wrap(oes)}))")
            bound = self.add(f"FACE_BOUND('',#{edge_loop},.T.)")
            axis = self.add(f"AXIS2_PLACEMENT_3D('',#{self.point(verts[loop[0]])},"
                            f"#{self.direction(normal)},#{self.direction(unit(*loop[:2])[0])})")
            plane = self.add(f"PLANE('',#{axis})")
            return self.add(f"ADVANCED_FACE('',(#{bound}),#{plane},.T.)")

        top = 4 * (len(zs) - 1)
        faces = [face([0, 3, 2, 1], (0.0, 0.0, -1.0)),
                 face([top, top + 1, top + 2, top + 3], (0.0, 0.0, 1.0))]
        sides: dict[tuple[int, int], int] = {}
        for i in range(len(zs) - 1):
            for j in range(4):
                a, b = 4 * i + j, 4 * i + (j + 1) % 4
                sides[(j, i)] = face([a, b, b + 4, a + 4], _SIDE_NORMALS[j])
                faces.append(sides[(j, i)])
        shell = self.add(f"CLOSED_SHELL('',({_wrap(faces)}))")
        return self.add(f"MANIFOLD_SOLID_BREP('{name}',#{shell})"), sides

    def box(self, name: str, x0: float, y0: float, x1: float, y1: float, z0: float,
            z1: float) -> int:
        """Same entities as ``split_box(name, x0, y0, x1, y1, [z0, z1])``, from a template."""
        template, slots, count = _box_template()
        values = (x0, y0, x1, y1, z0, z1, x1 - x0, y1 - y0, z1 - z0)
        texts = [_real(v) for v in values]
        base = self.next
        args = tuple(base + v if kind == 0 else (texts[v] if kind == 1 else name)
                     for kind, v in slots)
        self.lines.append(template % args)
        self.next += count
        return base + count - 1


@functools.lru_cache(maxsize=1)
def _box_template() -> tuple[str, tuple[tuple[int, int], ...], int]:
    """``%``-template of one box's entities: (text, slots, entity count).

    Made by writing a box with sentinel numbers and turning each entity reference into a
    ``%d`` slot (kind 0, relative id), each sentinel into ``%s`` (kind 1: x0, y0, x1, y1,
    z0, z1, then the three edge lengths) and the name into ``%s`` (kind 2).
    """
    sentinels = (1001.5, 1002.5, 8002.75, 8004.75, 1005.5, 8008.75, 7001.25, 7002.25, 7003.25)
    probe = _Text(0)
    probe.split_box("NAME", *sentinels[:4], [sentinels[4], sentinels[5]])
    text = "\n".join(probe.lines).replace("%", "%%")
    lookup = {_real(v): i for i, v in enumerate(sentinels)}
    token = re.compile(r"#(\d+)|(?<=[(,])(" + "|".join(re.escape(k) for k in lookup)
                       + r")(?=[,)])|'NAME'")
    slots: list[tuple[int, int]] = []

    def repl(m: re.Match[str]) -> str:
        if m.group(1) is not None:
            slots.append((0, int(m.group(1))))
            return "#%d"
        if m.group(2) is not None:
            slots.append((1, lookup[m.group(2)]))
            return "%s"
        slots.append((2, 0))
        return "'%s'"

    template = token.sub(repl, text)
    return template, tuple(slots), probe.next


def _solids(t: _Text, design: Design) -> tuple[list[tuple[int, Any]], list[tuple[int, int, Any]]]:
    """The base and one box per bar (side faces split at segment heights) written into ``t``:
    (solid id, colour) per solid, and (face id, solid index, colour) per segment face."""
    g = design.grid
    base = g.base
    heights = np.asarray(design.heights, dtype=np.float64)
    colors = np.asarray(design.colors, dtype=np.float64)
    segs_of: dict[tuple[int, int], list[Segment]] = {}
    for s in design.segments:
        segs_of.setdefault((s.r, s.c), []).append(s)
    solids: list[tuple[int, Any]] = []
    face_colors: list[tuple[int, int, Any]] = []
    solid_id, _ = t.split_box("base", 0.0, 0.0, g.size_x, g.size_y, [0.0, base])
    solids.append((solid_id, design.base_color))
    for r in range(g.ny):
        for c in range(g.nx):
            x0, y0, x1, y1 = bar_rect(g, r, c)
            h = float(heights[r, c])
            segs = segs_of.get((r, c), [])
            if not segs:
                solids.append((t.box(f"bar_{r}_{c}", x0, y0, x1, y1, base, base + h),
                               colors[r, c]))
                continue
            cuts = {0.0, h} | {min(max(float(z), 0.0), h) for s in segs for z in (s.z0, s.z1)}
            zs = sorted(cuts)
            zs = [base + z for i, z in enumerate(zs) if i == 0 or z - zs[i - 1] > 1e-9]
            solid_id, sides = t.split_box(f"bar_{r}_{c}", x0, y0, x1, y1, zs)
            for (j, i), fid in sides.items():
                rgb = segment_color(segs, _SIDE_FACES[j], 0.5 * (zs[i] + zs[i + 1]) - base)
                if rgb is not None:
                    face_colors.append((fid, len(solids), rgb))
            solids.append((solid_id, colors[r, c]))
    return solids, face_colors


def _presentation(t: _Text, solids: list[tuple[int, Any]], face_colors: list[tuple[int, int, Any]]
                  ) -> int:
    """The units context and the colour presentation of every solid and segment face; returns
    the id of the geometric representation context."""
    ctx = t.next
    t.add("( GEOMETRIC_REPRESENTATION_CONTEXT(3) \nGLOBAL_UNCERTAINTY_ASSIGNED_CONTEXT(("
          f"#{ctx + 4})) \nGLOBAL_UNIT_ASSIGNED_CONTEXT((#{ctx + 1},#{ctx + 2},#{ctx + 3})) \n"
          "REPRESENTATION_CONTEXT('Context #1',\n  '3D Context with UNIT and UNCERTAINTY') )")
    t.add("( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT(.MILLI.,.METRE.) )")
    t.add("( NAMED_UNIT(*) PLANE_ANGLE_UNIT() SI_UNIT($,.RADIAN.) )")
    t.add("( NAMED_UNIT(*) SI_UNIT($,.STERADIAN.) SOLID_ANGLE_UNIT() )")
    t.add(f"UNCERTAINTY_MEASURE_WITH_UNIT(LENGTH_MEASURE(1.E-07),#{ctx + 1},\n"
          "  'distance_accuracy_value','confusion accuracy')")
    t.add("PRODUCT_RELATED_PRODUCT_CATEGORY('part',$,(#7))")
    mdgpr_line = len(t.lines)
    mdgpr = t.add("MDGPR_PLACEHOLDER")
    styles: dict[tuple[int, int, int], int] = {}

    def psa(rgb: Any) -> int:
        key = tuple(round(float(v) * 1e6) for v in np.clip(rgb, 0.0, 1.0))
        if key not in styles:
            col = t.add("COLOUR_RGB('',{},{},{})".format(*(_real(k * 1e-6) for k in key)))
            fill_colour = t.add(f"FILL_AREA_STYLE_COLOUR('',#{col})")
            fill = t.add(f"FILL_AREA_STYLE('',(#{fill_colour}))")
            side = t.add(f"SURFACE_SIDE_STYLE('',(#{t.add(f'SURFACE_STYLE_FILL_AREA(#{fill})')}))")
            usage = t.add(f"SURFACE_STYLE_USAGE(.BOTH.,#{side})")
            styles[key] = t.add(f"PRESENTATION_STYLE_ASSIGNMENT((#{usage}))")
        return styles[key]

    items = [t.add(f"STYLED_ITEM('color',(#{psa(rgb)}),#{sid})") for sid, rgb in solids]
    items += [t.add(f"OVER_RIDING_STYLED_ITEM('overriding color',(#{psa(rgb)}),#{fid},"
                    f"#{items[k]})") for fid, k, rgb in face_colors]
    t.lines[mdgpr_line] = (f"#{mdgpr} = MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION("
                           f"'',(\n    {_wrap(items)}),#{ctx});")
    return ctx


def _header(design: Design, solids: list[tuple[int, Any]], ctx: int) -> list[str]:
    """The fixed header and the product entities #1..#14."""
    from ... import __version__

    return [
        "ISO-10303-21;", "HEADER;", "FILE_DESCRIPTION(('Parallax heightfield'),'2;1');",
        f"FILE_NAME('{design.name}','{TIMESTAMP}',(''),(''),'Parallax',\n"
        f"  'Parallax {__version__}','');",
        "FILE_SCHEMA(('AUTOMOTIVE_DESIGN { 1 0 10303 214 1 1 1 1 }'));", "ENDSEC;", "DATA;",
        "#1 = APPLICATION_PROTOCOL_DEFINITION('international standard',\n"
        "  'automotive_design',2000,#2);",
        "#2 = APPLICATION_CONTEXT(\n  'core data for automotive mechanical design processes');",
        "#3 = SHAPE_DEFINITION_REPRESENTATION(#4,#10);",
        "#4 = PRODUCT_DEFINITION_SHAPE('','',#5);",
        "#5 = PRODUCT_DEFINITION('design','',#6,#9);",
        "#6 = PRODUCT_DEFINITION_FORMATION('','',#7);",
        f"#7 = PRODUCT('{design.name}','{design.name}','',(#8));",
        "#8 = PRODUCT_CONTEXT('',#2,'mechanical');",
        "#9 = PRODUCT_DEFINITION_CONTEXT('part definition',#2,'design');",
        f"#10 = SHAPE_REPRESENTATION('',(\n    {_wrap([11] + [s for s, _ in solids])}),#{ctx});",
        "#11 = AXIS2_PLACEMENT_3D('',#12,#13,#14);",
        "#12 = CARTESIAN_POINT('',(0.,0.,0.));",
        "#13 = DIRECTION('',(0.,0.,1.));",
        "#14 = DIRECTION('',(1.,0.,0.));",
    ]


def write_step_text(design: Design, path: Path, stats: dict[str, float] | None = None) -> Path:
    """Write the same STEP content as `write_step` as text, without OCCT (much faster).

    Parameters
    ----------
    design : Design.
    path : Path, the file to write (replaced if present).
    stats : dict, optional; receives wall seconds ``write_s``.

    Returns
    -------
    Path, ``path``.
    """
    if not NAME_RE.fullmatch(design.name):
        raise ValueError(f"design name {design.name!r} must match [a-z0-9_-]+")
    t0 = time.perf_counter()
    if not (np.all(np.isfinite(design.heights)) and np.all(np.isfinite(design.colors))):
        raise ValueError("non-finite heights or colours cannot be written to STEP")
    t = _Text(15)
    solids, face_colors = _solids(t, design)
    ctx = _presentation(t, solids, face_colors)
    text = "\n".join(_header(design, solids, ctx) + t.lines + ["ENDSEC;", "END-ISO-10303-21;", ""])
    tmp = Path(path).with_name(f".{Path(path).name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(text.encode("ascii"))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    if stats is not None:
        stats["write_s"] = time.perf_counter() - t0
    return Path(path)
