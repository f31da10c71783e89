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

Two writers produce this content: `write_step` (``step_writer="xcaf"``) through OCCT's
STEPCAFControl_Writer, and `compiler.emit.step.text.write_step_text` (``step_writer="text"``,
the default), which writes the same entities as text from per-box templates without OCCT,
10 to 40 times faster; the tests read both back with OCCT and compare them solid by solid.

The header's FILE_NAME is fixed (name, ``1970-01-01T00:00:00``, empty author and
organisation, ``Parallax <version>``), so the same design gives the same bytes.
"""

from __future__ import annotations

import itertools
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from ...model.design import Design, Segment
from ...model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, bar_rect
from ...model.names import NAME_RE
from .common import TIMESTAMP, segment_color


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
    base = g.base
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
            x0, y0, x1, y1 = bar_rect(g, r, c)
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
            rgb = segment_color(segs, side, zm - base) if side >= 0 else None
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

    from ... import __version__

    if not NAME_RE.fullmatch(design.name):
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
