"""Recursive least squares with exponential forgetting on paper eq. (5): a baseline.

Regression
----------
With ``θ = θm − Γ/c`` (eq. 4) and every signal passed through the same causal
:class:`~estimators.differentiation.StateVariableFilter` ``F`` (subscript ``f``)::

    Γ_f = m (l² θ''_f + g l (cos θ)_f) + ν θ'_f  =  φᵀ [m, ν]

so ``y = Γ_f`` and ``φ = [l² θ''_f + g l (cos θ)_f, θ'_f]``. The filter gives the derivatives of
``θ`` without differentiating its noise; its ZOH discretization delays all channels alike.

Update (Kalman form, measurement noise variance ``R = torque_noise_std²``)::

    λ = exp(−h / memory)
    K = P φ / (λ R + φᵀ P φ)
    [m, ν] ← [m, ν] + K (y − φᵀ [m, ν])
    P ← (P − K φᵀ P) / λ       (not divided by λ while trace(P) exceeds that of P0: no wind-up)

``P`` is then the covariance of ``[m, ν]`` (kg², (N·m·s/rad)²). ``valid`` when the mass standard
deviation ``sqrt(P[0, 0])`` is below ``max_mass_std``. A reset (``reset()``, ``event=True``)
sets ``P`` back to ``P0`` and keeps the estimate as the new prior; the forgetting alone follows
an unannounced payload change.
"""

from __future__ import annotations

import math

import numpy as np

from estimators.base import Estimator, check_positive
from estimators.differentiation import StateVariableFilter
from flexarm_env.params import LinkParams


class RLSEstimator(Estimator):
    """RLS with forgetting on ``Γ = m (l² θ'' + g l cos θ) + ν θ'`` (filtered).

    Parameters
    ----------
    link : LinkParams, optional
        ``l``, ``c``, ``g`` (default Table 1); ``link.damping`` is the default prior of ``ν``.
    memory : float
        Forgetting time constant (s): ``λ = exp(−h / memory)`` per sample of period ``h``.
    filter_bandwidth : float
        Pole of the state-variable differentiator (rad/s).
    mass_prior : float
        Initial mass estimate (kg).
    mass_std : float
        Initial mass standard deviation (kg), ``sqrt(P0[0, 0])``.
    damping_prior : float, optional
        Initial damping estimate (N·m·s/rad); default ``link.damping``.
    damping_std : float
        Initial damping standard deviation (N·m·s/rad); 0 keeps ``ν`` fixed at its prior.
    torque_noise_std : float
        Measurement noise of the filtered torque (N·m), scales ``P``.
    max_mass_std : float
        ``valid`` when ``sqrt(P[0, 0])`` is below this (kg).
    warmup : float
        No valid estimate before this long (s) after the first sample: the filter's start-up.
    """

    name = "rls"

    def __init__(
        self,
        link: LinkParams | None = None,
        *,
        memory: float = 0.25,
        filter_bandwidth: float = 2 * math.pi * 10.0,
        mass_prior: float = 2.0,
        mass_std: float = 2.0,
        damping_prior: float | None = None,
        damping_std: float = 0.5,
        torque_noise_std: float = 0.025,
        max_mass_std: float = 0.02,
        warmup: float = 0.05,
    ) -> None:
        super().__init__()
        self.link = link if link is not None else LinkParams()
        if not isinstance(self.link, LinkParams):
            raise ValueError(f"link must be a LinkParams, got {link!r}")
        self.memory = check_positive(memory, "memory")
        self.filter_bandwidth = check_positive(filter_bandwidth, "filter_bandwidth")
        self.mass_prior = check_positive(mass_prior, "mass_prior")
        self.mass_std = check_positive(mass_std, "mass_std")
        prior = self.link.damping if damping_prior is None else damping_prior
        self.damping_prior = check_positive(prior, "damping_prior", allow_zero=True)
        self.damping_std = check_positive(damping_std, "damping_std", allow_zero=True)
        self.torque_noise_std = check_positive(torque_noise_std, "torque_noise_std")
        self.max_mass_std = check_positive(max_mass_std, "max_mass_std")
        self.warmup = check_positive(warmup, "warmup", allow_zero=True)
        self._p0 = np.diag([self.mass_std**2, self.damping_std**2])
        self._restart()

    def _restart(self) -> None:
        self.svf = StateVariableFilter(self.filter_bandwidth, 3)
        self.theta_hat = np.array([self.mass_prior, self.damping_prior])
        self.P = self._p0.copy()
        self.phi = np.zeros(2)
        self.residual = math.nan
        self.gain = np.zeros(2)
        self._u_prev: np.ndarray | None = None
        self._t_start: float | None = None
        self._t_last: float | None = None

    def _reset_window(self, t0: float) -> None:
        self.P = self._p0.copy()

    def _step(self, t: float, theta_m: float, torque: float) -> tuple[float, float, bool, bool]:
        link = self.link
        theta = theta_m - torque / link.stiffness  # eq. (4)
        u = np.array([theta, torque, math.cos(theta)])
        if self._u_prev is None:
            self.svf.reset(u)
            self._u_prev, self._t_start, self._t_last = u, t, t
            return self.mass_prior, self.damping_prior, False, False
        h = t - self._t_last  # type: ignore[operator]
        x = self.svf.step(h, self._u_prev)
        self._u_prev, self._t_last = u, t
        theta_f, rate_f, accel_f = x[0, 0], x[1, 0], x[2, 0]
        del theta_f
        y = x[0, 1]
        phi = np.array([link.length**2 * accel_f + link.gravity * link.length * x[0, 2], rate_f])
        lam = math.exp(-h / self.memory)
        P = self.P
        r = self.torque_noise_std**2
        pphi = P @ phi
        k = pphi / (lam * r + phi @ pphi)
        self.residual = float(y - phi @ self.theta_hat)
        self.theta_hat = self.theta_hat + k * self.residual
        P = P - np.outer(k, pphi)
        P = 0.5 * (P + P.T)
        if np.trace(P) / lam <= np.trace(self._p0):
            P = P / lam
        self.P, self.phi, self.gain = P, phi, k
        mass, damping = float(self.theta_hat[0]), float(self.theta_hat[1])
        valid = (
            t - self._t_start >= self.warmup  # type: ignore[operator]
            and math.sqrt(max(P[0, 0], 0.0)) <= self.max_mass_std
            and mass > 0
            and math.isfinite(mass)
        )
        return mass, damping, valid, False
