"""3MF package pieces written by hand (so any size streams, band by band): the fixed
entries, deterministic zip entries, vertex and triangle XML, and a writer of mesh objects
whose vertices go straight into the model entry while their triangles wait in a temporary
file (3MF puts an object's vertices before its triangles).

Used by core (the streamed whole-mesh / palette writer) and by the slicer projects
(prusa, bambu, cura).
"""

from __future__ import annotations

import shutil
import tempfile
import zipfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any
from xml.sax.saxutils import quoteattr

import numpy as np

from ...model.color import hex_to_rgb, rgb8
from ...model.names import HEX_RE, NAME_RE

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
CORE_NS = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"
MATERIAL_NS = "http://schemas.microsoft.com/3dmanufacturing/material/2015/02"
#: resource ids of a one-object model (as lib3mf numbers them)
OBJECT_ID, GROUP_ID = 1, 2
#: above this many bars the model entry may pass 2 GiB: write it as zip64
ZIP64_BARS = 2_000_000


def zinfo(name: str) -> zipfile.ZipInfo:
    """A zip entry with a fixed date, mode and deflate (zlib's default level, as in rezip)."""
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o644 << 16
    info.create_system = 3
    return info


def vertex_xml(v: np.ndarray) -> bytes:
    fmt = '     <vertex x="%.6f" y="%.6f" z="%.6f"/>\n'
    return "".join([fmt % tuple(r) for r in np.asarray(v, np.float64).tolist()]).encode("ascii")


def triangle_xml(f: np.ndarray, ids: np.ndarray | None = None) -> bytes:
    """Triangles (F, 3) vertex ids, with colour ids (F,) into the colour group GROUP_ID."""
    if ids is None:
        fmt = '     <triangle v1="%d" v2="%d" v3="%d"/>\n'
        return "".join([fmt % tuple(r) for r in np.asarray(f, np.int64).tolist()]).encode("ascii")
    fmt = f'     <triangle v1="%d" v2="%d" v3="%d" pid="{GROUP_ID}" p1="%d"/>\n'
    rows = np.column_stack([np.asarray(f, np.int64), np.asarray(ids, np.int64)]).tolist()
    return "".join([fmt % tuple(r) for r in rows]).encode("ascii")


def check_names(design: Any) -> None:
    """Re-check what reaches the files: the design name and palette colours."""
    if not NAME_RE.fullmatch(design.name):
        raise ValueError(f"design name {design.name!r} does not match [a-z0-9_-]+")
    for p in design.palette or ():
        if not HEX_RE.fullmatch(p):
            raise ValueError(f"palette colour {p!r} is not #rrggbb")


def colour_table(design: Any, palette_indices: list[int]) -> np.ndarray:
    """(n, 3) rgb8 of the palette colours, in the order given."""
    return rgb8(np.array([hex_to_rgb(design.palette[k]) for k in palette_indices]))


def model_head(namespaces: dict[str, str] | None = None, metadata: dict[str, str] | None = None
               ) -> list[str]:
    """``<model>`` start (millimetre, the core namespace plus ``namespaces``), its
    ``<metadata>`` and ``<resources>``."""
    ns = "".join(f" xmlns:{k}={quoteattr(v)}" for k, v in (namespaces or {}).items())
    head = ['<?xml version="1.0" encoding="UTF-8"?>',
            f'<model unit="millimeter" xml:lang="en-US" xmlns="{CORE_NS}"{ns}>']
    head += [f" <metadata name={quoteattr(k)}>{v}</metadata>" for k, v in (metadata or {}).items()]
    return [*head, " <resources>"]


@dataclass(frozen=True)
class MeshPart:
    """One mesh object of a model: its id, name, chunks (MeshChunk, faces local to the
    part), the palette index the STL sink gets (None: none), and XML placed in the object
    before its mesh (a ``<metadatagroup>``)."""

    oid: int
    name: str
    chunks: Callable[[], Iterable[Any]]
    key: int | None = None
    metadata: str = ""


def write_objects(fh: IO[bytes], out_dir: Path, parts: list[MeshPart],
                  sink: Callable[[int | None, Any], None] | None = None) -> list[int]:
    """Write each part as its own ``<object>`` (streamed); returns their triangle counts."""
    counts = []
    for part in parts:
        fh.write((f'  <object id="{part.oid}" name={quoteattr(part.name)} type="model">\n'
                  f"{part.metadata}   <mesh>\n    <vertices>\n").encode())
        nf = 0
        with tempfile.TemporaryFile(dir=out_dir) as tri:
            for ch in part.chunks():
                if sink is not None:
                    sink(part.key, ch)
                fh.write(vertex_xml(ch.vertices))
                tri.write(triangle_xml(ch.faces))
                nf += len(ch.faces)
            fh.write(b"    </vertices>\n    <triangles>\n")
            tri.seek(0)
            shutil.copyfileobj(tri, fh, 1 << 20)
        fh.write(b"    </triangles>\n   </mesh>\n  </object>\n")
        counts.append(nf)
    return counts


def zip64(design: Any) -> bool:
    ny, nx = design.grid.shape
    return nx * ny > ZIP64_BARS
