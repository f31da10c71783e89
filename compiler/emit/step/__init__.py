"""STEP output, ``<name>.step``: coloured named solids (one ``bar_<r>_<c>`` box per bar, side
faces split where segments colour them) written as text from per-box templates (``text``,
the default: 10 to 40 times faster, no OCCT needed) or by OCCT's XCAF (``xcaf``); both files
read back into the same solids, names, colours, faces and volumes (tests/test_emit_step.py).
A capped design (``Design.caps``, issue 22) is one closed solid of coloured planar faces from
its capped mesh (``capped``, either writer)."""

from __future__ import annotations

from pathlib import Path

from ...model.design import Design
from ..registry import EmitContext
from .common import DEFAULT_MAX_SOLIDS, solid_count


def emit(ctx: EmitContext) -> list[Path]:
    """Write ``<name>.step`` into ``ctx.out_dir``, or skip a design that is too large.

    Parameters
    ----------
    ctx : EmitContext, uses ``design``, ``out_dir``, ``options.step_max_solids``
        (int, default `DEFAULT_MAX_SOLIDS` when None) and ``options.step_writer`` (``"text"``,
        the default: `write_step_text`, the entities OCCT would write, written from templates,
        10 to 40 times faster; ``"xcaf"``: OCCT's STEPCAFControl_Writer).

    Returns
    -------
    list of Path, the one file written.

    Raises
    ------
    compiler.emit.Skipped
        When the design needs more solids than ``step_max_solids``.
    """
    design: Design = ctx.design
    limit = int(DEFAULT_MAX_SOLIDS if ctx.options.step_max_solids is None else ctx.options.step_max_solids)
    writer = ctx.options.step_writer
    if writer not in ("xcaf", "text"):
        raise ValueError(f"step_writer must be 'xcaf' or 'text', got {writer!r}")
    n = solid_count(design)
    if n > limit:
        from ..registry import Skipped

        ny, nx = design.grid.shape
        raise Skipped(
            "step",
            f"{nx} x {ny} bars need {n} solids, more than the STEP limit of {limit} "
            f"(about 110 KB of memory and 7 KB of file per solid); use fewer bars or leave "
            f"step out of outputs",
        )
    path = Path(ctx.out_dir) / f"{design.name}.step"
    if design.caps is not None:
        from .capped import write_step_capped

        return [write_step_capped(design, path)]
    if writer == "text":
        from .text import write_step_text

        return [write_step_text(design, path)]
    from .xcaf import write_step

    return [write_step(design, path)]
