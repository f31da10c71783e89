"""The Bambu Studio / OrcaSlicer project of a banded design, laid out as those programs write
their own (read from their loader, src/libslic3r/Format/bbs_3mf.cpp):

* ``3D/3dmodel.model``: one mesh object per filament solid (ids 1..n, slot order), and one
  object (id n + 1) made of them as ``<components>``, the only build item.  The loader
  collects the components of the build item's object (``_generate_current_object_list``)
  and makes one part of each (``_generate_volumes_new``), matching the parts of
  ``model_settings.config`` by sub-object id only; a part given as a triangle range
  (``firstid``/``lastid``) of one mesh matches nothing and the object prints in one colour.
* ``Metadata/model_settings.config``: the object (its name, extruder 1) with one
  ``<part id=`` sub-object id ``>`` per filament solid, its name and 1-based ``extruder``
  (slot t is extruder t + 1), and the plate holding the object.
* The model's ``Application`` metadata starts with ``BambuStudio-``, as the loader wants
  of its own projects.
* No ``project_settings.config``: a project config is the whole preset set of a printer
  (hundreds of keys, per-filament lists, the flush matrix); a partial one is filled with
  another printer's defaults.  Without it the programs keep the printer and filament
  presets the user has chosen, and print.md says which filament goes on which extruder.
* No colour groups (Bambu Studio 2.x turns them into painted faces).
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any
from xml.sax.saxutils import quoteattr

from .parts import CONTENT_TYPES, MODEL, RELS, MeshPart, check_names, model_head, write_objects, zinfo, zip64

if TYPE_CHECKING:
    from ..registry import EmitContext

BAMBU_CONFIG = "Metadata/model_settings.config"
BAMBU_PROJECT = "Metadata/project_settings.config"
#: what the model's Application metadata says (the loader reads projects whose Application
#: starts with "BambuStudio-" as its own)
APPLICATION = "BambuStudio-01.10.00.00"
BAMBU_NS = "http://schemas.bambulab.com/package/2021"


def bambu_model_config(object_id: int, name: str, parts: list[tuple[int, str, int, int]]) -> bytes:
    """``model_settings.config``: the object ``object_id`` and its parts
    (sub-object id, name, extruder, triangle count)."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<config>",
             f'  <object id="{object_id}">',
             f'    <metadata key="name" value={quoteattr(name)}/>',
             '    <metadata key="extruder" value="1"/>']
    for sub, pname, extruder, n_tri in parts:
        lines += [
            f'    <part id="{sub}" subtype="normal_part">',
            f'      <metadata key="name" value={quoteattr(pname)}/>',
            f'      <metadata key="extruder" value="{extruder}"/>',
            f'      <mesh_stat face_count="{n_tri}" edges_fixed="0" degenerate_facets="0" '
            'facets_removed="0" facets_reversed="0" backwards_edges="0"/>',
            "    </part>",
        ]
    lines += ["  </object>", "  <plate>", '    <metadata key="plater_id" value="1"/>',
              '    <metadata key="plater_name" value=""/>', '    <metadata key="locked" value="false"/>',
              "    <model_instance>", f'      <metadata key="object_id" value="{object_id}"/>',
              '      <metadata key="instance_id" value="0"/>',
              f'      <metadata key="identify_id" value="{object_id + 100}"/>',
              "    </model_instance>", "  </plate>", "</config>", ""]
    return "\n".join(lines).encode("utf-8")


def write_bambu_3mf(ctx: EmitContext, path: Path, parts: list[tuple[int, int, Any]],
                    swaps: list[Any] | None = None) -> list[int]:
    """Write the project; ``parts`` are (slot t, palette index k, () -> chunks) in slot
    order; with ``swaps`` (a layer-swap design, swaps.py) every part is on filament 1 and
    the project carries a pause per change.  Returns the slots written (a solid without
    triangles is left out)."""
    from .swaps import BAMBU_SWAPS, bambu_swaps_xml

    d = ctx.design
    check_names(d)
    mesh_parts = [MeshPart(i + 1, f"{d.name}-{t}-{d.palette[k].lstrip('#').lower()}", src)
                  for i, (t, k, src) in enumerate(parts)]
    top = len(parts) + 1
    head = model_head({"BambuStudio": BAMBU_NS},
                      {"Application": APPLICATION, "BambuStudio:3mfVersion": "1"})
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr(zinfo("[Content_Types].xml"), CONTENT_TYPES)
        with zf.open(zinfo(MODEL), "w", force_zip64=zip64(d)) as fh:
            fh.write(("\n".join(head) + "\n").encode("utf-8"))
            counts = write_objects(fh, Path(ctx.out_dir), mesh_parts)
            kept = [(p, n, t) for p, n, (t, _, _) in zip(mesh_parts, counts, parts, strict=True) if n]
            comps = "".join(f'    <component objectid="{p.oid}"/>\n' for p, _, _ in kept)
            fh.write((f'  <object id="{top}" name={quoteattr(d.name)} type="model">\n'
                      f"   <components>\n{comps}   </components>\n  </object>\n </resources>\n"
                      f' <build>\n  <item objectid="{top}"/>\n </build>\n</model>\n'
                      ).encode())
        zf.writestr(zinfo(BAMBU_CONFIG), bambu_model_config(
            top, d.name, [(p.oid, p.name, 1 if swaps is not None else t + 1, n)
                          for p, n, t in kept]))
        if swaps is not None:
            zf.writestr(zinfo(BAMBU_SWAPS), bambu_swaps_xml(swaps))
        zf.writestr(zinfo("_rels/.rels"), RELS)
    return [t for _, _, t in kept]
