"""The lack-of-fit test: does the estimator's model explain the data it is fitted to?

A wrong model (another rig's length or stiffness than the estimator assumes) still gives a fit,
and its standard error only measures the noise: the estimate is then confidently wrong. What the
noise cannot explain is the residual. Every estimator's model is the same equation (paper eq. 5,
with the beam's two known terms for a model-aware one, :mod:`estimators.beam_model`)::

    Γ + kθ θ'' − km θm'' = m (l² θ'' + g l cos θ) + ν θ',   θ = θm − Γ/c

Its residual at the estimator's current fit ``(m, ν)`` is tested over the last moments of data.

The test
--------
``Γ``, ``θ``, ``cos θ`` and ``θm`` go through the state-variable filter ``H(s) = ω³/(s + ω)³``
(``ω = 2π · bandwidth``; :class:`estimators.differentiation.StateVariableFilter`), which gives
``H[x]``, ``s H[x]`` and ``s² H[x]`` without differentiating noise, below the first mode of the
beam. With ``v`` the five
filtered signals ``(H[Γ], s²H[θ], s²H[θm], H[cos θ], s H[θ])`` and ``S`` their exponentially
weighted second moments (time constant ``memory``), the residual power of the fit ``(m, ν)``
over that memory is the quadratic form ``wᵀ S w`` with
``w = (1, kθ − m l², −km, −m g l, −ν)``: the current fit, not the fits of the past, is tested.

It is compared with what the model allows, the weighted mean of

- the white noise of the gauge (``σ̂²``, estimated from the data, :class:`estimators.noise.TorqueNoise`)
  and the encoder's quantization (``res²/12`` times the samples its error spans,
  :class:`estimators.noise.EncoderSpan`: a count toggling while the beam swings is far from white)
  through the filter and the fit's coefficients (the discrete Lyapunov equation of the filter
  gives their variance);
- the gauge's tare bias, ``σb²``;
- the one-mass model's own error on a beam with mass (``model_error_std`` of the beam,
  :func:`estimators.base.model_error_std`) on the mass regressor, ``(σm · (l² s²H[θ] + g l H[cos θ]))²``;
  kept for a model-aware estimator too, whose first-mode model leaves the higher modes out.

The fit is **rejected** when the residual power exceeds ``reject`` times this (9: its RMS three
times what the model allows), and accepted again once it is back within ``accept`` times it (1):
a rejected estimate is not ``valid``. A payload change is rejected too until the estimator has
re-identified the payload and the memory has passed; a wrong model, whose residual stays above
the budget while the arm moves, stays rejected.

What it cannot see: a wrong length at rest. With the arm still, ``m l`` is all the data identify,
and a wrong ``l`` fits them exactly with ``m l / l̂``; the test rejects that fit only from the
motion before and after.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from estimators.beam_model import BeamTerms, ChannelAlignment
from estimators.differentiation import StateVariableFilter
from estimators.noise import EncoderSpan, TorqueNoise
from flexarm_env.params import LinkParams, SensorParams

#: ``κ`` and the cap of the encoder quantization error's span (:class:`estimators.noise.EncoderSpan`),
#: the estimators' defaults: a count toggling while the beam swings is not white.
QUANTIZATION_CORRELATION, MAX_QUANTIZATION_SPAN = 0.2, 50.0


@dataclass(frozen=True)
class FitCheck:
    """The lack-of-fit test's settings (module doc).

    Parameters
    ----------
    bandwidth : float
        Corner of the state-variable filter ``ω³/(s + ω)³`` (Hz): below the beam's first mode
        (5.9 Hz for Table 1's arm with m2), above the moves of the experiments.
    memory : float
        Time constant of the residual power's exponential weighting (s).
    reject : float
        Reject the fit when the residual power exceeds this multiple of what the model allows.
    accept : float
        Accept a rejected fit again once the residual power is back within this multiple.
    """

    bandwidth: float = 2.0
    memory: float = 0.1
    reject: float = 9.0
    accept: float = 1.0

    def __post_init__(self) -> None:
        for name in ("bandwidth", "memory", "reject", "accept"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"FitCheck.{name} must be finite and > 0, got {value!r}")
        if self.accept > self.reject:
            raise ValueError(f"FitCheck.accept must be at most reject, got accept={self.accept!r} > {self.reject!r}")


def white_noise_covariance(svf: StateVariableFilter, h: float) -> NDArray[np.float64]:
    """The steady covariance of the filter's states per unit variance of a white input sampled every ``h`` (s).

    The filter's step ``x_k = Φ x_{k−1} + Γ₀ u_{k−1} + Γ₁ (u_k − u_{k−1})`` is a linear system of the
    state and the last input, ``z_k = [x_k, u_k]``; its discrete Lyapunov equation gives the covariance.
    """
    phi, gam0, gam1 = svf.discrete(h)
    a = np.zeros((4, 4))
    a[:3, :3] = phi
    a[:3, 3] = gam0 - gam1
    b = np.append(gam1, 1.0)
    return np.asarray(scipy.linalg.solve_discrete_lyapunov(a, np.outer(b, b))[:3, :3])


class FitState:
    """The running lack-of-fit test of one estimator (module doc): fed every sample it accepts.

    Parameters
    ----------
    check : FitCheck
        The settings.
    link : LinkParams
        The arm the estimator assumes (``l``, ``c``, ``g``, ``beam_mass``).
    sensors : SensorParams
        The sensors it assumes: ``dt``, the encoder's resolution, the tare bias, and (model-aware)
        the gauge channel's bandwidth and delay.
    model_aware : bool
        The beam's two known terms and the aligned encoder; else the one-mass model.
    budget : float
        The one-mass model's error on the mass regressor (kg), ``σm`` (module doc).
    """

    def __init__(
        self, check: FitCheck, link: LinkParams, sensors: SensorParams, model_aware: bool, budget: float
    ) -> None:
        self.check = check
        self.l2 = link.length**2
        self.gl = link.gravity * link.length
        self.c = link.stiffness
        self.link = link
        self.model_aware = bool(model_aware) and link.beam_mass > 0.0
        self.sensors = sensors
        self.omega = 2.0 * math.pi * check.bandwidth
        self.budget2 = float(budget) ** 2
        self.quant2 = sensors.encoder_resolution**2 / 12.0
        self.bias2 = sensors.torque_bias_std**2
        self.svf = StateVariableFilter(self.omega, 1)  # its discretization; applied here to four signals
        self.p = white_noise_covariance(self.svf, sensors.dt).tolist()  # per unit white input variance
        self._steps: dict[float, tuple[tuple[float, ...], ...]] = {}
        self.restart()

    def restart(self) -> None:
        """Forget the data (the next sample starts the filters at rest)."""
        self.alignment = ChannelAlignment(self.sensors) if self.model_aware else None
        self.noise = TorqueNoise()
        self.encoder = EncoderSpan(self.sensors.encoder_resolution, QUANTIZATION_CORRELATION, MAX_QUANTIZATION_SPAN)
        self.u_prev: tuple[float, ...] | None = None  # the last sample's θ, cos θ, Γ, θm
        self.x = [[0.0] * 4 for _ in range(3)]  # the filters' states: rows H, sH, s²H; columns as u_prev
        self.s = [0.0] * 15  # the upper triangle of S, row by row
        self.allowed = 0.0  # the weighted mean of what the model allows (N·m²)
        self.t_prev = math.nan
        self.terms = BeamTerms.of(self.link, 0.0)
        self.terms_mass = math.nan
        self.rejected = False

    def align(self, theta_m: float) -> float:
        """The encoder's angle on the gauge's time base: fed every finite encoder reading, rejected ones too."""
        return theta_m if self.alignment is None else self.alignment.update(theta_m)

    def _advance(self, h: float, u_prev: tuple[float, ...], u: tuple[float, ...]) -> list[list[float]]:
        """:meth:`StateVariableFilter.step` of the four signals over ``h`` (s), in scalar arithmetic."""
        key = round(h, 12)
        step = self._steps.get(key)
        if step is None:
            phi, gam0, gam1 = self.svf.discrete(h)
            if len(self._steps) > 64:  # irregular sampling: keep the cache small
                self._steps.clear()
            step = self._steps[key] = tuple(tuple(row) for row in np.column_stack([phi, gam0, gam1]).tolist())
        x0, x1, x2 = self.x
        new = []
        for r0, r1, r2, g0, g1 in step:
            new.append(
                [r0 * a + r1 * b + r2 * c + g0 * p + g1 * (q - p) for a, b, c, p, q in zip(x0, x1, x2, u_prev, u)]
            )
        self.x = new
        return new

    def _quadratic(self, c: tuple[float, float, float]) -> float:
        """``cᵀ P c`` of the filter's white-noise covariance ``P``."""
        (p00, p01, p02), (_, p11, p12), (_, _, p22) = self.p
        c0, c1, c2 = c
        return p00 * c0 * c0 + p11 * c1 * c1 + p22 * c2 * c2 + 2.0 * (p01 * c0 * c1 + p02 * c0 * c2 + p12 * c1 * c2)

    def update(self, t: float, theta_m: float, torque: float, mass: float, damping: float) -> bool:
        """One accepted sample (``theta_m`` aligned by :meth:`align`) and the fit ``(mass, damping)`` at it.

        Returns True while the fit is rejected (``mass`` NaN: no fit to test; the verdict is kept).
        """
        theta = theta_m - torque / self.c
        u = (theta, math.cos(theta), torque, theta_m)
        self.noise.update(t, torque)
        span = self.encoder.update(theta_m)
        if self.u_prev is None:  # at rest on the first sample, as StateVariableFilter.reset
            self.x = [list(u), [0.0] * 4, [0.0] * 4]
            self.u_prev, self.t_prev = u, t
            return self.rejected
        h = t - self.t_prev
        x = self._advance(h, self.u_prev, u)
        self.u_prev, self.t_prev = u, t
        a = 1.0 - math.exp(-h / self.check.memory)
        v = (x[0][2], x[2][0], x[2][3], x[0][1], x[1][0])
        s = self.s
        k = 0
        for i in range(5):
            vi = v[i]
            for j in range(i, 5):
                s[k] += a * (vi * v[j] - s[k])
                k += 1
        m = float(mass)
        nu = float(damping) if math.isfinite(damping) else self.link.damping
        mm = m if math.isfinite(m) and m > 0.0 else self.terms_mass if math.isfinite(self.terms_mass) else 1.0
        if self.model_aware and not abs(mm - self.terms_mass) <= 0.02 * self.terms_mass:
            self.terms, self.terms_mass = BeamTerms.of(self.link, mm), mm
        kt, km = (self.terms.k_theta, self.terms.k_motor) if self.model_aware else (0.0, 0.0)
        # the white noise through the filter and the fit's coefficients, the tare bias
        st = math.sin(theta)
        md = mm * self.l2 - kt
        cg = (1.0 - mm * self.gl * st / self.c, nu / self.c, md / self.c)
        cq = (mm * self.gl * st, -nu, -md - km)  # the encoder reads θm, and θ = θm − Γ/c
        vg = self._quadratic(cg)
        vq = self._quadratic(cq)
        self.allowed += a * (self.noise.variance * vg + self.quant2 * span * vq + self.bias2 - self.allowed)
        if not (math.isfinite(m) and m > 0.0):
            return self.rejected
        w = (1.0, kt - m * self.l2, -km, -m * self.gl, -nu)
        f = (0.0, self.l2, 0.0, self.gl, 0.0)
        residual = regressor = 0.0
        k = 0
        for i in range(5):
            for j in range(i, 5):
                weight = 1.0 if i == j else 2.0
                residual += weight * w[i] * w[j] * s[k]
                regressor += weight * f[i] * f[j] * s[k]
                k += 1
        allowed = self.allowed + self.budget2 * regressor
        if allowed > 0.0:
            ratio = residual / allowed
            self.rejected = ratio > self.check.reject or (self.rejected and ratio > self.check.accept)
        return self.rejected
