"""Extended Kalman filter on ``[θt, θt', μ = ln m (, ν)(, ρ), b]``: a baseline.

Model
-----
Process: the tip dynamics of paper eq. (1) driven by the measured coupling torque, eq. (3),
corrected by the strain gauge's offset ``b`` and interpolated linearly between samples::

    m l² θt'' = (Γ − b) − ν θt' − m g l cos θt

integrated over each sample period by RK4 on :func:`flexarm_env.dynamics.tip_acceleration`. The
payload is carried as its logarithm ``μ = ln m``, so that ``m = e^μ > 0`` in every state and
``∂/∂μ = m ∂/∂m`` never vanishes; ``μ`` is projected onto ``[ln min_mass, ln max_mass]`` after
each update (the bounds keep the RK4 step stable). ``μ`` (and ``ν``) follow random walks; ``b``
is a constant. Measurement: the tip angle of eq. (4), ``y = θm − Γ/c = θt − b/c + e − n/c``, with
the encoder's error ``e`` (``σθ``) and the torque noise ``n`` (``σΓ``). The encoder error thus enters
the measurement only and the torque noise the process (through ``Γ``) and, ``c`` times smaller,
the measurement: the model's noises are the sensors' own.

Filter
------
Predict ``x⁻ = F(x)``, ``P⁻ = Φ P Φᵀ + Q`` with ``Φ = ∂F/∂x`` by central finite differences of
the RK4 step (``jacobian="fd"``) or by the exact tangent of the RK4 stages (``"analytic"``; the two
agree to about 1e-7, tested); ``Q = diag(0, q_ω² h + (σΓ h / (m l²))², (q_m / m)² h[, q_ν² h], 0)``.
Update with the innovation ``e = y − (θt⁻ − b⁻/c)``, its variance ``S = H P⁻ Hᵀ + R`` with
``R = σθ² span + (σΓ / c)²``, ``σΓ = max(torque_noise_std, σ̂Γ)`` (``σ̂Γ`` estimated from the data,
``span`` the samples the encoder's quantization error spans, :class:`estimators.noise.EncoderSpan`), the
gain ``K = P⁻ Hᵀ / S`` and the Joseph form ``P = (I − K H) P⁻ (I − K H)ᵀ + K R Kᵀ``. The
innovation, ``S``, the gain and ``Φ`` of the last sample stay visible as attributes.

``mass = e^μ`` and ``std = m sqrt(P_μμ)``, the standard error of ``m`` to first order.

Given the model
---------------
``EKFEstimator(model=presets.get("rig"))`` runs on the beam with mass (:mod:`estimators.beam_model`)::

    (m l² − kθ) θ'' + km θm'' = (Γ − b) − ν θ' − m g l cos θ,    θ = θm − (Γ − b)/c

with ``m`` the static payload ``M + Mb/2`` and the known ``kθ = (1/2 − α) Mb l²``,
``km = (1/3 − α) Mb l²`` (:class:`~estimators.beam_model.BeamTerms`). The motor's acceleration
``θm''`` is not measured; the state carries instead the inertia-weighted angle::

    ψ = ((m l² − kθ) θ + km θm) / J,    J = m l² − kθ + km = (m − Mb/6) l²

(the rigid arm's inertia at the static mass), whose acceleration is ``J ψ'' = (Γ − b) − ν θ' −
m g l cos θ``: the same form as without the beam, on ``ψ``. With ``κ = km / J``, ``θ = ψ − κ (Γ − b)/c``
and ``θ' = ψ' − κ Γ'/c`` (``Γ'`` the slope of ``Γ`` between samples), and the measurement is::

    y = θm − Γ/c = ψ − κ Γ/c − (1 − κ) b/c + e − (1 − κ) n/c

so ``H = [1, 0, m ∂κ/∂m (b − Γ)/c(, 0), −(1 − κ)/c]`` and ``R = σθ² span + ((1 − κ) σΓ / c)²``;
the process noise on ``ψ'`` is ``σΓ h / J``. ``θm`` is put through the gauge channel's low-pass and
delay first (:class:`~estimators.beam_model.ChannelAlignment`); the gauge's offset ``b`` is a random
walk of the model's drift and bias jumps (``q_b = (torque_drift² + rate · std²) h``, the same second
moments as the compound Poisson jumps); the sensor figures are the model's. The mass follows no
random walk: the model's payloads are constant between their changes, which the resets, the
detector and (for leaks) ``ρ`` below carry; the massless filter, which knows no payload process,
keeps a margin of :data:`MASSLESS_MASS_RANDOM_WALK` (``EKFTuning.mass_random_walk``). ``kθ``,
``km`` are taken at the mass prior, then at the last valid estimate at every reset. With
``Mb = 0`` and the same ``mass_random_walk`` it is the massless filter on ``ψ = θt``. The
derivative ``m ∂a/∂m`` of the tip's acceleration ``a = ψ''`` in the analytic Jacobian takes
``∂J/∂m = l²`` and ``∂κ/∂m = −κ l²/J`` into account.

A model whose payloads leak (the ``hard`` tier's pick-and-place) adds the payload's rate
``ρ = μ'`` to the state, before ``b``: ``μ ← μ + h ρ`` over each step (the dynamics of the step
take the mass at its start), ``ρ`` a random walk of the leaks' second moment
(:func:`estimators.payload_process.leak_rate_variance`; ``EKFTuning.mass_rate_random_walk``
sets it instead), reset to a known zero with the mass. A linear leak is then followed without
lag; a random walk of ``μ`` alone falls behind it by ``ρ / √(q_μ I)`` (``I`` the data's
information on ``μ`` per second), many standard errors at the leaks' rates.

Change detection
----------------
A payload change biases the innovations. The detector tests their exponentially weighted mean
``ē ← ē + α (e/√S − ē)``, ``α = 1 − exp(−h / innovation_window)``, divided by its standard
deviation for white unit innovations, ``sqrt(α / (2 − α))``. An alarm, ``reset()`` and
``event=True`` re-initialise the mass state and the tip's covariance (see :meth:`EKFEstimator._reset_window`).
Between a change and its alarm a filter whose offset follows a random walk (a model with drift
or bias jumps) has explained part of the change by ``b`` (at rest the two are one to the gauge),
so an alarm first takes ``b`` back to its value at the last sample whose statistic was within
``settled_statistic``, with the square of the change since added to ``P_bb``
(:meth:`EKFEstimator._restore_bias`).
``valid`` needs ``std / mass <= max_relative_std`` and that statistic within
``max_innovation_mean``: a filter whose innovations are biased is not consistent with the data.
The derivations and the checks are in ``docs/estimators.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from estimators.base import Estimator, Tuning
from estimators.beam_model import BeamTerms, ChannelAlignment
from estimators.detectors import ChangeDetector
from estimators.lack_of_fit import FitCheck
from estimators.noise import EncoderSpan, TorqueNoise
from estimators.payload_process import leak_rate_variance
from estimators.robust import GaugeScreen, OutlierGate
from flexarm_env import dynamics
from flexarm_env.params import LinkParams, SensorParams

JACOBIANS = ("fd", "analytic")

#: The massless filter's random walk of ``m`` (kg/√s): a margin for a slow change of a payload whose
#: process it does not know (``EKFTuning.mass_random_walk``).
MASSLESS_MASS_RANDOM_WALK = 0.002


def _tip_with_torque(
    _a: float, _b: float, theta_t: float, theta_t_dot: float, gamma: float, c: float, mass: float, link: LinkParams
) -> tuple[float, float, float, float]:
    """Kernel of :func:`flexarm_env.dynamics.rk4` for the tip driven by the coupling torque ``Γ`` (N·m)."""
    return 0.0, 0.0, theta_t_dot, dynamics.tip_acceleration(theta_t + gamma / c, theta_t, theta_t_dot, mass, link, math)


def _rigid_inertia(mass: float, link: LinkParams) -> float:
    """``J = (m − Mb/6) l²`` (kg·m²): the rigid arm's inertia at the static payload ``m`` (kg), module doc."""
    return (mass - link.beam_mass / 6.0) * link.length**2


def _beam_accel(
    psi: float, psi_dot: float, gamma: float, gamma_rate: float, mass: float, link: LinkParams, k_motor: float
) -> tuple[float, float, float, float, float]:
    """``(ψ'', θ, θ', J, κ)`` of the beam with mass (module doc).

    ``gamma`` is ``Γ − b`` (N·m), ``gamma_rate`` is ``Γ'`` (N·m/s), ``k_motor`` is ``km`` (kg·m²).
    """
    inertia = _rigid_inertia(mass, link)
    kappa = k_motor / inertia
    theta = psi - kappa * gamma / link.stiffness
    theta_dot = psi_dot - kappa * gamma_rate / link.stiffness
    accel = (gamma - link.damping * theta_dot - mass * link.gravity * link.length * math.cos(theta)) / inertia
    return accel, theta, theta_dot, inertia, kappa


def _psi_with_torque(
    _a: float,
    _b: float,
    psi: float,
    psi_dot: float,
    gamma: float,
    gamma_rate: float,
    mass: float,
    link: LinkParams,
    k_motor: float,
) -> tuple[float, float, float, float]:
    """Kernel of :func:`flexarm_env.dynamics.rk4` for ``[ψ, ψ']`` of the beam with mass (module doc)."""
    return 0.0, 0.0, psi_dot, _beam_accel(psi, psi_dot, gamma, gamma_rate, mass, link, k_motor)[0]


@dataclass(frozen=True)
class EKFTuning(Tuning):
    """The tuning of :class:`EKFEstimator` (the shared fields: :class:`~estimators.base.Tuning`).

    Attributes
    ----------
    mass_prior : float
        Initial mass estimate (kg), and the value a reset restores.
    mass_std : float
        Initial mass standard deviation (kg): ``P_μμ = (mass_std / mass_prior)²``; also restored
        by a reset.
    angle_std : float
        Initial standard deviation of ``θt`` (rad) around ``θm − Γ/c``.
    rate_std : float
        Initial standard deviation of ``θt'`` (rad/s) around 0.
    rate_noise : float
        Process noise on ``θt'`` (rad/s/√s): unmodelled torques, the interpolation of ``Γ``.
    mass_random_walk : float, optional
        Random walk of ``m`` (kg/√s): how fast a slow change is followed (a sudden one is the
        detector's). None (the default): :data:`MASSLESS_MASS_RANDOM_WALK` for the massless
        filter, which knows no payload process; 0 given a model, whose payloads do not diffuse
        (they change at grasps and releases, which reset the mass, by blind swaps, the detector's,
        and by leaks, which the rate state carries).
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
    max_mass_std : float, optional
        If given, ``valid`` also needs ``std`` below this (kg).
    min_mass, max_mass : float
        Bounds of the mass state (kg), applied by projection.
    innovation_window : float
        Time constant (s) of the innovations' exponentially weighted mean seen by the detector.
    max_innovation_mean : float
        ``valid`` also needs the detector's statistic (the normalised mean innovation) within
        this (dimensionless): a filter whose innovations are biased is not consistent with the data.
    settled_statistic : float
        The detector's statistic within which the offset state counts as settled (dimensionless):
        an alarm takes ``b`` back to its last settled value, with the change since as its added
        variance, where ``b`` follows a random walk (a model with drift or bias jumps;
        :meth:`EKFEstimator._restore_bias`).
    mass_rate_random_walk : float, optional
        Random walk of the payload's rate ``ρ = (ln m)'`` (1/s/√s); > 0 adds ``ρ`` to the state
        (module doc). None (the default): the model's leaks
        (:func:`estimators.payload_process.leak_rate_variance`), none without a model.
    """

    mass_prior: float = 2.0
    mass_std: float = 1.0
    angle_std: float = 1e-3
    rate_std: float = 0.05
    rate_noise: float = 0.001
    mass_random_walk: float | None = None
    estimate_damping: bool = False
    damping_std: float = 0.2
    damping_random_walk: float = 0.01
    jacobian: str = "fd"
    fd_step: float = 1e-4
    max_mass_std: float | None = None
    min_mass: float = 0.05
    max_mass: float = 1000.0
    innovation_window: float = 0.02
    max_innovation_mean: float = 12.0
    settled_statistic: float = 3.0
    mass_rate_random_walk: float | None = None

    POSITIVE = (
        *Tuning.POSITIVE,
        "mass_prior",
        "mass_std",
        "angle_std",
        "rate_std",
        "damping_std",
        "fd_step",
        "max_mass_std",
        "min_mass",
        "max_mass",
        "innovation_window",
        "max_innovation_mean",
        "settled_statistic",
    )
    NONNEGATIVE = (
        *Tuning.NONNEGATIVE,
        "rate_noise",
        "mass_random_walk",
        "damping_random_walk",
        "mass_rate_random_walk",
    )
    OPTIONAL = ("max_mass_std", "mass_random_walk", "mass_rate_random_walk")
    FLAGS = ("estimate_damping",)
    OTHER = ("jacobian",)

    def __post_init__(self) -> None:
        if self.jacobian not in JACOBIANS:
            raise ValueError(f"EKFTuning.jacobian must be one of {JACOBIANS}, got {self.jacobian!r}")
        super().__post_init__()
        if not self.max_mass > self.min_mass:
            raise ValueError(f"EKFTuning.max_mass must exceed min_mass, got {self.max_mass!r} <= {self.min_mass!r}")
        if not self.min_mass <= self.mass_prior <= self.max_mass:
            raise ValueError(f"EKFTuning.mass_prior must lie in [min_mass, max_mass], got {self.mass_prior!r}")


class EKFEstimator(Estimator):
    """EKF on ``[θt, θt', ln m, b]`` (``ν`` after ``ln m`` with ``estimate_damping``, then ``ρ = (ln m)'``
    for a model whose payloads leak).

    Parameters
    ----------
    link : LinkParams, optional
        ``l``, ``c``, ``g`` and the known (or initial) ``ν`` (default Table 1). The paper's massless
        model; a ``beam_mass`` adds its model error to ``std`` (:mod:`estimators.base`).
    model : EnvConfig, optional
        The model-aware filter (module doc): the tier's own ``link`` (with ``beam_mass``) and
        ``sensors``: the state is ``[ψ, ψ', ln m(, ν), b]`` of the beam with mass, the encoder is put
        on the gauge's time base, the offset ``b`` follows the model's drift and bias jumps, and the
        sensor figures (torque noise, tare bias, encoder resolution, full scale) are the model's.
        Not with ``link``. Without it the filter is the paper's, with the paper tier's sensors.
    sensors : SensorParams, optional
        The gauge and encoder the estimator assumes (:func:`estimators.base.sensor_figures`);
        default ``SensorParams()``, the paper tier's; not with ``model``, which brings its own.
        In the filter, ``torque_noise_std`` is the least ``σΓ`` (it enters the process and the
        measurement) and ``torque_bias_std`` the prior of the tare-bias state.
    tuning : EKFTuning
        The priors, the process noise, the Jacobian, the bounds and the validity rule
        (:class:`EKFTuning`).
    detector : ChangeDetector or None
        Threshold-and-confirm test on the normalised mean innovation (dimensionless); None
        disables it.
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

    name = "ekf"
    tuning_type = EKFTuning
    tuning: EKFTuning

    def __init__(
        self,
        link: LinkParams | None = None,
        *,
        model: Any = None,
        sensors: SensorParams | None = None,
        tuning: EKFTuning = EKFTuning(),  # noqa: B008
        detector: ChangeDetector | None = ChangeDetector(threshold=12.0, confirm=3, min_window=0.2),  # noqa: B008
        outlier_gate: OutlierGate | None = OutlierGate(),  # noqa: B008
        gauge_screen: GaugeScreen | None = GaugeScreen(),  # noqa: B008
        fit_check: FitCheck | None = None,
    ) -> None:
        super().__init__()
        self._configure(link, model, sensors, tuning, detector, outlier_gate, gauge_screen, fit_check)
        if not self.torque_noise_std > 0.0:  # the least σΓ of the process and the measurement
            raise ValueError(f"sensors.torque_noise_std must be > 0 for the EKF, got {self.torque_noise_std!r}")
        tn = tuning
        #: growth of the variance of the payload's rate ``ρ = (ln m)'`` (1/s³): the tuning's, else the
        #: model's leaks (:func:`estimators.payload_process.leak_rate_variance`; 0 without a model)
        self.leak_rate_variance = (
            tn.mass_rate_random_walk**2
            if tn.mass_rate_random_walk is not None
            else (leak_rate_variance(model) if self.model_aware else 0.0)
        )
        #: the mass's random walk (kg/√s): the tuning's, else none given a model (EKFTuning.mass_random_walk)
        self.mass_random_walk = (
            tn.mass_random_walk
            if tn.mass_random_walk is not None
            else (0.0 if self.model_aware else MASSLESS_MASS_RANDOM_WALK)
        )
        self.n = 4 + int(tn.estimate_damping) + int(self.leak_rate_variance > 0.0)
        self.i_bias = self.n - 1
        #: index of ``ρ`` in the state, None without it
        self.i_rate = self.n - 2 if self.leak_rate_variance > 0.0 else None
        # the beam with mass: the static payload is at least Mb/2 (J > 0 above Mb/6)
        floor = max(tn.min_mass, 0.5 * self.link.beam_mass) if self.model_aware else tn.min_mass
        if self.model_aware and not floor <= tn.mass_prior:
            raise ValueError(
                f"EKFTuning.mass_prior must be at least beam_mass/2 = {floor!r} given a model, got {tn.mass_prior!r}"
            )
        self._mu_bounds = (math.log(floor), math.log(tn.max_mass))
        #: growth of the offset state's variance (N·m²/s): the model's drift and bias jumps (0 without a model)
        self.bias_variance_rate = (
            self.sensors.torque_drift**2 + self.bias_jump_variance_rate if self.model_aware else 0.0
        )
        stds = [tn.angle_std, tn.rate_std, tn.mass_std / tn.mass_prior]
        stds += [tn.damping_std] if tn.estimate_damping else []
        stds += [0.0] if self.i_rate is not None else []  # the rate starts known: zero
        stds += [self.torque_bias_std]
        self._p0 = np.diag(np.square(stds))
        # finite-difference steps, scaled by each state's initial standard deviation (1 mN·m for a
        # fixed bias, 1e-3/s for the rate)
        steps = stds[:-1] + [self.torque_bias_std or 1e-3]
        if self.i_rate is not None:
            steps[self.i_rate] = 1e-3
        self._fd = tn.fd_step * np.array(steps)
        self._restart()

    # ------------------------------------------------------------------ state
    def _restart(self) -> None:
        tn = self.tuning
        x = [0.0, 0.0, math.log(tn.mass_prior)] + ([self.link.damping] if tn.estimate_damping else [])
        x += [0.0] * (self.n - len(x))  # the rate (if any) and the offset
        self.x = np.array(x)
        self.P = self._p0.copy()
        self.F = np.eye(self.n)
        self.innovation = math.nan
        self.innovation_var = math.nan
        self.gain = np.zeros(self.n)
        self.mean_innovation = 0.0  # ē, the detector's input before normalisation
        self.statistic = 0.0  # ē normalised: what the detector tests
        self.count = 0  # detector: consecutive exceedances
        self.was_identified = False  # the previous sample's estimate was identified (std small enough)
        self.noise = TorqueNoise()
        self.encoder = EncoderSpan(self.encoder_resolution, tn.quantization_correlation, tn.max_quantization_span)
        self._since_reset = math.nan  # time of the last (re)initialisation of the mass state (s); NaN: none yet
        self._reinit_tip = False  # take the tip angle from the next sample
        self._prev: tuple[float, float] | None = None  # (t, Γ) of the previous sample
        #: the offset state at the last sample whose detector statistic was settled (N·m; NaN: none yet)
        self._settled_bias = math.nan
        #: the encoder's angle through the gauge channel's filter and delay (model-aware only)
        self.alignment = ChannelAlignment(self.sensors) if self.model_aware else None
        #: the beam's known terms of the filter's model (estimators.beam_model.BeamTerms; model-aware only)
        self.beam_terms = BeamTerms.of(self.link, tn.mass_prior) if self.model_aware else None

    def _restore_bias(self) -> None:
        """At an alarm: the offset state back to its last settled value, the change since as its variance.

        Between a payload change and its alarm the filter explains the change's torque partly by
        the gauge's offset ``b``; at rest the two are the same to the gauge. ``b`` is taken back to
        its value at the last sample whose detector statistic was within ``settled_statistic``, and
        ``P_bb`` grows by the square of the change since: the offset is then as uncertain as the
        filter's own drift during the detection delay, and the mass is re-identified with it.

        Only for an offset that follows a random walk (``bias_variance_rate > 0``, a model with
        drift or bias jumps): it keeps a gain and is pulled along. A constant offset's gain decays
        as it is identified; restored, the massless filter did worse on the measured cases (``hard``
        coverage 0.935 → 0.926; a rig 30 % stiffer than its link, valid and wrong 0.26 → 0.78 s).
        """
        ib = self.i_bias
        if not (self.bias_variance_rate > 0.0 and math.isfinite(self._settled_bias)):
            return
        shift = float(self.x[ib]) - self._settled_bias
        self.x[ib] = self._settled_bias
        self.P[ib, ib] += shift * shift

    def _reset_window(self, t0: float) -> None:
        """Re-initialise the mass (and damping) state and the tip's covariance; keep ``b``.

        A payload change also changes the tip rate (the angular momentum is conserved), so the
        tip angle and rate get their initial covariance back, uncorrelated, and the tip angle is
        taken from the next sample's eq. (4) (:meth:`_step`). Model-aware, the beam's terms are
        taken again at the last valid estimate (the mass prior before one).
        """
        if self.beam_terms is not None:
            last = self._last.mass  # the last valid value, also while not valid (NaN before one)
            self.beam_terms = BeamTerms.of(self.link, last if math.isfinite(last) else self.tuning.mass_prior)
        self.x[2] = math.log(self.tuning.mass_prior)
        if self.i_rate is not None:  # a new payload: its rate is known zero until the data say more
            self.x[self.i_rate] = 0.0
        if self.tuning.estimate_damping:
            self.x[3] = self.link.damping
        P = self.P.copy()
        for i in range(self.i_bias):
            P[i, :] = 0.0
            P[:, i] = 0.0
            P[i, i] = self._p0[i, i]
        P[1, 1] += float(self.x[1]) ** 2  # the swap scales θt' by m_old / m_new: unknown, as large as θt'
        self.P = P
        self.mean_innovation = 0.0
        self.count = 0
        self.was_identified = False
        self._since_reset = t0
        self._reinit_tip = True

    @property
    def mass(self) -> float:
        """The mass state ``e^μ`` (kg)."""
        return math.exp(float(self.x[2]))

    # ------------------------------------------------------------------ model
    def _link(self, x: np.ndarray) -> LinkParams:
        if not self.tuning.estimate_damping:
            return self.link
        return replace(self.link, damping=max(float(x[3]), 0.0))

    def _mass_of(self, x: np.ndarray) -> float:
        lo, hi = self._mu_bounds
        return math.exp(min(max(float(x[2]), lo), hi))

    def transition(self, x: np.ndarray, t: float, h: float, torque0: float, torque1: float) -> np.ndarray:
        """The process model: ``x`` advanced by ``h`` (s) with ``Γ`` linear from ``torque0`` to ``torque1`` (N·m)."""
        c = self.link.stiffness
        b = float(x[self.i_bias])
        g0, g1 = torque0 - b, torque1 - b
        state = (0.0, 0.0, float(x[0]), float(x[1]))
        if self.beam_terms is not None:  # ψ of the beam with mass (module doc)
            args: tuple[Any, ...] = ((g1 - g0) / h, self._mass_of(x), self._link(x), self.beam_terms.k_motor)
            out = dynamics.rk4(_psi_with_torque, state, h, g0, 0.5 * (g0 + g1), g1, args)
        else:  # the tip of eq. (1) with the coupling torque prescribed: θm = θt + Γ/c in the shared kernel
            args = (c, self._mass_of(x), self._link(x))
            out = dynamics.rk4(_tip_with_torque, state, h, g0, 0.5 * (g0 + g1), g1, args)
        y = x.copy()
        y[0], y[1] = out[2], out[3]
        if self.i_rate is not None:  # ln m follows its rate (the mass held over the step's dynamics)
            y[2] += h * float(x[self.i_rate])
        return y

    def jacobian_fd(self, x: np.ndarray, t: float, h: float, torque0: float, torque1: float) -> np.ndarray:
        """``∂F/∂x`` by central finite differences of :meth:`transition`."""
        J = np.empty((self.n, self.n))
        for i in range(self.n):
            d = np.zeros(self.n)
            d[i] = self._fd[i]
            up = self.transition(x + d, t, h, torque0, torque1)
            down = self.transition(x - d, t, h, torque0, torque1)
            J[:, i] = (up - down) / (2.0 * self._fd[i])
        return J

    def _rates(
        self, x: np.ndarray, gamma: float, link: LinkParams, gamma_rate: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """``f(x)`` and ``∂f/∂x`` of the continuous tip dynamics at one RK4 stage (``Γ`` without bias).

        Model-aware, of ``ψ`` on the beam with mass (module doc); ``gamma_rate`` is ``Γ'`` (N·m/s).
        """
        mass = self._mass_of(x)
        terms = self.beam_terms
        if terms is None:
            inertia, kappa = mass * link.length**2, 0.0
            theta, theta_dot = float(x[0]), float(x[1])
            accel = dynamics.tip_acceleration(x[0] + gamma / link.stiffness, x[0], x[1], mass, link, math)
        else:
            accel, theta, theta_dot, inertia, kappa = _beam_accel(
                float(x[0]), float(x[1]), gamma, gamma_rate, mass, link, terms.k_motor
            )
        weight = mass * link.gravity * link.length * math.sin(theta)  # −∂(m g l cos θ)/∂θ
        # m ∂/∂m: J grows by l², κ = km/J shrinks by κ l²/J, which moves θ and θ'
        dkappa = -kappa * link.length**2 / inertia
        dtheta, dtheta_dot = -dkappa * gamma / link.stiffness, -dkappa * gamma_rate / link.stiffness
        dnum = -link.damping * dtheta_dot - link.gravity * link.length * math.cos(theta) + weight * dtheta
        f = np.zeros(self.n)
        f[0], f[1] = x[1], accel
        A = np.zeros((self.n, self.n))
        A[0, 1] = 1.0
        A[1, 0] = weight / inertia  # ∂ψ''/∂ψ
        A[1, 1] = -link.damping / inertia
        A[1, 2] = mass * (dnum - accel * link.length**2) / inertia  # m ∂ψ''/∂m
        if self.tuning.estimate_damping and x[3] > 0:
            A[1, 3] = -theta_dot / inertia
        A[1, self.i_bias] = (-1.0 + weight * kappa / link.stiffness) / inertia
        return f, A

    def jacobian_analytic(self, x: np.ndarray, t: float, h: float, torque0: float, torque1: float) -> np.ndarray:
        """``∂F/∂x``: the exact tangent of the RK4 step, stage by stage."""
        link = self._link(x)
        b = float(x[self.i_bias])
        g0, g1 = torque0 - b, torque1 - b
        gm = 0.5 * (g0 + g1)
        rate = (g1 - g0) / h
        eye = np.eye(self.n)
        f1, A1 = self._rates(x, g0, link, rate)
        J1 = A1
        x2 = x + 0.5 * h * f1
        f2, A2 = self._rates(x2, gm, link, rate)
        J2 = A2 @ (eye + 0.5 * h * J1)
        x3 = x + 0.5 * h * f2
        f3, A3 = self._rates(x3, gm, link, rate)
        J3 = A3 @ (eye + 0.5 * h * J2)
        x4 = x + h * f3
        _, A4 = self._rates(x4, g1, link, rate)
        J4 = A4 @ (eye + h * J3)
        out = eye + h / 6.0 * (J1 + 2.0 * J2 + 2.0 * J3 + J4)
        if self.i_rate is not None:
            out[2, self.i_rate] = h
        return out

    # ------------------------------------------------------------------ one sample
    def _step(self, t: float, theta_m: float, torque: float) -> tuple[float, float, bool, bool, float]:
        c = self.link.stiffness
        ib = self.i_bias
        tn = self.tuning
        self.noise.update(t, torque)
        encoder = theta_m
        if self.alignment is not None:  # the encoder on the gauge's time base (estimators.beam_model)
            theta_m = self.alignment.update(theta_m)
        y = theta_m - torque / c  # eq. (4)
        if self._prev is None:
            self.x[0] = y - self._measurement(self.x, torque)[0]
            self.x[1] = 0.0
            self._prev = (t, torque)
            self.encoder.update(encoder)
            self._since_reset = t
            return self.mass, self._damping(), False, False, math.nan
        t0, g0 = self._prev
        h = t - t0
        jac = self.jacobian_fd if tn.jacobian == "fd" else self.jacobian_analytic
        F = jac(self.x, t0, h, g0, torque)
        x = self.transition(self.x, t0, h, g0, torque)
        sigma2 = max(self.torque_noise_std**2, self.noise.variance)
        m_prior = self._mass_of(self.x)
        q = np.zeros(self.n)
        q[1] = tn.rate_noise**2 * h + (math.sqrt(sigma2) / self._inertia(m_prior) * h) ** 2
        q[2] = (self.mass_random_walk / m_prior) ** 2 * h
        if tn.estimate_damping:
            q[3] = tn.damping_random_walk**2 * h
        if self.i_rate is not None:
            q[self.i_rate] = self.leak_rate_variance * h
        q[ib] = self.bias_variance_rate * h
        P = F @ self.P @ F.T + np.diag(q)
        if self._reinit_tip:  # after a reset: the tip angle from eq. (4), as at the first sample
            x[0] = y - self._measurement(x, torque)[0]
            P[0, :] = 0.0
            P[:, 0] = 0.0
            P[0, 0] = self._p0[0, 0]
            self._reinit_tip = False
        offset, H, share = self._measurement(x, torque)
        # the quantization error is correlated over a fraction of the time per count: as white
        # noise, its variance counts the samples it spans (its long-run variance), up to a cap
        R = self.angle_noise_std**2 * self.encoder.update(encoder) + share**2 * sigma2 / (c * c)
        e = y - (x[0] + offset)
        PH = P @ H
        S = float(H @ PH + R)
        K = PH / S
        x = x + K * e
        x[2] = min(max(x[2], self._mu_bounds[0]), self._mu_bounds[1])  # projection onto the mass bounds
        I_KH = np.eye(self.n) - np.outer(K, H)
        P = I_KH @ P @ I_KH.T + R * np.outer(K, K)
        self.x, self.P, self.F = x, 0.5 * (P + P.T), F
        self.innovation, self.innovation_var, self.gain = float(e), S, K
        self._prev = (t, torque)
        alarm = self._detect(t, h, float(e) / math.sqrt(S))
        if alarm:
            self._raise_alarm(t)
            self._restore_bias()
            self._reset_window(t)
        elif abs(self.statistic) <= tn.settled_statistic:
            self._settled_bias = float(self.x[ib])
        mass = self.mass
        std = mass * math.sqrt(max(self.P[2, 2], 0.0))
        identified = (
            not alarm and std <= tn.max_relative_std * mass and (tn.max_mass_std is None or std <= tn.max_mass_std)
        )
        self.was_identified = identified  # the detector tests an identified estimate, consistent or not
        valid = identified and abs(self.statistic) <= tn.max_innovation_mean  # consistent with the data
        return mass, self._damping(), valid, alarm, std

    def _inertia(self, mass: float) -> float:
        """The inertia that ``Γ`` accelerates (kg·m²): ``m l²``, model-aware ``(m − Mb/6) l²`` (module doc)."""
        return _rigid_inertia(mass, self.link) if self.beam_terms is not None else mass * self.link.length**2

    def _measurement(self, x: np.ndarray, torque: float) -> tuple[float, np.ndarray, float]:
        """The measurement's model: ``θm − Γ/c`` predicted as ``x[0] + offset``; ``(offset, H, 1 − κ)``.

        ``offset`` (rad): massless ``−b/c``, ``H = [1, 0, 0(, 0), −1/c]``; model-aware
        ``−b/c + κ (b − Γ)/c`` (module doc). ``1 − κ`` is the torque noise's share in the measurement.
        """
        c = self.link.stiffness
        ib = self.i_bias
        b = float(x[ib])
        H = np.zeros(self.n)
        H[0] = 1.0
        terms = self.beam_terms
        if terms is None:
            H[ib] = -1.0 / c
            return -b / c, H, 1.0
        mass = self._mass_of(x)
        inertia = self._inertia(mass)
        kappa = terms.k_motor / inertia
        H[2] = -mass * kappa * self.link.length**2 / inertia * (b - torque) / c  # m ∂κ/∂m (b − Γ)/c
        H[ib] = -(1.0 - kappa) / c
        return -b / c + kappa * (b - torque) / c, H, 1.0 - kappa

    def _detect(self, t: float, h: float, z: float) -> bool:
        """Feed the normalised innovation ``z`` to the detector; True on an alarm.

        The test is active while the previous estimate was identified and at least the detector's
        ``min_window`` after the last reset (:meth:`~estimators.base.Estimator._count_exceedance`).
        """
        alpha = 1.0 - math.exp(-h / self.tuning.innovation_window)
        self.mean_innovation += alpha * (z - self.mean_innovation)
        self.statistic = self.mean_innovation / math.sqrt(alpha / (2.0 - alpha))
        self.count, alarm = self._count_exceedance(
            self.count, self.was_identified, t - self._since_reset, self._exceeds
        )
        return alarm

    def _exceeds(self) -> bool:
        """The detector's test: the normalised mean innovation beyond the threshold."""
        return self.detector is not None and abs(self.statistic) > self.detector.threshold

    def _damping(self) -> float:
        return float(self.x[3]) if self.tuning.estimate_damping else self.link.damping
