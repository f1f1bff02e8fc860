"""Causal state-variable filter (SVF): filtered signals and their first two derivatives.

The filter is ``F(s) = ω³ / (s + ω)³`` (three real poles at ``−ω``). Its companion-form states
driven by an input ``u`` are ``[F u, s F u, s² F u]``: a low-passed copy of ``u`` and its first
and second derivatives, obtained without differentiating the noise. Applied with the *same*
filter to every signal of a linear-in-the-parameters model such as paper eq. (5), it keeps
the model exact: ``F Γ = m (l² s²F θ + g l F cos θ) + ν s F θ``.

Discretization: exact for an input linear between samples (first-order hold, the matrix
exponential of the companion matrix augmented with the input and its slope, computed once per
sample period and cached)::

    x_k = Φ x_{k−1} + Γ₀ u_{k−1} + Γ₁ (u_k − u_{k−1})

so the filtered signals follow the samples without the half-sample delay of a zero-order hold,
with an error second order in the sample period.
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

    def _discrete(self, h: float) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``Φ``, ``Γ₀`` and ``Γ₁`` for a step of ``h`` (s)."""
        key = round(h, 12)
        if key not in self._cache:
            m = np.zeros((5, 5))
            m[:3, :3] = self._a * h
            m[:3, 3] = self._b * h
            m[3, 4] = 1.0  # the input's slope over the step, in units of the step
            e = expm(m)
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = (e[:3, :3].copy(), e[:3, 3].copy(), e[:3, 4].copy())
        return self._cache[key]

    def reset(self, u: NDArray[np.float64]) -> None:
        """Start at rest on the input ``u`` (each channel constant for all past time)."""
        self.x = np.zeros((3, self.channels))
        self.x[0] = u

    def step(self, h: float, u_prev: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
        """Advance by ``h`` (s) with the input linear from ``u_prev`` to ``u`` over the interval."""
        phi, gam0, gam1 = self._discrete(h)
        self.x = phi @ self.x + np.outer(gam0, u_prev) + np.outer(gam1, u - u_prev)  # type: ignore[operator]
        return self.x
