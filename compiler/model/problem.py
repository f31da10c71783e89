"""What the optimiser is asked to solve, independent of YAML and files."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from .geometry import Grid
from .viewing import IDEAL, Viewing

if TYPE_CHECKING:
    from .bands import BandRules


@dataclass(frozen=True)
class View:
    """One view: where it is seen from and how much it counts (the one view record).

    Attributes
    ----------
    name : str, [a-z0-9_-]+ (validated by the spec loader); it names the view's files.
    azimuth, elevation : float, degrees (geometry.md).
    weight : float, the view's weight in the loss.
    """

    name: str
    azimuth: float
    elevation: float
    weight: float = 1.0


@dataclass(frozen=True)
class ViewTarget:
    """One view and the picture it must show.

    Attributes
    ----------
    view : View.
    rgb : ndarray of shape (H, W, 3), float64, sRGB in [0, 1], the target on the view's
        sample grid (pixel (i, j) anchored as geometry.md says).
    alpha : ndarray of shape (H, W), float64 in [0, 1], per-pixel weight (0 = ignored).
    """

    view: View
    rgb: np.ndarray
    alpha: np.ndarray

    @classmethod
    def of(cls, name: str, azimuth: float, elevation: float, rgb: np.ndarray, alpha: np.ndarray,
           weight: float = 1.0) -> ViewTarget:
        """A target from the view's fields and its pixels."""
        return cls(View(name, float(azimuth), float(elevation), float(weight)), rgb, alpha)

    def with_pixels(self, rgb: np.ndarray, alpha: np.ndarray) -> ViewTarget:
        """The same view with other target pixels (coarse levels, repeating units, tiles)."""
        return ViewTarget(self.view, rgb, alpha)

    @property
    def name(self) -> str:
        """The view's name."""
        return self.view.name

    @property
    def azimuth(self) -> float:
        """Degrees."""
        return self.view.azimuth

    @property
    def elevation(self) -> float:
        """Degrees."""
        return self.view.elevation

    @property
    def weight(self) -> float:
        """The view's weight in the loss."""
        return self.view.weight


@dataclass(frozen=True)
class Problem:
    """A design problem.

    Attributes
    ----------
    grid : Grid, final plate and bar grid.
    h_min, h_max : float, mm, bar height bounds above the base.
    views : tuple of ViewTarget.
    palette : ndarray of shape (P, 3) sRGB, or None for full colour.
    repeat : (ux, uy) bars of one repeating unit (nx % ux == 0, ny % uy == 0), or None.
    min_feature_mm : float, smallest printable feature (25.4 / dpi).
    layer_mm : float or None, heights are multiples of it when given.
    viewing : viewing.Viewing the design is optimised for (default the paper's ideal viewer;
        a spec's default is the person of ../shared/viewing.md).
    centre : (x, y) mm of the anchor-plane centre c that the near eye is placed from, in this
        grid's frame, or None for the grid's own centre (a tile's sub-problem keeps the plate's).
    """

    grid: Grid
    h_min: float
    h_max: float
    views: tuple[ViewTarget, ...]
    palette: np.ndarray | None = None
    repeat: tuple[int, int] | None = None
    min_feature_mm: float = 25.4 / 300
    layer_mm: float | None = None
    viewing: Viewing = IDEAL
    centre: tuple[float, float] | None = None


@dataclass(frozen=True)
class Tiling:
    """How a tiled optimisation runs (spec ``optimize.tile``, ``workers``, ``scheduler`` and the
    ``tile_*`` tuning keys; None = not given, the tiler's defaults apply).

    Attributes
    ----------
    tile : (tx, ty) bars of a tile's core, or None (untiled unless the grid is auto-tiled).
    workers : int or None, local worker processes (0: in-process).
    scheduler : str or None, a Dask scheduler address.
    sweeps, refine_phases, anneal_sweeps : int or None, refine sweeps over the colouring, the
        last sharpness phases a refine step re-runs, its pinned annealing sweeps.
    """

    tile: tuple[int, int] | None = None
    workers: int | None = None
    scheduler: str | None = None
    sweeps: int | None = None
    refine_phases: int | None = None
    anneal_sweeps: int | None = None

    #: field -> the spec key it comes from
    KEYS: ClassVar[dict[str, str]] = {"tile": "tile", "workers": "workers", "scheduler": "scheduler",
                                      "sweeps": "tile_sweeps", "refine_phases": "tile_refine_phases",
                                      "anneal_sweeps": "tile_anneal_sweeps"}

    @classmethod
    def of_keys(cls, keys: Mapping[str, Any]) -> Tiling:
        """From the spec's ``optimize:`` keys (the tiling ones; the others are ignored)."""
        given = {f: keys[k] for f, k in cls.KEYS.items() if keys.get(k) is not None}
        if "tile" in given:
            given["tile"] = (int(given["tile"][0]), int(given["tile"][1]))
        return cls(**given)

    def given(self) -> dict[str, Any]:
        """The given keys by their spec names (``tile`` as a list), as the spec wrote them."""
        out = {k: getattr(self, f) for f, k in self.KEYS.items() if getattr(self, f) is not None}
        if "tile" in out:
            out["tile"] = list(out["tile"])
        return out


@dataclass(frozen=True)
class OptimizeConfig:
    """How to optimise (spec ``optimize:`` section, resolved), every input typed.

    Attributes
    ----------
    seed : int, the one seed of every Generator the optimiser makes.
    effort : str, a level of the effort table (compiler.model.effort.EFFORTS).
    time_limit_s : float, the wall-clock safety cap of the whole run, seconds.
    options : mapping of optimiser knobs given explicitly (names of
        compiler.optimize.options.Options fields; any other name is refused there).
    bands : fdm.bands.BandRules, or None when the design is not printed in filament bands.
    base_color : sRGB triple of the base plate, or None (then no filament is kept for it).
    border_pass : bool, or None when the design has no repeating unit: re-optimise the
        plate's border strip after the unit (the whole plate's rays fit limits.ray_cells).
    tiling : Tiling, how a tiled optimisation runs.
    provenance : mapping str -> str, inputs recorded as text beside the options in the
        optimiser's stats (metrics.json ``optimizer.options``), never read.
    """

    seed: int = 0
    effort: str = "normal"
    time_limit_s: float = 600.0
    options: Mapping[str, Any] = field(default_factory=dict)
    bands: BandRules | None = None
    base_color: tuple[float, float, float] | None = None
    border_pass: bool | None = None
    tiling: Tiling = Tiling()
    provenance: Mapping[str, str] = field(default_factory=dict)

    def recorded(self) -> dict[str, Any]:
        """What the optimiser's stats record of the inputs besides its knobs."""
        out: dict[str, Any] = dict(self.provenance)
        if self.base_color is not None:
            out["base_color"] = tuple(self.base_color)
        if self.border_pass is not None:
            out["border_pass"] = self.border_pass
        return {**out, **self.tiling.given()}
