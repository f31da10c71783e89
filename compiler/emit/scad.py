"""OpenSCAD emitter: ``<name>.scad`` from ``templates/model.scad.tmpl``.

Every geometry decision is made here; the template only lays out numbers and lists.
The model is parametric (Customizer: bar width, base thickness, height scale, part) and
draws one ``cube`` per bar inside a ``color()``, with no enclosing ``union()``, so
OpenCSG previews a 128 x 128 design in seconds on OpenSCAD 2021.01 and the Manifold
backend of newer releases keeps one colour per bar in its 3MF export.

Side segments (``Design.segments``) cannot colour part of a cube face in OpenSCAD, so a
bar that has segments is split into boxes that tile it exactly: per height interval a
core in the bar colour and a thin skin (``scad_skin`` of the bar width, default 0.05)
behind each side face whose colour differs.  Volume and outline are exact; the only
colour error is a strip of width ``skin * w`` at the edges of the bar top.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..model.design import Design, Segment
from ..model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY
from ..spec.language import HEX_RE, NAME_RE

#: part codes understood by the template (palette filaments are 0..P-1)
PART_ALL, PART_BASE, PART_BARS = -1, -2, -3

_TEMPLATE = Path(__file__).resolve().parents[2] / "templates" / "model.scad.tmpl"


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


def scad_context(design: Design, skin: float = 0.05) -> dict[str, Any]:
    """Numbers and lists the template needs (all geometry decided here).

    Parameters
    ----------
    design : Design, in the geometry.md frame.
    skin : float in (0, 0.5), thickness of segment skins as a fraction of the bar width.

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

    if design.bands is not None and design.palette:
        pieces = _band_pieces(design, table)
        kinds[:, :] = -1
        return _context(design, name, part_choices, table, heights, kinds, pieces)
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
    return _context(design, name, part_choices, table, heights, kinds, pieces)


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
    }


def render_scad(design: Design, skin: float = 0.05) -> str:
    """The ``.scad`` text of a design (deterministic: same design, same bytes).

    Parameters
    ----------
    design : Design.
    skin : float, see `scad_context`.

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
    return env.get_template(_TEMPLATE.name).render(**scad_context(design, skin))


def emit(ctx: Any) -> list[Path]:
    """Write ``<name>.scad`` into ``ctx.out_dir``.

    Parameters
    ----------
    ctx : EmitContext, uses ``design``, ``out_dir`` and ``options["scad_skin"]``
        (float, default 0.05).

    Returns
    -------
    list of Path, the one file written.
    """
    design: Design = ctx.design
    skin = float((ctx.options or {}).get("scad_skin", 0.05))
    path = Path(ctx.out_dir) / f"{_check_name(design.name)}.scad"
    path.write_bytes(render_scad(design, skin).encode("ascii"))
    return [path]
