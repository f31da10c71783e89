"""Optimiser: from target images to bar heights and colours (see run.py for the schedule)."""

from .run import DEFAULTS, EFFORT, Outcome, optimize, resolve_options

__all__ = ["DEFAULTS", "EFFORT", "Outcome", "optimize", "resolve_options"]
