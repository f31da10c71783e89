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
    assert o.get("3mf_stl", True) is False and o.get("mesh_stream_bars", 7) == 7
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
