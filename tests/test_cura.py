"""The Cura route (issue 23 finding 3): files read by vertex position stay 2-manifold.

STL has no vertex identity and CuraEngine merges vertices within 0.03 mm
(``vertex_meld_distance``, src/mesh.cpp), which Cura also does with the 3MF's meshes it
sends the engine.  The band solids carry one vertex copy per sheet where solids touch along
an edge or at a point (compiler/mesh/stacks.py); at one position, merged, they made edges
used by four triangles ("Mesh has overlapping faces!").  The per-filament STLs and the Cura
3MF move each copy ``stacks.SEPARATION_MM`` into its own solid:

* every link configuration's copies get directions at least 1.63 apart (so copies end at
  least 0.08 mm apart, beyond the 0.03 mm meld), none zero;
* random stacks, merged within 0.03 mm in float32 as an STL stores them, use every edge
  exactly twice, with the same triangles and no triangle turned over; unseparated, four;
* the emitted STLs and the Cura 3MF's objects of a 16 x 16 banded design likewise;
* (marker ``curaengine``) CuraEngine 4.13 slices the four STLs as one four-extruder job with
  tests/data/cura-4.13-defaults.def.json: no "overlapping faces" warning (the unseparated
  STLs give it), every extruder T0..T3 in the G-code, and "Empty extruder plan" at most once
  per extruder after the first (its first plan, see docs/outputs-fdm.md).

No reference files; nothing to regenerate.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from test_slicer import _banded

from compiler.emit import EMITTERS, EmitContext
from compiler.emit.stl import read_stl, stl_bytes
from compiler.mesh.build import band_stacks
from compiler.mesh.stacks import COPY_DIRS, LINK_TABLE, SEPARATION_MM, mesh_stacks, stacks_of

MELD_MM = 0.03  # CuraEngine's vertex_meld_distance
CORE = "{http://schemas.microsoft.com/3dmanufacturing/core/2015/02}"
DEFAULTS = Path(__file__).parent / "data" / "cura-4.13-defaults.def.json"


def welded_edge_uses(corners: np.ndarray) -> Counter:
    """{uses: number of edges} after merging corners (F, 3, 3) within MELD_MM, in float32
    (written without the mesher: KD-tree pairs, connected components)."""
    pts = np.asarray(corners, np.float32).astype(np.float64).reshape(-1, 3)
    pairs = cKDTree(pts).query_pairs(MELD_MM, output_type="ndarray")
    graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                          shape=(len(pts), len(pts)))
    _, label = connected_components(graph, directed=False)
    tri = label.reshape(-1, 3)
    assert np.all((tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2]))
    edges = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    _, uses = np.unique(edges, axis=0, return_counts=True)
    return Counter(uses.tolist())


def test_copy_directions_are_apart():
    for cfg in range(256):
        n = int(LINK_TABLE[cfg].max()) + 1
        dirs = COPY_DIRS[cfg, :n]
        if n < 2:
            assert not dirs.any()
            continue
        np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0)
        gaps = [np.linalg.norm(dirs[a] - dirs[b]) for a in range(n) for b in range(a + 1, n)]
        assert min(gaps) > 1.6, (cfg, gaps)


def _random_stacks(rng: np.random.Generator, n: int):
    cells, z0, z1 = [], [], []
    for i in range(n * n):
        z = 0.0
        for _ in range(int(rng.integers(0, 4))):
            a = z + 0.2 * int(rng.integers(0, 3))
            b = a + 0.2 * int(rng.integers(1, 4))
            cells.append(i)
            z0.append(a)
            z1.append(b)
            z = b
    return stacks_of(1.0, float(n), (n, n), np.array(cells), np.array(z0), np.array(z1))


@pytest.mark.parametrize("seed", range(6))
def test_separated_stacks_weld_to_a_2_manifold(seed):
    s = _random_stacks(np.random.default_rng(seed), 6)
    v0, f0 = mesh_stacks(s, band_rows=2)
    v, f = mesh_stacks(s, band_rows=2, separate=SEPARATION_MM)
    np.testing.assert_array_equal(f, f0)  # the same triangles, only copies moved
    moved = np.linalg.norm(v - v0, axis=1)
    assert moved.max() == pytest.approx(SEPARATION_MM) and set(np.round(moved, 12)) <= {
        0.0, round(SEPARATION_MM, 12)}
    n0 = np.cross(v0[f][:, 1] - v0[f][:, 0], v0[f][:, 2] - v0[f][:, 0])
    n1 = np.cross(v[f][:, 1] - v[f][:, 0], v[f][:, 2] - v[f][:, 0])
    assert np.all(np.einsum("ij,ij->i", n0, n1) > 0), "a triangle turned over"
    assert set(welded_edge_uses(v[f])) == {2}
    assert 4 in welded_edge_uses(v0[f])  # negative control: merged copies share edges


def _emitted(tmp_path: Path):
    d = _banded()
    paths = {p.name: p for p in EMITTERS["3mf"](EmitContext(d, tmp_path))}
    stls = [paths[n] for n in sorted(paths) if re.fullmatch(r"slice-bands-\d-[0-9a-f]{6}\.stl", n)]
    assert len(stls) == 4
    return d, paths, stls


def test_filament_stls_and_cura_3mf_weld_to_2_manifolds(tmp_path):
    d, paths, stls = _emitted(tmp_path)
    for p in stls:
        corners, _ = read_stl(p.read_bytes())
        assert set(welded_edge_uses(corners)) == {2}, p.name
    with zipfile.ZipFile(paths["slice-bands-cura.3mf"]) as z:
        root = ET.fromstring(z.read("3D/3dmodel.model"))
    objects = list(root.iter(f"{CORE}object"))
    assert len(objects) == 4
    for o in objects:
        v = np.array([[float(x.get(a)) for a in "xyz"] for x in o.iter(f"{CORE}vertex")])
        t = np.array([[int(x.get(a)) for a in ("v1", "v2", "v3")]
                      for x in o.iter(f"{CORE}triangle")])
        assert set(welded_edge_uses(v[t])) == {2}, o.get("name")
    # negative control: the same solids unseparated, as the STLs were written before
    unseparated = [welded_edge_uses((lambda vf: vf[0][vf[1]])(mesh_stacks(st)))
                   for _, st in band_stacks(d)]
    assert all(4 in u for u in unseparated)


def _cura(stls: list[Path], out: Path) -> tuple[str, str]:
    cmd = ["CuraEngine", "slice", "-j", str(DEFAULTS), "-s", f"machine_extruder_count={len(stls)}"]
    for t, p in enumerate(stls):
        cmd += [f"-e{t}", "-l", str(p)]
    res = subprocess.run([*cmd, "-o", str(out)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    return res.stdout + res.stderr, out.read_text()


@pytest.mark.curaengine
@pytest.mark.skipif(shutil.which("CuraEngine") is None, reason="CuraEngine not installed")
def test_curaengine_slices_the_filament_stls_as_one_job(tmp_path):
    d, _, stls = _emitted(tmp_path)
    log, gcode = _cura(stls, tmp_path / "cura.gcode")
    assert "Mesh has overlapping faces" not in log
    assert set(re.findall(r"^T(\d+)\s*$", gcode, re.M)) == {"0", "1", "2", "3"}
    # CuraEngine 4.13's LayerPlanBuffer: an extruder's first plan starts at its print
    # temperature, so insertPrintTempCommand has none to add (docs/outputs-fdm.md)
    assert log.count("Empty extruder plan detected") <= len(stls) - 1
    # negative control: the unseparated solids, as STL, give the warning
    old = []
    for t, (_, st) in enumerate(band_stacks(d)):
        old.append(tmp_path / f"old-{t}.stl")
        old[-1].write_bytes(stl_bytes(*mesh_stacks(st)))
    log, _ = _cura(old, tmp_path / "old.gcode")
    assert "Mesh has overlapping faces" in log
