"""``compiler.model.safe_open`` under the name the spec readers import it by (``from
.safe_open import ...``): the one non-blocking reader of users' files lives in model/, the
layer every other one may import (fdm's filament lists included)."""

from __future__ import annotations

from ..model.safe_open import FileRefused, check_regular, is_regular, kind_of, open_regular, read_bytes, read_text

__all__ = ["FileRefused", "check_regular", "is_regular", "kind_of", "open_regular", "read_bytes",
           "read_text"]
