"""Renderers: view geometry (rays), exact hard visibility, and the smooth one with its adjoint."""
