"""STEP emitter: ``<name>.step``, coloured named solids written through OCCT's XCAF.

The only module that imports OCP (inside the functions).  build123d's
``Compound(children=...)`` is O(n^2) in the number of children, and so is XCAF's
``ColorTool.SetColor(label, Quantity_Color)``, which searches the colour table for an
equal colour before adding one.  This writer avoids both: it builds one XCAF document by
hand, creates each colour label directly under the colour table and links shapes to it.

Layout of the file (AP214, millimetres, sRGB colours): one product ``<name>`` whose shape
is a compound of box solids, ``base`` and one ``bar_<r>_<c>`` per bar, each coloured
(palette designs: the palette colour).  A bar with side segments is one closed solid whose
side faces are split at the segment heights; the split faces carry the segment colours.
It is one product on purpose: OCCT writes one colour presentation per top-level shape in
the order of a hash map keyed by memory address, so several parts would give unstable
bytes.

Two writers produce this content: `write_step` (default, ``step_writer="xcaf"``) through
OCCT's STEPCAFControl_Writer, and `write_step_text` (``step_writer="text"``), which writes
the same entities as text from a per-box template without OCCT, about 10 times faster at
128 x 128; the tests read both back with OCCT.

The header's FILE_NAME is fixed (name, ``1970-01-01T00:00:00``, empty author and
organisation, ``Parallax <version>``), so the same design gives the same bytes.
"""

from __future__ import annotations

import functools
import itertools
import os
import re
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..design import Design, Segment
from ..geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY

#: default for ``options["step_max_solids"]``: about 120 KB of memory and 9 KB of file per
#: solid were measured, so 20000 solids is about 2.5 GB and 180 MB (128 x 128 fits).
DEFAULT_MAX_SOLIDS = 20000
TIMESTAMP = "1970-01-01T00:00:00"
_NAME_RE = re.compile(r"[a-z0-9_-]+")


def solid_count(design: Design) -> int:
    """Number of solids the STEP file of ``design`` holds (bars + base)."""
    ny, nx = design.grid.shape
    return nx * ny + 1


def _silence() -> list[tuple[Any, Any]]:
    from OCP.Message import Message, Message_Gravity

    saved = []
    for printer in Message.DefaultMessenger_s().Printers():
        saved.append((printer, printer.GetTraceLevel()))
        printer.SetTraceLevel(Message_Gravity.Message_Fail)
    return saved


def _restore(saved: list[tuple[Any, Any]]) -> None:
    for printer, level in saved:
        printer.SetTraceLevel(level)


def _box(x0: float, y0: float, z0: float, x1: float, y1: float, z1: float) -> Any:
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox
    from OCP.gp import gp_Pnt

    return BRepPrimAPI_MakeBox(gp_Pnt(x0, y0, z0), gp_Pnt(x1, y1, z1)).Solid()


def _split_box(x0: float, y0: float, x1: float, y1: float, zs: list[float]) -> Any:
    """Closed box solid whose four side faces are split at the heights ``zs`` (ascending)."""
    from OCP.BRepBuilderAPI import (
        BRepBuilderAPI_MakeFace,
        BRepBuilderAPI_MakePolygon,
        BRepBuilderAPI_MakeSolid,
        BRepBuilderAPI_Sewing,
    )
    from OCP.BRepLib import BRepLib
    from OCP.gp import gp_Pnt
    from OCP.TopAbs import TopAbs_SHELL
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    def quad(*pts: tuple[float, float, float]) -> Any:
        poly = BRepBuilderAPI_MakePolygon()
        for p in pts:
            poly.Add(gp_Pnt(*p))
        poly.Close()
        return BRepBuilderAPI_MakeFace(poly.Wire(), True).Face()

    za, zb = zs[0], zs[-1]
    sew = BRepBuilderAPI_Sewing(1e-6)
    sew.Add(quad((x0, y0, za), (x0, y1, za), (x1, y1, za), (x1, y0, za)))
    sew.Add(quad((x0, y0, zb), (x1, y0, zb), (x1, y1, zb), (x0, y1, zb)))
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]
    for lo, hi in itertools.pairwise(zs):
        for (ax, ay), (bx, by) in itertools.pairwise(corners):
            sew.Add(quad((ax, ay, lo), (bx, by, lo), (bx, by, hi), (ax, ay, hi)))
    sew.Perform()
    shell = TopoDS.Shell(TopExp_Explorer(sew.SewedShape(), TopAbs_SHELL).Current())
    solid = BRepBuilderAPI_MakeSolid(shell).Solid()
    BRepLib.OrientClosedSolid_s(solid)
    return solid


def _face_side(face: Any, x0: float, y0: float, x1: float, y1: float) -> tuple[int, float]:
    """(side face id or -1 for top/bottom, mid z) of a face of an axis-aligned bar."""
    from OCP.Bnd import Bnd_Box
    from OCP.BRepBndLib import BRepBndLib

    box = Bnd_Box()
    BRepBndLib.Add_s(face, box)
    lo, hi = box.CornerMin(), box.CornerMax()
    bx0, by0, bz0, bx1, by1, bz1 = lo.X(), lo.Y(), lo.Z(), hi.X(), hi.Y(), hi.Z()
    tol = 1e-4 * max(x1 - x0, 1e-9)
    zm = 0.5 * (bz0 + bz1)
    if bx1 - bx0 < 10 * tol + 2e-6:
        return (FACE_PX if abs(0.5 * (bx0 + bx1) - x1) < abs(0.5 * (bx0 + bx1) - x0) else FACE_NX), zm
    if by1 - by0 < 10 * tol + 2e-6:
        return (FACE_PY if abs(0.5 * (by0 + by1) - y1) < abs(0.5 * (by0 + by1) - y0) else FACE_NY), zm
    return -1, zm


def _segment_color(segs: list[Segment], face: int, z: float) -> tuple[float, float, float] | None:
    """Colour of side ``face`` at height z (mm above the anchor plane); later segments win."""
    found = None
    for s in segs:
        if s.face == face and s.z0 <= z <= s.z1:
            found = tuple(s.color)
    return found


class _Doc:
    """A fresh XCAF document with direct colour labels (no colour-table search)."""

    def __init__(self) -> None:
        from OCP.TCollection import TCollection_ExtendedString
        from OCP.TDocStd import TDocStd_Document
        from OCP.XCAFApp import XCAFApp_Application
        from OCP.XCAFDoc import XCAFDoc_DocumentTool

        app = XCAFApp_Application.GetApplication_s()
        self.doc = TDocStd_Document(TCollection_ExtendedString("MDTV-XCAF"))
        app.NewDocument(TCollection_ExtendedString("MDTV-XCAF"), self.doc)
        XCAFDoc_DocumentTool.SetLengthUnit_s(self.doc, 0.001)
        self.shapes = XCAFDoc_DocumentTool.ShapeTool_s(self.doc.Main())
        self.colors = XCAFDoc_DocumentTool.ColorTool_s(self.doc.Main())
        self.shapes.SetAutoNaming_s(False)
        self._color_labels: dict[tuple[int, int, int], Any] = {}

    def name(self, label: Any, text: str) -> None:
        from OCP.TCollection import TCollection_ExtendedString
        from OCP.TDataStd import TDataStd_Name

        TDataStd_Name.Set_s(label, TCollection_ExtendedString(text))

    def color(self, label: Any, rgb: Any) -> None:
        """Give ``label`` the surface colour rgb (sRGB in [0, 1], stored to 1e-6)."""
        from OCP.Quantity import Quantity_Color, Quantity_TypeOfColor
        from OCP.TDF import TDF_TagSource
        from OCP.XCAFDoc import XCAFDoc_Color, XCAFDoc_ColorType

        key = tuple(round(float(v) * 1e6) for v in np.clip(rgb, 0.0, 1.0))
        cl = self._color_labels.get(key)
        if cl is None:
            qc = Quantity_Color(*(k * 1e-6 for k in key), Quantity_TypeOfColor.Quantity_TOC_sRGB)
            cl = TDF_TagSource.NewChild_s(self.colors.BaseLabel())
            XCAFDoc_Color.Set_s(cl, qc)
            self._color_labels[key] = cl
        self.colors.SetColor(label, cl, XCAFDoc_ColorType.XCAFDoc_ColorSurf)


def build_document(design: Design) -> Any:
    """XCAF document of a design (geometry.md frame, mm).

    Parameters
    ----------
    design : Design.

    Returns
    -------
    _Doc wrapper holding ``doc`` (TDocStd_Document), ready for STEPCAFControl_Writer.
    """
    from OCP.BRep import BRep_Builder
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS_Compound

    g = design.grid
    w, base = g.w, g.base
    heights = np.asarray(design.heights, dtype=np.float64)
    colors = np.asarray(design.colors, dtype=np.float64)
    segs_of: dict[tuple[int, int], list[Segment]] = {}
    for s in design.segments:
        segs_of.setdefault((s.r, s.c), []).append(s)

    builder = BRep_Builder()
    top = TopoDS_Compound()
    builder.MakeCompound(top)
    base_solid = _box(0.0, 0.0, 0.0, g.size_x, g.size_y, base)
    builder.Add(top, base_solid)
    solids = []
    for r in range(g.ny):
        for c in range(g.nx):
            x0, x1 = c * w, (c + 1) * w
            y0, y1 = g.size_y - (r + 1) * w, g.size_y - r * w
            h = float(heights[r, c])
            segs = segs_of.get((r, c), [])
            if segs:
                cuts = {0.0, h} | {min(max(float(z), 0.0), h) for s in segs for z in (s.z0, s.z1)}
                zs = sorted(base + z for z in cuts)
                zs = [z for i, z in enumerate(zs) if i == 0 or z - zs[i - 1] > 1e-9]
                solid = _split_box(x0, y0, x1, y1, zs)
            else:
                solid = _box(x0, y0, base, x1, y1, base + h)
            builder.Add(top, solid)
            solids.append((r, c, solid, segs, (x0, y0, x1, y1)))

    # one free shape only: OCCT writes one presentation (MDGPR) per free shape from a
    # hash map keyed by shape address, so two or more free shapes give unstable bytes
    d = _Doc()
    part = d.shapes.AddShape(top, False, False)
    d.name(part, design.name)
    base_label = d.shapes.AddSubShape(part, base_solid)
    d.name(base_label, "base")
    d.color(base_label, design.base_color)
    for r, c, solid, segs, (x0, y0, x1, y1) in solids:
        sub = d.shapes.AddSubShape(part, solid)
        d.name(sub, f"bar_{r}_{c}")
        d.color(sub, colors[r, c])
        if not segs:
            continue
        ex = TopExp_Explorer(solid, TopAbs_FACE)
        while ex.More():
            face = ex.Current()
            side, zm = _face_side(face, x0, y0, x1, y1)
            rgb = _segment_color(segs, side, zm - base) if side >= 0 else None
            if rgb is not None:
                d.color(d.shapes.AddSubShape(part, face), rgb)
            ex.Next()
    return d


def write_step(design: Design, path: Path, stats: dict[str, float] | None = None) -> Path:
    """Write ``design`` as STEP (AP214, mm, sRGB colours, fixed header) to ``path``.

    Parameters
    ----------
    design : Design.
    path : Path, the file to write (replaced if present).
    stats : dict, optional; receives wall seconds ``document_s``, ``transfer_s``, ``write_s``.

    Returns
    -------
    Path, ``path``.
    """
    from OCP.APIHeaderSection import APIHeaderSection_MakeHeader
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.Interface import Interface_Static
    from OCP.STEPCAFControl import STEPCAFControl_Controller, STEPCAFControl_Writer
    from OCP.STEPControl import STEPControl_StepModelType
    from OCP.TCollection import TCollection_HAsciiString
    from OCP.XSControl import XSControl_WorkSession

    from .. import __version__

    if not _NAME_RE.fullmatch(design.name):
        raise ValueError(f"design name {design.name!r} must match [a-z0-9_-]+")
    stats = {} if stats is None else stats
    saved = _silence()
    try:
        t0 = time.perf_counter()
        d = build_document(design)
        t1 = time.perf_counter()
        STEPCAFControl_Controller.Init_s()
        Interface_Static.SetCVal_s("write.step.schema", "AP214IS")
        Interface_Static.SetCVal_s("write.step.unit", "MM")
        Interface_Static.SetIVal_s("write.surfacecurve.mode", 0)
        Interface_Static.SetIVal_s("write.stepcaf.subshapes.name", 1)
        writer = STEPCAFControl_Writer(XSControl_WorkSession(), False)
        writer.SetColorMode(True)
        writer.SetNameMode(True)
        writer.SetLayerMode(False)
        if not writer.Transfer(d.doc, STEPControl_StepModelType.STEPControl_AsIs):
            raise RuntimeError(f"OCCT could not translate design {design.name!r} to STEP")
        t2 = time.perf_counter()
        header = APIHeaderSection_MakeHeader(writer.Writer().Model())
        header.SetName(TCollection_HAsciiString(design.name))
        header.SetTimeStamp(TCollection_HAsciiString(TIMESTAMP))
        header.SetAuthorValue(1, TCollection_HAsciiString(""))
        header.SetOrganizationValue(1, TCollection_HAsciiString(""))
        header.SetPreprocessorVersion(TCollection_HAsciiString("Open CASCADE"))
        header.SetOriginatingSystem(TCollection_HAsciiString(f"Parallax {__version__}"))
        header.SetAuthorisation(TCollection_HAsciiString(""))
        # write to a sibling temporary file so a failed write leaves no partial file
        tmp = Path(path).with_name(f".{Path(path).name}.{os.getpid()}.tmp")
        try:
            if writer.Write(str(tmp)) != IFSelect_ReturnStatus.IFSelect_RetDone:
                raise RuntimeError(f"OCCT failed to write {path}")
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        stats.update(document_s=t1 - t0, transfer_s=t2 - t1, write_s=time.perf_counter() - t2)
    finally:
        _restore(saved)
    return Path(path)


# ----------------------------------------------------------------------------- text writer
# The same file content written directly as ISO 10303-21 text (no OCCT), for large designs:
# every solid is an axis-aligned box whose side faces may be split at heights, so its B-rep
# is a fixed pattern of planar faces.  The entity layout copies what OCCT writes (AP214,
# MANIFOLD_SOLID_BREP in a SHAPE_REPRESENTATION, one MDGPR of STYLED_ITEMs) and the tests
# read it back with OCCT's reader.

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
    from .. import __version__

    if not _NAME_RE.fullmatch(design.name):
        raise ValueError(f"design name {design.name!r} must match [a-z0-9_-]+")
    t0 = time.perf_counter()
    g = design.grid
    w, base = g.w, g.base
    heights = np.asarray(design.heights, dtype=np.float64)
    colors = np.asarray(design.colors, dtype=np.float64)
    if not (np.all(np.isfinite(heights)) and np.all(np.isfinite(colors))):
        raise ValueError("non-finite heights or colours cannot be written to STEP")
    segs_of: dict[tuple[int, int], list[Segment]] = {}
    for s in design.segments:
        segs_of.setdefault((s.r, s.c), []).append(s)

    t = _Text(15)
    solids: list[tuple[int, Any]] = []  # (solid id, colour)
    face_colors: list[tuple[int, int, Any]] = []  # (face id, solid index, colour)
    solid_id, _ = t.split_box("base", 0.0, 0.0, g.size_x, g.size_y, [0.0, base])
    solids.append((solid_id, design.base_color))
    for r in range(g.ny):
        for c in range(g.nx):
            x0, x1 = c * w, (c + 1) * w
            y0, y1 = g.size_y - (r + 1) * w, g.size_y - r * w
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
                rgb = _segment_color(segs, _SIDE_FACES[j], 0.5 * (zs[i] + zs[i + 1]) - base)
                if rgb is not None:
                    face_colors.append((fid, len(solids), rgb))
            solids.append((solid_id, colors[r, c]))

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
    head = [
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
    text = "\n".join(head + t.lines + ["ENDSEC;", "END-ISO-10303-21;", ""])
    tmp = Path(path).with_name(f".{Path(path).name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(text.encode("ascii"))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    if stats is not None:
        stats["write_s"] = time.perf_counter() - t0
    return Path(path)


def emit(ctx: Any) -> list[Path]:
    """Write ``<name>.step`` into ``ctx.out_dir``, or skip a design that is too large.

    Parameters
    ----------
    ctx : EmitContext, uses ``design``, ``out_dir``, ``options["step_max_solids"]``
        (int, default `DEFAULT_MAX_SOLIDS`) and ``options["step_writer"]`` (``"xcaf"``,
        the default: OCCT's STEPCAFControl_Writer; ``"text"``: `write_step_text`, the same
        entities written by this module, about 10 times faster at 128 x 128).

    Returns
    -------
    list of Path, the one file written.

    Raises
    ------
    compiler.emit.Skipped
        When the design needs more solids than ``step_max_solids``.
    """
    design: Design = ctx.design
    options = ctx.options or {}
    limit = int(options.get("step_max_solids", DEFAULT_MAX_SOLIDS))
    writer = options.get("step_writer", "xcaf")
    if writer not in ("xcaf", "text"):
        raise ValueError(f"step_writer must be 'xcaf' or 'text', got {writer!r}")
    n = solid_count(design)
    if n > limit:
        from . import Skipped

        ny, nx = design.grid.shape
        raise Skipped(
            "step",
            f"{nx} x {ny} bars need {n} solids, more than step_max_solids = {limit} "
            f"(about 120 KB of memory and 9 KB of file per solid); raise the option "
            f"step_max_solids to write it anyway",
        )
    path = Path(ctx.out_dir) / f"{design.name}.step"
    return [(write_step if writer == "xcaf" else write_step_text)(design, path)]
