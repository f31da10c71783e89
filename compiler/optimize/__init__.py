"""Optimiser: from target images to bar heights and colours (see run.py for the schedule)."""

from .options import DEFAULTS, EFFORT, Options, resolve_options
from .run import Outcome, optimize

__all__ = ["DEFAULTS", "EFFORT", "Options", "Outcome", "optimize", "resolve_options"]
