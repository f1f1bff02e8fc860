"""Gain scheduling on the payload: a table of gains over grid points, interpolated.

python-control's gain-scheduling recipe: design at each grid point, interpolate linearly
between points, and hold the nearest point's gain outside the grid.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.design import DesignParams, design_gain
from flexarm_env.params import LinkParams, MotorParams, check_mass

Array = NDArray[np.float64]

#: Default payload grid (kg): 0.5 to 5.0 kg in 0.25 kg steps, covering every tier's payloads (Table 1's
#: 1.15–2.93 kg, the hard tier's 0.5–5 kg).
DEFAULT_GRID: tuple[float, ...] = tuple(float(m) for m in np.linspace(0.5, 5.0, 19))


@dataclass(frozen=True)
class GainSchedule:
    """Gains ``K(m)`` tabulated over a payload grid.

    Parameters
    ----------
    grid : tuple of float
        Payloads (kg), strictly increasing, at least one.
    gains : ndarray, shape (len(grid), n)
        Gain row at each grid point.
    """

    grid: tuple[float, ...]
    gains: Array = field(repr=False)

    def __post_init__(self) -> None:
        grid = tuple(check_mass(m, "grid payload") for m in self.grid)
        if not grid:
            raise ValueError("GainSchedule.grid must hold at least one payload")
        if any(b <= a for a, b in zip(grid, grid[1:])):
            raise ValueError(f"GainSchedule.grid must be strictly increasing, got {self.grid!r}")
        gains = np.array(self.gains, dtype=float)
        if gains.ndim != 2 or gains.shape[0] != len(grid):
            raise ValueError(f"GainSchedule.gains must have shape ({len(grid)}, n), got {gains.shape}")
        if not np.all(np.isfinite(gains)):
            raise ValueError(f"GainSchedule.gains must be finite, got {gains!r}")
        gains.setflags(write=False)
        object.__setattr__(self, "grid", grid)
        object.__setattr__(self, "gains", gains)

    @classmethod
    def from_design(cls, grid: Sequence[float], design: Callable[[float], ArrayLike]) -> GainSchedule:
        """Tabulate ``design(m)`` (a gain row) at every payload of ``grid`` (kg)."""
        grid = tuple(float(m) for m in grid)
        return cls(grid, np.array([np.asarray(design(m), float).reshape(-1) for m in grid]))

    @classmethod
    def tip_loop(
        cls,
        grid: Sequence[float] = DEFAULT_GRID,
        params: DesignParams | None = None,
        link: LinkParams | None = None,
        motor: MotorParams | None = None,
    ) -> GainSchedule:
        """The tip-loop gains of :func:`controllers.design.design_gain` over ``grid`` (kg)."""
        return cls.from_design(grid, lambda m: design_gain(m, params, link, motor))

    @property
    def bounds(self) -> tuple[float, float]:
        """Lowest and highest grid payload (kg)."""
        return self.grid[0], self.grid[-1]

    def __call__(self, mass: float) -> Array:
        """Gain row at payload ``mass`` (kg): linear between grid points, nearest point outside."""
        m = check_mass(mass)
        if len(self.grid) == 1:
            return self.gains[0].copy()
        return np.array([np.interp(m, self.grid, column) for column in self.gains.T])
