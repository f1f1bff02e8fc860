"""Causal state-variable filter (SVF): filtered signals and their first two derivatives.

The filter is ``F(s) = ω³ / (s + ω)³`` (three real poles at ``−ω``). Its companion-form states
driven by an input ``u`` are ``[F u, s F u, s² F u]``: a low-passed copy of ``u`` and its first
and second derivatives, obtained without differentiating the noise. Applied with the *same*
filter to every signal of a linear-in-the-parameters model such as paper eq. (5), it keeps
the model exact: ``F Γ = m (l² s²F θ + g l F cos θ) + ν s F θ``.

Discretization: exact for an input linear between samples (a first-order hold), computed once
per sample period and cached::

    x_k = Φ x_{k−1} + Γ₀ u_{k−1} + Γ₁ (u_k − u_{k−1})

so the filtered signals follow the samples without the half-sample delay of a zero-order hold,
with an error second order in the sample period. It is the project's one zero-order hold,
:func:`flexarm_env.dynamics.zoh`, of the filter augmented with its input as a state, in time
measured in sample periods (``σ = t / h``): over one step ``dx/dσ = h (A x + b u)`` and
``du/dσ = u_k − u_{k−1}``, an increment held constant over the step. Its ``(Φ, Γ)`` hold
``Φ`` and ``Γ₀`` in the augmented ``Φ``'s first rows, and ``Γ₁`` in ``Γ``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from flexarm_env.dynamics import zoh

Matrices = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]


class StateVariableFilter:
    """Third-order state-variable filter of several channels at once.

    Parameters
    ----------
    bandwidth : float
        Pole ``ω`` of ``ω³ / (s + ω)³`` (rad/s).
    channels : int
        Number of signals filtered in parallel.

    Attributes
    ----------
    x : ndarray, shape (3, channels)
        The states ``[F u, s F u, s² F u]`` of every channel; zero (at rest on a zero input) until
        :meth:`reset`.
    """

    def __init__(self, bandwidth: float, channels: int) -> None:
        if not (math.isfinite(bandwidth) and bandwidth > 0):
            raise ValueError(f"bandwidth must be finite and > 0 rad/s, got {bandwidth!r}")
        self.bandwidth = float(bandwidth)
        self.channels = int(channels)
        w = self.bandwidth
        self._a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-(w**3), -3.0 * w**2, -3.0 * w]])
        self._b = np.array([0.0, 0.0, w**3])
        self._cache: dict[float, Matrices] = {}
        self.x: NDArray[np.float64] = np.zeros((3, self.channels))  # value, rate, acceleration

    def discrete(self, h: float) -> Matrices:
        """``Φ`` (3×3), ``Γ₀`` and ``Γ₁`` (3,) of the step over ``h`` (s), input linear over the step.

        The zero-order hold over one sample period (``σ`` = 1) of the filter augmented with its input,
        driven by the input's increment over the step (see the module docstring).
        """
        key = round(h, 12)
        if key not in self._cache:
            a = np.zeros((4, 4))  # d[x, u]/dσ = [h (A x + b u), Δu]
            a[:3, :3] = self._a * h
            a[:3, 3] = self._b * h
            b = np.zeros((4, 1))
            b[3, 0] = 1.0  # the input's increment over the step, held
            phi, gamma = zoh(a, b, 1.0)
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = (phi[:3, :3].copy(), phi[:3, 3].copy(), gamma[:3, 0].copy())
        return self._cache[key]

    def reset(self, u: NDArray[np.float64]) -> None:
        """Start at rest on the input ``u`` (each channel constant for all past time)."""
        self.x = np.zeros((3, self.channels))
        self.x[0] = u

    def step(self, h: float, u_prev: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
        """Advance by ``h`` (s) with the input linear from ``u_prev`` to ``u`` over the interval."""
        phi, gam0, gam1 = self.discrete(h)
        self.x = phi @ self.x + np.outer(gam0, u_prev) + np.outer(gam1, u - u_prev)
        return self.x
