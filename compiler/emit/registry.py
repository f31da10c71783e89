"""Emitter registry (trimesh ``exchange/export.py`` style).

``EMITTERS[fmt](ctx) -> list[Path]`` writes ``<name>.<ext>`` and its extras into
``ctx.out_dir``.  Each entry names its module by string and imports it only when called,
so ``import compiler.emit`` stays cheap and a missing optional dependency (build123d for
STEP) fails with its own error only when that format is requested.

A format that is skipped (e.g. too large) raises ``Skipped(format, reason)``; the pipeline
records it in ``metrics.json`` and writes the other formats.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..model.design import Design
from ..spec.language import NAME_RE as NAME_RE  # re-exported: emitters check names


class Skipped(Exception):
    """A format was not written, with the reason (naming size and the option to change).

    Attributes
    ----------
    format : str, the EMITTERS key.
    reason : str, one sentence for metrics.json and the log.
    """

    def __init__(self, format: str, reason: str):
        super().__init__(f"{format}: {reason}")
        self.format = format
        self.reason = reason


@dataclass(frozen=True)
class EmitContext:
    """What an emitter gets.

    Attributes
    ----------
    design : Design.
    out_dir : Path, existing folder to write into.
    mesh : callable returning the (cached) compiler.mesh.Mesh of the design; when None,
        one is built on first call and cached in this context.
    options : dict, emitter options (``format`` and per-format keys).
    stats : dict the emitters fill for metrics.json (``"mesh"``: the figures of a streamed
        mesh, see compiler.emit.meshio); may be shared by the contexts of one build.
    """

    design: Design
    out_dir: Path
    mesh: Callable[[], Any] | None = None
    options: dict[str, Any] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "out_dir", Path(self.out_dir))
        if self.mesh is None:
            cache: list[Any] = []
            design = self.design

            def _mesh() -> Any:
                if not cache:
                    from ..mesh.build import build_mesh

                    cache.append(build_mesh(design))
                return cache[0]

            object.__setattr__(self, "mesh", _mesh)


#: default size limit of the mesh formats (3mf, stl, obj), in bars; ``options["mesh_max_bars"]``.
#: They stream above ``mesh.stream.MESH_STREAM_BARS``, so the limit is one of file size and time
#: (about 7 triangles and 0.1 ms of meshing per bar), not of memory.
MESH_MAX_BARS = 4096 * 4096


def check_size(ctx: EmitContext, fmt: str, option: str = "mesh_max_bars",
               default: int = MESH_MAX_BARS) -> None:
    """Raise Skipped when the design has more bars than ``ctx.options[option]``."""
    ny, nx = ctx.design.grid.shape
    limit = int(ctx.options.get(option, default))
    if nx * ny > limit:
        raise Skipped(fmt, f"{nx} x {ny} = {nx * ny} bars exceeds the limit of {limit} bars of "
                           f"this format (file size and time); use fewer bars or leave {fmt} "
                           f"out of outputs")


class _Lazy:
    """An emitter given as ``"module:function"``, imported on first call."""

    def __init__(self, target: str):
        self.target = target

    def __call__(self, ctx: EmitContext) -> list[Path]:
        module, _, name = self.target.partition(":")
        fn = getattr(importlib.import_module(module), name)
        return list(fn(ctx))

    def __repr__(self) -> str:
        return f"_Lazy({self.target!r})"


#: format key -> emitter; ``spec.outputs`` selects keys
EMITTERS: dict[str, Callable[[EmitContext], list[Path]]] = {
    "scad": _Lazy("compiler.emit.scad:emit"),
    "step": _Lazy("compiler.emit.step:emit"),
    "3mf": _Lazy("compiler.emit.threemf:emit"),
    "stl": _Lazy("compiler.emit.stl:emit"),
    "obj": _Lazy("compiler.emit.obj:emit"),
    "pov": _Lazy("compiler.emit.pov:emit"),
}
