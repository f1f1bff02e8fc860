"""Causal state-variable filter (SVF): filtered signals and their first two derivatives.

The filter is ``F(s) = ω³ / (s + ω)³`` (three real poles at ``−ω``). Its companion-form states
driven by an input ``u`` are ``[F u, s F u, s² F u]``: a low-passed copy of ``u`` and its first
and second derivatives, obtained without differentiating the noise. Applied with the *same*
filter to every signal of a linear-in-the-parameters model such as paper eq. (5), it keeps
the model exact: ``F Γ = m (l² s²F θ + g l F cos θ) + ν s F θ``.

Discretization: exact zero-order-hold (the matrix exponential of the companion matrix, computed
once per sample period and cached). The ZOH delays every channel by half a sample alike, so
the filtered signals stay consistent with each other to second order in the sample period.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm


class StateVariableFilter:
    """Third-order state-variable filter of several channels at once.

    Parameters
    ----------
    bandwidth : float
        Pole ``ω`` of ``ω³ / (s + ω)³`` (rad/s).
    channels : int
        Number of signals filtered in parallel.
    """

    def __init__(self, bandwidth: float, channels: int) -> None:
        if not (math.isfinite(bandwidth) and bandwidth > 0):
            raise ValueError(f"bandwidth must be finite and > 0 rad/s, got {bandwidth!r}")
        self.bandwidth = float(bandwidth)
        self.channels = int(channels)
        w = self.bandwidth
        self._a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-(w**3), -3.0 * w**2, -3.0 * w]])
        self._b = np.array([0.0, 0.0, w**3])
        self._cache: dict[float, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        self.x: NDArray[np.float64] | None = None  # (3, channels): value, rate, acceleration

    def _discrete(self, h: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        key = round(h, 12)
        if key not in self._cache:
            m = np.zeros((4, 4))
            m[:3, :3] = self._a * h
            m[:3, 3] = self._b * h
            e = expm(m)
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = (e[:3, :3].copy(), e[:3, 3].copy())
        return self._cache[key]

    def reset(self, u: NDArray[np.float64]) -> None:
        """Start at rest on the input ``u`` (each channel constant for all past time)."""
        self.x = np.zeros((3, self.channels))
        self.x[0] = u

    def step(self, h: float, u_prev: NDArray[np.float64]) -> NDArray[np.float64]:
        """Advance by ``h`` (s) with the input held at ``u_prev`` over the interval (ZOH)."""
        phi, gam = self._discrete(h)
        self.x = phi @ self.x + np.outer(gam, u_prev)  # type: ignore[operator]
        return self.x
