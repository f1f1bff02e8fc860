"""Extended Kalman filter on the augmented state ``[θt, θt', m]`` (optionally ``ν``): a baseline.

Model
-----
Process: the tip dynamics of paper eq. (1) with the measured motor angle ``θm`` as the input
(interpolated linearly between samples), integrated over each sample period by the physics
module's RK4 step (:func:`flexarm_env.dynamics.step_prescribed_components`, which evaluates
:func:`flexarm_env.dynamics.tip_acceleration`); ``m`` (and ``ν``) follow random walks so that a
payload change can be followed. Measurement: the strain gauge, eq. (3), ``Γ = c (θm − θt)``.

Filter
------
Predict ``x⁻ = F(x)``, ``P⁻ = Φ P Φᵀ + Q`` with ``Φ = ∂F/∂x`` by central finite differences of
the RK4 step (``jacobian="fd"``) or by the exact tangent of the RK4 stages (``"analytic"``; the
two agree to about 1e-7, tested); ``Q = diag(0, q_ω² h + (c σθ h / (m l²))², q_m² h[, q_ν² h])``. Update with the
innovation ``e = Γ − c (θm − θt⁻)``, its variance ``S = H P⁻ Hᵀ + R``, the gain ``K = P⁻ Hᵀ / S``
and the Joseph form ``P = (I − K H) P⁻ (I − K H)ᵀ + K R Kᵀ``. The innovation, ``S``, the gain and
``Φ`` of the last sample stay visible as attributes. A reset (``reset()``, ``event=True``) sets
the mass (and damping) variance back to its initial value, keeping the estimate.

Accuracy on the rig's data (exp2, servo drive, default noise)
--------------------------------------------------------------
The EKF ends exp2 about -2.4 / -3.1 / +0.5 % off for m1 / m2 / m3 (seeds 0-2: ±0.1 %), with
the same sign for every seed. Measured cause: the encoder quantization of ``θm`` (0.314 mrad
per count). Quantizing the noise-free servo recording alone gives -2.21 / -2.86 / +0.51 %; the
noise-free recording gives +0.01 %, the noise and bias without quantization -0.20 / -0.19 /
+0.03 %, a white dither of the quantization's variance -0.04 / -0.28 / -0.01 %. The error is set
by the trajectory (the same for every seed) and is not white while the arm slows down (on the
quantized noise-free recording the error reaches 1.4-2.9 % at each stop); exp2 ends at rest
pointing up, where neither gravity (``cos 90° = 0``) nor inertia identifies ``m``, so the
random walk on ``m`` lets the estimate drift after the last motion. It is not a bias outside
the model's uncertainty: the filter's own standard deviation of ``m`` at the end is 3.4 / 2.6 /
1.3 %, and the error stays within 3σ (tested). Neither taking ``θm`` as a state measured by the
encoder nor a Gauss-Markov state for the quantization error removed it (tried; m2 still ends
-2.8 / -2.3 %). A slower random walk shrinks it (``mass_random_walk=0.02`` on the quantized
noise-free recording: +0.20 / -0.50 / +0.13 %, σ 1.2 / 1.0 / 0.5 %) at the cost of following a
payload step more slowly (back within 5 % of the 1.15 -> 2.93 kg step in 0.70 s instead of
0.22 s); the default is kept.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from estimators.base import Estimator, check_positive
from flexarm_env import dynamics
from flexarm_env.params import LinkParams, MotorParams

JACOBIANS = ("fd", "analytic")
_MOTOR = MotorParams()  # only for dynamics.linearize's link rows; the motor rows are not used


class EKFEstimator(Estimator):
    """EKF on ``[θt, θt', m]`` (``[θt, θt', m, ν]`` with ``estimate_damping``).

    Parameters
    ----------
    link : LinkParams, optional
        ``l``, ``c``, ``g`` and the known (or initial) ``ν`` (default Table 1).
    mass_prior : float
        Initial mass estimate (kg).
    mass_std : float
        Initial mass standard deviation (kg); also the value a reset restores.
    angle_std : float
        Initial standard deviation of ``θt`` (rad) around ``θm − Γ/c``.
    rate_std : float
        Initial standard deviation of ``θt'`` (rad/s) around 0.
    torque_noise_std : float
        Strain-gauge noise (N·m).
    angle_noise_std : float
        Noise of the encoder reading of ``θm`` (rad; default the quantization of a 20000-count
        encoder, ``2π / 20000 / sqrt(12)``). ``θm`` is the model's input, so this noise enters
        the measurement, ``R = σΓ² + (c σθ)²``, and the process, as a tip-acceleration noise of
        ``c σθ / (m l²)`` held over each sample.
    rate_noise : float
        Process noise on ``θt'`` (rad/s/√s): unmodelled torques, the interpolation of ``θm``.
    mass_random_walk : float
        Random walk of ``m`` (kg/√s): sets how fast a payload change is followed.
    estimate_damping : bool
        Augment the state with ``ν`` (initial value ``link.damping``).
    damping_std : float
        Initial standard deviation of ``ν`` (N·m·s/rad) when estimated.
    damping_random_walk : float
        Random walk of ``ν`` (N·m·s/rad/√s) when estimated.
    jacobian : str
        ``"fd"`` (central finite differences of the RK4 step) or ``"analytic"``.
    fd_step : float
        Relative finite-difference step, scaled by each state's initial standard deviation.
    max_mass_std : float
        ``valid`` when the mass standard deviation is below this (kg).
    min_mass : float
        Floor of the mass used in the process model (kg), which divides by ``m``.
    """

    name = "ekf"

    def __init__(
        self,
        link: LinkParams | None = None,
        *,
        mass_prior: float = 2.0,
        mass_std: float = 1.0,
        angle_std: float = 1e-3,
        rate_std: float = 0.05,
        torque_noise_std: float = 0.025,
        angle_noise_std: float = 2 * math.pi / 20000 / math.sqrt(12.0),
        rate_noise: float = 0.01,
        mass_random_walk: float = 0.1,
        estimate_damping: bool = False,
        damping_std: float = 0.2,
        damping_random_walk: float = 0.01,
        jacobian: str = "fd",
        fd_step: float = 1e-4,
        max_mass_std: float = 0.1,
        min_mass: float = 0.05,
    ) -> None:
        super().__init__()
        self.link = link if link is not None else LinkParams()
        if not isinstance(self.link, LinkParams):
            raise ValueError(f"link must be a LinkParams, got {link!r}")
        if jacobian not in JACOBIANS:
            raise ValueError(f"jacobian must be one of {JACOBIANS}, got {jacobian!r}")
        self.mass_prior = check_positive(mass_prior, "mass_prior")
        self.mass_std = check_positive(mass_std, "mass_std")
        self.angle_std = check_positive(angle_std, "angle_std")
        self.rate_std = check_positive(rate_std, "rate_std")
        self.torque_noise_std = check_positive(torque_noise_std, "torque_noise_std")
        self.angle_noise_std = check_positive(angle_noise_std, "angle_noise_std", allow_zero=True)
        self.rate_noise = check_positive(rate_noise, "rate_noise", allow_zero=True)
        self.mass_random_walk = check_positive(mass_random_walk, "mass_random_walk", allow_zero=True)
        self.estimate_damping = bool(estimate_damping)
        self.damping_std = check_positive(damping_std, "damping_std")
        self.damping_random_walk = check_positive(damping_random_walk, "damping_random_walk", allow_zero=True)
        self.jacobian = jacobian
        self.fd_step = check_positive(fd_step, "fd_step")
        self.max_mass_std = check_positive(max_mass_std, "max_mass_std")
        self.min_mass = check_positive(min_mass, "min_mass")
        self.n = 4 if self.estimate_damping else 3
        stds = [self.angle_std, self.rate_std, self.mass_std] + ([self.damping_std] if self.estimate_damping else [])
        self._p0 = np.diag(np.square(stds))
        self._fd = self.fd_step * np.array(stds)
        self._restart()

    # ------------------------------------------------------------------ state
    def _restart(self) -> None:
        self.x = np.array([0.0, 0.0, self.mass_prior] + ([self.link.damping] if self.estimate_damping else []))
        self.P = self._p0.copy()
        self.F = np.eye(self.n)
        self.innovation = math.nan
        self.innovation_var = math.nan
        self.gain = np.zeros(self.n)
        self._prev: tuple[float, float] | None = None  # (t, θm) of the previous sample

    def _reset_window(self, t0: float) -> None:
        P = self.P.copy()
        for i in range(2, self.n):
            P[i, :] = 0.0
            P[:, i] = 0.0
            P[i, i] = self._p0[i, i]
        self.P = P

    # ------------------------------------------------------------------ model
    def _link(self, x: np.ndarray) -> LinkParams:
        if not self.estimate_damping:
            return self.link
        return replace(self.link, damping=max(float(x[3]), 0.0))

    def transition(self, x: np.ndarray, t: float, h: float, theta_m0: float, theta_m1: float) -> np.ndarray:
        """The process model: ``x`` advanced by ``h`` (s) with ``θm`` linear from ``θm0`` to ``θm1`` (rad)."""
        slope = (theta_m1 - theta_m0) / h

        def path(s: float) -> tuple[float, float, float]:
            return theta_m0 + slope * (s - t), slope, 0.0

        mass = max(float(x[2]), self.min_mass)
        out = dynamics.step_prescribed_components(
            (theta_m0, slope, float(x[0]), float(x[1])), mass, path, t, h, self._link(x), 1, math
        )
        y = x.copy()
        y[0], y[1] = out[2], out[3]
        return y

    def jacobian_fd(self, x: np.ndarray, t: float, h: float, theta_m0: float, theta_m1: float) -> np.ndarray:
        """``∂F/∂x`` by central finite differences of :meth:`transition`."""
        J = np.empty((self.n, self.n))
        for i in range(self.n):
            d = np.zeros(self.n)
            d[i] = self._fd[i]
            up = self.transition(x + d, t, h, theta_m0, theta_m1)
            down = self.transition(x - d, t, h, theta_m0, theta_m1)
            J[:, i] = (up - down) / (2.0 * self._fd[i])
        return J

    def _rates(self, x: np.ndarray, theta_m: float, link: LinkParams) -> tuple[np.ndarray, np.ndarray]:
        """``f(x)`` and ``∂f/∂x`` of the continuous tip dynamics at one RK4 stage."""
        mass = max(float(x[2]), self.min_mass)
        accel = dynamics.tip_acceleration(theta_m, x[0], x[1], mass, link, math)
        a_lin, _ = dynamics.linearize([theta_m, 0.0, x[0], x[1]], mass, 0.0, link, _MOTOR)
        ml2 = mass * link.length**2
        f = np.zeros(self.n)
        f[0], f[1] = x[1], accel
        A = np.zeros((self.n, self.n))
        A[0, 1] = 1.0
        A[1, 0], A[1, 1] = a_lin[3, 2], a_lin[3, 3]
        if x[2] > self.min_mass:  # ∂θt''/∂m from m l² θt'' = Γ − ν θt' − m g l cos θt
            A[1, 2] = -(link.length**2 * accel + link.gravity * link.length * math.cos(x[0])) / ml2
        if self.estimate_damping and x[3] > 0:
            A[1, 3] = -x[1] / ml2
        return f, A

    def jacobian_analytic(self, x: np.ndarray, t: float, h: float, theta_m0: float, theta_m1: float) -> np.ndarray:
        """``∂F/∂x``: the exact tangent of the RK4 step, stage by stage."""
        link = self._link(x)
        slope = (theta_m1 - theta_m0) / h
        eye = np.eye(self.n)
        f1, A1 = self._rates(x, theta_m0, link)
        J1 = A1
        x2 = x + 0.5 * h * f1
        f2, A2 = self._rates(x2, theta_m0 + 0.5 * h * slope, link)
        J2 = A2 @ (eye + 0.5 * h * J1)
        x3 = x + 0.5 * h * f2
        f3, A3 = self._rates(x3, theta_m0 + 0.5 * h * slope, link)
        J3 = A3 @ (eye + 0.5 * h * J2)
        x4 = x + h * f3
        _, A4 = self._rates(x4, theta_m1, link)
        J4 = A4 @ (eye + h * J3)
        return eye + h / 6.0 * (J1 + 2.0 * J2 + 2.0 * J3 + J4)

    # ------------------------------------------------------------------ one sample
    def _step(self, t: float, theta_m: float, torque: float) -> tuple[float, float, bool, bool]:
        c = self.link.stiffness
        if self._prev is None:
            self.x[0] = theta_m - torque / c  # eq. (4)
            self.x[1] = 0.0
            self._prev = (t, theta_m)
            return float(self.x[2]), self._damping(), False, False
        t0, th0 = self._prev
        h = t - t0
        jac = self.jacobian_fd if self.jacobian == "fd" else self.jacobian_analytic
        F = jac(self.x, t0, h, th0, theta_m)
        x = self.transition(self.x, t0, h, th0, theta_m)
        q = np.zeros(self.n)
        ml2 = max(float(self.x[2]), self.min_mass) * self.link.length**2
        q[1] = self.rate_noise**2 * h + (c * self.angle_noise_std / ml2 * h) ** 2
        q[2] = self.mass_random_walk**2 * h
        if self.estimate_damping:
            q[3] = self.damping_random_walk**2 * h
        P = F @ self.P @ F.T + np.diag(q)
        # measurement Γ = c (θm − θt): H = [−c, 0, 0(, 0)]
        H = np.zeros(self.n)
        H[0] = -c
        R = self.torque_noise_std**2 + (c * self.angle_noise_std) ** 2
        e = torque - c * (theta_m - x[0])
        PH = P @ H
        S = float(H @ PH + R)
        K = PH / S
        x = x + K * e
        I_KH = np.eye(self.n) - np.outer(K, H)
        P = I_KH @ P @ I_KH.T + R * np.outer(K, K)
        self.x, self.P, self.F = x, 0.5 * (P + P.T), F
        self.innovation, self.innovation_var, self.gain = float(e), S, K
        self._prev = (t, theta_m)
        mass = float(x[2])
        valid = math.sqrt(max(self.P[2, 2], 0.0)) <= self.max_mass_std and mass > 0 and math.isfinite(mass)
        return mass, self._damping(), valid, False

    def _damping(self) -> float:
        return float(self.x[3]) if self.estimate_damping else self.link.damping
