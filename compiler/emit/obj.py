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
from typing import Any

import numpy as np

_NAME_RE = re.compile(r"[a-z0-9_-]+")
_MTL_RE = re.compile(r"[A-Za-z0-9_]+")


def material_name(index: int, rgb8: np.ndarray, palette_index: int = -1) -> str:
    """Safe material name for a colour (raises ValueError if it would not be)."""
    hexc = "".join(f"{int(x):02x}" for x in rgb8)
    name = f"p{palette_index}_{hexc}" if palette_index >= 0 else f"c{index}_{hexc}"
    if not _MTL_RE.fullmatch(name):
        raise ValueError(f"unsafe material name {name!r}")
    return name


def obj_texts(name: str, mesh: Any) -> tuple[str, str]:
    """(OBJ text, MTL text) of a mesh.

    Parameters
    ----------
    name : design name, [a-z0-9_-]+ (re-validated).
    mesh : compiler.mesh.Mesh, face_colors (F, 3) sRGB and face_palette (F,).
    """
    if not _NAME_RE.fullmatch(name):
        raise ValueError(f"design name {name!r} does not match [a-z0-9_-]+")
    rgb8 = np.clip(np.rint(mesh.face_colors * 255.0), 0, 255).astype(np.int64)
    keys = np.column_stack([rgb8, mesh.face_palette])
    table, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    names = [material_name(k, row[:3], int(row[3])) for k, row in enumerate(table)]
    mtl = [f"# {name}.mtl - Parallax, one material per colour; Kd is sRGB", ""]
    for n, row in zip(names, table, strict=True):
        r, g, b = (f"{x / 255.0:.6f}" for x in row[:3])
        mtl += [f"newmtl {n}", f"Ka {r} {g} {b}", f"Kd {r} {g} {b}", "Ks 0 0 0", "d 1",
                "illum 1", ""]
    obj = [f"# {name}.obj - Parallax heightfield, millimetres, z up, base bottom at z = 0",
           f"mtllib {name}.mtl", f"o {name}"]
    obj += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in np.asarray(mesh.vertices)]
    order = np.argsort(inv, kind="stable")
    faces = np.asarray(mesh.faces, np.int64)[order] + 1
    mats = inv[order]
    starts = np.flatnonzero(np.r_[True, mats[1:] != mats[:-1]])
    ends = np.r_[starts[1:], len(mats)]
    for s, e in zip(starts, ends, strict=True):
        obj.append(f"usemtl {names[mats[s]]}")
        obj += [f"f {a} {b} {c}" for a, b, c in faces[s:e]]
    return "\n".join(obj) + "\n", "\n".join(mtl)


def emit(ctx: Any) -> list[Path]:
    """Emitter entry point (``EMITTERS["obj"]``): writes ``<name>.obj`` and ``<name>.mtl``.

    Returns
    -------
    list of Path, [obj, mtl].
    """
    from . import check_size

    check_size(ctx, "obj")
    d = ctx.design
    obj, mtl = obj_texts(d.name, ctx.mesh())
    out = Path(ctx.out_dir)
    po, pm = out / f"{d.name}.obj", out / f"{d.name}.mtl"
    po.write_text(obj, encoding="ascii", newline="\n")
    pm.write_text(mtl, encoding="ascii", newline="\n")
    return [po, pm]
