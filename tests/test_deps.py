"""Dependencies declare what is imported (issue 21).

Every third-party top-level module that a compiler/ module imports (at the top or inside a
function) is provided by a distribution named in pyproject.toml's ``dependencies`` or an
optional extra; the import names are mapped to distributions with
``importlib.metadata.packages_distributions()`` (plus the files a distribution installs, for
bare extension modules such as manifold3d that it does not list).  Negative controls: an
undeclared import in a synthetic module is reported, and a declared distribution no module
imports (build123d, once) would be flagged by the converse check.
"""

from __future__ import annotations

import ast
import functools
import importlib.metadata as md
import re
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: declared for what they pull in, not imported by compiler/ (the reason each)
NOT_IMPORTED: dict[str, str] = {}


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def declared(pyproject: Path = ROOT / "pyproject.toml") -> set[str]:
    """Normalised distribution names of dependencies and every optional extra."""
    meta = tomllib.loads(pyproject.read_text())["project"]
    reqs = list(meta.get("dependencies", []))
    for extra in meta.get("optional-dependencies", {}).values():
        reqs += extra
    return {_norm(re.match(r"[A-Za-z0-9_.-]+", r).group(0)) for r in reqs}


def top_imports(root: Path) -> dict[str, str]:
    """Top-level module name -> first file importing it, for absolute imports under root."""
    out: dict[str, str] = {}
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for n in names:
                out.setdefault(n.split(".")[0], str(path.relative_to(root.parent)))
    return out


@functools.cache
def _packages() -> dict[str, list[str]]:
    return md.packages_distributions()


@functools.cache
def distributions_of(module: str) -> set[str]:
    """Normalised names of the installed distributions that provide a top-level module."""
    found = {_norm(d) for d in _packages().get(module, [])}
    if not found:
        for dist in md.distributions():
            for f in dist.files or ():
                if len(f.parts) == 1 and f.name.split(".")[0] == module and f.suffix in (".so", ".pyd", ".py"):
                    found.add(_norm(dist.metadata["Name"]))
    return found


def undeclared(root: Path, own: str, pyproject: Path = ROOT / "pyproject.toml") -> dict[str, str]:
    """Third-party modules imported under root that no declared distribution provides."""
    decl = declared(pyproject)
    bad = {}
    for mod, where in top_imports(root).items():
        if mod == own or mod in sys.stdlib_module_names:
            continue
        dists = distributions_of(mod)
        if not dists & decl:
            bad[mod] = f"{where} (provided by {sorted(dists) or 'nothing installed'})"
    return bad


def test_every_third_party_import_is_declared():
    assert undeclared(ROOT / "compiler", "compiler") == {}


def test_every_declared_runtime_dependency_is_imported():
    """The converse for ``dependencies`` and the ``step`` extra: nothing declared and unused."""
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = meta["dependencies"] + meta["optional-dependencies"]["step"]
    names = {_norm(re.match(r"[A-Za-z0-9_.-]+", r).group(0)) for r in reqs}
    provided = set().union(*(distributions_of(m) for m in top_imports(ROOT / "compiler")))
    assert names - provided - {_norm(n) for n in NOT_IMPORTED} == set()


def test_checker_reports_an_undeclared_import(tmp_path):
    """Negative controls: a module importing an installed but undeclared distribution (cv2, from
    the test extra, left out of this pyproject) is reported; with build123d the only STEP
    dependency, OCP is reported too."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "a.py").write_text("import numpy\n\ndef f():\n    import cv2\n    from OCP.STEPControl import X\n")
    (tmp_path / "pyproject.toml").write_text(
        '[project]\nname = "x"\ndependencies = ["numpy"]\n[project.optional-dependencies]\nstep = ["build123d"]\n')
    bad = undeclared(pkg, "pkg", tmp_path / "pyproject.toml")
    assert set(bad) == {"cv2", "OCP"}, bad
