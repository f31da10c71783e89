"""Binary STL: ``<name>.stl`` of the whole mesh and, with a palette, one closed solid per
filament ``<name>-<k>-<rrggbb>.stl`` (k = palette index), for slicers that want separate
files.  Bytes are deterministic (fixed header, float32 little-endian, no timestamps).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

_NAME_RE = re.compile(r"[a-z0-9_-]+")
_HEX_RE = re.compile(r"#?[0-9a-fA-F]{6}")

_STL_DTYPE = np.dtype([("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def stl_bytes(vertices: np.ndarray, faces: np.ndarray, label: str = "parallax") -> bytes:
    """Binary STL of a triangle mesh.

    Parameters
    ----------
    vertices : ndarray of shape (V, 3), float, mm.
    faces : ndarray of shape (F, 3), int, counter-clockwise seen from outside.
    label : ASCII text for the 80-byte header (must not start with "solid").

    Returns
    -------
    bytes, 84 + 50 * F long.
    """
    head = f"binary STL {label}".encode("ascii")[:80].ljust(80, b" ")
    v = np.asarray(vertices, np.float64)[np.asarray(faces, np.int64)]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = n / np.where(norm > 0, norm, 1.0)
    rec = np.zeros(len(v), dtype=_STL_DTYPE)
    rec["normal"] = n
    rec["v"] = v
    return head + np.uint32(len(v)).tobytes() + rec.tobytes()


def read_stl(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of a binary STL: (corners (F, 3, 3) float32 mm, normals (F, 3))."""
    n = int(np.frombuffer(data, "<u4", 1, 80)[0])
    rec = np.frombuffer(data, _STL_DTYPE, n, 84)
    return rec["v"].copy(), rec["normal"].copy()


def filament_stl_name(name: str, index: int, hex_colour: str) -> str:
    """``<name>-<k>-<rrggbb>.stl`` with the name and colour re-validated."""
    if not _NAME_RE.fullmatch(name):
        raise ValueError(f"design name {name!r} does not match [a-z0-9_-]+")
    if not _HEX_RE.fullmatch(hex_colour):
        raise ValueError(f"palette colour {hex_colour!r} is not #rrggbb")
    return f"{name}-{int(index)}-{hex_colour.lstrip('#').lower()}.stl"


def write_stls(ctx: Any) -> list[Path]:
    """Write ``<name>.stl`` and, with a palette, one STL per filament.

    Parameters
    ----------
    ctx : EmitContext (design, out_dir, mesh).

    Returns
    -------
    list of Path written, whole mesh first, then filaments by palette index.
    """
    from ..mesh import split_by_palette

    d = ctx.design
    mesh = ctx.mesh()
    out = Path(ctx.out_dir)
    whole = out / f"{filament_stl_name(d.name, 0, '000000')[: -len('-0-000000.stl')]}.stl"
    whole.write_bytes(stl_bytes(mesh.vertices, mesh.faces, d.name))
    paths = [whole]
    for k, part in split_by_palette(mesh):
        p = out / filament_stl_name(d.name, k, d.palette[k])
        p.write_bytes(stl_bytes(part.vertices, part.faces, f"{d.name} filament {k}"))
        paths.append(p)
    return paths


def emit(ctx: Any) -> list[Path]:
    """Emitter entry point (``EMITTERS["stl"]``): see ``write_stls``."""
    from . import check_size

    check_size(ctx, "stl")
    return write_stls(ctx)
