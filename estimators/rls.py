"""Recursive least squares with exponential forgetting on paper eq. (5): a baseline.

Regression
----------
With ``θ = θm − Γ/c`` (eq. 4) and every signal passed through the same causal
:class:`~estimators.differentiation.StateVariableFilter` ``F`` (subscript ``f``)::

    Γ_f = m (l² θ''_f + g l (cos θ)_f) + ν θ'_f  =  φᵀ [m, ν]

so ``y = Γ_f`` and ``φ = [l² θ''_f + g l (cos θ)_f, θ'_f]``.

Update (Kalman form, ``R = torque_noise_std²``, ``r = y − φᵀ θ̂`` the a-priori residual)::

    λ = exp(−h / memory)
    K = P φ / (λ R + φᵀ P φ)
    θ̂ ← θ̂ + K r
    P ← (P − K φᵀ P) / λ       (not divided by λ while trace(P) exceeds that of P0: no wind-up)

A reset (``reset()``, ``event=True``, a detector alarm) makes the estimate invalid at once and,
once the filter has settled (``warmup`` later), sets ``P`` back to ``P0`` and keeps the estimate
as the new prior.

The filter starts at rest on the first sample (each channel constant for all past time). While
the recording has rested since (:func:`rested_since_start`: the encoder within one count of its
first reading and the torque within :data:`REST_TORQUE_SIGMAS` noise standard deviations of its
first), that start is exact and the fit is valid as soon as its ``std`` allows, before
``warmup``; once it moves, or where it started in motion, the ``warmup`` holds as after a reset
(a recording cut in mid-motion was otherwise valid while more than 3 std and 5 % off for about
0.2 s, measured on exp2 cut at 2 s and 3 s).

Standard error
--------------
``P`` is the covariance of ``θ̂`` only if the residual were white with variance ``R``; it is not
(``F`` colours it, and the regressor carries the differentiated encoder noise). The error
``ε = θ̂ − θ`` obeys, linearised about the truth, ``ε ← (I − K φᵀ) ε + K (C ξ + b)``, where ``ξ``
are the states of ``F`` driven by the white torque noise ``n`` (``σ̂Γ``, estimated from the data),
by the tip-angle noise ``δθ = e − n/c`` (encoder, ``σθ``) and by ``−sin θ δθ`` (the ``cos θ``
channel), ``C = [1 | −ν̂ s, −m̂ l² s² | −m̂ g l]`` picks the residual out of them and ``b`` is the
tare bias (``σb``). The covariance ``Z`` of ``[ε, ξ, b]`` (12 × 12) is propagated exactly with the
filter's own gains, so ``Z_εε`` is the covariance of ``θ̂`` under that noise model. Where the
residual shows more than the model predicts (``ρ``, the ratio of the forgotten means of ``r²``
and of its predicted variance, above 1: model error, structured quantization, a payload change),
the standard error is scaled by ``sqrt(ρ)``::

    std = sqrt(Z_mm · max(1, ρ))

Given the model
---------------
``RLSEstimator(model=presets.get("rig"))`` fits the beam with mass (:mod:`estimators.beam_model`)::

    Γ + kθ θ'' − km θm'' = m (l² θ'' + g l cos θ) + ν θ'

with ``m`` the static payload ``M + Mb/2``. ``θm`` is first put through the gauge channel's low-pass
and delay (:class:`~estimators.beam_model.ChannelAlignment`) and ``θ`` taken from it. Since
``θm = θ + Γ/c`` (eq. 4, exact by the definition of ``θ``), ``θm'' = θ'' + Γ''/c`` and the filtered
target is::

    y = Γ_f + (kθ − km) θ''_f − (km / c) Γ''_f

from the filter's own channels; ``φ`` is unchanged. ``kθ``, ``km``
(:class:`~estimators.beam_model.BeamTerms`) are taken at the mass prior, then at the last valid
estimate at every covariance reset. In the standard error the torque noise enters ``y`` also
through ``−(km/c) n''_f`` and the tip-angle noise with ``kθ − km`` beside ``−m̂ l²``::

    C = [1 − (km/c) s² | −ν̂ s − (m̂ l² − (kθ − km)) s² | −m̂ g l]

(``m̂ l² − (kθ − km) = (m̂ − Mb/6) l²``, the rigid arm's inertia at the static mass ``m̂``; the
encoder's noise through the alignment filter is still taken as white, as without the model). The
model's bias jumps (``model.faults``: permanent offset steps ``N(0, bias_jump_std²)`` at
``bias_jump_rate``) make ``b`` a compound Poisson process, whose increments are independent with
variance ``rate · std² · h`` per sample: ``b`` becomes a random walk in ``Z`` with that variance, the
same second moments (the filter's transient after a jump, about ``warmup``, is left out; ``b``
enters ``y`` at once).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from estimators.base import Estimator, Tuning
from estimators.beam_model import BeamTerms, ChannelAlignment
from estimators.detectors import ChangeDetector
from estimators.differentiation import StateVariableFilter
from estimators.lack_of_fit import FitCheck
from estimators.noise import EncoderSpan, TorqueNoise
from estimators.robust import GaugeScreen, OutlierGate
from flexarm_env.params import LinkParams, SensorParams

#: How far (noise standard deviations) the torque may stray from its first reading while the
#: recording counts as resting since its start (:func:`rested_since_start`).
REST_TORQUE_SIGMAS = 5.0


def rested_since_start(
    theta_m: float, torque: float, first: tuple[float, float], resolution: float, torque_std: float
) -> bool:
    """Whether a sample is still at the first sample's rest (module doc).

    ``first`` is ``(θm, Γ)`` of the first sample (rad, N·m); the encoder may differ from it by one
    count (``resolution``, rad: the quantization's toggling) and the torque by
    :data:`REST_TORQUE_SIGMAS` times ``torque_std`` (N·m).
    """
    return (
        abs(theta_m - first[0]) <= resolution * (1.0 + 1e-9)
        and abs(torque - first[1]) <= REST_TORQUE_SIGMAS * torque_std
    )


_E, _N, _T, _C, _B, _W = slice(0, 2), slice(2, 5), slice(5, 8), slice(8, 11), 11, slice(12, 14)  # blocks of Z


@dataclass(frozen=True)
class RLSTuning(Tuning):
    """The tuning of :class:`RLSEstimator` (the shared fields: :class:`~estimators.base.Tuning`).

    Attributes
    ----------
    memory : float
        Forgetting time constant (s): ``λ = exp(−h / memory)`` per sample of period ``h``.
    filter_bandwidth : float
        Pole of the state-variable differentiator (rad/s).
    mass_prior : float
        Initial mass estimate (kg).
    mass_std : float
        Initial mass standard deviation (kg), ``sqrt(P0[0, 0])``.
    damping_prior : float, optional
        Initial damping estimate (N·m·s/rad); None: the ``link``'s ``damping``.
    damping_std : float
        Initial damping standard deviation (N·m·s/rad); 0 keeps ``ν`` fixed at its prior.
    max_mass_std : float, optional
        If given, ``valid`` also needs ``std`` below this (kg).
    warmup : float
        No valid estimate before this long (s) after the first sample and after every reset, and
        ``P`` is reset this long after a change: the state-variable filter still holds the data
        from before it (its impulse response falls to 1 % in about ``10 / filter_bandwidth``,
        0.16 s), and the change itself sets the beam swinging. From the first sample, not while
        the recording has rested since it (:func:`rested_since_start`): the filter starts at rest
        on that sample, which is then the truth, and the regression is the static weighing.
    """

    memory: float = 0.25
    filter_bandwidth: float = 2 * math.pi * 10.0
    mass_prior: float = 2.0
    mass_std: float = 2.0
    damping_prior: float | None = None
    damping_std: float = 0.5
    max_mass_std: float | None = None
    warmup: float = 0.2

    POSITIVE = (*Tuning.POSITIVE, "memory", "filter_bandwidth", "mass_prior", "mass_std", "max_mass_std")
    NONNEGATIVE = (*Tuning.NONNEGATIVE, "damping_prior", "damping_std", "warmup")
    OPTIONAL = ("damping_prior", "max_mass_std")


class RLSEstimator(Estimator):
    """RLS with forgetting on ``Γ = m (l² θ'' + g l cos θ) + ν θ'`` (filtered).

    Parameters
    ----------
    link : LinkParams, optional
        ``l``, ``c``, ``g`` (default Table 1); ``link.damping`` is the default prior of ``ν``. The
        paper's massless model: a ``beam_mass`` is not used.
    model : EnvConfig, optional
        The model-aware estimator: the tier's own ``link`` (with ``beam_mass``) and ``sensors``
        (module doc, :mod:`estimators.beam_model`). The regression takes the beam's two known
        terms (``m`` is then the static payload ``M + Mb/2``), the encoder is put on the gauge's
        time base (its bandwidth and delay), and the sensor figures (torque noise, tare bias,
        encoder resolution, full scale) are the model's; its bias jumps (``model.faults``) widen
        the offset's variance in the standard error by ``rate · std²`` per second. Not with
        ``link``. Without it the estimator is the paper's, with the paper tier's sensors.
    sensors : SensorParams, optional
        The gauge and encoder the estimator assumes (:func:`estimators.base.sensor_figures`);
        default ``SensorParams()``, the paper tier's; not with ``model``, which brings its own.
        In the gain, ``torque_noise_std`` is the measurement noise of the filtered torque; the
        standard error uses the noise estimated from the data instead.
    tuning : RLSTuning
        The forgetting, the differentiator, the priors and the validity rule (:class:`RLSTuning`).
    detector : ChangeDetector or None
        Threshold-and-confirm test on the normalised a-priori residual ``r / sqrt(v max(1, ρ))``
        (dimensionless, ``v`` its predicted variance); an alarm makes the estimate invalid and
        resets ``P`` once the filter has settled. None disables it.
    outlier_gate : OutlierGate or None
        The single-sample outlier test on the torque (:mod:`estimators.robust`); None disables it.
    gauge_screen : GaugeScreen or None
        The tests of the gauge channel (:class:`estimators.robust.GaugeScreen`: frozen readings,
        offset steps); None disables them, as for noise-free data, which repeat at rest.
    fit_check : FitCheck or None
        The lack-of-fit test of the residual (:mod:`estimators.lack_of_fit`): with ``FitCheck()``, a
        fit the model does not explain (a wrong ``link``, an undetected change, a hammer hit) is not
        ``valid``. Off by default (None): it also rejects about 1 s after every hammer hit of a
        `paper`-tier exp3.
    """

    name = "rls"
    tuning_type = RLSTuning
    tuning: RLSTuning

    def __init__(
        self,
        link: LinkParams | None = None,
        *,
        model: Any = None,
        sensors: SensorParams | None = None,
        tuning: RLSTuning = RLSTuning(),  # noqa: B008
        detector: ChangeDetector | None = ChangeDetector(threshold=8.0, confirm=3, min_window=0.2),  # noqa: B008
        outlier_gate: OutlierGate | None = OutlierGate(),  # noqa: B008
        gauge_screen: GaugeScreen | None = GaugeScreen(),  # noqa: B008
        fit_check: FitCheck | None = None,
    ) -> None:
        super().__init__()
        self._configure(link, model, sensors, tuning, detector, outlier_gate, gauge_screen, fit_check)
        if not self.torque_noise_std > 0.0:  # the gain's measurement noise
            raise ValueError(f"sensors.torque_noise_std must be > 0 for RLS, got {self.torque_noise_std!r}")
        #: the initial damping estimate (N·m·s/rad): the tuning's, else the link's
        self.damping_prior = self.link.damping if tuning.damping_prior is None else tuning.damping_prior
        self._p0 = np.diag([tuning.mass_std**2, tuning.damping_std**2])
        self._restart()

    def _restart(self) -> None:
        #: the encoder's angle through the gauge channel's filter and delay (model-aware only)
        self.alignment = ChannelAlignment(self.sensors) if self.model_aware else None
        #: the beam's known terms of the current fit (estimators.beam_model.BeamTerms; model-aware only)
        self.beam_terms = BeamTerms.of(self.link, self.tuning.mass_prior) if self.model_aware else None
        self.svf = StateVariableFilter(self.tuning.filter_bandwidth, 3)
        self.theta_hat = np.array([self.tuning.mass_prior, self.damping_prior])
        self.P = self._p0.copy()
        self.phi = np.zeros(2)
        self.residual = math.nan  # the last a-priori residual r (N·m)
        self.residual_var = math.nan  # its predicted variance under the noise model (N·m²)
        self.gain = np.zeros(2)
        self.Z = np.zeros((14, 14))  # covariance of [ε, ξ_n, ξ_δθ, ξ_cos, b, w_prev]
        self.Z[_E, _E] = self._p0
        self.Z[_B, _B] = self.torque_bias_std**2
        self.rho_num = 0.0  # forgotten sums of r² and of its predicted variance
        self.rho_den = 0.0
        self.noise = TorqueNoise()
        tn = self.tuning
        self.encoder = EncoderSpan(self.encoder_resolution, tn.quantization_correlation, tn.max_quantization_span)
        self.statistic = 0.0  # the normalised residual the detector tests
        self.count = 0  # detector: consecutive exceedances
        self.was_valid = False  # the previous sample gave a valid estimate
        self._since_reset = math.nan  # time of the last reset (s); NaN before the first sample
        self._restart_at: float | None = None  # time of the pending covariance reset (s)
        self._u_prev: np.ndarray | None = None
        self._sin_prev = 0.0
        self._t_start: float | None = None
        self._t_last: float | None = None
        #: ``(θm, Γ)`` of the first sample while every sample since has rested there (None: it moved,
        #: or a reset came): the warmup is not needed then (``RLSTuning.warmup``)
        self._start_rest: tuple[float, float] | None = None

    def _reset_window(self, t0: float) -> None:
        """A change at ``t0`` (s): invalid at once; ``P`` back to ``P0`` once the filter has settled.

        The state-variable filter holds the data from before the change for about ``warmup``:
        the covariance is reset then, so that the new fit starts on data of the new payload.
        """
        self.count = 0
        self.was_valid = False
        self._since_reset = t0
        self._restart_at = t0 + self.tuning.warmup
        self._start_rest = None

    def _restart_fit(self) -> None:
        """``P`` back to ``P0`` (the estimate kept as the new prior), ``Z``'s estimate rows with it.

        Model-aware, the beam's terms are taken again at the last valid estimate (the mass prior
        before one).
        """
        if self.beam_terms is not None:
            mass = self._last.mass  # the last valid value, also while not valid (NaN before one)
            self.beam_terms = BeamTerms.of(self.link, mass if math.isfinite(mass) else self.tuning.mass_prior)
        self.P = self._p0.copy()
        Z = self.Z
        Z[_E, :] = 0.0
        Z[:, _E] = 0.0
        Z[_E, _E] = self._p0
        self.rho_num = self.rho_den = 0.0
        self._restart_at = None

    @property
    def rho(self) -> float:
        """Observed over predicted residual variance, forgotten with the estimator's memory."""
        return self.rho_num / self.rho_den if self.rho_den > 0.0 else 1.0

    def _propagate_noise(self, h: float, sigma2: float, sin_now: float, var_theta: float) -> None:
        """``Z`` over one sample: the filter states of the noise sources advance (inputs linear between samples).

        ``ξ_k = Φ ξ_{k−1} + (Γ₀ − Γ₁) w_{k−1} + Γ₁ w_k`` for the white inputs ``w = (n, e)`` (torque
        and encoder noise), so the previous sample's ``w`` is carried in ``Z`` too.
        """
        phi, gam0, gam1 = self.svf.discrete(h)
        c = self.link.stiffness
        Z = self.Z

        def inputs(gam: np.ndarray, s: float) -> np.ndarray:
            G = np.zeros((14, 2))  # how (n, e) of one sample enters ξ
            G[_N, 0] = gam
            G[_T, 0], G[_T, 1] = -gam / c, gam
            G[_C, 0], G[_C, 1] = gam * (s / c), -gam * s
            return G

        A = np.eye(14)
        A[_N, _N] = A[_T, _T] = A[_C, _C] = phi
        A[:, _W] = inputs(gam0 - gam1, self._sin_prev)  # w_{k−1} into ξ, and out of its slot
        A[_W, _W] = 0.0
        G = inputs(gam1, sin_now)
        G[_W, :] = np.eye(2)  # w_k becomes the next step's w_{k−1}
        q = np.array([sigma2, var_theta])
        self.Z = A @ Z @ A.T + (G * q) @ G.T
        if self.bias_jump_variance_rate:  # the bias jumps: b a random walk of the same variance
            self.Z[_B, _B] += self.bias_jump_variance_rate * h

    def _step(self, t: float, theta_m: float, torque: float) -> tuple[float, float, bool, bool, float]:
        link = self.link
        self.noise.update(t, torque)
        if self.alignment is not None:  # the encoder on the gauge's time base (estimators.beam_model)
            theta_m = self.alignment.update(theta_m)
        theta = theta_m - torque / link.stiffness  # eq. (4)
        u = np.array([theta, torque, math.cos(theta)])
        if self._u_prev is None or self._t_last is None:  # the first sample (both are set together)
            self._start_rest = (theta_m, torque)
            self.svf.reset(u)
            self._u_prev, self._sin_prev, self._t_start, self._t_last = u, math.sin(theta), t, t
            self.encoder.update(theta_m)
            self._since_reset = t
            return self.tuning.mass_prior, self.damping_prior, False, False, math.nan
        h = t - self._t_last
        if self._restart_at is not None and t >= self._restart_at:
            self._restart_fit()
        x = self.svf.step(h, self._u_prev, u)
        sin_now = math.sin(theta)
        var_theta = self.angle_noise_std**2 * self.encoder.update(theta_m)
        self._propagate_noise(h, max(self.noise.variance, 0.0), sin_now, var_theta)
        self._u_prev, self._sin_prev, self._t_last = u, sin_now, t
        y = x[0, 1]  # Γ_f; x[k, j]: the k-th derivative of channel j (θ, Γ, cos θ), filtered
        terms = self.beam_terms
        if terms is not None:  # the beam with mass: y = Γ_f + (kθ − km) θ''_f − (km / c) Γ''_f
            k_motor = terms.k_motor
            y = y + (terms.k_theta - k_motor) * x[2, 0] - (k_motor / link.stiffness) * x[2, 1]
        phi = np.array([link.length**2 * x[2, 0] + link.gravity * link.length * x[0, 2], x[1, 0]])
        lam = math.exp(-h / self.tuning.memory)
        m_hat, nu_hat = self.theta_hat
        # the a-priori residual r = C ξ + b − φᵀ ε and its predicted variance
        C = np.zeros(14)
        C[0], C[1] = -phi[0], -phi[1]
        C[2] = 1.0
        C[6], C[7] = -nu_hat, -m_hat * link.length**2
        if terms is not None:  # the torque noise through −(km/c) n''_f, the tip angle's through kθ − km
            C[4] = -k_motor / link.stiffness
            C[7] += terms.k_theta - k_motor
        C[8] = -m_hat * link.gravity * link.length
        C[_B] = 1.0
        Z = self.Z
        ZC = Z @ C
        v = float(C @ ZC)
        P = self.P
        pphi = P @ phi
        k = pphi / (lam * self.torque_noise_std**2 + phi @ pphi)
        r = float(y - phi @ self.theta_hat)
        self.theta_hat = self.theta_hat + k * r
        P = P - np.outer(k, pphi)
        P = 0.5 * (P + P.T)
        if np.trace(P) / lam <= np.trace(self._p0):
            P = P / lam
        # ε ← ε + K (C ξ + b − φᵀ ε) = ε + K (C·z): Z ← T Z Tᵀ with T = I + K ⊗ C on the ε rows
        KZC = np.outer(k, ZC)  # K (C Z)
        Z[_E, :] += KZC
        Z[:, _E] += KZC.T
        Z[_E, _E] += v * np.outer(k, k)
        self.statistic = r / math.sqrt(v) if v > 0.0 else 0.0
        self.rho_num = lam * self.rho_num + r * r
        self.rho_den = lam * self.rho_den + v
        self.P, self.phi, self.gain, self.residual, self.residual_var = P, phi, k, r, v
        self.count, alarm = self._count_exceedance(self.count, self.was_valid, t - self._since_reset, self._exceeds)
        if alarm:
            self._raise_alarm(t)
            self._reset_window(t)
        mass, damping = float(self.theta_hat[0]), float(self.theta_hat[1])
        std = math.sqrt(max(self.Z[0, 0], 0.0) * max(1.0, self.rho))
        tn = self.tuning
        if self._start_rest is not None and not rested_since_start(
            theta_m, torque, self._start_rest, self.encoder_resolution, self.torque_noise_std
        ):
            self._start_rest = None
        valid = (
            not alarm
            and self._restart_at is None
            and (t - self._since_reset >= tn.warmup or self._start_rest is not None)
            and mass > 0
            and math.isfinite(mass)
            and std <= tn.max_relative_std * mass
            and (tn.max_mass_std is None or std <= tn.max_mass_std)
        )
        self.was_valid = valid
        return mass, damping, valid, alarm, std

    def _exceeds(self) -> bool:
        """The detector's test: the normalised a-priori residual beyond the threshold."""
        return self.detector is not None and abs(self.statistic) > self.detector.threshold
