"""3MF emitter (``EMITTERS["3mf"]``): ``<name>.3mf`` plus the STLs (stl.write_stls).

core: the lib3mf and streamed writers of one object (full colour, or the filament solids
with PrusaSlicer's volumes); parts: the hand-written 3MF pieces; banded: a banded design's
projects, one per slicer family: prusa (PrusaSlicer, with the stock printer profile of
prusa_profile), bambu (Bambu Studio / OrcaSlicer), cura (Cura), and the full-colour one.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from .bambu import BAMBU_CONFIG, BAMBU_PROJECT
from .banded import emit_banded
from .core import rezip, threemf_bytes, write_3mf_stream
from .cura import CURA_NS
from .prusa import PRUSA_CONFIG, PRUSA_PRINT_CONFIG

if TYPE_CHECKING:
    from ..registry import EmitContext

__all__ = ["BAMBU_CONFIG", "BAMBU_PROJECT", "CURA_NS", "PRUSA_CONFIG", "PRUSA_PRINT_CONFIG",
           "emit", "emit_banded", "rezip", "threemf_bytes", "write_3mf_stream"]


def emit(ctx: EmitContext) -> list[Path]:
    """Emitter entry point (``EMITTERS["3mf"]``).

    Parameters
    ----------
    ctx : EmitContext (design, out_dir, mesh, options).  ``options.threemf_stl`` (bool)
        also writes the STL files of stl.write_stls; default True unless "stl" is among
        ``design.spec["outputs"]`` (then the stl emitter writes them).

    Returns
    -------
    list of Path: ``<name>.3mf``, then the STLs (a banded design: its projects, the STLs
    and print.md, banded.emit_banded).
    """
    from ...mesh.stream import streaming, whole_chunks
    from ...model.outputs import format_files
    from ..registry import check_size
    from ..stl import StlSink, stls_with_3mf, write_stls

    check_size(ctx, "3mf")
    d = ctx.design
    if d.bands is not None and d.palette:
        return emit_banded(ctx)
    path = Path(ctx.out_dir) / format_files(d.name, "3mf")[0]
    # with "stl" among the spec's outputs, EMITTERS["stl"] writes them (once)
    stls = stls_with_3mf(ctx)
    if ctx.options.threemf_writer == "stream" or streaming(ctx):
        # one pass over the mesh writes the 3MF and the STLs of the same chunks
        sink = StlSink(ctx) if stls else None
        write_3mf_stream(ctx, path, sink)
        if sink is None:
            return [path]
        if d.palette:  # the 3MF holds the filament solids; the whole-mesh STL needs a pass
            for ch in whole_chunks(ctx):
                sink(None, ch)
        return [path, *sink.close()]
    path.write_bytes(threemf_bytes(d, ctx.mesh()))
    return [path, *write_stls(ctx)] if stls else [path]
