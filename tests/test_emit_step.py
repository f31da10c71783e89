"""STEP emitter, checked by meaning through OCP's own reader (STEPCAFControl_Reader).

Read back: one product, solid count, solid names, sRGB colours within 1/255, split-face
segment colours, bounding boxes and length unit (mm); two writes (same process and a fresh
one) give identical bytes and the header has the fixed timestamp; a design over
``step_max_solids`` raises ``Skipped``.  The text writer (the default) is equivalent to
OCCT's: a segment-rich design written by both reads back into the same solids, names,
colours per solid and per face, face counts, volumes and bounding boxes.
No reference files: nothing to regenerate.  Designs are at most 12 x 12 bars so CI
stays fast (about a second each).
"""

from __future__ import annotations

import itertools
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from compiler.emit import EmitContext, Skipped
from compiler.model.design import Design, Segment
from compiler.model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, Grid

pytest.importorskip("OCP")
pytestmark = pytest.mark.step


def make_design(n: int = 6, seed: int = 0, palette: bool = False, segments: bool = True) -> Design:
    """n x n bars of 0.5 mm on a 1.2 mm base, heights 0.4..3 mm, random colours."""
    rng = np.random.default_rng(seed)
    grid = Grid(0.5 * n, 0.5 * n, n, n, 1.2)
    heights = rng.uniform(0.4, 3.0, (n, n))
    pal, pidx = None, None
    if palette:
        pal = ("#ff0000", "#00ff00", "#0000ff")
        rgb = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
        pidx = rng.integers(0, 3, (n, n))
        colors = rgb[pidx]
    else:
        colors = rng.uniform(0, 1, (n, n, 3))
    segs: tuple[Segment, ...] = ()
    if segments:
        segs = (
            Segment(1, 2, FACE_PX, 0.1, 0.3, (1.0, 0.5, 0.0)),
            Segment(1, 2, FACE_NY, 0.2, 0.35, (0.0, 0.25, 1.0)),
        )
    return Design("steptest", grid, heights, colors, segments=segs, palette=pal,
                  palette_index=pidx, base_color=(0.9, 0.9, 0.8))


def make_rich_design(n: int = 7, seed: int = 3) -> Design:
    """Segment-rich n x n design: most bars carry 1..6 segments on random faces (overlapping,
    touching, reaching the top or the base), some colours repeat and some are pure white or
    black (OCCT writes white as a pre-defined colour)."""
    rng = np.random.default_rng(seed)
    grid = Grid(0.8 * n, 0.8 * n, n, n, 1.0)
    heights = np.round(rng.uniform(0.3, 3.0, (n, n)), 4)
    colors = rng.uniform(0, 1, (n, n, 3))
    colors[0, 0], colors[0, 1], colors[1, 0] = (1, 1, 1), (0, 0, 0), colors[2, 2]
    faces = (FACE_PX, FACE_NX, FACE_PY, FACE_NY)
    segs = []
    for r in range(n):
        for c in range(n):
            h = float(heights[r, c])
            for _ in range(int(rng.integers(0, 7))):
                z0 = float(rng.choice([0.0, rng.uniform(0, h)]))
                z1 = float(rng.choice([h, rng.uniform(z0, h)]))
                if z1 - z0 < 1e-3:
                    continue
                color = (1.0, 1.0, 1.0) if rng.random() < 0.1 else tuple(rng.uniform(0, 1, 3))
                segs.append(Segment(r, c, int(rng.choice(faces)), z0, z1, color))
    segs.append(Segment(n - 1, n - 1, FACE_PX, 0.0, float(heights[n - 1, n - 1]), (0, 0, 0)))
    return Design("steprich", grid, heights, colors, segments=tuple(segs),
                  base_color=(1.0, 1.0, 1.0))


@pytest.fixture(params=["xcaf", "text"])
def writer(request: pytest.FixtureRequest) -> str:
    """Both STEP writers must pass every read-back test."""
    return request.param


def write(design: Design, out: Path, **options) -> Path:
    from compiler.emit.step import emit

    out.mkdir(parents=True, exist_ok=True)
    (path,) = emit(EmitContext(design=design, out_dir=out, mesh=None, options=options))
    return path


def read_step(path: Path) -> dict:
    """Parts -> solids with name, sRGB colour, bbox and coloured faces, read with XCAF."""
    from OCP.Bnd import Bnd_Box
    from OCP.BRepBndLib import BRepBndLib
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.BRepGProp import BRepGProp
    from OCP.collections import Sequence_TDF_Label
    from OCP.GProp import GProp_GProps
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.Interface import Interface_Static
    from OCP.Quantity import Quantity_Color, Quantity_TypeOfColor
    from OCP.STEPCAFControl import STEPCAFControl_Controller, STEPCAFControl_Reader
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDataStd import TDataStd_Name
    from OCP.TDF import TDF_Label
    from OCP.TDocStd import TDocStd_Document
    from OCP.TopAbs import TopAbs_FACE, TopAbs_SOLID
    from OCP.TopExp import TopExp_Explorer
    from OCP.XCAFApp import XCAFApp_Application
    from OCP.XCAFDoc import XCAFDoc_ColorType, XCAFDoc_DocumentTool

    STEPCAFControl_Controller.Init_s()
    Interface_Static.SetIVal_s("read.stepcaf.subshapes.name", 1)
    doc = TDocStd_Document(TCollection_ExtendedString("MDTV-XCAF"))
    XCAFApp_Application.GetApplication_s().NewDocument(TCollection_ExtendedString("MDTV-XCAF"),
                                                       doc)
    reader = STEPCAFControl_Reader()
    reader.SetColorMode(True)
    reader.SetNameMode(True)
    assert reader.ReadFile(str(path)) == IFSelect_ReturnStatus.IFSelect_RetDone
    assert reader.Transfer(doc)
    shapes = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    colors = XCAFDoc_DocumentTool.ColorTool_s(doc.Main())
    surf = XCAFDoc_ColorType.XCAFDoc_ColorSurf

    def name(label) -> str | None:
        attr = TDataStd_Name()
        if label.IsAttribute(TDataStd_Name.GetID_s()) and label.FindAttribute(
                TDataStd_Name.GetID_s(), attr):
            return attr.Get().ToExtString()
        return None

    def color_of(shape) -> tuple[float, ...] | None:
        c = Quantity_Color()
        if colors.GetColor(shape, surf, c):
            return c.Values(Quantity_TypeOfColor.Quantity_TOC_sRGB)
        return None

    def bbox(shape) -> np.ndarray:
        box = Bnd_Box()
        box.SetGap(0.0)
        BRepBndLib.Add_s(shape, box, False)
        lo, hi = box.CornerMin(), box.CornerMax()
        return np.array([[lo.X(), lo.Y(), lo.Z()], [hi.X(), hi.Y(), hi.Z()]])

    free = Sequence_TDF_Label()
    shapes.GetFreeShapes(free)
    assert free.Length() == 1, f"{free.Length()} top-level shapes, expected 1"
    part = free.Value(1)
    part_shape = shapes.GetShape_s(part)
    solids = {}
    ex = TopExp_Explorer(part_shape, TopAbs_SOLID)
    while ex.More():
        solid = ex.Current()
        sub = TDF_Label()
        if not shapes.FindSubShape(part, solid, sub):  # a file of one solid: the part is it
            assert part_shape.IsSame(solid), "solid without its own label"
            sub = part
        faces, n_faces = [], 0
        fx = TopExp_Explorer(solid, TopAbs_FACE)
        while fx.More():
            n_faces += 1
            fc = color_of(fx.Current())
            if fc is not None:
                faces.append((bbox(fx.Current()), fc))
            fx.Next()
        key = name(sub)
        assert key not in solids, f"two solids named {key}"
        props = GProp_GProps()
        BRepGProp.VolumeProperties_s(solid, props)
        solids[key] = {"color": color_of(solid), "bbox": bbox(solid), "faces": faces,
                       "n_faces": n_faces, "volume": props.Mass(),
                       "valid": BRepCheck_Analyzer(solid).IsValid()}
        ex.Next()
    return {"name": name(part), "solids": solids, "bbox": bbox(part_shape)}


def test_read_back_solids_names_colours_bbox(tmp_path: Path, writer: str) -> None:
    d = make_design(6)
    path = write(d, tmp_path, step_writer=writer)
    assert path.name == "steptest.step"
    got = read_step(path)
    assert got["name"] == "steptest"
    assert len(got["solids"]) == d.grid.nx * d.grid.ny + 1
    g = d.grid
    np.testing.assert_allclose(got["bbox"], [[0, 0, 0], [g.size_x, g.size_y,
                                                         g.base + d.heights.max()]], atol=1e-6)
    assert all(s["valid"] for s in got["solids"].values()), "invalid B-rep solid"
    volume = sum(s["volume"] for s in got["solids"].values())
    assert volume == pytest.approx(g.size_x * g.size_y * g.base + g.w**2 * d.heights.sum(),
                                   rel=1e-9)
    base = got["solids"]["base"]
    np.testing.assert_allclose(base["color"], d.base_color, atol=1 / 255)
    np.testing.assert_allclose(base["bbox"], [[0, 0, 0], [g.size_x, g.size_y, g.base]], atol=1e-6)
    bars = got["solids"]
    for r in range(g.ny):
        for c in range(g.nx):
            s = bars[f"bar_{r}_{c}"]
            np.testing.assert_allclose(s["color"], d.colors[r, c], atol=1 / 255)
            w = g.w
            expected = [[c * w, g.size_y - (r + 1) * w, g.base],
                        [(c + 1) * w, g.size_y - r * w, g.base + d.heights[r, c]]]
            np.testing.assert_allclose(s["bbox"], expected, atol=1e-6)


def test_segments_colour_split_side_faces(tmp_path: Path, writer: str) -> None:
    d = make_design(4)
    bar = read_step(write(d, tmp_path, step_writer=writer))["solids"]["bar_1_2"]
    g, w = d.grid, d.grid.w
    x1, y0 = 3 * w, g.size_y - 2 * w
    coloured = bar["faces"]
    # +x face split at z = 0.1, 0.2, 0.3, 0.35 -> two orange pieces (0.1..0.2, 0.2..0.3);
    # -y face: blue over 0.2..0.3 and 0.3..0.35
    orange = [b for b, col in coloured if np.allclose(col, (1.0, 0.5, 0.0), atol=1 / 255)]
    blue = [b for b, col in coloured if np.allclose(col, (0.0, 0.25, 1.0), atol=1 / 255)]
    assert len(orange) == 2 and len(blue) == 2 and len(coloured) == 4
    for b in orange:
        assert np.allclose(b[:, 0], x1, atol=1e-6)
    assert min(b[0, 2] for b in orange) == pytest.approx(g.base + 0.1, abs=1e-6)
    assert max(b[1, 2] for b in orange) == pytest.approx(g.base + 0.3, abs=1e-6)
    for b in blue:
        assert np.allclose(b[:, 1], y0, atol=1e-6)
    assert max(b[1, 2] for b in blue) == pytest.approx(g.base + 0.35, abs=1e-6)
    # the split bar is still one valid closed solid with the bar's full outline and volume
    assert bar["valid"]
    assert bar["volume"] == pytest.approx(w * w * d.heights[1, 2], rel=1e-9)
    np.testing.assert_allclose(bar["bbox"][1, 2], g.base + d.heights[1, 2], atol=1e-6)


def test_palette_bars_have_their_filament_colour(tmp_path: Path, writer: str) -> None:
    d = make_design(5, palette=True, segments=False)
    solids = read_step(write(d, tmp_path, step_writer=writer))["solids"]
    for r in range(5):
        for c in range(5):
            k = d.palette_index[r, c]
            np.testing.assert_allclose(solids[f"bar_{r}_{c}"]["color"], np.eye(3)[k],
                                       atol=1 / 255)


def test_units_header_and_byte_determinism(tmp_path: Path, writer: str) -> None:
    d = make_design(8)
    a = write(d, tmp_path / "a", step_writer=writer).read_bytes()
    b = write(d, tmp_path / "b", step_writer=writer).read_bytes()
    assert a == b, "two writes of one design differ"
    # and in a fresh process (OCCT hash maps keyed by address differ between processes)
    code = ("import sys; sys.path.insert(0, sys.argv[2]); from pathlib import Path; "
            "from test_emit_step import make_design, write; "
            "write(make_design(8), Path(sys.argv[1]), step_writer=sys.argv[3])")
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "c"), str(Path(__file__).parent),
                    writer],
                   check=True, cwd=Path(__file__).parent.parent)
    assert (tmp_path / "c" / "steptest.step").read_bytes() == a, "bytes differ between processes"
    text = a.decode("ascii")
    assert "FILE_NAME('steptest','1970-01-01T00:00:00',(''),(''),'" in text
    assert "'Parallax " in text.split("ENDSEC;")[0]
    assert re.search(r"LENGTH_UNIT\(\)\s+NAMED_UNIT\(\*\)\s+SI_UNIT\(\.MILLI\.,\.METRE\.\)", text)
    assert len(re.findall(r"MANIFOLD_SOLID_BREP\('bar_\d+_\d+'", text)) == 64
    # colours are written as sRGB numbers (OCCT keeps linear RGB inside: the reader would
    # convert a linear write back symmetrically, so check the text itself)
    rgbs = np.array([[float(v) for v in m] for m in re.findall(
        r"COLOUR_RGB\('',\s*([-\dE.+]+),\s*([-\dE.+]+),\s*([-\dE.+]+)\s*\)", text)])
    assert np.abs(rgbs - np.array(d.base_color)).max(axis=1).min() < 1e-6
    assert np.abs(rgbs[:, None, :] - d.colors.reshape(1, -1, 3)).max(axis=2).min(axis=0).max() < 1e-6


def test_too_many_solids_is_skipped(tmp_path: Path) -> None:
    d = make_design(6, segments=False)
    with pytest.raises(Skipped, match=r"6 x 6 bars need 37 solids, more than the STEP limit of 30") as e:
        write(d, tmp_path, step_max_solids=30)
    assert e.value.format == "step"
    assert not (tmp_path / "steptest.step").exists()
    assert write(d, tmp_path, step_max_solids=37).exists()


def test_text_writer_reads_back_as_the_occt_file(tmp_path: Path) -> None:
    """The default writer is equivalent to OCCT's: same solids, names, colours per solid and
    per face (with each coloured face's bounding box), face counts, volumes and boxes."""
    d = make_rich_design()
    assert len(d.segments) > 3 * d.grid.nx * d.grid.ny
    default = write(d, tmp_path / "default")
    text = write(d, tmp_path / "text", step_writer="text")
    assert default.read_bytes() == text.read_bytes(), "the default writer is not 'text'"
    occt = read_step(write(d, tmp_path / "xcaf", step_writer="xcaf"))
    ours = read_step(text)
    assert ours["name"] == occt["name"] == "steprich"
    np.testing.assert_allclose(ours["bbox"], occt["bbox"], atol=1e-9)
    assert sorted(ours["solids"]) == sorted(occt["solids"])
    assert len(ours["solids"]) == d.grid.nx * d.grid.ny + 1
    n_coloured = 0
    for key, a in ours["solids"].items():
        b = occt["solids"][key]
        assert a["valid"] and b["valid"], key
        assert a["n_faces"] == b["n_faces"], key
        np.testing.assert_allclose(a["color"], b["color"], atol=1e-6, err_msg=key)
        np.testing.assert_allclose(a["bbox"], b["bbox"], atol=1e-9, err_msg=key)
        assert a["volume"] == pytest.approx(b["volume"], rel=1e-12), key

        def faces(s: dict) -> list:
            return sorted((tuple(np.round(bb, 9).ravel()), tuple(np.round(col, 6)))
                          for bb, col in s["faces"])

        fa, fb = faces(a), faces(b)
        assert len(fa) == len(fb), key
        for (ba, ca), (bb, cb) in zip(fa, fb, strict=True):
            np.testing.assert_allclose(ba, bb, atol=1e-8, err_msg=key)
            np.testing.assert_allclose(ca, cb, atol=1e-6, err_msg=key)
        n_coloured += len(fa)
    assert n_coloured > 2 * d.grid.nx * d.grid.ny  # the comparison saw many segment faces


@pytest.mark.parametrize("zs", [[1.0, 2.25], [1.0, 1.5, 2.25], [0.0, 0.1, 0.2, 1.0, 3.5]])
def test_text_writer_template_equals_generic_path(zs: list[float]) -> None:
    from compiler.emit.step.text import Text

    generic, templated = Text(100), Text(100)
    expected = generic.split_box("bar_1_2", 0.5, 1.0, 1.0, 1.5, zs)
    assert templated.templated_box("bar_1_2", 0.5, 1.0, 1.0, 1.5, zs) == expected
    assert templated.lines == ["\n".join(generic.lines)] and templated.next == generic.next
    if len(zs) == 2:
        boxed = Text(100)
        assert boxed.box("bar_1_2", 0.5, 1.0, 1.0, 1.5, *zs) == expected[0]
        assert boxed.lines == templated.lines


def test_no_ocp_import_at_module_level() -> None:
    code = ("import sys, compiler.emit.step, compiler.emit.step.text; "
            "sys.exit(any(m.startswith('OCP') for m in sys.modules))")
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


#: slab counts the exhaustive test covers: every one from 1 (a plain box) to here, then the
#: counts below; a bar's slab count has no bound of its own (its height over the segment or
#: layer length), so the template's sentinels are distinct by construction for every count
EVERY_SLAB_COUNT = 128
LARGER_SLAB_COUNTS = (255, 1024)


def one_bar_design(n: int) -> Design:
    """One 0.5 mm bar, 3 mm tall, whose +x side is split into n slabs by alternating segments."""
    grid = Grid(0.5, 0.5, 1, 1, 1.0)
    h = 3.0
    cuts = np.linspace(0.0, h, n + 1)
    segs = tuple(Segment(0, 0, FACE_PX, float(a), float(b), (k % 2, 0.5, 1.0 - k % 2))
                 for k, (a, b) in enumerate(itertools.pairwise(cuts)))
    return Design("slabs", grid, np.full((1, 1), h), np.full((1, 1, 3), 0.25), segments=segs,
                  base_color=(1.0, 1.0, 1.0))


def test_every_slab_count_writes_step(tmp_path: Path) -> None:
    """Issue 25 item 0: some slab counts (12, 20, ...) made the box template's sentinel
    numbers collide and the emit stage fail; every count must template and write."""
    from compiler.emit.step.text import Text, _box_template, write_step_text

    for n in [*range(1, EVERY_SLAB_COUNT + 1), *LARGER_SLAB_COUNTS]:
        zs = [1.0 + 3.0 * k / n for k in range(n + 1)]
        generic, templated = Text(15), Text(15)
        expected = generic.split_box("bar_0_0", 0.0, 0.0, 0.5, 0.5, zs)
        assert templated.templated_box("bar_0_0", 0.0, 0.0, 0.5, 0.5, zs) == expected, n
        assert templated.lines == ["\n".join(generic.lines)], n
        if n <= 40 or n in LARGER_SLAB_COUNTS:
            write_step_text(one_bar_design(n), tmp_path / f"s{n}.step")
        _box_template.cache_clear()


def test_sentinel_texts_distinct_for_many_counts() -> None:
    from compiler.emit.step.text import _sentinels, real

    for n in range(1, 1500):
        texts = {real(v) for v in _sentinels(n)[2]} | {"0.", "1.", "-1."}
        assert len(texts) == 2 * n + 7 + 3, n


def test_largest_slab_count_reads_back_in_occt(tmp_path: Path) -> None:
    n = LARGER_SLAB_COUNTS[-1]
    path = write(one_bar_design(n), tmp_path, step_writer="text")
    got = read_step(path)["solids"]
    assert sorted(got) == ["bar_0_0", "base"]
    bar = got["bar_0_0"]
    assert bar["valid"] and bar["n_faces"] == 2 + 4 * n
    assert bar["volume"] == pytest.approx(0.5 * 0.5 * 3.0, rel=1e-9)
    assert len(bar["faces"]) == n  # every +x slab keeps its own colour
