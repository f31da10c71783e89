"""The spec language: YAML -> a frozen ``Spec``.  ``reading`` (load_spec / parse_spec and the
section readers), ``keys`` (key tables and constants), ``records`` (the frozen records),
``printer`` (printer / palette / FDM rules), ``files`` (file resolution), ``resources`` (the
ray budget against ``limits:``), ``trust`` (what the command line allows a spec), its YAML node
reader (``yamlnodes``), target images (``images``) and the published JSON Schema (schema.json)."""

from .images import load_targets
from .keys import AUTO_TILE, AUTO_TILE_BARS, MAX_BARS, NAME_RE, SCHEDULER_RE
from .reading import load_spec, parse_spec
from .records import Spec, ViewSpec

__all__ = [
    "AUTO_TILE", "AUTO_TILE_BARS", "MAX_BARS", "NAME_RE", "SCHEDULER_RE", "Spec", "ViewSpec",
    "load_spec", "load_targets", "parse_spec",
]
