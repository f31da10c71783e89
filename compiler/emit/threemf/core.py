"""3MF writers: ``<name>.3mf`` of a design written with lib3mf (made byte-deterministic)
or streamed band by band.

* Full colour: one mesh object (the closed 2-manifold of compiler.mesh.build_mesh) with
  per-triangle colours in a 3MF materials-extension colour group, units millimetre.
* Palette: one object whose triangles are the filament solids of
  compiler.mesh.split_by_palette, one after another, each coloured in its filament colour,
  plus ``Metadata/Slic3r_PE_model.config`` (prusa.py), one volume (triangle range) per
  filament with ``extruder`` = position in the palette + 1, because PrusaSlicer ignores
  colour groups (../shared/ECOSYSTEM.md); ``Metadata/model_settings.config`` repeats the
  ranges, which Bambu Studio / OrcaSlicer do not split (bambu.py says why; banded designs
  have a project of their own for them).
* Determinism: lib3mf writes into a memory buffer, which is re-zipped with sorted entries
  (``[Content_Types].xml`` first), a fixed 1980 timestamp and fixed compression.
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
from typing import TYPE_CHECKING, Any
from xml.sax.saxutils import quoteattr

import numpy as np

from ...model.color import rgb8
from ...model.names import HEX_RE, NAME_RE
from .bambu import BAMBU_CONFIG
from .parts import CONTENT_TYPES, GROUP_ID, MODEL, OBJECT_ID, RELS, ZIP64_BARS, triangle_xml, vertex_xml, zinfo
from .prusa import PRUSA_CONFIG, prusa_model_config

if TYPE_CHECKING:
    from ...mesh.build import Mesh
    from ...model.design import Design
    from ..registry import EmitContext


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


def bambu_range_config(object_id: int, name: str, volumes: list[tuple[int, int, str, int]]) -> bytes:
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


def threemf_bytes(design: Design, mesh: Mesh) -> bytes:
    """The 3MF file of a design as bytes (deterministic).

    Parameters
    ----------
    design : Design; with a palette, the object is made of filament parts.
    mesh : Mesh of the design (compiler.mesh.build_mesh), used for full colour.
    """
    from ...mesh.build import split_by_palette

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
    return rezip(data, {PRUSA_CONFIG: prusa_model_config(oid, name, volumes),
                        BAMBU_CONFIG: bambu_range_config(oid, name, volumes)})


# ---------------------------------------------------------------------------------------
# streamed writer (designs above options["mesh_stream_bars"], see compiler.emit.meshio)

def write_3mf_stream(ctx: EmitContext, path: Path,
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
    from ...mesh.stream import colour_ids, part_streams, whole_chunks, whole_colour_table

    d = ctx.design
    name = d.name
    if not NAME_RE.fullmatch(name):
        raise ValueError(f"design name {name!r} does not match [a-z0-9_-]+")
    if d.palette:
        for p in d.palette:
            if not HEX_RE.fullmatch(p):
                raise ValueError(f"palette colour {p!r} is not #rrggbb")
        from ...model.color import hex_to_rgb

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
            ' <resources>', f'  <m:colorgroup id="{GROUP_ID}">']
    head += [f'   <m:color color="#{r:02X}{g:02X}{b:02X}FF"/>' for r, g, b in table.tolist()]
    head += ["  </m:colorgroup>",
             f'  <object id="{OBJECT_ID}" name={quoteattr(name)} type="model" '
             f'pid="{GROUP_ID}" pindex="0">', "   <mesh>", "    <vertices>", ""]
    volumes: list[tuple[int, int, str, int]] = []
    with zipfile.ZipFile(path, "w") as zf, tempfile.TemporaryFile(dir=ctx.out_dir) as tri:
        zf.writestr(zinfo("[Content_Types].xml"), CONTENT_TYPES)
        with zf.open(zinfo(MODEL), "w", force_zip64=nx * ny > ZIP64_BARS) as fh:
            fh.write("\n".join(head).encode("utf-8"))
            nv = nf = 0
            for k, stream in streams:
                f0, v0 = nf, nv
                for ch in stream():
                    if sink is not None:
                        sink(k, ch)
                    fh.write(vertex_xml(ch.vertices))
                    nv += len(ch.vertices)
                    tri.write(triangle_xml(ch.faces + v0, colour_ids(table, ch.colors)))
                    nf += len(ch.faces)
                if k is not None and nf > f0:
                    hexc = d.palette[k].lstrip("#").lower()
                    volumes.append((f0, nf - 1, f"{name}-{k}-{hexc}", k + 1))
            fh.write(b"    </vertices>\n    <triangles>\n")
            tri.seek(0)
            shutil.copyfileobj(tri, fh, 1 << 20)
            fh.write((f"    </triangles>\n   </mesh>\n  </object>\n </resources>\n"
                      f' <build>\n  <item objectid="{OBJECT_ID}"/>\n </build>\n</model>\n'
                      ).encode())
        if volumes:
            zf.writestr(zinfo(PRUSA_CONFIG), prusa_model_config(OBJECT_ID, name, volumes))
            zf.writestr(zinfo(BAMBU_CONFIG), bambu_range_config(OBJECT_ID, name, volumes))
        zf.writestr(zinfo("_rels/.rels"), RELS)
