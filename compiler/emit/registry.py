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
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..model.design import Design

if TYPE_CHECKING:
    from ..mesh.build import Mesh
    from ..mesh.stream import MeshSpool
from ..model.names import NAME_RE as NAME_RE  # re-exported: emitters check names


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


#: dict keys of EmitOptions that are not Python names
_KEY_ALIASES = {"3mf_stl": "threemf_stl", "3mf_writer": "threemf_writer"}
#: keys of the spec's ``validate:`` section that only POV-Ray validation reads
VALIDATE_ONLY = ("photo", "sweep", "timeout_s")


@dataclass(frozen=True)
class EmitOptions:
    """Every emitter option, typed (None = the emitter's own default).

    Attributes
    ----------
    format : str, the EMITTERS key being written ("" when not said).
    pov_geometry : "mesh" (the mesher's triangles) or "boxes" (one box per bar).
    mesh_max_bars : int, mesh formats (3mf, stl, obj) above this many bars are skipped.
    mesh_stream_bars : int or None, designs above this many bars are meshed band by band
        (compiler.mesh.stream.MESH_STREAM_BARS when None).
    mesh_band_rows : int or None, rows per streamed band (about 4096 bars when None).
    threemf_stl : bool or None, the 3MF emitter also writes the per-filament STLs (``3mf_stl``;
        None: when ``stl`` is not among the outputs).
    threemf_writer : "auto" or "stream" (``3mf_writer``).
    scad_skin : float, mm, the SCAD segments' skin.
    scad_solid_bars : int or None, above this many bars the SCAD file has no per-bar solids.
    step_max_solids : int or None, STEP above this many solids is skipped.
    step_writer : "text" or "xcaf".
    metrics_supersample : int or None, the spec's render.metrics_supersample.
    """

    format: str = ""
    pov_geometry: str = "mesh"
    mesh_max_bars: int = 4096 * 4096
    mesh_stream_bars: int | None = None
    mesh_band_rows: int | None = None
    threemf_stl: bool | None = None
    threemf_writer: str = "auto"
    scad_skin: float = 0.05
    scad_solid_bars: int | None = None
    step_max_solids: int | None = None
    step_writer: str = "text"
    metrics_supersample: int | None = None

    @staticmethod
    def from_dict(d: Mapping[str, Any] | None) -> EmitOptions:
        """Options from their dict form (``3mf_stl``, ``3mf_writer`` as keys); the spec's
        validation-only keys (VALIDATE_ONLY) are ignored, any other unknown key is refused
        (a misspelt option must not vanish)."""
        known = {f.name for f in fields(EmitOptions)}
        kw: dict[str, Any] = {}
        for key, value in (d or {}).items():
            name = _KEY_ALIASES.get(key, key)
            if name in known:
                kw[name] = value
            elif key not in VALIDATE_ONLY:
                raise ValueError(f"unknown emitter option {key!r}; known: {sorted(known)}")
        return EmitOptions(**kw)


@dataclass(frozen=True)
class EmitContext:
    """What an emitter gets.

    Attributes
    ----------
    design : Design.
    out_dir : Path, existing folder to write into.
    mesh : callable returning the (cached) compiler.mesh.Mesh of the design; when None,
        one is built on first call and cached in this context.
    options : EmitOptions (a dict is read by ``EmitOptions.from_dict``).
    stats : dict the emitters fill for metrics.json (``"mesh"``: the figures of a streamed
        mesh, see compiler.mesh.stream); may be shared by the contexts of one build.
    spool : compiler.mesh.stream.MeshSpool or None: a streamed mesh's chunks kept for the
        emitters after the first (shared by the contexts of one build, closed by its owner).
    """

    design: Design
    out_dir: Path
    mesh: Callable[[], Mesh] | None = None
    options: EmitOptions = field(default_factory=EmitOptions)
    stats: dict[str, Any] = field(default_factory=dict)
    spool: MeshSpool | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "out_dir", Path(self.out_dir))
        if not isinstance(self.options, EmitOptions):
            object.__setattr__(self, "options", EmitOptions.from_dict(self.options))
        if self.mesh is None:
            cache: list[Mesh] = []
            design = self.design

            def _mesh() -> Mesh:
                if not cache:
                    from ..mesh.shaped import design_mesh  # bars or capped bars

                    cache.append(design_mesh(design))
                return cache[0]

            object.__setattr__(self, "mesh", _mesh)


#: default size limit of the mesh formats (3mf, stl, obj), in bars; ``options["mesh_max_bars"]``.
#: They stream above ``mesh.stream.MESH_STREAM_BARS``, so the limit is one of file size and time
#: (about 7 triangles and 0.1 ms of meshing per bar), not of memory.
MESH_MAX_BARS = EmitOptions.mesh_max_bars


def check_size(ctx: EmitContext, fmt: str, option: str = "mesh_max_bars",
               default: int = MESH_MAX_BARS) -> None:
    """Raise Skipped when the design has more bars than the option ``option`` of
    ``ctx.options`` (an EmitOptions attribute; ``default`` when it is None)."""
    ny, nx = ctx.design.grid.shape
    value = getattr(ctx.options, option)
    limit = int(default if value is None else value)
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
