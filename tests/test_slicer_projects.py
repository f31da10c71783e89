"""The slicer projects of a banded design, read by the rules of the programs that open them
(issue 23 findings 1, 3, 4; issue 25 item 7).

* Bambu Studio / OrcaSlicer (``-bambu.3mf``): read as their loader does
  (src/libslic3r/Format/bbs_3mf.cpp): the build item's object, its components collected
  (``_generate_current_object_list``), one part per component matched to the
  ``model_settings.config`` part of the same sub-object id (``_generate_volumes_new``; a
  part given as a triangle range has sub-object id -1 and matches nothing), a lone volume
  losing its extruder; every filament must be its own part on its own 1-based extruder.
* PrusaSlicer (``<name>.3mf``): the stock MK3S MMU2S printer (bed, flavour, start G-code),
  and the filaments' own types and temperatures, down to the G-code it slices.
* Cura (``-cura.3mf``): one object per filament with ``cura:extruder_nr`` in Cura's
  namespace, read as libSavitar's SceneNode reads it.
* Filament types: an unknown type in a filament list is a SpecError naming the allowed ones.

No reference files; nothing to regenerate.
"""

from __future__ import annotations

import re
import shutil
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_mesh import PALETTE, independent_edge_check
from test_slicer import _banded, _run

from compiler.emit import EMITTERS, EmitContext
from compiler.errors import SpecError
from compiler.fdm.printing import slots

CORE = "{http://schemas.microsoft.com/3dmanufacturing/core/2015/02}"
CURA_NS = "http://software.ultimaker.com/xml/cura/3mf/2015/10"


def _emit(tmp_path: Path, design=None, **options) -> dict[str, Path]:
    d = design or _banded(n=8)
    paths = EMITTERS["3mf"](EmitContext(d, tmp_path, options=options))
    return {p.name: p for p in paths}


def _objects(model: bytes) -> tuple[dict[int, dict], list[int], dict[str, str]]:
    """(objects by id: {"mesh": (verts, tris) or None, "components": [ids]}, build item
    object ids, model metadata)."""
    root = ET.fromstring(model)
    objs = {}
    for o in root.iter(f"{CORE}object"):
        mesh = o.find(f"{CORE}mesh")
        geo = None
        if mesh is not None:
            v = np.array([[float(x.get(a)) for a in "xyz"] for x in mesh.iter(f"{CORE}vertex")])
            t = np.array([[int(x.get(a)) for a in ("v1", "v2", "v3")]
                          for x in mesh.iter(f"{CORE}triangle")], np.int64)
            geo = (v, t)
        comps = [int(c.get("objectid")) for c in o.iter(f"{CORE}component")]
        objs[int(o.get("id"))] = {"mesh": geo, "components": comps, "name": o.get("name"),
                                  "xml": o}
    items = [int(i.get("objectid")) for i in root.iter(f"{CORE}item")]
    meta = {m.get("name"): (m.text or "") for m in root.findall(f"{CORE}metadata")}
    return objs, items, meta


def bambu_volumes(path: Path) -> tuple[list[dict], dict[str, str]]:
    """The volumes Bambu Studio / OrcaSlicer make of a 3MF: [{"name", "extruder",
    "mesh"}] per build item's object, by bbs_3mf.cpp's rules; and the model metadata."""
    with zipfile.ZipFile(path) as z:
        objs, items, meta = _objects(z.read("3D/3dmodel.model"))
        config = ET.fromstring(z.read("Metadata/model_settings.config"))
    out = []
    for item in items:
        sub, queue = [], [item]
        while queue:  # _generate_current_object_list
            oid = queue.pop(0)
            if objs[oid]["components"]:
                queue += objs[oid]["components"]
            elif objs[oid]["mesh"] is not None:
                sub.append(oid)
        obj_cfg = next(o for o in config.iter("object") if int(o.get("id")) == item)
        obj_meta = {m.get("key"): m.get("value") for m in obj_cfg.findall("metadata")}
        parts = []
        for p in obj_cfg.iter("part"):
            # VolumeMetadata(first, last, ...) has subobject_id -1: a range matches no sub-object
            sid = -1 if p.get("lastid") not in (None, "0") else int(p.get("id"))
            parts.append((sid, {m.get("key"): m.get("value") for m in p.findall("metadata")}))
        vols = []
        for s in sub:  # _generate_volumes_new: parts by sub-object id only
            md = next((m for sid, m in parts if sid == s), {})
            vols.append({"name": md.get("name", objs[item]["name"]),
                         "extruder": int(md.get("extruder", obj_meta.get("extruder", 1))),
                         "mesh": objs[s]["mesh"]})
        if len(vols) == 1:  # a lone volume's extruder is erased: the object's
            vols[0]["extruder"] = int(obj_meta.get("extruder", 1))
        out += vols
    return out, meta


def test_bambu_project_has_one_part_per_filament(tmp_path):
    """Finding 1: by the loader's rules, every filament solid is a part of one object, on
    extruder slot + 1, named with its colour; no colour groups, no partial project config."""
    d = _banded(n=8)
    files = _emit(tmp_path, d)
    path = files["slice-bands-bambu.3mf"]
    vols, meta = bambu_volumes(path)
    order = slots(d)
    assert meta.get("Application", "").startswith("BambuStudio-")
    assert [v["extruder"] for v in vols] == [t + 1 for t in range(len(order))]
    assert [v["name"] for v in vols] == [f"slice-bands-{t}-{d.palette[k].lstrip('#')}"
                                         for t, k in enumerate(order)]
    for v in vols:
        independent_edge_check(*v["mesh"])
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
        assert b"colorgroup" not in z.read("3D/3dmodel.model")
    # a project config is a printer's whole preset set or none: this one carries none
    assert "Metadata/project_settings.config" not in names


def test_bambu_reader_sees_one_colour_in_a_triangle_range_file(tmp_path):
    """Negative control of the reader above: a file whose parts are triangle ranges of one
    mesh (the layout before the fix) loads as one volume on extruder 1."""
    files = _emit(tmp_path)
    src = files["slice-bands-bambu.3mf"]
    with zipfile.ZipFile(src) as z:
        objs, _, _ = _objects(z.read("3D/3dmodel.model"))
    meshes = [o["mesh"] for o in objs.values() if o["mesh"] is not None]
    verts, tris, ranges, nv = [], [], [], 0
    for v, t in meshes:
        ranges.append((sum(len(x) for x in tris), sum(len(x) for x in tris) + len(t) - 1))
        verts.append(v)
        tris.append(t + nv)
        nv += len(v)
    vx = "".join(f'<vertex x="{a}" y="{b}" z="{c}"/>' for a, b, c in np.vstack(verts))
    tx = "".join(f'<triangle v1="{a}" v2="{b}" v3="{c}"/>' for a, b, c in np.vstack(tris))
    model = (f'<model xmlns="{CORE[1:-1]}"><metadata name="Application">BambuStudio-1</metadata>'
             f'<resources><object id="1" type="model"><mesh><vertices>{vx}</vertices>'
             f"<triangles>{tx}</triangles></mesh></object></resources>"
             '<build><item objectid="1"/></build></model>')
    parts = "".join(f'<part id="{i + 1}" firstid="{a}" lastid="{b}"><metadata key="extruder" '
                    f'value="{i + 1}"/></part>' for i, (a, b) in enumerate(ranges))
    config = f'<config><object id="1"><metadata key="extruder" value="1"/>{parts}</object></config>'
    bad = tmp_path / "ranges.3mf"
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr("3D/3dmodel.model", model)
        z.writestr("Metadata/model_settings.config", config)
    vols, _ = bambu_volumes(bad)
    assert [v["extruder"] for v in vols] == [1]


def _config(path: Path) -> dict[str, str]:
    with zipfile.ZipFile(path) as z:
        text = z.read("Metadata/Slic3r_PE.config").decode()
    return dict(re.findall(r"^; (\w+) = (.*)$", text, re.M)), text


def _petg(d):
    fils = [{"color": c, "brand": "X", "name": f"n{i}", "type": "PETG", "td_mm": None}
            for i, c in enumerate(d.palette)]
    spec = dict(d.spec, printer=dict(d.spec["printer"], filaments=fils))
    return replace(d, spec=spec)


def test_prusa_project_is_a_stock_printer_with_the_filaments(tmp_path):
    """Finding 4 and issue 25 item 7: the project is PrusaSlicer's stock MK3S MMU2S (bed 250 x
    210, Marlin, heated bed, a start G-code that heats, homes and levels), says so, and
    carries the filaments' colours, types and temperatures, one per slot."""
    d = _petg(_banded(n=8))
    keys, text = _config(_emit(tmp_path, d)["slice-bands.3mf"])
    n = max(len(slots(d)), 5)
    assert "Original Prusa i3 MK3S & MK3S+ MMU2S" in text.splitlines()[1]
    assert keys["printer_settings_id"] == "Original Prusa i3 MK3S & MK3S+ MMU2S"
    assert keys["bed_shape"] == "0x0,250x0,250x210,0x210"
    assert keys["gcode_flavor"] == "marlin" and keys["printer_model"] == "MK3SMMU2S"
    assert "G28" in keys["start_gcode"] and "M190 S[first_layer_bed_temperature]" in keys["start_gcode"]
    used = len(slots(d))
    assert keys["filament_type"].split(";")[:used] == ["PETG"] * used
    assert keys["temperature"].split(",")[:used] == ["240"] * used
    assert keys["first_layer_bed_temperature"].split(",")[:used] == ["85"] * used
    assert keys["filament_colour"].split(";")[:used] == [d.palette[k].upper() for k in slots(d)]
    for k in ("nozzle_diameter", "temperature", "bed_temperature", "retract_length"):
        assert len(keys[k].split(",")) == n, k
    assert len(keys["filament_type"].split(";")) == n


@pytest.mark.prusaslicer
@pytest.mark.skipif(shutil.which("prusa-slicer") is None, reason="prusa-slicer not installed")
def test_prusa_project_slices_with_the_filaments_temperatures(tmp_path):
    """The G-code PrusaSlicer slices from the project as it opens heats the PETG bed and nozzle."""
    d = _petg(_banded(n=8))
    path = _emit(tmp_path, d)["slice-bands.3mf"]
    out = tmp_path / "p.gcode"
    res = _run(["--export-gcode", "-o", str(out), str(path)], tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    g = out.read_text()
    assert re.search(r"^M190 S85", g, re.M) and re.search(r"^M109 S230", g, re.M)
    assert re.search(r"^M862.3 P \"MK3SMMU2S\"", g, re.M)
    assert "; filament_type = PETG;PETG;PETG;PETG" in g
    assert set(re.findall(r"^T(\d+)\s*$", g, re.M)) == {"0", "1", "2", "3"}


def cura_objects(path: Path) -> list[tuple[int, str, tuple]]:
    """(extruder_nr, name, mesh) of every build item, as libSavitar's SceneNode reads its
    settings: ``<metadatagroup><metadata name="P:extruder_nr">`` with P bound to Cura's
    namespace."""
    with zipfile.ZipFile(path) as z:
        raw = z.read("3D/3dmodel.model")
    objs, items, _ = _objects(raw)
    prefixes = {m.group(1) for m in re.finditer(rb'xmlns:(\w+)="([^"]+)"', raw)
                if m.group(2).decode() == CURA_NS}
    out = []
    for i in items:
        o = objs[i]
        nr = None
        for md in o["xml"].iter(f"{CORE}metadata"):
            pre, _, key = md.get("name").partition(":")
            if key == "extruder_nr" and pre.encode() in prefixes:
                nr = int(md.text)
        out.append((nr, o["name"], o["mesh"]))
    return out


def test_cura_project_puts_each_filament_on_its_extruder(tmp_path):
    """Finding 3: the Cura 3MF has one closed object per filament, on extruder t (0-based)."""
    d = _banded(n=8)
    objs = cura_objects(_emit(tmp_path, d)["slice-bands-cura.3mf"])
    assert [(nr, name) for nr, name, _ in objs] == [
        (t, f"slice-bands-{t}-{d.palette[k].lstrip('#')}") for t, k in enumerate(slots(d))]
    for _, _, mesh in objs:
        independent_edge_check(*mesh)


def test_every_project_reads_strictly_in_lib3mf(tmp_path):
    import lib3mf

    files = _emit(tmp_path, _banded(n=8))
    for name in ("slice-bands.3mf", "slice-bands-bambu.3mf", "slice-bands-cura.3mf",
                 "slice-bands-color.3mf"):
        model = lib3mf.get_wrapper().CreateModel()
        reader = model.QueryReader("3mf")
        reader.SetStrictModeActive(True)
        reader.ReadFromFile(str(files[name]))
        assert reader.GetWarningCount() == 0, name


def test_unknown_filament_type_is_refused(tmp_path):
    from compiler.fdm.filaments import read_filaments

    f = tmp_path / "f.csv"
    f.write_text("Brand,Type,Color\nA,PLA+,#ffffff\nB,Silk PLA,#000000\nC,PETG-CF,#ff0000\n")
    assert [x.type for x in read_filaments(f)] == ["PLA+", "Silk PLA", "PETG-CF"]
    f.write_text("Brand,Type,Color\nA,PLA,#ffffff\nB,Unobtainium,#000000\n")
    with pytest.raises(SpecError, match=r"unknown filament type 'Unobtainium'.*PLA, PETG, ABS") as e:
        read_filaments(f)
    assert e.value.line == 3 and "Type" in str(e.value)


def test_palette_of_colours_prints_pla():
    from compiler.fdm.materials import DEFAULT, design_materials, material_of

    assert material_of("") is DEFAULT and material_of("petg").type == "PETG"
    assert material_of("TPU 95A").type == "FLEX" and material_of("wood") is None
    assert [m.type for m in design_materials(_banded(n=8), list(PALETTE))] == ["PLA"] * 4
