"""The optimiser's options: a typed record made from defaults, the effort budget and the
spec's ``optimize:`` keys (``resolve_options``)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from ..model.effort import EFFORT as LEVELS_BY_NAME
from ..model.problem import OptimizeConfig

#: effort -> its work budget as options: the lead search of the effort table (model/effort.py),
#: the same tiled (every refine step) and untiled (the border pass, the options record)
EFFORT: dict[str, dict[str, Any]] = {name: level.budget() for name, level in LEVELS_BY_NAME.items()}


@dataclass(frozen=True)
class Options:
    """Every knob of ``compiler.optimize.optimize`` (defaults as here, then the effort's budget,
    then the spec's explicit keys).

    Schedule: ``coarse_to_fine`` over grids halving down to ``coarse`` bars; per level
    ``phases`` sharpness phases of ``iters`` solver iterations (``solver``: "lbfgs" or
    "adam" with step ``lr``), the Heaviside ``heaviside`` of width from ``k_start`` to
    ``k_end`` (in units of a bar's offset span w tan(el)) or ending at ``k_mm`` mm; heights
    and colours jointly or alternately (``block_coordinate``); ``color_step``: the exact
    colour step after each phase; ``init``: the initial configuration; ``portfolio``: also a
    direct descent on the final grid.  Rays per pixel side: ``supersample`` (final level),
    ``coarse_supersample``, ``final_supersample`` (the exact losses that choose), and
    ``segment_supersample`` (fitting side segments of ``segment_mm``, schedule.segment_length).
    Then ``anneal`` (``anneal_sweeps`` sweeps under the exact loss), ``palette_phases``,
    ``segments`` with ``segment_aware`` height phases (``segment_phases``), ``dither``.
    ``light_refresh``: the lit terms' sky brightness is recomputed every that many solver
    iterations (None: once per phase; docs/viewing.md measures that this converges);
    ``floor_guard``: rescue searches while a view does not beat its floor (search.py).
    Regularisers ``lam_barrier`` and ``lam_neighbour``; ``coarse_images``: box-average the targets on coarse levels.
    """

    solver: str = "lbfgs"
    heaviside: str = "tanh"
    coarse_to_fine: bool = True
    coarse: int = 8
    block_coordinate: bool = False
    init: str = "flat"
    supersample: int = 2
    coarse_supersample: int = 2
    k_start: float = 0.5
    k_end: float = 0.1
    k_mm: float | None = None
    lam_barrier: float = 0.0
    lam_neighbour: float = 0.0
    color_step: bool = True
    lr: float = 0.02
    segments: bool = True
    segment_mm: float | None = None
    segment_supersample: int = 4
    final_supersample: int = 4
    portfolio: bool = True
    segment_aware: bool = True
    segment_phases: int = 2
    palette_phases: int = 2
    dither: bool = False
    coarse_images: bool = False
    iters: int = 20
    phases: int = 3
    anneal: bool = False
    anneal_sweeps: int = 0
    light_refresh: int | None = None
    floor_guard: bool = True

    def as_dict(self) -> dict[str, Any]:
        """Every option as a flat dict."""
        return asdict(self)


FIELDS = frozenset(f.name for f in fields(Options))


def resolve_options(cfg: OptimizeConfig) -> Options:
    """Defaults < effort budget < explicit options (None means not given).

    Raises ValueError for an effort that is not in the table or an option that is not an
    ``Options`` field (the spec reader checks the user's keys; this is the internal seam, where
    a misspelt option would otherwise vanish).
    """
    if cfg.effort not in EFFORT:
        raise ValueError(f"unknown effort {cfg.effort!r}; expected one of {sorted(EFFORT)}")
    unknown = sorted(set(cfg.options) - FIELDS)
    if unknown:
        raise ValueError(f"unknown optimiser option {unknown[0]!r} (of {unknown}); expected one of "
                         f"{sorted(FIELDS)} (band rules, base colour, border pass and tiling are "
                         f"OptimizeConfig fields)")
    given = {k: v for k, v in cfg.options.items() if v is not None}
    return replace(Options(), **{**EFFORT[cfg.effort], **given})


#: the default options as a dict (documentation and tests)
DEFAULTS: dict[str, Any] = Options().as_dict()
