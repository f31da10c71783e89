"""Emitters: one module per output format behind the registry (``registry.EMITTERS``)."""

from .registry import EMITTERS, NAME_RE, EmitContext, EmitOptions, Skipped, check_size

__all__ = ["EMITTERS", "NAME_RE", "EmitContext", "EmitOptions", "Skipped", "check_size"]
