"""Do two builds of the example specs give the same bytes?  (Restructuring checks.)

    .venv/bin/python tools/same_outputs.py manifest out/ > before.txt     # hash every file
    ... change the code, rebuild into out2/ ...
    .venv/bin/python tools/same_outputs.py manifest out2/ > after.txt
    .venv/bin/python tools/same_outputs.py compare before.txt after.txt   # exit 1 on a difference

A manifest lists ``sha256  <design>/<file>`` for every file of every built design under the
output folder, except ``timings.json`` (wall times, the one non-deterministic file) and
make's stamps and depfiles.
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

SKIP_NAMES = {"timings.json"}


def manifest(out: Path) -> list[str]:
    rows = []
    for p in sorted(out.rglob("*")):
        rel = p.relative_to(out)
        if not p.is_file() or p.name in SKIP_NAMES or rel.parts[0].startswith("."):
            continue
        rows.append(f"{hashlib.sha256(p.read_bytes()).hexdigest()}  {rel.as_posix()}")
    return rows


def compare(a: Path, b: Path) -> list[str]:
    def read(p: Path) -> dict[str, str]:
        return {line.split("  ", 1)[1]: line.split("  ", 1)[0]
                for line in p.read_text().splitlines() if line.strip()}

    ha, hb = read(a), read(b)
    out = [f"only in {a}: {k}" for k in sorted(ha.keys() - hb.keys())]
    out += [f"only in {b}: {k}" for k in sorted(hb.keys() - ha.keys())]
    out += [f"differs: {k}" for k in sorted(ha.keys() & hb.keys()) if ha[k] != hb[k]]
    return out


def main(argv: list[str]) -> int:
    if len(argv) == 2 and argv[0] == "manifest":
        print("\n".join(manifest(Path(argv[1]))))
        return 0
    if len(argv) == 3 and argv[0] == "compare":
        diff = compare(Path(argv[1]), Path(argv[2]))
        print("\n".join(diff) if diff else "identical")
        return 1 if diff else 0
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
