"""The shape of compiler/: import graph, layers, private names, module and function sizes, one
copy of each shared helper (docs/INTERNALS.md states these rules and the exceptions kept).

Everything is read with ``ast`` from the source files, so the checks see lazy imports inside
functions too.  Negative controls feed each checker a small synthetic package that breaks its
rule and assert that it is caught.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "compiler"
#: longest function body allowed in compiler/ (docs/INTERNALS.md lists any exception)
MAX_FUNCTION_LINES = 80
MAX_PIPELINE_LINES = 300
#: longest module allowed in compiler/ (STYLE.md 14: split above ~600)
MAX_MODULE_LINES = 600
#: the layers (docs/INTERNALS.md, "Layers"): package -> the packages its modules may import.
#: Every module may import compiler.errors and compiler (the root: __version__ only);
#: compiler.__main__ is the cli.  model <- render <- optimize <- build <- cli, with the
#: feature packages placed between: emitters and mesh read the model only.
LAYERS: dict[str, frozenset[str]] = {
    "model": frozenset(),
    "fdm": frozenset({"model"}),
    "spec": frozenset({"model", "fdm"}),
    "render": frozenset({"model"}),
    "mesh": frozenset({"model"}),
    "optimize": frozenset({"model", "fdm", "render"}),
    "emit": frozenset({"model", "mesh", "fdm"}),
    "validate": frozenset({"model", "emit"}),
    "report": frozenset({"model", "fdm", "render"}),
    "build": frozenset({"model", "fdm", "spec", "render", "mesh", "optimize", "emit", "validate", "report"}),
    "cli": frozenset({"model", "fdm", "spec", "render", "mesh", "optimize", "emit", "validate", "report",
                      "build"}),
}
ANYWHERE = frozenset({"errors", "compiler"})
#: THE known violations of the size and layer rules, each with its reason; to be emptied (a
#: fixed entry fails test_known_violations_are_still_violations, so delete it then).  Keys:
#: "size <file>" or "layer <importing module or package> -> <imported module>".
KNOWN_VIOLATIONS: dict[str, str] = {
}
#: helpers that must be defined exactly once in compiler/ (issue 12)
SHARED = ("psnr", "weighted_mse", "save_png", "save_rgba_png", "hex_to_rgb", "rgb8", "agreement",
          "NAME_RE", "HEX_RE")


def modules(root: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every .py under ``root`` (a package folder)."""
    out = {}
    for p in sorted(root.rglob("*.py")):
        parts = list(p.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def imports(name: str, path: Path, known: set[str]) -> list[tuple[str, list[str], int]]:
    """(imported module, imported names, line) for every import in a module, lazy ones
    included; ``from pkg import sub`` counts as importing ``pkg.sub`` when that is a module."""
    is_pkg = path.name == "__init__.py"
    base = name.split(".") if is_pkg else name.split(".")[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                up = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                mod = ".".join(up + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            names = [a.name for a in node.names]
            subs = [f"{mod}.{n}" for n in names if f"{mod}.{n}" in known]
            out.append((mod, [n for n in names if f"{mod}.{n}" not in known], node.lineno))
            out += [(s, [], node.lineno) for s in subs]
    return out


def graph(root: Path) -> dict[str, set[str]]:
    """Module -> the package modules it imports (a package's import runs its __init__ too)."""
    mods = modules(root)
    known = set(mods)
    g: dict[str, set[str]] = {}
    for name, path in mods.items():
        deps = set()
        for mod, _, _ in imports(name, path, known):
            if mod in known and mod != name:
                deps.add(mod)
        g[name] = deps
    return g


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(g.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def _is_ancestor(pkg: str, mod: str) -> bool:
    return mod.startswith(pkg + ".")


def import_cycles(root: Path) -> list[list[str]]:
    """Import cycles, not counting a package importing its own submodules (its __init__
    re-exporting them) nor a submodule importing its parent package's siblings through it."""
    g = graph(root)
    pruned = {m: {d for d in deps if not _is_ancestor(m, d) and not _is_ancestor(d, m)}
              for m, deps in g.items()}
    return cycles(pruned)


def private_imports(root: Path) -> list[str]:
    """``from x import _y`` between package modules."""
    mods = modules(root)
    known = set(mods)
    bad = []
    for name, path in mods.items():
        for mod, names, line in imports(name, path, known):
            if mod in known and mod != name:
                bad += [f"{path.relative_to(root.parent)}:{line} imports {mod}.{n}"
                        for n in names if n.startswith("_") and not n.startswith("__")]
    return bad


def long_functions(root: Path, limit: int) -> list[str]:
    out = []
    for p in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > limit:
                    out.append(f"{p.relative_to(root.parent)}::{node.name} ({n} lines)")
    return out


def definitions(root: Path, names: tuple[str, ...]) -> dict[str, list[str]]:
    """Where each name is defined (def, class or module-level assignment)."""
    found: dict[str, list[str]] = {n: [] for n in names}
    for p in sorted(root.rglob("*.py")):
        tree = ast.parse(p.read_text())
        for node in tree.body:
            targets = []
            if isinstance(node, ast.FunctionDef | ast.ClassDef):
                targets = [node.name]
            elif isinstance(node, ast.Assign):
                targets = [t.id for t in node.targets if isinstance(t, ast.Name)]
            for t in targets:
                if t in found:
                    found[t].append(str(p.relative_to(root.parent)))
    return found


def long_modules(root: Path, limit: int) -> list[str]:
    """Modules over ``limit`` lines, as "size <file>"."""
    out = []
    for p in sorted(root.rglob("*.py")):
        if len(p.read_text().splitlines()) > limit:
            out.append(f"size {p.relative_to(root.parent)}")
    return out


def layer_of(module: str) -> str:
    """The layer of a dotted module name: its package under the root, "cli" for __main__."""
    parts = module.split(".")
    if len(parts) == 1:
        return "compiler"
    return "cli" if parts[1] == "__main__" else parts[1]


def layer_violations(root: Path, layers: dict[str, frozenset[str]], known: dict[str, str]) -> list[str]:
    """Imports that cross the layers, as "layer <module> -> <imported>", but those that a key of
    ``known`` covers ("layer <module or a package above it> -> <imported>")."""
    out = []
    for mod, deps in sorted(graph(root).items()):
        src = layer_of(mod)
        for dep in sorted(deps):
            dst = layer_of(dep)
            if dst == src or dst in ANYWHERE or dst in layers.get(src, frozenset()):
                continue
            parts = mod.split(".")
            keys = {f"layer {'.'.join(parts[:i])} -> {dep}" for i in range(2, len(parts) + 1)}
            if not keys & set(known):
                out.append(f"layer {mod} -> {dep}")
    return out


def kept_exceptions() -> set[str]:
    """Function names docs/INTERNALS.md keeps above the size rule (its 'Long functions' list)."""
    text = (ROOT / "docs" / "INTERNALS.md").read_text()
    part = text.split("## Long functions", 1)[-1].split("\n## ", 1)[0] if "## Long functions" in text else ""
    return set(re.findall(r"`(compiler/[\w/]+\.py::\w+)`", part))


# ----------------------------------------------------------------------------- the rules


def test_no_import_cycles() -> None:
    assert import_cycles(PKG) == []


def test_no_private_names_imported_across_modules() -> None:
    assert private_imports(PKG) == []


def test_pipeline_is_the_stage_list() -> None:
    n = len((PKG / "build" / "pipeline.py").read_text().splitlines())
    assert n <= MAX_PIPELINE_LINES, f"pipeline.py has {n} lines"


def test_no_long_functions_but_the_listed_ones() -> None:
    found = {f.split(" (")[0]: f for f in long_functions(PKG, MAX_FUNCTION_LINES)}
    unlisted = sorted(v for k, v in found.items() if k not in kept_exceptions())
    assert not unlisted, f"functions over {MAX_FUNCTION_LINES} lines: {unlisted}"


def test_no_long_modules() -> None:
    found = [f for f in long_modules(PKG, MAX_MODULE_LINES) if f not in KNOWN_VIOLATIONS]
    assert not found, f"modules over {MAX_MODULE_LINES} lines: {found}"


def test_layers() -> None:
    assert set(LAYERS) | {"errors", "compiler"} >= {layer_of(m) for m in modules(PKG)}, "a package has no layer"
    assert layer_violations(PKG, LAYERS, KNOWN_VIOLATIONS) == []


def test_known_violations_are_still_violations() -> None:
    """An entry of KNOWN_VIOLATIONS that no longer happens is deleted (the list only shrinks)."""
    sizes = set(long_modules(PKG, MAX_MODULE_LINES))
    crossing = layer_violations(PKG, LAYERS, {})
    stale = []
    for key in KNOWN_VIOLATIONS:
        if key.startswith("size "):
            hit = key in sizes
        else:
            src, dep = key.removeprefix("layer ").split(" -> ")
            hit = any(c.startswith(f"layer {src}") and c.endswith(f" -> {dep}") for c in crossing)
        if not hit:
            stale.append(key)
    assert not stale, f"fixed, delete from KNOWN_VIOLATIONS: {stale}"


def test_one_copy_of_each_shared_helper() -> None:
    found = definitions(PKG, SHARED)
    assert {n: v for n, v in found.items() if len(v) != 1} == {}


# ----------------------------------------------------------------------------- negative controls


def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "pkg"
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return root


def test_checkers_catch_what_they_forbid(tmp_path: Path) -> None:
    root = _package(tmp_path, {
        "__init__.py": "",
        "a.py": "from .b import f\n\ndef _hidden():\n    pass\n",
        "b.py": "def f():\n    from .a import _hidden\n" + "    x = 1\n" * 90,
        "sub/__init__.py": "from .c import g\n",
        "sub/c.py": "from ..a import _hidden\n\ndef g():\n    pass\n\ndef psnr():\n    pass\n",
        "sub/d.py": "def psnr():\n    pass\n",
    })
    assert import_cycles(root) == [["pkg.a", "pkg.b"]]
    assert len(private_imports(root)) == 2
    assert long_functions(root, MAX_FUNCTION_LINES) == ["pkg/b.py::f (92 lines)"]
    assert definitions(root, ("psnr",)) == {"psnr": ["pkg/sub/c.py", "pkg/sub/d.py"]}


@pytest.mark.parametrize("code", ["from . import sub\n", "import pkg.sub.c\n"])
def test_a_package_importing_its_submodules_is_not_a_cycle(tmp_path: Path, code: str) -> None:
    root = _package(tmp_path, {"__init__.py": code, "sub/__init__.py": "from .c import g\n",
                               "sub/c.py": "def g():\n    pass\n"})
    assert import_cycles(root) == []


def test_size_and_layer_rules_catch_what_they_forbid(tmp_path: Path) -> None:
    """A 601-line module; a model module importing render, an emitter importing the optimiser
    (lazily) and build importing the cli are caught; the allowed direction and errors are not;
    a known violation is skipped only for the module or package it names."""
    root = _package(tmp_path, {
        "__init__.py": "",
        "errors.py": "",
        "__main__.py": "from .build import run\n",
        "model/__init__.py": "", "model/geo.py": "from ..render.exact import f\nfrom ..errors import x\n",
        "render/__init__.py": "", "render/exact.py": "from ..model import geo\n",
        "optimize/__init__.py": "", "optimize/run.py": "from ..render.exact import f\n" + "x = 1\n" * 600,
        "emit/__init__.py": "", "emit/stl.py": "def f():\n    from ..optimize.run import g\n",
        "emit/obj.py": "from ..optimize.run import g\n",
        "build/__init__.py": "", "build/run.py": "from .. import __main__\nfrom ..emit import stl\n",
    })
    assert long_modules(root, MAX_MODULE_LINES) == ["size pkg/optimize/run.py"]
    assert long_modules(root, 601) == []
    assert layer_violations(root, LAYERS, {}) == [
        "layer pkg.build.run -> pkg.__main__", "layer pkg.emit.obj -> pkg.optimize.run",
        "layer pkg.emit.stl -> pkg.optimize.run", "layer pkg.model.geo -> pkg.render.exact"]
    known = {"layer pkg.emit.stl -> pkg.optimize.run": "", "layer pkg.model -> pkg.render.exact": ""}
    assert layer_violations(root, LAYERS, known) == [
        "layer pkg.build.run -> pkg.__main__", "layer pkg.emit.obj -> pkg.optimize.run"]
