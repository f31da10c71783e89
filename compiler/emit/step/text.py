"""STEP as text, without OCCT: the same entities `compiler.emit.step.write_step` writes.

Every solid of a design is an axis-aligned box whose side faces may be split at some
heights, so its B-rep is a fixed pattern of planar faces (150 entities for a plain box).
The layout copies what OCCT 8 writes (AP214 ``AUTOMOTIVE_DESIGN``, one product whose
SHAPE_REPRESENTATION holds MANIFOLD_SOLID_BREPs named ``base`` and ``bar_<r>_<c>``, one
MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION of STYLED_ITEMs with sRGB
COLOUR_RGB, OVER_RIDING_STYLED_ITEMs for segment faces, millimetres).  Every box is filled
into a ``%``-template made once per slab count from a sentinel box, which is what makes it
fast, and the solids are streamed to the file (the header is written first from the planned
entity counts), so memory does not grow with the file.  This is the default writer:
``tests/test_emit_step.py`` reads every file back with OCCT (validity, volume, colours,
names, units) and checks that it reads back exactly as OCCT's own file of the same design.
"""

from __future__ import annotations

import functools
import itertools
import operator
import os
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ...model.design import Design, Segment
from ...model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, bar_rect
from ...model.names import NAME_RE
from .common import TIMESTAMP, segment_color

_SIDE_NORMALS = ((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0))
_SIDE_FACES = (FACE_NY, FACE_PX, FACE_PY, FACE_NX)  # side j runs from corner j to j + 1


def real(x: float) -> str:
    """A STEP REAL: 12 significant digits, always with a decimal point, never ``-0.``."""
    s = f"{float(x) + 0.0:.12g}"
    if "e" in s:
        mant, exp = s.split("e")
        return (mant if "." in mant else mant + ".") + "E" + exp
    return s if "." in s else s + "."


def wrap(ids: list[int]) -> str:
    refs = [f"#{i}" for i in ids]
    return ",\n    ".join(",".join(refs[k:k + 10]) for k in range(0, len(refs), 10))


class Text:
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
        return self.add(f"CARTESIAN_POINT('',({real(p[0])},{real(p[1])},{real(p[2])}))")

    def direction(self, d: tuple[float, ...]) -> int:
        return self.add(f"DIRECTION('',({real(d[0])},{real(d[1])},{real(d[2])}))")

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
                vec = self.add(f"VECTOR('',#{self.direction(direction)},{real(length)})")
                line = self.add(f"LINE('',#{self.point(verts[key[0]])},#{vec})")
                e = self.add(f"EDGE_CURVE('',#{vid[key[0]]},#{vid[key[1]]},#{line},.T.)")
                edges[key] = e
            return self.add(f"ORIENTED_EDGE('',*,*,#{e},{'.T.' if a < b else '.F.'})")

        def face(loop: list[int], normal: tuple[float, ...]) -> int:
            oes = [oriented_edge(a, b) for a, b in zip(loop, loop[1:] + loop[:1], strict=True)]
            edge_loop = self.add(f"EDGE_LOOP('',({wrap(oes)}))")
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
        shell = self.add(f"CLOSED_SHELL('',({wrap(faces)}))")
        return self.add(f"MANIFOLD_SOLID_BREP('{name}',#{shell})"), sides

    def box(self, name: str, x0: float, y0: float, x1: float, y1: float, z0: float,
            z1: float) -> int:
        """Same entities as ``split_box(name, x0, y0, x1, y1, [z0, z1])``, from a template."""
        return self.templated_box(name, x0, y0, x1, y1, [z0, z1])[0]

    def templated_box(self, name: str, x0: float, y0: float, x1: float, y1: float,
                      zs: list[float]) -> tuple[int, dict[tuple[int, int], int]]:
        """Same entities and result as `split_box`, filled into `_box_template(len(zs) - 1)`."""
        tpl = _box_template(len(zs) - 1)
        values = [x0, y0, x1, y1, x1 - x0, y1 - y0, *zs,
                  *(b - a for a, b in itertools.pairwise(zs))]
        base = self.next
        # the slots' values in one list (ids, numbers, name), picked in slot order in C
        args = (tpl.ids + base).tolist() + [real(v) for v in values] + [name]
        self.lines.append(tpl.text % tpl.pick(args))
        self.next += tpl.count
        return base + tpl.count - 1, {k: base + v for k, v in tpl.sides.items()}

    def flush(self, fh: Any) -> None:
        """Write the lines so far to the text file ``fh`` and forget them."""
        if self.lines:
            fh.write("\n".join(self.lines))
            fh.write("\n")
            self.lines.clear()


def _sentinels(n: int) -> tuple[tuple[float, float, float, float], list[float], list[float]]:
    """Sentinel numbers of `_box_template` for n slabs: (x0, y0, x1, y1), the n + 1 heights and
    every number the template fills ([x0, y0, x1, y1, x1 - x0, y1 - y0, *heights, *slab heights]).

    Distinct by construction for every n: the slab heights are the integers 2 .. n + 1, the
    plan numbers (with B = n + 2) x0 = B, y0 = B + 1, x1 - x0 = B + 2, y1 - y0 = B + 3,
    x1 = 2B + 2, y1 = 2B + 4, and the heights start at 2B + 5 and rise by the slab heights.
    All are integers below 2^53 (exact in float64) that no direction component (0, 1, -1)
    equals, and ``real`` writes distinct integers below 10^12 as distinct texts.
    """
    b = n + 2
    xy = (float(b), float(b + 1), float(2 * b + 2), float(2 * b + 4))
    zs = [float(2 * b + 5)]
    for k in range(n):
        zs.append(zs[-1] + 2.0 + k)
    numbers = [*xy, float(b + 2), float(b + 3), *zs, *(float(2 + k) for k in range(n))]
    return xy, zs, numbers


class _Template(NamedTuple):
    """The entities of a box with n slabs as a ``%``-template (see `_box_template`)."""

    text: str
    ids: np.ndarray  # relative entity id of each reference slot, in slot order
    pick: Callable[[list[Any]], tuple[Any, ...]]  # [*ids, *numbers, name] -> slot values
    count: int  # entities
    sides: dict[tuple[int, int], int]  # (side j, slab i) -> relative id of its ADVANCED_FACE


@functools.lru_cache(maxsize=64)
def _box_template(n: int = 1) -> _Template:
    """``%``-template of the entities of a box with n slabs.

    Made by writing such a box with sentinel numbers and turning each entity reference into
    a ``%d`` slot (a relative id), each sentinel into ``%s`` (one of x0, y0, x1, y1,
    x1 - x0, y1 - y0, the n + 1 heights, the n slab heights) and the name into ``%s``.
    """
    xy, zs, sentinels = _sentinels(n)
    probe = Text(0)
    _, sides = probe.split_box("NAME", *xy, zs)
    text = "\n".join(probe.lines).replace("%", "%%")
    lookup = {real(v): i for i, v in enumerate(sentinels)}
    assert len(lookup) == len(sentinels), "sentinel numbers must have distinct texts"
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
    ids = [v for kind, v in slots if kind == 0]
    where = {0: 0, 1: len(ids), 2: len(ids) + len(sentinels)}
    order, k = [], 0
    for kind, v in slots:
        order.append(k if kind == 0 else where[kind] + v)
        k += kind == 0
    return _Template(template, np.array(ids, dtype=np.int64), operator.itemgetter(*order),
                     probe.next, sides)


def _bar_zs(h: float, segs: list[Segment], base: float) -> list[float]:
    """Heights (mm above z = 0) where the side faces of a bar of height h are split."""
    if not segs:
        return [base, base + h]
    cuts = {0.0, h} | {min(max(float(z), 0.0), h) for s in segs for z in (s.z0, s.z1)}
    zs = sorted(cuts)
    return [base + z for i, z in enumerate(zs) if i == 0 or z - zs[i - 1] > 1e-9]


def _plan(design: Design) -> list[tuple[str, tuple[float, float, float, float], list[float], Any,
                                        list[Segment]]]:
    """(name, (x0, y0, x1, y1), split heights, colour, segments) of the base and every bar."""
    g = design.grid
    heights = np.asarray(design.heights, dtype=np.float64)
    colors = np.asarray(design.colors, dtype=np.float64)
    segs_of: dict[tuple[int, int], list[Segment]] = {}
    for s in design.segments:
        segs_of.setdefault((s.r, s.c), []).append(s)
    plan = [("base", (0.0, 0.0, g.size_x, g.size_y), [0.0, g.base], design.base_color, [])]
    for r in range(g.ny):
        for c in range(g.nx):
            segs = segs_of.get((r, c), [])
            plan.append((f"bar_{r}_{c}", bar_rect(g, r, c),
                         _bar_zs(float(heights[r, c]), segs, g.base), colors[r, c], segs))
    return plan


def _solids(t: Text, design: Design, plan: list | None = None, fh: Any = None
            ) -> tuple[list[tuple[int, Any]], list[tuple[int, int, Any]]]:
    """The base and one box per bar (side faces split at segment heights) written into ``t``
    (and on to ``fh`` as they are made, when given): (solid id, colour) per solid, and
    (face id, solid index, colour) per segment face."""
    base = design.grid.base
    solids: list[tuple[int, Any]] = []
    face_colors: list[tuple[int, int, Any]] = []
    for name, (x0, y0, x1, y1), zs, rgb, segs in (_plan(design) if plan is None else plan):
        solid_id, sides = t.templated_box(name, x0, y0, x1, y1, zs)
        for (j, i), fid in sides.items() if segs else ():
            col = segment_color(segs, _SIDE_FACES[j], 0.5 * (zs[i] + zs[i + 1]) - base)
            if col is not None:
                face_colors.append((fid, len(solids), col))
        solids.append((solid_id, rgb))
        if fh is not None and len(t.lines) >= 256:
            t.flush(fh)
    return solids, face_colors


def presentation(t: Text, solids: list[tuple[int, Any]], face_colors: list[tuple[int, int, Any]]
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
        key = tuple(round(min(max(float(v), 0.0), 1.0) * 1e6) for v in rgb)
        if key not in styles:
            col = t.add("COLOUR_RGB('',{},{},{})".format(*(real(k * 1e-6) for k in key)))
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
                           f"'',(\n    {wrap(items)}),#{ctx});")
    return ctx


def header(design: Design, solid_ids: list[int], ctx: int) -> list[str]:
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
        f"#10 = SHAPE_REPRESENTATION('',(\n    {wrap([11, *solid_ids])}),#{ctx});",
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
    # every solid's entity count is known from its template, so the header (which lists the
    # solids and the context id after them) is written first and the solids streamed after it
    plan = _plan(design)
    ids, nxt = [], 15
    for _, _, zs, _, _ in plan:
        nxt += _box_template(len(zs) - 1).count
        ids.append(nxt - 1)
    tmp = Path(path).with_name(f".{Path(path).name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding="ascii", newline="\n") as fh:
            fh.write("\n".join(header(design, ids, nxt)) + "\n")
            t = Text(15)
            solids, face_colors = _solids(t, design, plan, fh)
            assert [sid for sid, _ in solids] == ids, "solid ids differ from the plan"
            ctx = presentation(t, solids, face_colors)
            assert ctx == nxt, f"context id {ctx}, planned {nxt}"
            t.lines += ["ENDSEC;", "END-ISO-10303-21;"]
            t.flush(fh)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    if stats is not None:
        stats["write_s"] = time.perf_counter() - t0
    return Path(path)
