"""What the optimiser is asked to solve, independent of YAML and files."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .geometry import Grid
from .viewing import IDEAL, Viewing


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


@dataclass(frozen=True)
class OptimizeConfig:
    """How to optimise (spec ``optimize:`` section, resolved)."""

    seed: int = 0
    effort: str = "normal"
    time_limit_s: float = 600.0
    options: dict = field(default_factory=dict)
