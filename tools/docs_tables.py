"""Generate the README's "Measured" table and docs/viewing.md's example table (``make docs``).

``python tools/docs_tables.py [--out out] [--data docs/data/examples.json] [--check]``

1. Collect: for every example spec (``specs/*.yaml``) built in ``--out`` (``out/<name>/
   metrics.json`` and ``timings.json``), the four figures of ../shared/viewing.md per view
   (ideal, cone mean and worst, persp, lit), the floor's ideal and lit, and the build's wall
   time; and, where ``out/<name>/viewcheck.json`` exists (``viewcheck.py ... --json``), the
   independent checker's figures.  These go into ``--data``, a small committed JSON summary;
   an example not built in ``--out`` keeps its entry (so a partial ``make`` updates what it
   built), and so do viewcheck figures when no viewcheck.json was found.
2. Write: the tables, generated from ``--data`` only, between the marker comments
   ``<!-- BEGIN generated:NAME -->`` and ``<!-- END generated:NAME -->`` in README.md
   (NAME ``measured``) and docs/viewing.md (``viewcheck``).

``--check`` writes nothing and exits 1 when a committed table differs from what ``--data``
gives (tests/test_docs_tables.py does the same); ``--no-collect`` skips step 1.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "docs/data/examples.json"
#: table name -> the file that holds it
TARGETS = {"measured": ROOT / "README.md", "viewcheck": ROOT / "docs/viewing.md"}
FIGURES = ("ideal", "cone", "cone_worst", "persp", "lit")
#: the figures whose renders must look like their own target (viewing.md section 5, "distinct")
LIKE_FIGURES = ("ideal", "lit")


def example_names(specs: Path = ROOT / "specs") -> list[str]:
    """The ``name:`` of every example spec (the folder each builds into)."""
    names = []
    for p in sorted(specs.glob("*.yaml")):
        m = re.search(r"^name:\s*([\w.-]+)", p.read_text(), re.M)
        names.append(m.group(1) if m else p.stem)
    return names


def _r(x: Any) -> float | None:
    return None if x is None else round(float(x), 2)


def summary_of(folder: Path) -> dict[str, Any]:
    """One example's entry from its build folder (metrics.json, timings.json, viewcheck.json)."""
    metrics = json.loads((folder / "metrics.json").read_text())
    views = {}
    for view, v in sorted(metrics["views"].items()):
        views[view] = {**{f: _r(v.get(f"psnr_{f}")) for f in FIGURES},
                       "floor_ideal": _r(v.get("psnr_floor_ideal")), "floor_lit": _r(v.get("psnr_floor_lit"))}
        if v.get("distinct"):  # viewing.md section 5: the view each figure's render looks like
            views[view]["looks_like"] = {f: d["looks_like"] for f, d in sorted(v["distinct"].items())}
    timings = folder / "timings.json"
    build_s = json.loads(timings.read_text()).get("total_s") if timings.is_file() else None
    entry: dict[str, Any] = {"build_s": _r(build_s), "views": views}
    vc = folder / "viewcheck.json"
    if vc.is_file():
        entry["viewcheck"] = {r["view"]: {**{f: _r(r.get(f"{f}_psnr")) for f in FIGURES},
                                          **({"looks_like": {f: r[f"distinct_{f}"] for f in LIKE_FIGURES}}
                                             if all(f"distinct_{f}" in r for f in LIKE_FIGURES) else {})}
                              for r in json.loads(vc.read_text())}
    return entry


def collect(out: Path, data: dict[str, Any], names: list[str]) -> dict[str, Any]:
    """``data`` updated with every example built in ``out`` (others kept as they were)."""
    examples = dict(data.get("examples", {}))
    for name in names:
        folder = out / name
        if not (folder / "metrics.json").is_file():
            continue
        entry = summary_of(folder)
        if "viewcheck" not in entry and "viewcheck" in examples.get(name, {}):
            entry["viewcheck"] = examples[name]["viewcheck"]
        examples[name] = entry
    return {"examples": dict(sorted(examples.items()))}


def _f(x: float | None, fmt: str = "{:.1f}") -> str:
    return "–" if x is None else fmt.format(x)


def measured_table(data: dict[str, Any]) -> str:
    """README's table: per view ideal, cone (worst), persp, lit, floor ideal / lit; build time."""
    lines = ["| example | view | ideal | cone (worst) | persp | lit | floor | build |",
             "|---|---|---|---|---|---|---|---|"]
    for name, ex in data["examples"].items():
        for i, (view, v) in enumerate(ex["views"].items()):
            build = (_f(ex.get("build_s"), "{:.0f}") + " s") if i == 0 and ex.get("build_s") is not None else ""
            lines.append(f"| {name if i == 0 else ''} | {view} | {_f(v['ideal'])} | {_f(v['cone'])} "
                         f"({_f(v['cone_worst'])}) | {_f(v['persp'])} | {_f(v['lit'])} | "
                         f"{_f(v['floor_ideal'])} / {_f(v['floor_lit'])} | {build} |")
    return "\n".join(lines) + distinct_note(data)


def distinct_note(data: dict[str, Any]) -> str:
    """A note under the README's table (viewing.md section 5): which renders look more like another
    view's target than their own; nothing when no entry was measured for it (older data)."""
    measured, alike = 0, []
    for name, ex in data["examples"].items():
        for view, v in ex["views"].items():
            for f, other in (v.get("looks_like") or {}).items():
                measured += 1
                if other != view:
                    alike.append(f"{name} {view} {f} looks like {other}")
    if not measured:
        return ""
    if not alike:
        return (f"\n\nDistinct (viewing.md section 5): all {measured} ideal and lit renders measured look most like "
                "their own view.")
    return (f"\n\nNot distinct (viewing.md section 5; {len(alike)} of {measured} ideal and lit renders look more like "
            f"another view's target than their own): " + "; ".join(alike) + ".")


def viewcheck_table(data: dict[str, Any]) -> str:
    """docs/viewing.md's table: ours / viewcheck per figure (– where viewcheck has no figure)."""
    lines = ["| example | view | ideal | cone | cone-worst | persp | lit |", "|---|---|---|---|---|---|---|"]
    for name, ex in data["examples"].items():
        vc = ex.get("viewcheck", {})
        for view, v in ex["views"].items():
            theirs = vc.get(view, {})
            cells = [f"{_f(v[f], '{:.2f}')} / {_f(theirs.get(f), '{:.2f}')}" for f in FIGURES]
            lines.append(f"| {name} | {view} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + viewcheck_distinct_note(data)


def viewcheck_distinct_note(data: dict[str, Any]) -> str:
    """Under docs/viewing.md's table: our "looks like" against viewcheck's, where both measured it."""
    same, differ = 0, []
    for name, ex in data["examples"].items():
        for view, v in ex["views"].items():
            theirs = (ex.get("viewcheck", {}).get(view) or {}).get("looks_like") or {}
            for f, ours in (v.get("looks_like") or {}).items():
                if f in theirs:
                    same += ours == theirs[f]
                    differ += [] if ours == theirs[f] else [f"{name} {view} {f}: {ours} / {theirs[f]}"]
    if not same and not differ:
        return ""
    text = (f"\n\nLooks like (viewing.md section 5), ours and viewcheck's: the same in {same} of "
            f"{same + len(differ)} renders")
    return text + (("; differ (ours / viewcheck): " + "; ".join(differ)) if differ else "") + "."


TABLES = {"measured": measured_table, "viewcheck": viewcheck_table}


def _markers(name: str) -> tuple[str, str]:
    return f"<!-- BEGIN generated:{name} -->", f"<!-- END generated:{name} -->"


def replace_block(text: str, name: str, table: str) -> str:
    """``text`` with the block between NAME's markers replaced by ``table``."""
    begin, end = _markers(name)
    a, b = text.find(begin), text.find(end)
    if a < 0 or b < a:
        raise ValueError(f"markers {begin} ... {end} not found")
    return text[: a + len(begin)] + "\n" + table + "\n" + text[b:]


def committed_block(text: str, name: str) -> str:
    """The table between NAME's markers, as committed."""
    begin, end = _markers(name)
    return text.split(begin, 1)[1].split(end, 1)[0].strip("\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "out", help="build folder (default out/)")
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--check", action="store_true", help="compare only; exit 1 on a difference")
    ap.add_argument("--no-collect", action="store_true", help="do not read --out")
    args = ap.parse_args(argv)
    data = json.loads(args.data.read_text()) if args.data.is_file() else {"examples": {}}
    if not args.check and not args.no_collect:
        data = collect(args.out, data, example_names())
        args.data.parent.mkdir(parents=True, exist_ok=True)
        args.data.write_text(json.dumps(data, indent=1, sort_keys=True, ensure_ascii=False) + "\n")
    stale = []
    for name, path in TARGETS.items():
        text = path.read_text()
        table = TABLES[name](data)
        if committed_block(text, name) != table:
            stale.append(f"{path.relative_to(ROOT)}: {name}")
            if not args.check:
                path.write_text(replace_block(text, name, table))
    if args.check and stale:
        print("tables differ from " + str(args.data) + ": " + ", ".join(stale) + " (run `make docs`)")
        return 1
    print(("updated: " + ", ".join(stale)) if stale and not args.check else "tables up to date")
    return 0


if __name__ == "__main__":
    sys.exit(main())
