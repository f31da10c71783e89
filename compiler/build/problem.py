"""A checked spec and its loaded targets -> what the optimiser is asked (Problem, OptimizeConfig)."""

from __future__ import annotations

import numpy as np

from ..model.color import hex_to_rgb
from ..model.problem import OptimizeConfig, Problem
from ..spec.language import Spec, full_plate_cells


def to_problem(spec: Spec, targets: tuple) -> tuple[Problem, OptimizeConfig]:
    """(Problem, OptimizeConfig) for the optimiser from a spec and its loaded targets.

    ``OptimizeConfig.options`` holds the spec's extra ``optimize:`` keys plus
    ``supersample`` (render.supersample), ``base_color`` (sRGB triple) and, with
    ``printer.process: fdm``, ``fdm``: the resolved ``printer:`` section, from which
    ``bands.BandRules.of_spec({"printer": options["fdm"]})`` gives the band rules.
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
    options = dict(spec.optimize.options)
    options["supersample"] = spec.render.supersample
    options["base_color"] = hex_to_rgb(spec.base_color)
    if spec.printer.fdm:
        # the band rules (compiler.fdm.bands.BandRules.of_spec reads this same dict)
        options["fdm"] = spec.printer.to_dict()
    if spec.repeat:
        # the whole plate's border strip is optimised after the unit when the whole plate's
        # rays fit the same bound as the unit's share (limits.ray_cells)
        options["border_pass"] = full_plate_cells(spec) <= spec.limits.ray_cells
    cfg = OptimizeConfig(seed=spec.optimize.seed, effort=spec.optimize.effort,
                         time_limit_s=spec.optimize.time_limit_s, options=options)
    return problem, cfg
