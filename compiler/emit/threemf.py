"""3MF emitter: ``<name>.3mf`` written with lib3mf, made byte-deterministic, plus STLs.

* Full colour: one mesh object (the closed 2-manifold of compiler.mesh.build_mesh) with
  per-triangle colours in a 3MF materials-extension colour group, units millimetre.
* Palette: one object whose triangles are the filament solids of
  compiler.mesh.split_by_palette, one after another, each coloured in its filament colour,
  plus the slicers' own metadata, because PrusaSlicer ignores colour groups
  (../shared/ECOSYSTEM.md): ``Metadata/Slic3r_PE_model.config`` declares one volume
  (triangle range) per filament with ``extruder`` = position in the palette + 1, and
  ``Metadata/model_settings.config`` says the same for Bambu Studio / OrcaSlicer.
* Determinism: lib3mf writes into a memory buffer, which is re-zipped with sorted entries
  (``[Content_Types].xml`` first), a fixed 1980 timestamp and fixed compression.
* Extras (stl.write_stls): ``<name>.stl`` and, with a palette, ``<name>-<k>-<rrggbb>.stl``.
* Banded designs (``printer.process: fdm``, docs/outputs-fdm.md): three files, one per
  slicer family, each one object whose volumes are the band solids, one per filament in
  slot order (``printing.slots``; volume t is extruder t + 1, tool T t):
  ``<name>.3mf`` for PrusaSlicer (``Slic3r_PE_model.config`` volumes and a
  ``Slic3r_PE.config`` with the layers, nozzles, filament colours and wipe tower, so it
  slices as it opens), ``<name>-bambu.3mf`` for Bambu Studio / OrcaSlicer (no colour
  groups, which Bambu Studio 2.x turns into painted faces; ``model_settings.config`` part
  extruders and ``project_settings.config`` filament colours and layers), and
  ``<name>-color.3mf``, the whole mesh in full colour (colour groups) for PolyJet and
  viewers; the STLs are named by slot (``<name>-<t>-<rrggbb>.stl``, for Cura) and
  ``print.md`` says what goes where.
"""

from __future__ import annotations

import ctypes
import hashlib
import io
import shutil
import tempfile
import uuid
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from ..model.color import rgb8
from ..model.outputs import family_files, format_files
from ..spec.language import HEX_RE, NAME_RE

#: names of the slicer metadata parts
PRUSA_CONFIG = "Metadata/Slic3r_PE_model.config"
PRUSA_PRINT_CONFIG = "Metadata/Slic3r_PE.config"
BAMBU_CONFIG = "Metadata/model_settings.config"
BAMBU_PROJECT = "Metadata/project_settings.config"
#: nozzle temperature written into the projects (PLA)
PLA_TEMPERATURE = 210


def _set_mesh(wrapper: Any, obj: Any, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Bulk SetGeometry through the C API (the Python wrapper builds per-item ctypes)."""
    import lib3mf

    v = np.ascontiguousarray(vertices, dtype="<f4")
    f = np.ascontiguousarray(faces, dtype="<u4")
    vbuf = (lib3mf.Position * len(v)).from_buffer_copy(v.tobytes())
    fbuf = (lib3mf.Triangle * len(f)).from_buffer_copy(f.tobytes())
    wrapper.checkError(obj, wrapper.lib.lib3mf_meshobject_setgeometry(
        obj._handle, ctypes.c_uint64(len(v)), vbuf, ctypes.c_uint64(len(f)), fbuf))


def _set_colours(wrapper: Any, model: Any, obj: Any, colors8: np.ndarray) -> None:
    """One colour group with the distinct colours; per-triangle properties point into it."""
    import lib3mf

    table, inv = np.unique(colors8.reshape(-1, 3), axis=0, return_inverse=True)
    group = model.AddColorGroup()
    ids = np.array([group.AddColor(wrapper.RGBAToColor(int(r), int(g), int(b), 255))
                    for r, g, b in table], dtype=np.uint32)
    rid = group.GetResourceID()
    props = np.empty((len(inv), 4), dtype="<u4")
    props[:, 0] = rid
    props[:, 1:] = ids[inv.reshape(-1)][:, None]
    buf = (lib3mf.TriangleProperties * len(props)).from_buffer_copy(props.tobytes())
    wrapper.checkError(obj, wrapper.lib.lib3mf_meshobject_setalltriangleproperties(
        obj._handle, ctypes.c_uint64(len(props)), buf))
    obj.SetObjectLevelProperty(rid, int(ids[inv.reshape(-1)[0]]))


def _model_bytes(name: str, vertices: np.ndarray, faces: np.ndarray,
                 colors8: np.ndarray) -> tuple[bytes, int]:
    """lib3mf model with one coloured mesh object -> (3MF bytes, object resource id)."""
    import lib3mf

    wrapper = lib3mf.get_wrapper()
    model = wrapper.CreateModel()
    model.SetUnit(lib3mf.ModelUnit.MilliMeter)
    obj = model.AddMeshObject()
    obj.SetName(name)
    _set_mesh(wrapper, obj, vertices, faces)
    _set_colours(wrapper, model, obj, colors8)
    item = model.AddBuildItem(obj, wrapper.GetIdentityTransform())
    # lib3mf draws random production-extension UUIDs; derive them from the content instead
    digest = hashlib.sha256(name.encode() + np.ascontiguousarray(vertices).tobytes()
                            + np.ascontiguousarray(faces).tobytes() + colors8.tobytes()).hexdigest()
    space = uuid.UUID(digest[:32])
    obj.SetUUID(str(uuid.uuid5(space, "object")))
    item.SetUUID(str(uuid.uuid5(space, "item")))
    model.SetBuildUUID(str(uuid.uuid5(space, "build")))
    writer = model.QueryWriter("3mf")
    need = ctypes.c_uint64(0)
    wrapper.checkError(writer, wrapper.lib.lib3mf_writer_writetobuffer(
        writer._handle, ctypes.c_uint64(0), need, None))
    buf = (ctypes.c_uint8 * need.value)()
    wrapper.checkError(writer, wrapper.lib.lib3mf_writer_writetobuffer(
        writer._handle, ctypes.c_uint64(need.value), need, buf))
    return bytes(buf), int(obj.GetResourceID())


def rezip(data: bytes, extra: dict[str, bytes] | None = None) -> bytes:
    """Deterministic zip: entries sorted (``[Content_Types].xml`` first), 1980 timestamps,
    deflate level 6, fixed attributes; ``extra`` entries added."""
    entries: dict[str, bytes] = {}
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        for n in z.namelist():
            entries[n] = z.read(n)
    entries.update(extra or {})
    order = sorted(entries, key=lambda n: (n != "[Content_Types].xml", n))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        for n in order:
            info = zipfile.ZipInfo(n, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            info.create_system = 3
            z.writestr(info, entries[n], compress_type=zipfile.ZIP_DEFLATED, compresslevel=6)
    return out.getvalue()


def _prusa_config(object_id: int, name: str, volumes: list[tuple[int, int, str, int]]) -> bytes:
    """PrusaSlicer's per-volume metadata: (first triangle, last triangle, name, extruder)."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<config>",
             f' <object id="{object_id}" instances_count="1">',
             f'  <metadata type="object" key="name" value={quoteattr(name)}/>']
    for first, last, vname, extruder in volumes:
        lines += [
            f'  <volume firstid="{first}" lastid="{last}">',
            f'   <metadata type="volume" key="name" value={quoteattr(vname)}/>',
            '   <metadata type="volume" key="volume_type" value="ModelPart"/>',
            f'   <metadata type="volume" key="extruder" value="{extruder}"/>',
            '   <mesh edges_fixed="0" degenerate_facets="0" facets_removed="0" '
            'facets_reversed="0" backwards_edges="0"/>',
            "  </volume>",
        ]
    lines += [" </object>", "</config>", ""]
    return "\n".join(lines).encode("utf-8")


def _bambu_config(object_id: int, name: str, volumes: list[tuple[int, int, str, int]]) -> bytes:
    """Bambu Studio / OrcaSlicer per-part metadata, same volumes as _prusa_config.

    Their importer (bbs_3mf.cpp) reads a ``<part>`` with ``lastid > 0`` as a triangle range
    of the object's one mesh, with its ``extruder`` metadata; neither program is installed
    here, so this file is checked by its layout only (PrusaSlicer's is sliced in CI).
    """
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<config>",
             f'  <object id="{object_id}">',
             f'    <metadata key="name" value={quoteattr(name)}/>',
             f'    <metadata key="extruder" value="{volumes[0][3] if volumes else 1}"/>']
    for k, (first, last, vname, extruder) in enumerate(volumes):
        lines += [
            # firstid/lastid: a triangle range of the one mesh (their importer's legacy path)
            f'    <part id="{k + 1}" subtype="normal_part" firstid="{first}" lastid="{last}">',
            f'      <metadata key="name" value={quoteattr(vname)}/>',
            f'      <metadata key="extruder" value="{extruder}"/>',
            f'      <mesh_stat face_count="{last - first + 1}" edges_fixed="0" '
            'degenerate_facets="0" facets_removed="0" facets_reversed="0" '
            'backwards_edges="0"/>',
            "    </part>",
        ]
    lines += ["  </object>", "</config>", ""]
    return "\n".join(lines).encode("utf-8")


def threemf_bytes(design: Any, mesh: Any) -> bytes:
    """The 3MF file of a design as bytes (deterministic).

    Parameters
    ----------
    design : Design; with a palette, the object is made of filament parts.
    mesh : Mesh of the design (compiler.mesh.build_mesh), used for full colour.
    """
    from ..mesh.build import split_by_palette

    name = design.name
    if not NAME_RE.fullmatch(name):
        raise ValueError(f"design name {name!r} does not match [a-z0-9_-]+")
    parts = split_by_palette(mesh) if design.palette else []
    if not parts:
        data, _ = _model_bytes(name, mesh.vertices, mesh.faces, rgb8(mesh.face_colors))
        return rezip(data)
    for p in design.palette:
        if not HEX_RE.fullmatch(p):
            raise ValueError(f"palette colour {p!r} is not #rrggbb")
    verts, faces, cols, volumes = [], [], [], []
    nv = nf = 0
    for k, part in parts:
        verts.append(part.vertices)
        faces.append(part.faces + nv)
        cols.append(rgb8(part.face_colors))
        hexc = design.palette[k].lstrip("#").lower()
        volumes.append((nf, nf + part.n_triangles - 1, f"{name}-{k}-{hexc}", k + 1))
        nv += len(part.vertices)
        nf += part.n_triangles
    data, oid = _model_bytes(name, np.vstack(verts), np.vstack(faces), np.vstack(cols))
    return rezip(data, {PRUSA_CONFIG: _prusa_config(oid, name, volumes),
                        BAMBU_CONFIG: _bambu_config(oid, name, volumes)})


# ---------------------------------------------------------------------------------------
# streamed writer (designs above options["mesh_stream_bars"], see compiler.emit.meshio)

CONTENT_TYPES = (
    b'<?xml version="1.0" encoding="UTF-8"?>\n'
    b'<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">\n'
    b' <Default Extension="model" '
    b'ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>\n'
    b' <Default Extension="rels" '
    b'ContentType="application/vnd.openxmlformats-package.relationships+xml"/>\n'
    b' <Default Extension="config" ContentType="application/xml"/>\n'
    b"</Types>\n")
RELS = (
    b'<?xml version="1.0" encoding="UTF-8"?>\n'
    b'<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">\n'
    b' <Relationship Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel" '
    b'Target="/3D/3dmodel.model" Id="rel0"/>\n'
    b"</Relationships>\n")
MODEL = "3D/3dmodel.model"
#: resource ids of the streamed model (as lib3mf numbers them)
_OBJECT_ID, _GROUP_ID = 1, 2
#: above this many bars the model entry may pass 2 GiB: write it as zip64
_ZIP64_BARS = 2_000_000


def _zinfo(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED  # level: zlib's default (6), as in rezip
    info.external_attr = 0o644 << 16
    info.create_system = 3
    return info


def _vertex_xml(v: np.ndarray) -> bytes:
    fmt = '     <vertex x="%.6f" y="%.6f" z="%.6f"/>\n'
    return "".join([fmt % tuple(r) for r in np.asarray(v, np.float64).tolist()]).encode("ascii")


def _triangle_xml(f: np.ndarray, ids: np.ndarray) -> bytes:
    fmt = f'     <triangle v1="%d" v2="%d" v3="%d" pid="{_GROUP_ID}" p1="%d"/>\n'
    rows = np.column_stack([np.asarray(f, np.int64), np.asarray(ids, np.int64)]).tolist()
    return "".join([fmt % tuple(r) for r in rows]).encode("ascii")


def write_3mf_stream(ctx: Any, path: Path,
                     sink: Callable[[int | None, Any], None] | None = None) -> None:
    """Write the design's 3MF band by band, never holding its whole mesh.

    Same content as ``threemf_bytes`` (one object: the whole mesh in full colour, or the
    filament solids one after another with the PrusaSlicer and Bambu metadata), written as
    3MF core + materials XML by hand, since lib3mf needs the whole mesh in memory.  The
    vertices go straight into the zip entry and the triangles into an unnamed temporary
    file in ``ctx.out_dir``, appended after the vertices (3MF puts every vertex first).
    Deterministic: fixed entry order, dates and deflate level, no UUIDs.  ``sink(k, chunk)``,
    if given, also gets every chunk (k = None for the whole mesh, else the filament), so
    the STLs can be written in the same pass (stl.StlSink).
    """
    from ..mesh.stream import colour_ids, part_streams, whole_chunks, whole_colour_table

    d = ctx.design
    name = d.name
    if not NAME_RE.fullmatch(name):
        raise ValueError(f"design name {name!r} does not match [a-z0-9_-]+")
    if d.palette:
        for p in d.palette:
            if not HEX_RE.fullmatch(p):
                raise ValueError(f"palette colour {p!r} is not #rrggbb")
        from ..model.color import hex_to_rgb

        table = np.unique(rgb8(np.array([hex_to_rgb(p) for p in d.palette])), axis=0)
        streams = list(part_streams(ctx))
    else:
        table = whole_colour_table(ctx)
        streams = [(None, lambda: whole_chunks(ctx))]
    ny, nx = d.grid.shape
    head = ['<?xml version="1.0" encoding="UTF-8"?>',
            '<model unit="millimeter" xml:lang="en-US" '
            'xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02" '
            'xmlns:m="http://schemas.microsoft.com/3dmanufacturing/material/2015/02">',
            ' <resources>', f'  <m:colorgroup id="{_GROUP_ID}">']
    head += [f'   <m:color color="#{r:02X}{g:02X}{b:02X}FF"/>' for r, g, b in table.tolist()]
    head += ["  </m:colorgroup>",
             f'  <object id="{_OBJECT_ID}" name={quoteattr(name)} type="model" '
             f'pid="{_GROUP_ID}" pindex="0">', "   <mesh>", "    <vertices>", ""]
    volumes: list[tuple[int, int, str, int]] = []
    with zipfile.ZipFile(path, "w") as zf, tempfile.TemporaryFile(dir=ctx.out_dir) as tri:
        zf.writestr(_zinfo("[Content_Types].xml"), CONTENT_TYPES)
        with zf.open(_zinfo(MODEL), "w", force_zip64=nx * ny > _ZIP64_BARS) as fh:
            fh.write("\n".join(head).encode("utf-8"))
            nv = nf = 0
            for k, stream in streams:
                f0, v0 = nf, nv
                for ch in stream():
                    if sink is not None:
                        sink(k, ch)
                    fh.write(_vertex_xml(ch.vertices))
                    nv += len(ch.vertices)
                    tri.write(_triangle_xml(ch.faces + v0, colour_ids(table, ch.colors)))
                    nf += len(ch.faces)
                if k is not None and nf > f0:
                    hexc = d.palette[k].lstrip("#").lower()
                    volumes.append((f0, nf - 1, f"{name}-{k}-{hexc}", k + 1))
            fh.write(b"    </vertices>\n    <triangles>\n")
            tri.seek(0)
            shutil.copyfileobj(tri, fh, 1 << 20)
            fh.write((f"    </triangles>\n   </mesh>\n  </object>\n </resources>\n"
                      f' <build>\n  <item objectid="{_OBJECT_ID}"/>\n </build>\n</model>\n'
                      ).encode())
        if volumes:
            zf.writestr(_zinfo(PRUSA_CONFIG), _prusa_config(_OBJECT_ID, name, volumes))
            zf.writestr(_zinfo(BAMBU_CONFIG), _bambu_config(_OBJECT_ID, name, volumes))
        zf.writestr(_zinfo("_rels/.rels"), RELS)


def emit(ctx: Any) -> list[Path]:
    """Emitter entry point (``EMITTERS["3mf"]``).

    Parameters
    ----------
    ctx : EmitContext (design, out_dir, mesh, options).  ``options["3mf_stl"]`` (bool)
        also writes the STL files of stl.write_stls; default True unless "stl" is among
        ``design.spec["outputs"]`` (then the stl emitter writes them).

    Returns
    -------
    list of Path: ``<name>.3mf``, then the STLs.
    """
    from ..mesh.stream import streaming, whole_chunks
    from .registry import check_size
    from .stl import StlSink, write_stls

    check_size(ctx, "3mf")
    d = ctx.design
    if d.bands is not None and d.palette:
        return emit_banded(ctx)
    path = Path(ctx.out_dir) / format_files(d.name, "3mf")[0]
    # with "stl" among the spec's outputs, EMITTERS["stl"] writes them (once)
    listed = "stl" in (d.spec.get("outputs") or ())
    stls = bool(ctx.options.get("3mf_stl", not listed))
    if str(ctx.options.get("3mf_writer", "auto")) == "stream" or streaming(ctx):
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


# ---------------------------------------------------------------------------------------
# banded designs: one project per slicer family


def _slot_parts(ctx: Any) -> list[tuple[int, int, Callable[[], Any]]]:
    """(slot index, palette index, () -> chunks) of the band solids, in slot order."""
    from ..fdm.printing import slot_of
    from ..mesh.stream import part_streams

    slot = slot_of(ctx.design)
    return sorted(((slot[k], k, src) for k, src in part_streams(ctx)), key=lambda t: t[0])


def prusa_print_config(design: Any, n_tools: int) -> bytes:
    """``Metadata/Slic3r_PE.config``: the print settings PrusaSlicer applies when it opens
    (or slices) the project: layers, one nozzle and filament colour per slot (slot order),
    a single-nozzle changer with a wipe tower, relative extrusion."""
    from ..fdm.bands import BandRules
    from ..fdm.printing import slots

    rules = BandRules.of_spec(design.spec) or BandRules()
    cols = [design.palette[k].upper() for k in slots(design)][:n_tools]

    def per_tool(v: Any) -> str:
        return ",".join([str(v)] * n_tools)

    g = design.grid
    keys = {
        "layer_height": f"{rules.layer_mm:g}",
        "first_layer_height": f"{rules.first_layer_mm:g}",
        "nozzle_diameter": per_tool(f"{rules.nozzle_mm:g}"),
        "extruder_colour": ";".join(cols),
        "filament_colour": ";".join(cols),
        "filament_type": ";".join(["PLA"] * n_tools),
        "temperature": per_tool(PLA_TEMPERATURE),
        "first_layer_temperature": per_tool(PLA_TEMPERATURE),
        "single_extruder_multi_material": "1" if n_tools > 1 else "0",
        # the wipe tower purges; priming lines along the bed's front edge would need room
        "single_extruder_multi_material_priming": "0",
        "wipe_tower": "1" if n_tools > 1 else "0",
        "wipe_tower_x": f"{g.size_x + 10:g}",
        "wipe_tower_y": "10",
        "use_relative_e_distances": "1",
        "bed_shape": f"0x0,{max(200, g.size_x + 80):g}x0,{max(200, g.size_x + 80):g}"
                     f"x{max(200, g.size_y + 20):g},0x{max(200, g.size_y + 20):g}",
    }
    lines = ["; generated by Parallax (print settings of a banded design, docs/outputs-fdm.md)"]
    lines += [f"; {k} = {v}" for k, v in keys.items()]
    return ("\n".join(lines) + "\n").encode("ascii")


def bambu_project_settings(design: Any, n_tools: int) -> bytes:
    """``Metadata/project_settings.config`` (JSON): filament colours (slot order) and
    layers, as Bambu Studio / OrcaSlicer keep them in a project."""
    import json

    from ..fdm.bands import BandRules
    from ..fdm.printing import slots

    rules = BandRules.of_spec(design.spec) or BandRules()
    cols = [design.palette[k].upper() for k in slots(design)][:n_tools]
    settings = {
        "filament_colour": cols,
        "filament_type": ["PLA"] * n_tools,
        "layer_height": f"{rules.layer_mm:g}",
        "initial_layer_print_height": f"{rules.first_layer_mm:g}",
        "nozzle_diameter": [f"{rules.nozzle_mm:g}"],
        "enable_prime_tower": "1" if n_tools > 1 else "0",
        "name": "project_settings",
        "from": "project",
    }
    return (json.dumps(settings, indent=4, sort_keys=True) + "\n").encode("ascii")


def write_parts_3mf(ctx: Any, path: Path, family: str,
                    sink: Callable[[int | None, Any], None] | None = None) -> list[int]:
    """Write a banded design's project for one slicer family ("prusa" or "bambu"): one
    object whose volumes are the band solids in slot order, written as 3MF XML by hand
    (band by band, so any size streams), with the family's metadata.  Prusa keeps a colour
    group (PrusaSlicer ignores it, viewers show it); Bambu has none.  ``sink(k, chunk)``
    gets every chunk (k the palette index) for the STLs.  Returns the slot indices written."""
    from ..model.color import hex_to_rgb

    d = ctx.design
    name = d.name
    if not NAME_RE.fullmatch(name):
        raise ValueError(f"design name {name!r} does not match [a-z0-9_-]+")
    for p in d.palette:
        if not HEX_RE.fullmatch(p):
            raise ValueError(f"palette colour {p!r} is not #rrggbb")
    parts = _slot_parts(ctx)
    coloured = family == "prusa"
    table = rgb8(np.array([hex_to_rgb(d.palette[k]) for _, k, _ in parts]))
    head = ['<?xml version="1.0" encoding="UTF-8"?>',
            '<model unit="millimeter" xml:lang="en-US" '
            'xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02"'
            + (' xmlns:m="http://schemas.microsoft.com/3dmanufacturing/material/2015/02">'
               if coloured else ">"), " <resources>"]
    if coloured:
        head += [f'  <m:colorgroup id="{_GROUP_ID}">']
        head += [f'   <m:color color="#{r:02X}{g:02X}{b:02X}FF"/>' for r, g, b in table.tolist()]
        head += ["  </m:colorgroup>", f'  <object id="{_OBJECT_ID}" name={quoteattr(name)} '
                 f'type="model" pid="{_GROUP_ID}" pindex="0">']
    else:
        head += [f'  <object id="{_OBJECT_ID}" name={quoteattr(name)} type="model">']
    head += ["   <mesh>", "    <vertices>", ""]
    volumes: list[tuple[int, int, str, int]] = []
    written: list[int] = []
    ny, nx = d.grid.shape
    with zipfile.ZipFile(path, "w") as zf, tempfile.TemporaryFile(dir=ctx.out_dir) as tri:
        zf.writestr(_zinfo("[Content_Types].xml"), CONTENT_TYPES)
        with zf.open(_zinfo(MODEL), "w", force_zip64=nx * ny > _ZIP64_BARS) as fh:
            fh.write("\n".join(head).encode("utf-8"))
            nv = nf = 0
            for t, k, stream in parts:
                f0, v0 = nf, nv
                for ch in stream():
                    if sink is not None:
                        sink(k, ch)
                    fh.write(_vertex_xml(ch.vertices))
                    nv += len(ch.vertices)
                    faces = ch.faces + v0
                    tri.write(_triangle_xml(faces, np.full(len(faces), t)) if coloured
                              else _plain_triangle_xml(faces))
                    nf += len(ch.faces)
                if nf > f0:
                    hexc = d.palette[k].lstrip("#").lower()
                    volumes.append((f0, nf - 1, f"{name}-{t}-{hexc}", t + 1))
                    written.append(t)
            fh.write(b"    </vertices>\n    <triangles>\n")
            tri.seek(0)
            shutil.copyfileobj(tri, fh, 1 << 20)
            fh.write((f"    </triangles>\n   </mesh>\n  </object>\n </resources>\n"
                      f' <build>\n  <item objectid="{_OBJECT_ID}"/>\n </build>\n</model>\n'
                      ).encode())
        n_tools = len(parts)
        if family == "prusa":
            zf.writestr(_zinfo(PRUSA_CONFIG), _prusa_config(_OBJECT_ID, name, volumes))
            zf.writestr(_zinfo(PRUSA_PRINT_CONFIG), prusa_print_config(d, n_tools))
        else:
            zf.writestr(_zinfo(BAMBU_CONFIG), _bambu_config(_OBJECT_ID, name, volumes))
            zf.writestr(_zinfo(BAMBU_PROJECT), bambu_project_settings(d, n_tools))
        zf.writestr(_zinfo("_rels/.rels"), RELS)
    return written


def _plain_triangle_xml(f: np.ndarray) -> bytes:
    fmt = '     <triangle v1="%d" v2="%d" v3="%d"/>\n'
    return "".join([fmt % tuple(r) for r in np.asarray(f, np.int64).tolist()]).encode("ascii")


def emit_banded(ctx: Any) -> list[Path]:
    """The banded design's files: the PrusaSlicer, Bambu / Orca and full-colour 3MFs, the
    STLs (unless the stl output writes them), and print.md."""
    from dataclasses import replace

    from ..fdm.printing import write_print_md
    from ..mesh.check import check_mesh
    from ..mesh.stream import streaming
    from .stl import StlSink, stl_paths

    d = ctx.design
    out = Path(ctx.out_dir)
    if not streaming(ctx):  # streamed parts are checked band by band (mesh.stream)
        from ..mesh.build import split_by_palette

        for _, part in split_by_palette(ctx.mesh()):
            check_mesh(part, pieces=None)
    files = family_files(d.name)  # the one table of output paths
    listed = "stl" in (d.spec.get("outputs") or ())
    stls = bool(ctx.options.get("3mf_stl", not listed))
    sink = StlSink(ctx) if stls else None
    paths = [out / files["PrusaSlicer"]]
    write_parts_3mf(ctx, paths[0], "prusa", sink)
    paths.append(out / files["Bambu Studio / OrcaSlicer"])
    write_parts_3mf(ctx, paths[1], "bambu")
    colour = out / files["full colour (PolyJet, viewers)"]
    plain = replace(d, palette=None, palette_index=None)
    if streaming(ctx):
        write_3mf_stream(replace(ctx, design=plain), colour)
    else:
        colour.write_bytes(threemf_bytes(plain, ctx.mesh()))
    paths.append(colour)
    if sink is not None:
        from ..mesh.stream import whole_chunks

        for ch in whole_chunks(ctx):
            sink(None, ch)
        paths += sink.close()
    _, by_k = stl_paths(ctx)
    from ..fdm.printing import slot_of

    for k, t in slot_of(d).items():
        if k in by_k:
            files[f"slot:{t}"] = f"`{by_k[k].name}`"
    md = write_print_md(d, out, files)
    return paths + ([md] if md is not None else [])
