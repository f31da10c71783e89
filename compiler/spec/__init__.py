"""The spec language (``language``: YAML -> a frozen ``Spec``), its YAML node reader
(``yamlnodes``), target images (``images``) and the published JSON Schema (schema.json)."""

from .images import load_targets
from .language import (
    AUTO_TILE,
    AUTO_TILE_BARS,
    MAX_BARS,
    NAME_RE,
    SCHEDULER_RE,
    Spec,
    ViewSpec,
    load_spec,
    parse_spec,
)

__all__ = [
    "AUTO_TILE", "AUTO_TILE_BARS", "MAX_BARS", "NAME_RE", "SCHEDULER_RE", "Spec", "ViewSpec",
    "load_spec", "load_targets", "parse_spec",
]
