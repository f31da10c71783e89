"""POV-Ray scene emitter: ``<name>.pov``, one file for every view, validation and photo.

The scene (templates/scene.pov.tmpl) holds only numbers: box corners or mesh triangles in
the geometry.md frame, sRGB colours, and one camera per view.  The validation camera is an
*oblique* orthographic camera: POV-Ray starts the ray of image point (u, v) in [-1/2, 1/2]^2
at ``location + u * right + v * up`` and sends it along ``direction``; with
``right = (size_x, 0, 0)``, ``up = (0, size_y, 0)``, ``direction = -d`` and
``location = c + L d`` (c the centre of the anchor plane), pixel (i, j)'s ray is exactly
geometry.md's ``p + t d`` with p its anchor.  ``right`` and ``up`` are not perpendicular to
``direction``; POV-Ray 3.7 uses them as given (no ``look_at``, so no re-orthogonalisation,
and no handedness flip because image axes map straight onto plate axes).

Geometry comes in one of two forms (``EmitOptions.pov_geometry``):

- ``"mesh"`` (default): the triangles of ``compiler.mesh.build_mesh`` (the 3MF's single
  source of truth) as a ``mesh2`` with per-triangle textures, so POV-Ray checks the very
  geometry that is printed.
- ``"boxes"``: the base and one box per bar, colours from the design; side segments are
  object-pattern pigments on the bar's own box, so they are exactly coplanar with the face
  they colour (no z-fighting).  Boxes are analytic and watertight (no ray can slip between
  triangles) and need no mesh: a cross-check of the mesher, and cheaper to write.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import BuildError
from ..model.design import Design
from ..model.geometry import FACE_NX, FACE_NY, FACE_PX, FACE_PY, view_dir
from ..model.surface import surface_of
from .registry import EmitContext

_TEMPLATE = Path(__file__).resolve().parents[2] / "templates" / "scene.pov.tmpl"
_NAME = re.compile(r"^[a-z0-9_-]+$")
#: half thickness of a segment's pigment region around its face, in bar widths
_SEG_EPS = 1e-6


def _f(x: float) -> str:
    """A finite float as POV-Ray text (10 significant digits, no "-0")."""
    x = float(x)
    if not math.isfinite(x):
        raise BuildError(f"POV-Ray scene: non-finite number {x!r}")
    s = format(x, ".10g")
    return "0" if s in ("-0", "0") else s


def _v(a: Any) -> list[str]:
    return [_f(t) for t in np.asarray(a, np.float64).ravel()]


def _rows(a: Any) -> list[str]:
    """Rows of an (N, 3) float array as "x, y, z" text (10 significant digits, no "-0")."""
    a = np.asarray(a, np.float64) + 0.0  # + 0.0 turns -0.0 into 0.0
    if not np.all(np.isfinite(a)):
        raise BuildError("POV-Ray scene: non-finite vertex coordinate")
    return [f"{x:.10g}, {y:.10g}, {z:.10g}" for x, y, z in a.tolist()]


def camera_vectors(design: Design, azimuth: float, elevation: float) -> dict[str, np.ndarray]:
    """Validation camera of one view (oblique orthographic).

    Returns
    -------
    dict with ``location``, ``direction``, ``right``, ``up``: ndarray of shape (3,), mm.
        ``location`` is the anchor-plane centre moved back along d far enough that every
        ray starts above the tallest bar.
    """
    g = design.grid
    d = view_dir(azimuth, elevation)
    h_top = float(np.max(design.heights)) if design.heights.size else 0.0
    back = (h_top + g.base + 10.0) / max(d[2], 1e-6) + 10.0
    centre = np.array([g.size_x / 2, g.size_y / 2, g.base])
    return {
        "location": centre + back * d,
        "direction": -d,
        "right": np.array([g.size_x, 0.0, 0.0]),
        "up": np.array([0.0, g.size_y, 0.0]),
    }


def person_setup(design: Design) -> dict[str, Any]:
    """The viewing model's numbers (viewing.md, the design's ``viewing:``): eye distance, the
    anchor-plane centre, the plate-spanning right/up vectors, and the sky's parallel lights."""
    from ..model.viewing import sky_directions

    g = design.grid
    dist = design.viewing.distance_mm
    centre = np.array([g.size_x / 2, g.size_y / 2, g.base])
    dirs, wts = sky_directions()
    far = 10.0 * (g.size_x + g.size_y + float(np.max(design.heights)) + 100.0)
    return {
        # an eye at infinity is not a POV-Ray camera: a million plate sizes away is
        "dist": _f(dist if math.isfinite(dist) else 1e6 * max(g.size_x, g.size_y)),
        "centre": _v(centre), "right": _v([g.size_x, 0.0, 0.0]), "up": _v([0.0, g.size_y, 0.0]),
        "sky": [{"at": _v(centre + far * u), "w": _f(w)} for u, w in zip(dirs, wts, strict=True)],
    }


def photo_setup(design: Design) -> dict[str, Any]:
    """Perspective photo numbers: look-at centre, distance, field of view, lights (mm)."""
    g = design.grid
    diag = math.hypot(g.size_x, g.size_y)
    h_mean = float(np.mean(design.heights)) if design.heights.size else 0.0
    dist = max(4.0 * diag, 250.0)
    centre = np.array([g.size_x / 2, g.size_y / 2, g.base + h_mean / 2])
    light = centre + np.array([-0.8, -1.2, 2.5]) * max(diag, 50.0) * 2.0
    fill = centre + np.array([1.5, 1.0, 1.0]) * max(diag, 50.0) * 2.0
    return {
        "centre": _v(centre),
        "dist": _f(dist),
        "angle": _f(2.0 * math.degrees(math.atan(0.5 * diag / dist))),
        "light": _v(light),
        "light_size": _f(max(diag, 50.0)),
        "fill": _v(fill),
    }


class _Textures:
    """Deduplicated colour table (sRGB triples, 9 decimals)."""

    def __init__(self) -> None:
        self.index: dict[tuple[float, ...], int] = {}

    def __call__(self, rgb: Any) -> int:
        key = tuple(round(float(t), 9) for t in np.asarray(rgb, np.float64).ravel()[:3])
        if not all(0.0 <= t <= 1.0 for t in key):
            raise BuildError(f"POV-Ray scene: colour {key} outside [0, 1]")
        return self.index.setdefault(key, len(self.index))

    def rows(self) -> list[list[str]]:
        return [_v(k) for k in self.index]


def _segment_region(design: Design, seg: Any) -> tuple[np.ndarray, np.ndarray]:
    """Pigment region of a side segment: a box hugging its face, (lo, hi) corners in mm."""
    g, w = design.grid, design.grid.w
    x0, x1 = seg.c * w, (seg.c + 1) * w
    y0, y1 = g.size_y - (seg.r + 1) * w, g.size_y - seg.r * w
    z0, z1 = g.base + seg.z0, g.base + seg.z1
    e = _SEG_EPS * w
    plane = {FACE_PX: ("x", x1), FACE_NX: ("x", x0), FACE_PY: ("y", y1), FACE_NY: ("y", y0)}
    if seg.face not in plane:
        raise BuildError(f"POV-Ray scene: segment on face {seg.face} is not a side face")
    axis, at = plane[seg.face]
    if axis == "x":
        return np.array([at - e, y0, z0]), np.array([at + e, y1, z1])
    return np.array([x0, at - e, z0]), np.array([x1, at + e, z1])


def scene_context(design: Design, mesh: Any = None, geometry: str = "mesh",
                  stream: bool = False) -> dict[str, Any]:
    """Everything the scene template needs, as numbers and lists of numbers.

    Parameters
    ----------
    design : Design.
    mesh : compiler.mesh.Mesh or None; for ``geometry == "mesh"`` it is built when None.
    geometry : "boxes" or "mesh".
    stream : with "mesh", leave the triangles out: the template gets ``mesh_stream`` and
        markers that ``write_scene`` fills band by band (textures: every colour of the
        design's mesh field, sorted).
    """
    g = design.grid
    tex = _Textures()
    base_t = tex(design.base_color)
    views = []
    for v in design.views:
        cam = camera_vectors(design, v.azimuth, v.elevation)
        views.append(
            {"az": _f(v.azimuth), "el": _f(v.elevation), **{k: _v(a) for k, a in cam.items()}}
        )
    if not views:
        raise BuildError("POV-Ray scene: the design has no views")
    ctx: dict[str, Any] = {
        "nx": g.nx, "ny": g.ny, "size_x": _f(g.size_x), "size_y": _f(g.size_y),
        "base": _f(g.base), "views": views, "photo": photo_setup(design),
        "person": person_setup(design),
        "boxes": geometry == "boxes", "base_texture": base_t, "bars": [], "segmented": [],
        "triangles": [], "vertices": [], "seg_eps": _f(_SEG_EPS * g.w), "geometry": geometry,
        "mesh_stream": False,
    }
    if geometry == "boxes":
        surf = surface_of(design)
        by_bar: dict[tuple[int, int], list[Any]] = {}
        for (r, c, _), segs in surf.side_segments().items():
            by_bar.setdefault((r, c), []).extend(segs)
        w = g.w
        for r in range(g.ny):
            for c in range(g.nx):
                lo = [c * w, g.size_y - (r + 1) * w, g.base]
                hi = [(c + 1) * w, g.size_y - r * w, g.base + surf.heights[r, c]]
                color = surf.colors[r, c]
                if (r, c) in by_bar:
                    segs = []
                    for s in sorted(by_bar[(r, c)], key=lambda s: (s.face, s.z0, s.z1)):
                        tex(s.color)  # range check
                        slo, shi = _segment_region(design, s)
                        segs.append({"lo": _v(slo), "hi": _v(shi), "color": _v(s.color)})
                    tex(color)
                    ctx["segmented"].append(
                        {"lo": _v(lo), "hi": _v(hi), "color": _v(color), "segs": segs}
                    )
                else:
                    ctx["bars"].append({"lo": _v(lo), "hi": _v(hi), "t": tex(color)})
    elif geometry == "mesh" and stream:
        from ..mesh.build import design_field

        table = np.unique(np.round(np.asarray(design_field(design).colors), 9), axis=0)
        ctx["mesh_stream"] = True
        ctx["mesh_table"] = table  # sorted colours of the stream, and their texture numbers
        ctx["mesh_texture"] = np.array([tex(col) for col in table], np.int64)
    elif geometry == "mesh":
        if mesh is None:
            from ..mesh.shaped import design_mesh  # bars or capped bars

            mesh = design_mesh(design)
        fc = np.round(np.asarray(mesh.face_colors, np.float64), 9)
        faces = np.asarray(mesh.faces, np.int64)
        uniq, inv = np.unique(fc, axis=0, return_inverse=True)
        t_index = np.array([tex(col) for col in uniq], np.int64)
        ctx["vertices"] = _rows(mesh.vertices)
        ctx["triangles"] = [
            f"{a}, {b}, {c}>, {t}"
            for (a, b, c), t in zip(faces.tolist(), t_index[inv.ravel()].tolist(), strict=True)
        ]
    else:
        raise BuildError(f"POV-Ray scene: unknown geometry {geometry!r} (use 'boxes' or 'mesh')")
    ctx["textures"] = tex.rows()
    return ctx


def render_scene(design: Design, mesh: Any = None, geometry: str = "mesh") -> str:
    """The ``.pov`` text of a design (deterministic: same design, same bytes).

    Parameters
    ----------
    design : Design.
    mesh : compiler.mesh.Mesh or None; built from the design when needed and None.
    geometry : "mesh" (default, the 3MF's triangles) or "boxes".

    Returns
    -------
    str, the scene (numbers only; see templates/scene.pov.tmpl for the declared switches).
    """
    return _render(scene_context(design, mesh, geometry))


def _render(ctx: dict[str, Any]) -> str:
    """Render templates/scene.pov.tmpl with a scene_context."""
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(_TEMPLATE.parent)),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        autoescape=False,
    )
    return env.get_template(_TEMPLATE.name).render(**ctx)


def write_scene(design: Design, out_dir: Path, mesh: Any = None, geometry: str = "mesh",
                chunks: Iterable[Any] | None = None) -> Path:
    """Write ``out_dir/<name>.pov``.

    Parameters
    ----------
    design : Design; its name must match ``[a-z0-9_-]+``.
    out_dir : Path, existing folder.
    mesh, geometry : as for ``render_scene``.
    chunks : with geometry "mesh", the mesh as compiler.mesh.MeshChunks (a large design's
        stream, compiler.emit.meshio): vertices and faces go to two unnamed temporary files
        in ``out_dir`` as they come and are spliced into the scene at the end (mesh2 wants
        the counts first), so the whole mesh is never held.

    Returns
    -------
    Path of the written scene.
    """
    if not _NAME.match(design.name):
        raise BuildError(f"POV-Ray scene: design name {design.name!r} is not [a-z0-9_-]+")
    path = Path(out_dir) / f"{design.name}.pov"
    if chunks is None or geometry != "mesh":
        path.write_text(render_scene(design, mesh, geometry), encoding="utf-8", newline="\n")
        return path
    import shutil
    import tempfile

    sc = scene_context(design, None, geometry, stream=True)
    head, rest = _render(sc).split("@@VERTICES@@\n", 1)
    middle, tail = rest.split("@@FACES@@\n", 1)
    table, texture = sc["mesh_table"], sc["mesh_texture"]
    nv = nf = 0
    with tempfile.TemporaryFile(dir=out_dir) as vf, tempfile.TemporaryFile(dir=out_dir) as ff:
        for ch in chunks:
            rows = _rows(ch.vertices)
            if rows:
                vf.write(((",\n" if nv else "") + ",\n".join(f"    <{r}>" for r in rows))
                         .encode("ascii"))
                nv += len(rows)
            if len(ch.faces):
                t = texture[_texture_ids(table, ch.colors)]
                f = np.column_stack([np.asarray(ch.faces, np.int64), t]).tolist()
                ff.write(((",\n" if nf else "")
                          + ",\n".join(f"    <{a}, {b}, {c}>, {k}" for a, b, c, k in f))
                         .encode("ascii"))
                nf += len(f)
        with open(path, "wb") as out:
            out.write(head.replace("@@N_VERTICES@@", str(nv)).encode("utf-8"))
            vf.seek(0)
            shutil.copyfileobj(vf, out, 1 << 20)
            out.write(b"\n" + middle.replace("@@N_FACES@@", str(nf)).encode("utf-8"))
            ff.seek(0)
            shutil.copyfileobj(ff, out, 1 << 20)
            out.write(b"\n" + tail.encode("utf-8"))
    return path


def _texture_ids(table: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    """Row of each colour (rounded to 9 decimals) in the sorted texture table."""
    want = np.round(np.asarray(rgb, np.float64), 9)
    # lexicographic search over (r, g, b) rows of the sorted unique table
    view = np.ascontiguousarray(table).view([("r", "f8"), ("g", "f8"), ("b", "f8")]).ravel()
    key = np.ascontiguousarray(want).view(view.dtype).ravel()
    ids = np.searchsorted(view, key)
    if len(key) and (ids.max() >= len(view) or np.any(view[np.minimum(ids, len(view) - 1)] != key)):
        raise BuildError("POV-Ray scene: a face colour is missing from the texture table")
    return ids


def emit(ctx: EmitContext) -> list[Path]:
    """Emitter entry point (compiler.emit.EMITTERS["pov"]).

    Parameters
    ----------
    ctx : EmitContext with ``design``, ``out_dir``, ``mesh`` (callable returning a
        compiler.mesh.Mesh, called unless ``options.pov_geometry == "boxes"``) and
        ``options`` (EmitOptions).

    Returns
    -------
    list of Path: ``[out_dir/<name>.pov]``.
    """
    from ..mesh.stream import streaming, whole_chunks

    geometry = ctx.options.pov_geometry
    if geometry == "mesh" and streaming(ctx):
        return [write_scene(ctx.design, Path(ctx.out_dir), None, geometry, whole_chunks(ctx))]
    mesh = ctx.mesh() if geometry == "mesh" else None
    return [write_scene(ctx.design, Path(ctx.out_dir), mesh, geometry)]


def scene_geometry(path: Path) -> str | None:
    """The geometry form ("boxes" or "mesh") recorded in a written scene's header."""
    with open(path, encoding="utf-8") as fh:
        for _, line in zip(range(8), fh, strict=False):
            m = re.match(r"^// geometry: (boxes|mesh)$", line.strip())
            if m:
                return m.group(1)
    return None
