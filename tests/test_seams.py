"""Typed seams between packages (issue 21): the viewing record and the band rules are read from
their dict forms by one parser each, and every reader (Design, the POV-Ray scene, the viewer)
goes through it.  No references to regenerate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from compiler.fdm.bands import BandRules
from compiler.model.design import Design
from compiler.model.geometry import Grid
from compiler.model.viewing import IDEAL, Viewing, is_infinite


@pytest.mark.parametrize("v", [Viewing(), IDEAL, Viewing(2.5, 120.0, "none"), Viewing(0.0, math.inf)])
def test_viewing_round_trips_through_its_dict(v: Viewing) -> None:
    assert Viewing.from_dict(v.to_dict()) == v


def test_viewing_from_dict_defaults_are_viewing_md() -> None:
    assert Viewing.from_dict(None) == Viewing() == Viewing.from_dict({})
    assert Viewing.from_dict({"light": "none"}) == Viewing(light="none")
    assert Viewing.from_dict({"distance_mm": float("inf")}).distance_mm == math.inf
    assert is_infinite("inf") and is_infinite(math.inf)
    assert not is_infinite(350.0) and not is_infinite(-math.inf) and not is_infinite("350")


def _design(spec: dict) -> Design:
    g = Grid(4.0, 2.0, 2, 1, 1.0)
    return Design("s", g, np.ones((1, 2)), np.full((1, 2, 3), 0.5), spec=spec)


def test_design_carries_its_viewing_and_band_rules() -> None:
    d = _design({"viewing": {"distance_mm": "inf", "light": "none", "cone_deg": 0}})
    assert d.viewing == IDEAL and d.band_rules is None
    assert _design({}).viewing == Viewing()
    printer = {"process": "fdm", "palette": ["#ffffff", "#000000"], "layer_mm": 0.1,
               "min_band_layers": 3, "palette_max": 2}
    d = _design({"printer": printer})
    assert d.band_rules == BandRules(layer_mm=0.1, min_band_layers=3, palette_max=2)
    assert d.band_rules == BandRules.of_spec({"printer": printer}) == BandRules.from_dict(printer)
    assert BandRules.from_dict({**printer, "process": "polyjet"}) is None


def test_pov_and_viewer_read_the_design_viewing() -> None:
    """The scene's eye distance and the viewer's (distance, light) are Design.viewing's."""
    from compiler.emit.pov import person_setup
    from compiler.report.viewer import _viewing

    near = _design({"viewing": {"distance_mm": 120.0, "light": "none"}})
    far = _design({"viewing": {"distance_mm": "inf"}})
    assert person_setup(near)["dist"] == "120" and person_setup(far)["dist"] == "4000000"
    assert _viewing(near) == (120.0, "none") and _viewing(far) == (None, "overcast")
    assert _viewing(_design({})) == (350.0, "overcast")


def test_emit_options_are_typed_and_refuse_unknown_keys() -> None:
    from compiler.emit import EmitContext, EmitOptions

    o = EmitOptions.from_dict({"3mf_stl": False, "pov_geometry": "boxes", "photo": True, "sweep": False})
    assert o == EmitOptions(pov_geometry="boxes", threemf_stl=False)
    assert o.threemf_stl is False and o.mesh_stream_bars is None
    assert not hasattr(o, "get")  # attributes only: no dict-style reads left
    with pytest.raises(ValueError, match="unknown emitter option 'pov_geometri'"):
        EmitOptions.from_dict({"pov_geometri": "boxes"})
    ctx = EmitContext(_design({}), ".", options={"mesh_band_rows": 3})
    assert isinstance(ctx.options, EmitOptions) and ctx.options.mesh_band_rows == 3
    assert ctx.spool is None


def test_stage_records_are_frozen_and_typed() -> None:
    """No Any left in the records the stages hand each other (Optimised, MeshStage, ...)."""
    import dataclasses
    import typing

    from compiler.build import stages

    for rec in (stages.Optimised, stages.MeshStage, stages.ExactMetrics, stages.Emitted,
                stages.Gate, stages.Validation, stages.Reported):
        assert rec.__dataclass_params__.frozen, rec
        hints = typing.get_type_hints(rec, vars(stages) | _heavy_names())
        assert all(h is not typing.Any for h in hints.values()), (rec, hints)
        assert {f.name for f in dataclasses.fields(rec)} == set(hints)


def _heavy_names() -> dict:
    from compiler.mesh.build import Mesh
    from compiler.optimize import Outcome

    return {"Mesh": Mesh, "Outcome": Outcome}


def _segment_design() -> Design:
    from compiler.model.design import Segment
    from compiler.model.geometry import FACE_NY, FACE_PX

    g = Grid(4.0, 2.0, 2, 1, 1.0)
    segs = (Segment(0, 0, FACE_PX, 0.5, 1.0, (1.0, 0.0, 0.0)),
            Segment(0, 0, FACE_PX, 0.1, 0.3, (0.0, 1.0, 0.0)),
            Segment(0, 1, FACE_NY, 0.0, 0.4, (0.0, 0.0, 1.0)))
    return Design("s", g, np.array([[1.5, 0.5]]), np.full((1, 2, 3), 0.5), segments=segs)


def test_bars_faces_close_each_bar_with_outward_normals() -> None:
    from compiler.model.surface import Bars, surface_of

    d = _segment_design()
    s = surface_of(d)
    assert isinstance(s, Bars) and s.shape == "bars"
    for r, c in ((0, 0), (0, 1)):
        faces = s.faces(r, c)
        w, h = d.grid.w, d.heights[r, c]
        centre = np.array([(c + 0.5) * w, d.grid.size_y - (r + 0.5) * w, d.grid.base + h / 2])
        area = 0.0
        for f in faces:
            p = f.corners
            newell = 0.5 * np.cross(p, np.roll(p, -1, axis=0)).sum(axis=0)  # area-weighted normal
            area += float(np.linalg.norm(newell))
            np.testing.assert_allclose(newell / np.linalg.norm(newell), f.normal, atol=1e-12)
            assert float(np.dot(p.mean(axis=0) - centre, f.normal)) > 0
        assert area == pytest.approx(w * w + 4 * w * h)


def test_bars_side_pieces_split_the_exposed_interval() -> None:
    from compiler.model.geometry import FACE_PX
    from compiler.model.surface import surface_of

    s = surface_of(_segment_design())
    grey, red, green = s.colors[0, 0], (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)
    got = s.side_pieces(0, 0, FACE_PX, 0.2, 1.5)
    want = [(0.2, 0.3, green), (0.3, 0.5, grey), (0.5, 1.0, red), (1.0, 1.5, grey)]
    assert [(a, b) for a, b, _ in got] == [(a, b) for a, b, _ in want]
    for (_, _, x), (_, _, y) in zip(got, want, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert list(s.side_segments()) == [(0, 0, FACE_PX), (0, 1, 4)]


@pytest.mark.parametrize("module, call", [
    ("compiler.mesh.build", lambda d: __import__("compiler.mesh.build", fromlist=["x"]).design_field(d)),
    ("compiler.report.viewer", lambda d: __import__("compiler.report.viewer", fromlist=["x"]).quads_of(d)),
    ("compiler.emit.pov", lambda d: __import__("compiler.emit.pov", fromlist=["x"]).scene_context(
        d, geometry="boxes")),
])
def test_readers_take_the_geometry_from_the_surface_model(monkeypatch, module, call) -> None:
    """The mesher, the viewer and the POV-Ray scene read a design's geometry through
    surface_of (the seam a second shape joins)."""
    import importlib

    from compiler.model.problem import View
    from compiler.model.surface import surface_of

    mod = importlib.import_module(module)
    seen = []
    monkeypatch.setattr(mod, "surface_of", lambda d: seen.append(d) or surface_of(d))
    d = _segment_design()
    from dataclasses import replace

    call(replace(d, views=(View("v", 270.0, 45.0, 1.0),)))
    assert len(seen) == 1
