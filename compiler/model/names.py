"""The two text rules every layer re-checks before a user's text reaches a file: design and view
names (``NAME_RE``: lower-case letters, digits, '-' and '_') and colours (``HEX_RE``: #rgb or
#rrggbb).  The spec reader enforces them; emitters and the report check them again (defence in
depth), so they live here, below both."""

from __future__ import annotations

import re

NAME_RE = re.compile(r"[a-z0-9_-]+")
HEX_RE = re.compile(r"#([0-9a-fA-F]{6}|[0-9a-fA-F]{3})")
