"""A banded design's files (``printer.process: fdm``, docs/outputs-fdm.md): one project per
slicer family, each made of the band solids, one per filament in slot order
(``printing.slots``; slot t is extruder t + 1, tool T t):

* ``<name>.3mf``, PrusaSlicer: one object whose volumes are the solids
  (``Slic3r_PE_model.config``) with a colour group (PrusaSlicer ignores it, viewers show
  it) and ``Slic3r_PE.config``: the stock printer profile, layers, nozzles, the filaments'
  colours, types and temperatures and a wipe tower, so it slices as it opens (prusa.py);
* ``<name>-bambu.3mf``, Bambu Studio / OrcaSlicer: one object with one part per solid
  (bambu.py);
* ``<name>-cura.3mf``, Cura: one object per solid on its extruder (cura.py);
* ``<name>-color.3mf``, the whole mesh in full colour (colour groups) for PolyJet and
  viewers;

plus the STLs named by slot (``<name>-<t>-<rrggbb>.stl``) and ``print.md``.
"""

from __future__ import annotations

import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any
from xml.sax.saxutils import quoteattr

import numpy as np

from ...model.outputs import family_files
from .bambu import write_bambu_3mf
from .core import threemf_bytes, write_3mf_stream
from .cura import write_cura_3mf
from .parts import (
    CONTENT_TYPES,
    GROUP_ID,
    MATERIAL_NS,
    MODEL,
    OBJECT_ID,
    RELS,
    check_names,
    colour_table,
    model_head,
    triangle_xml,
    vertex_xml,
    zinfo,
    zip64,
)
from .prusa import PRUSA_CONFIG, PRUSA_PRINT_CONFIG, prusa_model_config, prusa_print_config
from .swaps import PRUSA_SWAPS, Swap, prusa_swaps_xml, single_extruder, swap_plan

if TYPE_CHECKING:
    from ..registry import EmitContext


def slot_parts(ctx: EmitContext, separated: bool = False) -> list[tuple[int, int, Callable[[], Any]]]:
    """(slot index, palette index, () -> chunks) of the band solids, in slot order;
    ``separated``: with the vertex copies apart, for files read by position (STL, Cura:
    ``stl.filament_sources``)."""
    from ...fdm.printing import slot_of
    from ...mesh.stream import part_streams
    from ..stl import filament_sources

    slot = slot_of(ctx.design)
    sources = filament_sources(ctx) if separated else part_streams(ctx)
    return sorted(((slot[k], k, src) for k, src in sources), key=lambda t: t[0])


def _tee(parts: list[tuple[int, int, Callable[[], Any]]],
         sink: Callable[[int | None, Any], None] | None) -> list[tuple[int, int, Callable[[], Any]]]:
    """The same parts, each chunk also handed to ``sink(k, chunk)`` as it is read."""
    if sink is None:
        return parts

    def fed(k: int, src: Callable[[], Any]) -> Any:
        for ch in src():
            sink(k, ch)
            yield ch

    return [(t, k, lambda k=k, src=src: fed(k, src)) for t, k, src in parts]


def write_prusa_3mf(ctx: EmitContext, path: Path, parts: list[tuple[int, int, Any]],
                    sink: Callable[[int | None, Any], None] | None = None,
                    swaps: list[Swap] | None = None) -> list[int]:
    """Write the PrusaSlicer project: one object whose volumes are the band solids in slot
    order, written as 3MF XML by hand (band by band, so any size streams).  ``sink(k,
    chunk)`` gets every chunk (k the palette index) for the STLs.  With ``swaps`` (a
    layer-swap design, swaps.py) every volume is on extruder 1 and the project carries the
    colour changes.  Returns the slots written."""
    d = ctx.design
    check_names(d)
    table = colour_table(d, [k for _, k, _ in parts])
    head = [*model_head({"m": MATERIAL_NS}), f"  <m:colorgroup id=\"{GROUP_ID}\">"]
    head += [f'   <m:color color="#{r:02X}{g:02X}{b:02X}FF"/>' for r, g, b in table.tolist()]
    head += ["  </m:colorgroup>", f'  <object id="{OBJECT_ID}" name={quoteattr(d.name)} '
             f'type="model" pid="{GROUP_ID}" pindex="0">', "   <mesh>", "    <vertices>", ""]
    volumes: list[tuple[int, int, str, int]] = []
    written: list[int] = []
    with zipfile.ZipFile(path, "w") as zf, tempfile.TemporaryFile(dir=ctx.out_dir) as tri:
        zf.writestr(zinfo("[Content_Types].xml"), CONTENT_TYPES)
        with zf.open(zinfo(MODEL), "w", force_zip64=zip64(d)) as fh:
            fh.write("\n".join(head).encode("utf-8"))
            nv = nf = 0
            for t, k, stream in parts:
                f0, v0 = nf, nv
                for ch in stream():
                    if sink is not None:
                        sink(k, ch)
                    fh.write(vertex_xml(ch.vertices))
                    nv += len(ch.vertices)
                    faces = ch.faces + v0
                    tri.write(triangle_xml(faces, np.full(len(faces), t)))
                    nf += len(ch.faces)
                if nf > f0:
                    hexc = d.palette[k].lstrip("#").lower()
                    volumes.append((f0, nf - 1, f"{d.name}-{t}-{hexc}",
                                    1 if swaps is not None else t + 1))
                    written.append(t)
            fh.write(b"    </vertices>\n    <triangles>\n")
            tri.seek(0)
            while block := tri.read(1 << 20):
                fh.write(block)
            fh.write((f"    </triangles>\n   </mesh>\n  </object>\n </resources>\n"
                      f' <build>\n  <item objectid="{OBJECT_ID}"/>\n </build>\n</model>\n'
                      ).encode())
        zf.writestr(zinfo(PRUSA_CONFIG), prusa_model_config(OBJECT_ID, d.name, volumes))
        zf.writestr(zinfo(PRUSA_PRINT_CONFIG),
                    prusa_print_config(d, 1 if swaps is not None else len(parts)))
        if swaps is not None:
            zf.writestr(zinfo(PRUSA_SWAPS), prusa_swaps_xml(swaps))
        zf.writestr(zinfo("_rels/.rels"), RELS)
    return written


def emit_banded(ctx: EmitContext) -> list[Path]:
    """The banded design's files: the PrusaSlicer, Bambu / Orca, Cura and full-colour 3MFs,
    the STLs (unless the stl output writes them), and print.md."""
    from dataclasses import replace

    from ...fdm.printing import slot_of, write_print_md
    from ...mesh.check import check_mesh
    from ...mesh.stream import streaming, whole_chunks
    from ..stl import StlSink, stl_paths, stls_with_3mf

    d = ctx.design
    out = Path(ctx.out_dir)
    if not streaming(ctx):  # streamed parts are checked band by band (mesh.stream)
        from ...mesh.build import split_by_palette

        for _, part in split_by_palette(ctx.mesh()):
            check_mesh(part, pieces=None)
    files = family_files(d.name)  # the one table of output paths
    sink = StlSink(ctx) if stls_with_3mf(ctx) else None
    parts = slot_parts(ctx)
    paths = [out / files["PrusaSlicer"], out / files["Bambu Studio / OrcaSlicer"],
             out / files["Cura"]]
    swaps = None
    if single_extruder(d):
        from ...fdm.bands import BandRules

        swaps = swap_plan(d, (BandRules.of_spec(d.spec) or BandRules()).layer_mm)
    write_prusa_3mf(ctx, paths[0], parts, swaps=swaps)
    write_bambu_3mf(ctx, paths[1], parts, swaps=swaps)
    # Cura hands CuraEngine positions, which it merges within 0.03 mm: copies kept apart
    write_cura_3mf(ctx, paths[2], _tee(slot_parts(ctx, separated=True), sink))
    colour = out / files["full colour (PolyJet, viewers)"]
    plain = replace(d, palette=None, palette_index=None)
    if streaming(ctx):
        write_3mf_stream(replace(ctx, design=plain), colour)
    else:
        colour.write_bytes(threemf_bytes(plain, ctx.mesh()))
    paths.append(colour)
    if sink is not None:
        for ch in whole_chunks(ctx):
            sink(None, ch)
        paths += sink.close()
    _, by_k = stl_paths(ctx)
    for k, t in slot_of(d).items():
        if k in by_k:
            files[f"slot:{t}"] = f"`{by_k[k].name}`"
    md = write_print_md(d, out, files)
    return paths + ([md] if md is not None else [])
