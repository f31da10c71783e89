"""Regenerate tests/data/cura-4.13-defaults.def.json: every setting's default_value of
Cura 4.13's fdmprinter.def.json and fdmextruder.def.json (Debian package ``cura``,
/usr/share/cura/resources/definitions), flattened, which is all CuraEngine's ``-j`` reads
(CommandLine::loadJSONSettings takes only leaves' default_value).

    python tests/data/make_cura_defaults.py DEFINITIONS_DIR > tests/data/cura-4.13-defaults.def.json
"""

import json
import sys
from pathlib import Path


def leaves(tree: dict, out: dict) -> None:
    for key, node in tree.items():
        if "children" in node:
            leaves(node["children"], out)
        elif "default_value" in node:
            v = node["default_value"]
            # the engine reads strings, numbers and booleans; Cura sends lists as text
            out[key] = {"default_value": json.dumps(v) if isinstance(v, list | dict) else v}


if __name__ == "__main__":
    root = Path(sys.argv[1])
    flat: dict = {}
    for name in ("fdmprinter.def.json", "fdmextruder.def.json"):
        leaves(json.loads((root / name).read_text())["settings"], flat)
    json.dump({"name": "Cura 4.13 defaults", "version": 2, "settings": flat}, sys.stdout,
              indent=0, sort_keys=True)
    sys.stdout.write("\n")
