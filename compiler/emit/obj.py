"""OBJ + MTL emitter: ``<name>.obj`` and ``<name>.mtl``, one material per distinct colour.

The format the paper fed to its PolyJet printer's software.  Geometry is the closed mesh
of compiler.mesh.build_mesh (millimetres, geometry.md frame); triangles are grouped by
material.  Material names are generated (``c<k>_<rrggbb>``, or ``p<index>_<rrggbb>`` for a
palette filament) and validated against ``[A-Za-z0-9_]+``, so no user text reaches the
files except the validated design name.  ``Kd`` is the sRGB colour (8-bit exact values
written as ``k/255`` with 6 decimals).  Output is deterministic.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..model.color import rgb8
from ..model.names import NAME_RE
from .registry import EmitContext

_MTL_RE = re.compile(r"[A-Za-z0-9_]+")


def material_name(index: int, color8: np.ndarray, palette_index: int = -1) -> str:
    """Safe material name for a colour (raises ValueError if it would not be)."""
    hexc = "".join(f"{int(x):02x}" for x in color8)
    name = f"p{palette_index}_{hexc}" if palette_index >= 0 else f"c{index}_{hexc}"
    if not _MTL_RE.fullmatch(name):
        raise ValueError(f"unsafe material name {name!r}")
    return name


def _material_table(ctx: EmitContext) -> np.ndarray:
    """Distinct (r, g, b, palette index) rows of the faces (sorted), int64 (K, 4)."""
    from ..mesh.build import design_field
    from ..mesh.stream import streaming

    if streaming(ctx):
        f = design_field(ctx.design)
        cols, pal = f.colors, f.palette
    else:
        m = ctx.mesh()
        cols, pal = m.face_colors, m.face_palette
    return np.unique(np.column_stack([rgb8(cols).astype(np.int64), np.asarray(pal, np.int64)]), axis=0)


def write_obj(ctx: EmitContext, obj_path: Path, mtl_path: Path) -> None:
    """Write ``<name>.obj`` and ``<name>.mtl`` from the context's mesh stream.

    Vertices of each chunk come before the faces that use them (OBJ allows that); within a
    chunk the faces are grouped by material, so a whole (small) mesh has one ``usemtl``
    group per material and a streamed one a group per material and band.
    """
    from ..mesh.stream import whole_chunks

    name = ctx.design.name
    if not NAME_RE.fullmatch(name):
        raise ValueError(f"design name {name!r} does not match [a-z0-9_-]+")
    table = _material_table(ctx)
    names = [material_name(k, row[:3], int(row[3])) for k, row in enumerate(table)]
    code = table @ np.array([1 << 26, 1 << 18, 1 << 10, 1]) + 1  # palette index >= -1
    mtl = [f"# {name}.mtl - Parallax, one material per colour; Kd is sRGB", ""]
    for n, row in zip(names, table, strict=True):
        r, g, b = (f"{x / 255.0:.6f}" for x in row[:3])
        mtl += [f"newmtl {n}", f"Ka {r} {g} {b}", f"Kd {r} {g} {b}", "Ks 0 0 0", "d 1",
                "illum 1", ""]
    v_fmt, f_fmt = "v %.6f %.6f %.6f\n", "f %d %d %d\n"
    with open(obj_path, "w", encoding="ascii", newline="\n") as fh:
        fh.write(f"# {name}.obj - Parallax heightfield, millimetres, z up, base bottom at "
                 f"z = 0\nmtllib {name}.mtl\no {name}\n")
        for ch in whole_chunks(ctx):
            fh.write("".join([v_fmt % tuple(v)
                              for v in np.asarray(ch.vertices, np.float64).tolist()]))
            keys = np.column_stack([rgb8(ch.colors).astype(np.int64), np.asarray(ch.palette, np.int64)])
            inv = np.searchsorted(code, keys @ np.array([1 << 26, 1 << 18, 1 << 10, 1]) + 1)
            order = np.argsort(inv, kind="stable")
            faces = np.asarray(ch.faces, np.int64)[order] + 1
            mats = inv[order]
            starts = np.flatnonzero(np.r_[True, mats[1:] != mats[:-1]]) if len(mats) else []
            ends = np.r_[starts[1:], len(mats)] if len(mats) else []
            for s0, e0 in zip(starts, ends, strict=True):
                fh.write(f"usemtl {names[mats[s0]]}\n")
                fh.write("".join([f_fmt % tuple(f) for f in faces[s0:e0].tolist()]))
    mtl_path.write_text("\n".join(mtl), encoding="ascii", newline="\n")


def emit(ctx: EmitContext) -> list[Path]:
    """Emitter entry point (``EMITTERS["obj"]``): writes ``<name>.obj`` and ``<name>.mtl``.

    Returns
    -------
    list of Path, [obj, mtl].
    """
    from .registry import check_size

    check_size(ctx, "obj")
    d = ctx.design
    out = Path(ctx.out_dir)
    po, pm = out / f"{d.name}.obj", out / f"{d.name}.mtl"
    write_obj(ctx, po, pm)
    return [po, pm]
