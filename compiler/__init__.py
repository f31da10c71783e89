"""Parallax: compile view-dependent printable heightfields from YAML specs."""

__version__ = "0.1.0"
