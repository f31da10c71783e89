"""Filament materials: the types a filament list may name and the temperatures the slicer
projects print them at (compiler/emit/threemf: PrusaSlicer, Bambu Studio / OrcaSlicer, Cura).

The temperatures are those of the slicers' generic profiles of each material (PrusaSlicer
2.5's ``Generic PLA`` / ``Generic PETG`` / ... in PrusaResearch.ini): nozzle, first-layer
nozzle, bed and first-layer bed, in degrees Celsius, and the density in g / cm^3.
A list's ``Type`` is matched without regard to case, and by its words: ``PLA+``,
``Silk PLA``, ``PLA Matte`` and ``PETG-CF`` are PLA, PLA, PLA and PETG.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Material:
    """A filament material as the slicer projects print it.

    Attributes
    ----------
    type : str, the slicers' name of the type ("PLA", "PETG", "FLEX" for TPU in PrusaSlicer).
    nozzle, first_nozzle, bed, first_bed : int, degrees Celsius.
    density : float, g / cm^3.
    """

    type: str
    nozzle: int
    first_nozzle: int
    bed: int
    first_bed: int
    density: float


#: type word -> material (PrusaSlicer 2.5 generic profiles; TPU is PrusaSlicer's FLEX)
MATERIALS: dict[str, Material] = {
    "PLA": Material("PLA", 215, 215, 60, 60, 1.24),
    "PETG": Material("PETG", 240, 230, 90, 85, 1.27),
    "ABS": Material("ABS", 255, 255, 110, 100, 1.04),
    "ASA": Material("ASA", 260, 260, 110, 105, 1.07),
    "TPU": Material("FLEX", 240, 240, 50, 50, 1.21),
    "PC": Material("PC", 275, 275, 110, 110, 1.20),
    "PA": Material("PA", 260, 260, 90, 90, 1.14),
    "PVA": Material("PVA", 215, 215, 60, 60, 1.23),
    "HIPS": Material("HIPS", 220, 220, 100, 100, 1.04),
}
#: other spellings of a type word
ALIASES = {"FLEX": "TPU", "NYLON": "PA", "PCTG": "PETG", "PET": "PETG"}
#: the type of a filament whose list gives none
DEFAULT = MATERIALS["PLA"]
_WORDS = re.compile(r"[A-Z0-9]+")


def material_of(type_text: str) -> Material | None:
    """The material a list's ``Type`` text names (DEFAULT for ""), or None when no word of
    it is a known type."""
    if not type_text.strip():
        return DEFAULT
    for word in _WORDS.findall(type_text.upper()):
        word = ALIASES.get(word, word)
        if word in MATERIALS:
            return MATERIALS[word]
    return None


def allowed() -> str:
    """The known types, for messages ("PLA, PETG, ...")."""
    return ", ".join(MATERIALS)


def design_materials(design: Any, colours: list[str]) -> list[Material]:
    """The material of each palette colour "#rrggbb" of a design: its filament list's type
    (``spec.printer.filaments``), DEFAULT for a palette of colours."""
    fils = ((design.spec or {}).get("printer") or {}).get("filaments") or []
    by_colour = {str(f.get("color", "")).lower(): str(f.get("type") or "") for f in fils}
    return [material_of(by_colour.get(c.lower(), "")) or DEFAULT for c in colours]
