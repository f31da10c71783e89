"""Shared fixtures: a tiny valid spec with its images, a CLI runner, stage test doubles.

The test doubles (``fake_backends``) stand in for the optimiser, mesher, emitters and
POV-Ray validation so the pipeline's wiring can be tested in milliseconds; every test that
uses them says so.  Tests marked ``slow`` run the real modules.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from compiler.emit.registry import EmitContext, EmitOptions, Skipped
from compiler.optimize.outcome import Outcome

REPO = Path(__file__).resolve().parent.parent

#: a valid spec; tests patch one thing at a time (line numbers are asserted: keep them)
TINY = """\
name: tiny
surface:
  size_mm: [8, 8]
  bars: [8, 8]
  height_mm: [0.2, 2.0]
  base_mm: 1.0
printer:
  dpi: 254
views:
  - name: front
    azimuth: 270
    elevation: 45
    image: img.png
  - name: back
    azimuth: 90
    elevation: 45
    color: "#000000"
repeat:
  unit: [4, 4]
optimize:
  seed: 0
  effort: draft
outputs: []
"""


def write_images(d: Path) -> None:
    """img.png (checker with a transparent corner), clear.png, img.gif, notimg.txt in d."""
    rng = np.random.default_rng(0)
    a = np.zeros((64, 48, 4), np.uint8)
    a[..., :3] = (rng.random((64, 48, 1)) > 0.5) * 255
    a[..., 3] = 255
    a[8:16, :8, 3] = 0  # top-left corner of the centre crop (rows 8..56)
    Image.fromarray(a, "RGBA").save(d / "img.png")
    Image.fromarray(np.zeros((8, 8, 4), np.uint8), "RGBA").save(d / "clear.png")
    Image.fromarray(a[..., :3], "RGB").save(d / "img.gif")
    (d / "notimg.txt").write_text("not an image\n")
    (d / "img.jpg").write_bytes(b"\xff\xd8\xff\xe0 truncated")


@pytest.fixture
def spec_dir(tmp_path: Path) -> Path:
    """A folder holding tiny.yaml (TINY) and its images."""
    d = tmp_path / "specs"
    d.mkdir()
    write_images(d)
    (d / "tiny.yaml").write_text(TINY)
    return d


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    """``python -m compiler ARGS`` in a subprocess (text output)."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "compiler", *args], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=timeout, check=False)


def tree_hashes(root: Path, skip: tuple[str, ...] = ()) -> dict[str, str]:
    """SHA-256 of every file under root, by relative path."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and p.name not in skip}


# ----------------------------------------------------------------------------- test doubles


FAKE_MESH = types.SimpleNamespace(faces=np.zeros((12, 3), np.int64), vertices=np.zeros((8, 3)))




@pytest.fixture
def fake_backends(monkeypatch: pytest.MonkeyPatch) -> types.SimpleNamespace:
    """TEST DOUBLES for compiler.optimize / mesh / emit / validate (fast wiring tests).

    The fake optimiser returns mid-height bars coloured with each target's mean; fake
    emitters write ``<name>.<fmt>`` text files, "step" raises Skipped; fake validate writes
    renders/<view>.png and returns metrics with a timing entry.
    """
    calls: dict[str, list] = {"optimize": [], "emit": [], "validate": [], "mesh": []}

    def optimize(problem, cfg, progress=None):
        calls["optimize"].append((problem, cfg))
        g = problem.grid
        shape = g.shape if problem.repeat is None else (problem.repeat[1], problem.repeat[0])
        h = np.full(shape, 0.5 * (problem.h_min + problem.h_max))
        mean = np.mean([v.rgb.reshape(-1, 3).mean(axis=0) for v in problem.views], axis=0)
        if progress:
            progress({"stage": "fake", "level": 0, "step": 1, "total": 1, "loss": 0.1})
        # the real record (compiler.optimize.outcome is light), so the double cannot drift from it
        return Outcome(h, np.broadcast_to(mean, (*shape, 3)).copy(), stats={"nfev": 1},
                       timings={"wall_seconds": 0.5})

    def build_mesh(design):
        calls["mesh"].append(design.name)
        return FAKE_MESH

    def check_mesh(mesh):
        assert mesh is FAKE_MESH

    def split_by_palette(mesh):
        return [(0, mesh)]

    def emitter(fmt):
        def emit(ctx):
            calls["emit"].append(fmt)
            if fmt == "step":
                raise Skipped("step", "too many faces for the test")
            p = Path(ctx.out_dir) / f"{ctx.design.name}.{fmt}"
            p.write_text(f"{fmt} {len(ctx.mesh().faces)} triangles\n")
            return [p]
        return emit

    def validate(design, targets, scene, exact_images, options=None):
        calls["validate"].append(options)
        out_dir = Path(scene).parent
        assert set(exact_images) == {t.name for t in targets}
        (Path(out_dir) / "renders").mkdir(exist_ok=True)
        views = {}
        for t in targets:
            Image.new("RGB", (2, 2)).save(Path(out_dir) / "renders" / f"{t.name}.png")
            views[t.name] = {"mse_pov": 0.01, "psnr_pov": 20.0, "pov_seconds": 1.5}
        return {"views": views, "povray": {"seconds": 3.0, "supersample": 4}}

    mods = {
        "compiler.optimize": types.SimpleNamespace(optimize=optimize),
        "compiler.mesh": types.SimpleNamespace(build_mesh=build_mesh, design_mesh=build_mesh, check_mesh=check_mesh,
                                               split_by_palette=split_by_palette),
        "compiler.emit": types.SimpleNamespace(
            EMITTERS={f: emitter(f) for f in ("scad", "step", "3mf", "obj", "pov")},
            EmitContext=EmitContext, EmitOptions=EmitOptions, Skipped=Skipped),
        "compiler.validate.views": types.SimpleNamespace(validate=validate),
    }
    import importlib

    for name, mod in mods.items():
        parent, leaf = name.rsplit(".", 1)
        owner = importlib.import_module(parent)  # the real parent package (compiler, compiler.validate)
        monkeypatch.setitem(sys.modules, name, mod)
        # `from ..validate import views` reads the parent's attribute when the real submodule was
        # imported earlier in this process (another test): replace it there too
        monkeypatch.setattr(owner, leaf, mod, raising=False)
    return types.SimpleNamespace(calls=calls, modules=mods)
