"""STEP of a capped design (``Design.caps``, issue 22): one closed solid of planar faces.

The capped mesh (mesh.capped.capped_mesh, the mesh every other output draws) is grouped into
its faces: the triangles of one cell's face (a cap face, a wall, or the base's bottom and
outer walls) that share a colour and a plane.  A group whose boundary is one simple loop is
one ADVANCED_FACE on a PLANE bounded by that loop (collinear points kept, so neighbouring
faces share their edges); any other group (a wall cut in two by a crossing profile) is
written triangle by triangle.  Every face carries its colour (OVER_RIDING_STYLED_ITEM over
the solid's base colour), in the same AP214 layout as the bars' text writer (``text``):
one product, one MANIFOLD_SOLID_BREP named ``capped``, millimetres.  Both ``step_writer``
values write this file for a capped design (the OCCT writer draws boxes only).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ...model.design import Design
from ...model.names import NAME_RE
from .text import Text, header, presentation, real, wrap


def _loop(tris: np.ndarray) -> list[int] | None:
    """The boundary of oriented triangles (T, 3) as one vertex loop in their orientation, or
    None when it is not one simple loop."""
    directed = {(int(a), int(b)) for t in tris.tolist() for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))}
    nxt: dict[int, int] = {}
    for a, b in sorted(directed):
        if (b, a) in directed:
            continue
        if a in nxt:
            return None
        nxt[a] = b
    if not nxt:
        return None
    start = min(nxt)
    out = [start]
    while True:
        v = nxt[out[-1]]
        if v == start:
            break
        if v not in nxt or len(out) > len(nxt):
            return None
        out.append(v)
    return out if len(out) == len(nxt) else None


def _faces(mesh: Any, cell: np.ndarray, face: np.ndarray) -> list[tuple[list[int], np.ndarray, np.ndarray]]:
    """(vertex loop, unit outward normal, sRGB) of every planar face, in a fixed order."""
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64)
    rgb = np.asarray(mesh.face_colors, np.float64)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    groups: dict[tuple, list[int]] = {}
    for i in range(len(f)):
        key = (int(cell[i]), int(face[i]), *np.round(rgb[i], 6).tolist(), *np.round(n[i], 6).tolist())
        groups.setdefault(key, []).append(i)
    out = []
    for idx in groups.values():
        loop = _loop(f[idx])
        if loop is not None:
            out.append((loop, n[idx[0]], rgb[idx[0]]))
        else:
            out += [(f[i].tolist(), n[i], rgb[i]) for i in idx]
    return out


def _solid(t: Text, name: str, verts: np.ndarray, faces: list) -> tuple[int, list[tuple[int, Any]]]:
    """MANIFOLD_SOLID_BREP of ``faces`` over ``verts``; (solid id, [(face id, colour)])."""
    vid: dict[int, int] = {}
    edges: dict[tuple[int, int], int] = {}

    def vertex(i: int) -> int:
        if i not in vid:
            vid[i] = t.add(f"VERTEX_POINT('',#{t.point(tuple(verts[i]))})")
        return vid[i]

    def unit(a: int, b: int) -> tuple[tuple[float, ...], float]:
        vec = verts[b] - verts[a]
        length = float(math.sqrt(float(vec @ vec)))
        return tuple((vec / length).tolist()), length

    def oriented_edge(a: int, b: int) -> int:
        key = (min(a, b), max(a, b))
        e = edges.get(key)
        if e is None:
            direction, length = unit(*key)
            vec = t.add(f"VECTOR('',#{t.direction(direction)},{real(length)})")
            line = t.add(f"LINE('',#{t.point(tuple(verts[key[0]]))},#{vec})")
            e = edges[key] = t.add(f"EDGE_CURVE('',#{vertex(key[0])},#{vertex(key[1])},#{line},.T.)")
        return t.add(f"ORIENTED_EDGE('',*,*,#{e},{'.T.' if a < b else '.F.'})")

    out = []
    for loop, normal, rgb in faces:
        oes = [oriented_edge(a, b) for a, b in zip(loop, loop[1:] + loop[:1], strict=True)]
        edge_loop = t.add(f"EDGE_LOOP('',({wrap(oes)}))")
        bound = t.add(f"FACE_BOUND('',#{edge_loop},.T.)")
        axis = t.add(f"AXIS2_PLACEMENT_3D('',#{t.point(tuple(verts[loop[0]]))},"
                     f"#{t.direction(tuple(normal.tolist()))},#{t.direction(unit(loop[0], loop[1])[0])})")
        plane = t.add(f"PLANE('',#{axis})")
        out.append((t.add(f"ADVANCED_FACE('',(#{bound}),#{plane},.T.)"), rgb))
    shell = t.add(f"CLOSED_SHELL('',({wrap([fid for fid, _ in out])}))")
    return t.add(f"MANIFOLD_SOLID_BREP('{name}',#{shell})"), out


def write_step_capped(design: Design, path: Path) -> Path:
    """Write the capped design's STEP (module docstring) to ``path``; returns ``path``."""
    from ...mesh.capped import capped_mesh
    from ...model.surface import surface_of

    if not NAME_RE.fullmatch(design.name):
        raise ValueError(f"design name {design.name!r} must match [a-z0-9_-]+")
    mesh, cell, face = capped_mesh(surface_of(design))
    verts = np.asarray(mesh.vertices, np.float64)
    if not np.all(np.isfinite(verts)):
        raise ValueError("non-finite heights cannot be written to STEP")
    t = Text(15)
    sid, faces = _solid(t, "capped", verts, _faces(mesh, cell, face))
    ctx = presentation(t, [(sid, design.base_color)], [(fid, 0, rgb) for fid, rgb in faces])
    t.lines += ["ENDSEC;", "END-ISO-10303-21;"]
    tmp = Path(path).with_name(f".{Path(path).name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding="ascii", newline="\n") as fh:
            fh.write("\n".join(header(design, [sid], ctx)) + "\n")
            t.flush(fh)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return Path(path)
