"""Reference trajectories for the motor angle: sums of rest-to-rest moves.

A :class:`Trajectory` starts at ``start`` (rad) and adds one displacement per move. Every
move is rest-to-rest, so moves that do not overlap simply add, and the trajectory and its
first two derivatives evaluate in closed form for scalar or array times.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

PROFILES = ("poly7", "trapezoidal")


@dataclass(frozen=True)
class Move:
    """One rest-to-rest move.

    Parameters
    ----------
    t0 : float
        Start time (s).
    duration : float
        Duration ``T`` (s), > 0.
    delta : float
        Displacement (rad).
    profile : str
        ``"poly7"``: the 7th-order polynomial ``35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷`` (velocity,
        acceleration and jerk zero at both ends). ``"trapezoidal"``: a trapezoidal velocity
        profile with constant acceleration over the first and last ``accel_fraction`` of T.
    accel_fraction : float
        Share of ``T`` spent accelerating (and again decelerating), in (0, 0.5].
    """

    t0: float
    duration: float
    delta: float
    profile: str = "poly7"
    accel_fraction: float = 0.25

    def __post_init__(self) -> None:
        for name in ("t0", "duration", "delta", "accel_fraction"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"Move.{name} must be finite, got {getattr(self, name)!r}")
        if self.duration <= 0:
            raise ValueError(f"Move.duration must be > 0 s, got {self.duration!r}")
        if self.profile not in PROFILES:
            raise ValueError(f"Move.profile must be one of {PROFILES}, got {self.profile!r}")
        if not 0 < self.accel_fraction <= 0.5:
            raise ValueError(f"Move.accel_fraction must be in (0, 0.5], got {self.accel_fraction!r}")

    def shape(self, t: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """Normalised path ``s``, ``ds/dt``, ``d²s/dt²`` at times ``t`` (s)."""
        T = self.duration
        tau = np.clip((t - self.t0) / T, 0.0, 1.0)
        inside = (t > self.t0) & (t < self.t0 + T)
        if self.profile == "poly7":
            s = tau**4 * (35 - 84 * tau + 70 * tau**2 - 20 * tau**3)
            ds = tau**3 * (140 - 420 * tau + 420 * tau**2 - 140 * tau**3) / T
            dds = tau**2 * (420 - 1680 * tau + 2100 * tau**2 - 840 * tau**3) / T**2
            return s, ds * inside, dds * inside
        f = self.accel_fraction
        v = 1.0 / (1.0 - f)  # peak of ds/dτ
        a = v / f  # d²s/dτ²
        s = np.where(
            tau < f,
            0.5 * a * tau**2,
            np.where(tau <= 1 - f, 0.5 * a * f**2 + v * (tau - f), 1.0 - 0.5 * a * (1 - tau) ** 2),
        )
        ds = np.where(tau < f, a * tau, np.where(tau <= 1 - f, v, a * (1 - tau))) / T
        dds = np.where(tau < f, a, np.where(tau <= 1 - f, 0.0, -a)) / T**2
        return s, ds * inside, dds * inside


@dataclass(frozen=True)
class Trajectory:
    """A motor-angle reference: ``start`` plus a sum of rest-to-rest moves.

    Parameters
    ----------
    start : float
        Angle at ``t = 0`` (rad).
    moves : tuple of Move
        Moves, in any order; they add.
    """

    start: float
    moves: tuple[Move, ...] = ()

    def __post_init__(self) -> None:
        if not math.isfinite(self.start):
            raise ValueError(f"Trajectory.start must be finite, got {self.start!r}")

    def __call__(self, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Angle (rad), rate (rad/s) and acceleration (rad/s²) at times ``t`` (s)."""
        t = np.asarray(t, dtype=float)
        q = np.full(t.shape, self.start)
        dq = np.zeros(t.shape)
        ddq = np.zeros(t.shape)
        for move in self.moves:
            s, ds, dds = move.shape(t)
            q = q + move.delta * s
            dq = dq + move.delta * ds
            ddq = ddq + move.delta * dds
        return q, dq, ddq

    def end(self) -> float:
        """Angle after the last move (rad)."""
        return self.start + sum(m.delta for m in self.moves)


def point_to_point(
    waypoints: tuple[float, ...], move_time: float, dwell: float, t_start: float = 0.0, profile: str = "poly7"
) -> Trajectory:
    """Moves through ``waypoints`` (rad), each in ``move_time`` (s), resting ``dwell`` (s) between them."""
    moves = []
    t = t_start
    for a, b in zip(waypoints[:-1], waypoints[1:]):
        moves.append(Move(t, move_time, b - a, profile))
        t += move_time + dwell
    return Trajectory(waypoints[0], tuple(moves))
