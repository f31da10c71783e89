"""OpenSCAD emitter: ``<name>.scad`` from ``templates/model.scad.tmpl``.

Every geometry decision is made here; the template only lays out numbers and lists.
The model is parametric (Customizer: bar width, base thickness, height scale, part).  Its
preview (F5, PNG) draws one ``cube`` per bar inside a ``color()``, with no enclosing
``union()``, so OpenCSG previews a 128 x 128 design in seconds on OpenSCAD 2021.01.  Its
render (F6, ``openscad -o x.stl``) draws each part as one ``polyhedron``: the closed,
outward 2-manifold of Parallax's own mesher (``compiler.mesh``: the whole plate, the bars,
or filament K's solid), with points in bar widths and designed millimetres that the
template maps through the Customizer's parameters.  A union of cubes made OpenSCAD run a
CGAL boolean (93 s for 32 x 32 bars) and warn that the result "may not be a valid
2-manifold" (the checkerboard corners); one polyhedron needs no boolean at all
(``bench/bench_scad.py``).  Above ``SOLID_BARS`` bars (option ``scad_solid_bars``) the
meshes are left out and the render falls back to the cubes.

Side segments (``Design.segments``) cannot colour part of a cube face in OpenSCAD, so a
bar that has segments is split into boxes that tile it exactly: per height interval a
core in the bar colour and a thin skin (``scad_skin`` of the bar width, default 0.05)
behind each side face whose colour differs.  Volume and outline are exact; the only
colour error is a strip of width ``skin * w`` at the edges of the bar top.

A capped design (``Design.caps``, issue 22) is drawn from its capped mesh
(mesh.shaped.design_mesh): the render is that one polyhedron, the preview the same triangles
grouped by face colour (``CAP_PREVIEW``); parts are all and base, and bar_width,
base_thickness and height_scale map its points as they map the bars' (Z is affine above the
anchor plane, so cap faces stay planar).  Bars designs' files are unchanged.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..model.design import Design, Segment
from ..model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY
from ..model.names import HEX_RE, NAME_RE
from .registry import EmitContext

#: part codes understood by the template (palette filaments are 0..P-1)
PART_ALL, PART_BASE, PART_BARS = -1, -2, -3

_TEMPLATE = Path(__file__).resolve().parents[2] / "templates" / "model.scad.tmpl"
#: largest design (bars) whose render meshes are written into the .scad
SOLID_BARS = 128 * 128


def fmt(x: float, nd: int = 4) -> str:
    """Fixed-point number text for OpenSCAD: ``nd`` decimals, trailing zeros removed.

    Parameters
    ----------
    x : float, finite.
    nd : int, decimals kept.

    Returns
    -------
    str, e.g. ``fmt(0.5) == "0.5"``, ``fmt(2.0) == "2"``, never ``"-0"``.
    """
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"non-finite number {x!r} cannot be written to OpenSCAD")
    s = f"{x:.{nd}f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _vec(v: Any, nd: int = 4) -> str:
    return "[" + ", ".join(fmt(x, nd) for x in v) + "]"


def _ivec(v: Any) -> str:
    return "[" + ", ".join(str(int(x)) for x in v) + "]"


def _check_name(name: str) -> str:
    if not isinstance(name, str) or not NAME_RE.fullmatch(name):
        raise ValueError(f"design name {name!r} must match [a-z0-9_-]+ to be written to OpenSCAD")
    return name


class _ColorTable:
    """Deduplicated (sRGB rounded to 4 decimals, palette index) entries."""

    def __init__(self) -> None:
        self.index: dict[tuple[str, int], int] = {}
        self.rows: list[str] = []
        self.parts: list[int] = []

    def add(self, rgb: Any, part: int) -> int:
        text = _vec(np.clip(np.asarray(rgb, dtype=np.float64), 0.0, 1.0))
        key = (text, int(part))
        k = self.index.get(key)
        if k is None:
            k = self.index[key] = len(self.rows)
            self.rows.append(text)
            self.parts.append(int(part))
        return k


def bar_pieces(
    h: float, bar_k: int, segs: list[tuple[Segment, int]], skin: float
) -> list[tuple[float, float, float, float, float, float, int]]:
    """Split one bar with side segments into boxes that tile it exactly.

    Parameters
    ----------
    h : float, bar height in mm above the base top.
    bar_k : int, colour-table index of the bar colour (top and uncovered sides).
    segs : list of (Segment, colour-table index), this bar's segments; a later segment
        wins where two on the same face overlap.
    skin : float in (0, 0.5), skin thickness as a fraction of the bar width.

    Returns
    -------
    list of (u0, v0, u1, v1, z0, z1, k): u, v in bar widths from the bar's low (x, y)
    corner, z in mm above the base top, k a colour-table index.  Their union is the bar
    box [0, 1] x [0, 1] x [0, h] and their interiors are disjoint.
    """
    cuts = {0.0, float(h)}
    for s, _ in segs:
        for z in (s.z0, s.z1):
            cuts.add(min(max(float(z), 0.0), float(h)))
    zs = sorted(cuts)
    slabs: list[tuple[float, float, dict[int, int]]] = []
    for za, zb in itertools.pairwise(zs):
        if zb - za <= 1e-9:
            continue
        zm = 0.5 * (za + zb)
        faces: dict[int, int] = {}
        for s, k in segs:
            if s.z0 <= zm <= s.z1 and k != bar_k:
                faces[s.face] = k
            elif s.z0 <= zm <= s.z1:
                faces.pop(s.face, None)
        # merge with the slab below when every face has the same colour
        if slabs and slabs[-1][2] == faces:
            slabs[-1] = (slabs[-1][0], zb, faces)
        else:
            slabs.append((za, zb, faces))
    out = []
    t = float(skin)
    for za, zb, faces in slabs:
        u0 = t if FACE_NX in faces else 0.0
        u1 = 1.0 - t if FACE_PX in faces else 1.0
        v0 = t if FACE_NY in faces else 0.0
        v1 = 1.0 - t if FACE_PY in faces else 1.0
        if FACE_NX in faces:
            out.append((0.0, 0.0, t, 1.0, za, zb, faces[FACE_NX]))
        if FACE_PX in faces:
            out.append((1.0 - t, 0.0, 1.0, 1.0, za, zb, faces[FACE_PX]))
        if FACE_NY in faces:
            out.append((u0, 0.0, u1, t, za, zb, faces[FACE_NY]))
        if FACE_PY in faces:
            out.append((u0, 1.0 - t, u1, 1.0, za, zb, faces[FACE_PY]))
        out.append((u0, v0, u1, v1, za, zb, bar_k))
    return out


def _part_choices(palette: tuple[str, ...] | None) -> str:
    items = [f"{PART_ALL}:all", f"{PART_BASE}:base", f"{PART_BARS}:bars"]
    for k, hexcol in enumerate(palette or ()):
        if not isinstance(hexcol, str) or not HEX_RE.fullmatch(hexcol):
            raise ValueError(f"palette[{k}] = {hexcol!r} is not a #rrggbb colour")
        items.append(f"{k}:filament_{k}_{hexcol[1:].lower()}")
    return ", ".join(items)


def scad_context(design: Design, skin: float = 0.05, mesh: Any = None,
                 solid_bars: int = SOLID_BARS) -> dict[str, Any]:
    """Numbers and lists the template needs (all geometry decided here).

    Parameters
    ----------
    design : Design, in the geometry.md frame.
    skin : float in (0, 0.5), thickness of segment skins as a fraction of the bar width.
    mesh : the build's Mesh of the design, a callable returning it (``EmitContext.mesh``),
        or None (then meshed here).
    solid_bars : int, the render's polyhedra (``scad_solids``) are written up to this many
        bars; above it the render draws the preview's cubes.

    Returns
    -------
    dict of template variables; strings are pre-formatted numbers, validated names, or
    ``filament_K_rrggbb`` labels.
    """
    if not 0.0 < skin < 0.5:
        raise ValueError(f"scad_skin must be in (0, 0.5), got {skin}")
    name = _check_name(design.name)
    part_choices = _part_choices(design.palette)  # validates every palette entry
    g = design.grid
    ny, nx = g.shape
    heights = np.asarray(design.heights, dtype=np.float64)
    colors = np.asarray(design.colors, dtype=np.float64)
    assert heights.shape == (ny, nx), f"heights {heights.shape}, expected {(ny, nx)}"
    assert colors.shape == (ny, nx, 3), f"colors {colors.shape}"
    pidx = design.palette_index
    n_pal = len(design.palette) if design.palette is not None else 0
    table = _ColorTable()
    kinds = np.zeros((ny, nx), dtype=np.int64)
    for r in range(ny):
        for c in range(nx):
            part = int(pidx[r, c]) if pidx is not None else -1
            kinds[r, c] = table.add(colors[r, c], part if 0 <= part < n_pal else -1)

    if design.caps is not None:
        return _capped_context(design, name, table, heights, mesh)
    if design.bands is not None and design.palette:
        pieces = _band_pieces(design, table)
        kinds[:, :] = -1
        out = _context(design, name, part_choices, table, heights, kinds, pieces)
        return _with_solids(out, design, mesh, solid_bars)
    by_bar: dict[tuple[int, int], list[tuple[Segment, int]]] = {}
    for s in design.segments:
        assert 0 <= s.r < ny and 0 <= s.c < nx, f"segment bar {(s.r, s.c)} outside {(ny, nx)}"
        assert s.face in (FACE_PX, FACE_NX, FACE_PY, FACE_NY), f"segment face {s.face}"
        part = int(s.palette_index) if 0 <= int(s.palette_index) < n_pal else -1
        by_bar.setdefault((s.r, s.c), []).append((s, table.add(s.color, part)))
    pieces = []
    for (r, c) in sorted(by_bar):
        for u0, v0, u1, v1, z0, z1, k in bar_pieces(heights[r, c], int(kinds[r, c]),
                                                     by_bar[(r, c)], skin):
            nums = ", ".join(fmt(x) for x in (u0, v0, u1, v1, z0, z1))
            pieces.append(f"[{r}, {c}, {nums}, {k}]")
        kinds[r, c] = -1
    out = _context(design, name, part_choices, table, heights, kinds, pieces)
    return _with_solids(out, design, mesh, solid_bars)


def _with_solids(out: dict[str, Any], design: Design, mesh: Any, solid_bars: int) -> dict[str, Any]:
    small = design.grid.nx * design.grid.ny <= solid_bars
    if small and callable(mesh):
        mesh = mesh()  # the build's cached mesh (EmitContext.mesh)
    out["solids"] = scad_solids(design, mesh) if small else []
    out["solid_bars"] = int(solid_bars)
    return out


def _capped_context(design: Design, name: str, table: _ColorTable, heights: np.ndarray,
                    mesh: Any) -> dict[str, Any]:
    """A capped design (``Design.caps``, issue 22): the render draws the capped mesh
    (mesh.shaped.design_mesh: walls, cap faces and base) as one polyhedron, the preview draws
    the same triangles grouped by face colour; part -1 (all) and -2 (the base plate)."""
    from ..mesh.shaped import design_mesh

    if callable(mesh):
        mesh = mesh()
    if mesh is None or mesh.design is not design:
        mesh = design_mesh(design)
    table.rows, table.parts, table.index = [], [], {}
    ids = np.array([table.add(rgb, -1) for rgb in np.asarray(mesh.face_colors, np.float64)], np.int64)
    kinds = np.full(design.grid.shape, -1, np.int64)
    part_choices = f"{PART_ALL}:all, {PART_BASE}:base"
    out = _context(design, name, part_choices, table, heights, kinds, [])
    points, faces = _solid_rows(mesh.vertices, mesh.faces, design.grid.w)
    out["solids"] = [{"part": PART_ALL, "points": points, "faces": faces}]
    out["solid_bars"] = int(design.grid.nx * design.grid.ny)
    groups = []
    for k in range(len(table.rows)):
        fcs = [f"[{a}, {b}, {c}]" for c, b, a in np.asarray(mesh.faces, np.int64)[ids == k].tolist()]
        groups.append(f"[{k}, [" + ", ".join(fcs) + "]]")
    out["main"] = (
        f"// Capped design (surface.shape: {design.caps.shape}): CAP_PREVIEW lists the triangles of\n"
        "// SOLIDS[0] by colour-table entry, [k, faces]; preview draws them, render the polyhedron.\n"
        "CAP_PREVIEW = [\n" + "".join(f"  {g}{',' if i + 1 < len(groups) else ''}\n"
                                      for i, g in enumerate(groups)) + "];\n\n"
        "module cap_preview() {\n"
        "  pts = [for (p = SOLIDS[0][1]) [p[0] * bar_width, p[1] * bar_width, Z(p[2])]];\n"
        "  for (g = CAP_PREVIEW) color(COLORS[g[0]]) polyhedron(points = pts, faces = g[1]);\n"
        "}\n\n"
        "if (part == -2) base();\n"
        "else if ($preview) cap_preview();\n"
        "else solid(SOLIDS[0]);")
    return out


def _band_pieces(design: Design, table: _ColorTable) -> list[str]:
    """A banded design's bars as their bands: one box per band, the whole bar width, in
    the band's filament (``part`` K then exports exactly filament K's band solid)."""
    from ..model.color import hex_to_rgb

    b = design.bands
    nx = design.grid.nx
    bottom, top = b.bottom.tolist(), b.top.tolist()
    pieces = []
    for i, (bar, k) in enumerate(zip(b.bar.tolist(), b.index.tolist(), strict=True)):
        r, c = divmod(bar, nx)
        kk = table.add(hex_to_rgb(design.palette[k]), k)
        pieces.append(f"[{r}, {c}, 0, 0, 1, 1, {fmt(bottom[i])}, {fmt(top[i])}, {kk}]")
    return pieces


def _solid_rows(vertices: np.ndarray, faces: np.ndarray, w: float) -> tuple[list[str], list[str]]:
    """A mesh as template rows: points ``[u, v, z]`` (u, v in bar widths, z in mm) and
    faces reversed to OpenSCAD's clockwise-from-outside order, 8 entries a row."""
    pts = [f"[{fmt(x / w)}, {fmt(y / w)}, {fmt(z)}]" for x, y, z in np.asarray(vertices).tolist()]
    fcs = [f"[{a}, {b}, {c}]" for c, b, a in np.asarray(faces, np.int64).tolist()]
    return ([", ".join(pts[i:i + 8]) for i in range(0, len(pts), 8)],
            [", ".join(fcs[i:i + 8]) for i in range(0, len(fcs), 8)])


def scad_solids(design: Design, mesh: Any = None) -> list[dict[str, Any]]:
    """The render's polyhedra: the whole plate (part -1), the bars without the base (part
    -3) and every filament's closed solid (part K, ``mesh.split_by_palette``), each a
    closed outward 2-manifold from Parallax's mesher.

    Parameters
    ----------
    design : Design.
    mesh : Mesh of ``build_mesh(design)`` when the build has one (its split is cached).

    Returns
    -------
    list of {"part": int, "points": rows of [u, v, z], "faces": rows of [i, j, k]}.
    """
    from ..mesh import build_mesh, split_by_palette
    from ..mesh.build import iter_field_chunks
    from ..mesh.heightfield import Field

    g = design.grid
    whole = mesh if mesh is not None and mesh.design is design else build_mesh(design)
    zero = np.zeros(g.shape, np.int64)
    bars = Field(w=g.w, size_y=g.size_y, base=0.0, tops=np.asarray(design.heights, np.float64),
                 top_key=zero, bottom_key=zero, base_key=0, segs={}, colors=np.zeros((1, 3)),
                 palette=np.array([-1], np.int64))
    chunks = list(iter_field_chunks(bars, g.base))
    meshes = [(PART_ALL, whole.vertices, whole.faces)]
    if chunks:
        meshes.append((PART_BARS, np.vstack([c.vertices for c in chunks]),
                       np.vstack([c.faces for c in chunks])))
    meshes += [(k, m.vertices, m.faces) for k, m in split_by_palette(whole)]
    out = []
    for part, v, f in meshes:
        points, faces = _solid_rows(v, f, g.w)
        out.append({"part": part, "points": points, "faces": faces})
    return out


def _context(design: Design, name: str, part_choices: str, table: _ColorTable,
             heights: np.ndarray, kinds: np.ndarray, pieces: list[str]) -> dict[str, Any]:
    g = design.grid
    ny, nx = g.shape
    base_rgb = np.asarray(design.base_color, dtype=np.float64)
    base_part = PART_BASE
    for k, hexcol in enumerate(design.palette or ()):
        rgb = np.array([int(hexcol[i:i + 2], 16) for i in (1, 3, 5)]) / 255.0
        if np.all(np.abs(rgb - base_rgb) <= 0.5 / 255.0):
            base_part = k
            break
    from .. import __version__

    return {
        "name": name,
        "version": __version__,
        "nx": nx,
        "ny": ny,
        "size_x": fmt(g.size_x),
        "size_y": fmt(g.size_y),
        "bar_width": fmt(g.w, 6),
        "base": fmt(g.base),
        "part_choices": part_choices,
        "base_part": base_part,
        "base_color": _vec(base_rgb),
        "colors": table.rows,
        "color_part": _ivec(table.parts),
        "heights": [_vec(row) for row in heights],
        "kinds": [_ivec(row) for row in kinds],
        "pieces": pieces,
        "main": "if ($preview || len(SOLIDS) == 0 || part == -2) cubes();\n"
                "else for (s = SOLIDS) if (s[0] == part) solid(s);",
    }


def render_scad(design: Design, skin: float = 0.05, mesh: Any = None,
                solid_bars: int = SOLID_BARS) -> str:
    """The ``.scad`` text of a design (deterministic: same design, same bytes).

    Parameters
    ----------
    design : Design.
    skin, mesh, solid_bars : see `scad_context`.

    Returns
    -------
    str, OpenSCAD source ending in a newline.
    """
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(_TEMPLATE.parent)),
        undefined=jinja2.StrictUndefined,
        autoescape=False,
        keep_trailing_newline=True,
        trim_blocks=False,
    )
    return env.get_template(_TEMPLATE.name).render(**scad_context(design, skin, mesh, solid_bars))


def emit(ctx: EmitContext) -> list[Path]:
    """Write ``<name>.scad`` into ``ctx.out_dir``.

    Parameters
    ----------
    ctx : EmitContext, uses ``design``, ``out_dir``, ``mesh`` (None: meshed here),
        ``options.scad_skin`` (float, default 0.05) and ``options.scad_solid_bars``
        (int, default ``SOLID_BARS`` when None).

    Returns
    -------
    list of Path, the one file written.
    """
    design: Design = ctx.design
    skin = float(ctx.options.scad_skin)
    solid_bars = int(SOLID_BARS if ctx.options.scad_solid_bars is None else ctx.options.scad_solid_bars)
    path = Path(ctx.out_dir) / f"{_check_name(design.name)}.scad"
    text = render_scad(design, skin, getattr(ctx, "mesh", None), solid_bars)
    path.write_bytes(text.encode("ascii"))
    return [path]
