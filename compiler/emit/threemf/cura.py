"""The Cura project of a banded design: one mesh object per filament solid, each a build
item, carrying ``cura:extruder_nr`` (0-based: slot t is extruder t) in its
``<metadatagroup>``, the namespace Cura's 3MF reader (libSavitar ``SceneNode``, through
plugins/3MFReader/ThreeMFReader.py) takes for its own settings
(``http://software.ultimaker.com/xml/cura/3mf/2015/10``).  Cura sets each object's extruder
from it; the objects keep their places (select them all and "Merge models" keeps them
aligned when moved).
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .parts import CONTENT_TYPES, MODEL, RELS, MeshPart, check_names, model_head, write_objects, zinfo, zip64

if TYPE_CHECKING:
    from ..registry import EmitContext

CURA_NS = "http://software.ultimaker.com/xml/cura/3mf/2015/10"


def extruder_metadata(t: int) -> str:
    """The ``<metadatagroup>`` that puts an object on Cura's extruder t (0-based)."""
    return ("   <metadatagroup>\n"
            f'    <metadata name="cura:extruder_nr" preserve="true" type="xs:string">{int(t)}'
            "</metadata>\n   </metadatagroup>\n")


def write_cura_3mf(ctx: EmitContext, path: Path, parts: list[tuple[int, int, Any]]) -> list[int]:
    """Write the project; ``parts`` are (slot t, palette index k, () -> chunks) in slot
    order.  Returns the slots written (a solid without triangles is left out)."""
    d = ctx.design
    check_names(d)
    mesh_parts = [MeshPart(i + 1, f"{d.name}-{t}-{d.palette[k].lstrip('#').lower()}", src,
                           metadata=extruder_metadata(t))
                  for i, (t, k, src) in enumerate(parts)]
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr(zinfo("[Content_Types].xml"), CONTENT_TYPES)
        with zf.open(zinfo(MODEL), "w", force_zip64=zip64(d)) as fh:
            fh.write(("\n".join(model_head({"cura": CURA_NS})) + "\n").encode("utf-8"))
            counts = write_objects(fh, Path(ctx.out_dir), mesh_parts)
            items = "".join(f'  <item objectid="{p.oid}"/>\n'
                            for p, n in zip(mesh_parts, counts, strict=True) if n)
            fh.write(f" </resources>\n <build>\n{items} </build>\n</model>\n".encode())
        zf.writestr(zinfo("_rels/.rels"), RELS)
    return [t for (t, _, _), n in zip(parts, counts, strict=True) if n]
