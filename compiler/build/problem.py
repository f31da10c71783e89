"""A checked spec and its loaded targets -> what the optimiser is asked (Problem, OptimizeConfig)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..fdm.bands import BandRules
from ..model.color import hex_to_rgb
from ..model.problem import OptimizeConfig, Problem, Tiling
from ..spec.records import Spec
from ..spec.resources import full_plate_cells


class Asked(NamedTuple):
    """What the optimiser is asked: the problem and how to optimise it."""

    problem: Problem
    config: OptimizeConfig


def to_problem(spec: Spec, targets: tuple) -> Asked:
    """(Problem, OptimizeConfig) for the optimiser from a spec and its loaded targets.

    ``OptimizeConfig.options`` holds the spec's optimiser knobs (``optimize:`` keys that are
    ``compiler.optimize.options.Options`` fields) and ``supersample`` (render.supersample); the
    band rules (``printer.process: fdm``), base colour, border pass and tiling keys are its
    typed fields.
    """
    pal = spec.printer.palette
    problem = Problem(
        grid=spec.grid,
        h_min=spec.surface.height_mm[0],
        h_max=spec.surface.height_mm[1],
        views=tuple(targets),
        palette=np.array([hex_to_rgb(c) for c in pal], np.float64) if pal else None,
        repeat=spec.repeat,
        min_feature_mm=spec.printer.min_feature_mm,
        layer_mm=spec.printer.layer_mm,
        viewing=spec.viewing,
    )
    tiling_keys = set(Tiling.KEYS.values())
    options = {k: v for k, v in spec.optimize.options.items() if k not in tiling_keys}
    options["supersample"] = spec.render.supersample
    printer = spec.printer.to_dict()
    cfg = OptimizeConfig(
        seed=spec.optimize.seed, effort=spec.optimize.effort, time_limit_s=spec.optimize.time_limit_s,
        options=options,
        bands=BandRules.from_dict(printer) if spec.printer.fdm else None,
        base_color=hex_to_rgb(spec.base_color),
        # the whole plate's border strip is optimised after the unit when the whole plate's
        # rays fit the same bound as the unit's share (limits.ray_cells)
        border_pass=full_plate_cells(spec) <= spec.limits.ray_cells if spec.repeat else None,
        tiling=Tiling.of_keys(spec.optimize.options),
        # the resolved printer section, as the options record has always shown it
        provenance={"fdm": str(printer)} if spec.printer.fdm else {},
    )
    return Asked(problem, cfg)
