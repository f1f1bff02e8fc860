"""LQG designs on the tier's design model: the regulator, the Kalman filter, the robust design and the runtime filter.

Design at a payload, on the design model ``z⁺ = A z + B δ``, ``y = C z`` with ``y`` the measured
outputs ``[encoder, encoder_rate, gauge]``:

- regulator: ``δ = −K ẑ`` from ``control.dlqr(A, B, Q, R)``, ``Q`` weighting the tip angle and the
  tip rate (the performance outputs; the tip is not measured), ``R`` the offset;
- Kalman filter: the stationary filter of ``control.dlqe(A, G, C, QN, RN)``, process noise entering
  with the offset (``G = B``, a disturbance of the drive's command) plus a small white term on every
  state, and sensor noise ``RN`` from :class:`~flexarm_env.params.SensorParams` (the gauge's white
  noise, the encoder's quantization, the rate filter's differenced quantization). Run in its
  filtered form (:class:`LQGFilter`): ``ẑ[k|k] = ẑ[k|k−1] + M (ỹ[k] − C ẑ[k|k−1])``,
  ``ẑ[k+1|k] = A ẑ[k|k] + B δ̃[k]``, whose predictor gain ``A M`` is ``dlqe``'s ``L`` (tested).

The model is of deviations about rest; a controller runs it about the reference, with the
measurements taken relative to what the tier's model gives for a tip resting on the reference
(:func:`rest_relation`). :func:`robust_design` is one design that meets the margins and the damping
floor over a whole payload range, for a controller that does not know the payload. Its users:
:mod:`controllers.lqg` (the ``oracle_lqg`` controller) and :mod:`controllers.two_loop` (``adaptive``'s
robust fallback).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import control
import numpy as np
from numpy.typing import NDArray

from controllers.design import DESIGN_TARGETS, LoopCheck, LoopRequirements, loop_check
from controllers.design_model import DesignKey, DesignModel, design_config, design_key, design_model
from flexarm_env.config import EnvConfig
from flexarm_env.linearization import OUTPUTS
from flexarm_env.params import check_fields, check_mass

Array = NDArray[np.float64]

#: The outputs the filter measures, as :data:`flexarm_env.linearization.OUTPUTS` names them.
MEASURED = ("encoder", "encoder_rate", "gauge")


@dataclass(frozen=True)
class LQGParams:
    """Weights and noise levels of the LQG design.

    Parameters
    ----------
    q_tip : float
        Weight on the tip angle's deviation from the reference (1/rad²), > 0.
    q_tip_rate : float
        Weight on the tip rate's deviation (s²/rad²), >= 0.
    r_offset : float
        Weight on the command offset beyond the feed-forward (1/rad²), > 0.
    input_noise : float
        Standard deviation of the process noise entering with the offset, per control period (rad).
    state_noise : float
        Standard deviation of the small white process noise on every state (state units), > 0: it
        keeps every mode of the filter observable-weighted.
    bias_rate : float
        How fast the gauge's bias wanders (N·m/√s), > 0: the filter's bias state is a random walk
        of step ``bias_rate √dt``. A bias is what the gauge reads beyond the model at rest.
    encoder_bias_rate : float
        The same for the encoder (rad/√s), > 0: its quantization and the gear's backlash leave a
        static offset the linear model does not hold. With both biases the compensator has no gain
        at rest: the tip's static position is the feed-forward's, and the loop damps and tracks.
    rest_encoder_bias_rate : float
        The encoder's bias rate (rad/√s), > 0, that :class:`~controllers.lqg.LQGController` designs with while the
        reference is at rest: at rest the quantization error is a constant, which the filter then
        takes as the bias it is within a fraction of a second instead of as a tip offset; in
        motion it is not, and the slower ``encoder_bias_rate`` keeps the filter tracking.
    payload_step : float
        Resolution (kg) of the payloads :class:`~controllers.lqg.LQGController` designs at.
    pose_step : float
        Resolution (rad) of the poses :class:`~controllers.lqg.LQGController` designs at (the reference's, rounded):
        gravity's stiffness and the static relation between the gauge and the tip depend on it.
    theta : float
        Pose (rad) of :func:`lqg_design`'s model.
    """

    q_tip: float = 1.0e6
    q_tip_rate: float = 1.0e2
    r_offset: float = 1.0e5
    input_noise: float = 1.0e-4
    state_noise: float = 1.0e-7
    bias_rate: float = 0.01
    encoder_bias_rate: float = 3.0e-6
    rest_encoder_bias_rate: float = 1.0e-4
    payload_step: float = 0.01
    pose_step: float = math.radians(5.0)
    theta: float = 0.0

    def __post_init__(self) -> None:
        positive = ("q_tip", "r_offset", "state_noise", "bias_rate", "encoder_bias_rate", "rest_encoder_bias_rate")
        check_fields(self, positive=(*positive, "payload_step", "pose_step"), nonnegative=("q_tip_rate", "input_noise"))


@dataclass(frozen=True)
class LQGDesign:
    """The LQG design at one payload.

    Attributes
    ----------
    model : DesignModel
        The plant it is designed on.
    k : ndarray, shape (n + 2,)
        Regulator gain (rad per unit state) on the filter's state: ``δ = −k · ẑ``; ``control.dlqr``'s
        on the model's ``n`` states, 0 on the biases.
    m : ndarray, shape (n + 2, 3)
        Filter (measurement-update) gain on :data:`MEASURED`.
    l : ndarray, shape (n + 2, 3)
        Predictor gain ``A m``, as ``control.dlqe`` returns it.
    a, b, c : ndarray, shapes (n + 2, n + 2), (n + 2,), (3, n + 2)
        The filter's model (:func:`augmented`): the design model with the biases of :data:`BIASED`.
    regulator_poles, estimator_poles : ndarray
        Eigenvalues of ``A − B k`` (the model's) and of ``A − l c`` (the filter's), per control period.
    gauge_rest : float
        Gauge reading at rest horizontal (N·m) at this payload: ``Γ_ref = gauge_rest · cos θref``.
    compliance : float
        Encoder angle above the tip per N·m of base torque at rest (rad/(N·m)).
    """

    model: DesignModel
    k: Array = field(repr=False)
    m: Array = field(repr=False)
    l: Array = field(repr=False)  # noqa: E741 - python-control's name
    a: Array = field(repr=False)
    b: Array = field(repr=False)
    c: Array = field(repr=False)
    regulator_poles: Array = field(repr=False)
    estimator_poles: Array = field(repr=False)
    gauge_rest: float = 0.0
    compliance: float = 0.0

    def controller(self) -> control.StateSpace:
        """The LQG compensator as a discrete system from :data:`MEASURED` to the offset ``δ`` (rad)."""
        a, b = self.a, self.b[:, None]
        eye = np.eye(len(a))
        abk = a - b @ self.k[None, :]
        ac = abk @ (eye - self.m @ self.c)
        bc = abk @ self.m
        cc = -self.k[None, :] @ (eye - self.m @ self.c)
        dc = -self.k[None, :] @ self.m
        return control.ss(ac, bc, cc, dc, self.model.dt, inputs=list(MEASURED), outputs=["offset"])

    def closed_loop_poles(self, model: DesignModel | None = None) -> Array:
        """Poles of ``model`` (default: the one designed on) closed by :meth:`controller` (discrete)."""
        lin = (model or self.model).linear
        comp = self.controller()
        ac, bc, cc, dc = (np.asarray(x, dtype=float) for x in (comp.A, comp.B, comp.C, comp.D))
        cp = lin.c[[OUTPUTS.index(name) for name in MEASURED]]
        top = np.concatenate([lin.a + lin.b @ dc @ cp, lin.b @ cc], axis=1)
        bottom = np.concatenate([bc @ cp, ac], axis=1)
        return np.linalg.eigvals(np.concatenate([top, bottom]))

    def check(self, points: int = 2000) -> LoopCheck:
        """:meth:`check_on` the model designed on."""
        return self.check_on(self.model, points)

    def check_on(self, model: DesignModel, points: int = 2000) -> LoopCheck:
        """Margins at every crossover and the first mode's damping, the loop broken at the offset,
        of this compensator closed on ``model`` (any payload's, of the same configuration).

        As :class:`controllers.design.LoopChecker` gives them for the rate loops: ``L = −C_lqg P``
        on a log grid of ``points`` frequencies from ``ω1/100`` to just below Nyquist, and the
        damping of the closed-loop pole nearest the open loop's first mode.
        """
        first = model.first_mode()[0]
        omega = np.geomspace(first / 100.0, 0.999 * math.pi / model.dt, points)
        plant = np.stack([model.frequency_response(name, omega) for name in MEASURED], axis=1)
        comp = self.controller()
        ac, bc, cc, dc = (np.asarray(x, dtype=float) for x in (comp.A, comp.B, comp.C, comp.D))
        z = np.exp(1j * omega * model.dt)
        x = np.linalg.solve(z[:, None, None] * np.eye(len(ac)) - ac, np.broadcast_to(bc, (points,) + bc.shape))
        gain = (cc @ x)[:, 0, :] + dc[0]
        values = -np.sum(gain * plant, axis=1)
        return loop_check(values, self.closed_loop_poles(model), first, model.dt)

    def loop_transfer(self) -> control.StateSpace:
        """``L = −C_lqg P``: the loop broken at the offset (negative-feedback convention), SISO."""
        rows = [OUTPUTS.index(name) for name in MEASURED]
        plant = self.model.system[rows, 0]
        return -control.series(plant, self.controller())


def sensor_noise(config: EnvConfig) -> Array:
    """Covariance ``RN`` (3×3, diagonal) of :data:`MEASURED`'s noise on ``config``'s sensors.

    The encoder's quantization step ``q = 2π / counts`` gives ``q²/12`` (rad²) on the angle and, through
    the rate filter's backward difference, ``2 (q²/12) / dt²`` times the filter's white-noise gain
    ``α / (2 − α)`` on the rate ((rad/s)²); the gauge its white noise ``torque_noise_std²`` (N·m²),
    with the ADC's quantization added, and at least ``(1e-3 N·m)²``.
    """
    s = config.sensors
    q = 2.0 * math.pi / s.encoder_counts
    angle = q * q / 12.0
    alpha = s.dt / (s.rate_filter_tau + s.dt)
    rate = 2.0 * angle / s.dt**2 * alpha / (2.0 - alpha)
    adc = (2.0 * s.torque_full_scale / 2**s.adc_bits) ** 2 / 12.0 if s.quantize else 0.0
    gauge = max(s.torque_noise_std**2 + adc, 1e-6)
    return np.diag([angle, rate, gauge])


#: The measured outputs whose static offsets the filter estimates, as the last states of its model.
BIASED = ("encoder", "gauge")


def augmented(a: Array, b: Array, c: Array) -> tuple[Array, Array, Array]:
    """The filter's model: ``(A, B, C)`` of :data:`MEASURED` with a bias of each output of
    :data:`BIASED` appended as a constant state (a random walk through its process noise)."""
    n, extra = len(a), len(BIASED)
    a_f = np.eye(n + extra)
    a_f[:n, :n] = a
    b_f = np.concatenate([b, np.zeros((extra, 1))])
    c_f = np.concatenate([c, np.zeros((len(c), extra))], axis=1)
    for j, name in enumerate(BIASED):
        c_f[MEASURED.index(name), n + j] = 1.0
    return a_f, b_f, c_f


def bias_noise(config: EnvConfig, params: LQGParams) -> Array:
    """Standard deviations of the biases' steps per control period, in :data:`BIASED`'s order: the
    encoder's ``params.encoder_bias_rate`` (rad/√s) and the gauge's ``params.bias_rate`` (N·m/√s),
    times ``√dt``."""
    return np.array([params.encoder_bias_rate, params.bias_rate]) * math.sqrt(config.dt)


def lqg_design(config: EnvConfig, payload: float, params: LQGParams | None = None) -> LQGDesign:
    """The LQG design on ``config``'s design model at ``payload`` (kg).

    Parameters
    ----------
    config : EnvConfig
        The tier (servo drive, ``motor_position``), at the env's ``frame_skip``.
    payload : float
        Payload (kg), ``info["payload"]``'s convention.
    params : LQGParams, optional

    Returns
    -------
    LQGDesign
    """
    params = params or LQGParams()
    model = design_model(config, payload, params.theta)
    lin = model.linear
    a, b = lin.a, lin.b
    n = len(a)
    tip, tip_rate = lin.states.index("theta_t"), lin.states.index("theta_t_dot")
    q = np.zeros((n, n))
    q[tip, tip], q[tip_rate, tip_rate] = params.q_tip, params.q_tip_rate
    k, _, regulator_poles = control.dlqr(a, b, q, np.array([[params.r_offset]]))
    # The filter's model: the plant and the gauge's bias, a random walk added to the gauge reading.
    a_f, b_f, c_f = augmented(lin.a, lin.b, lin.c[[OUTPUTS.index(name) for name in MEASURED]])
    extra = len(BIASED)
    g = np.concatenate([b_f, np.eye(n + extra)], axis=1)
    qn = np.diag(
        np.concatenate([[params.input_noise**2], [params.state_noise**2] * n, bias_noise(config, params) ** 2])
    )
    rn = sensor_noise(config)
    l_pred, p, estimator_poles = control.dlqe(a_f, g, c_f, qn, rn)
    m = p @ c_f.T @ np.linalg.inv(c_f @ p @ c_f.T + rn)  # the filter's gain; A m is dlqe's predictor gain
    # The static relations at rest, horizontal, where gravity loads the beam most.
    flat = lin if params.theta == 0.0 else design_model(config, payload, 0.0).linear
    rest = flat.operating_point
    base = flat.states.index("theta_b") if "theta_b" in flat.states else flat.states.index("theta_m")
    compliance = (rest[base] - rest[tip]) / flat.gauge if flat.gauge else 0.0
    return LQGDesign(
        model=model,
        k=np.concatenate([np.asarray(k, dtype=float).reshape(n), np.zeros(extra)]),
        m=np.asarray(m, dtype=float),
        l=np.asarray(l_pred, dtype=float),
        a=a_f,
        b=b_f[:, 0],
        c=c_f,
        regulator_poles=np.asarray(regulator_poles),
        estimator_poles=np.asarray(estimator_poles),
        gauge_rest=float(flat.gauge),
        compliance=float(compliance),
    )


@lru_cache(maxsize=1024)
def cached_design(parts: DesignKey, payload: float, params: LQGParams) -> LQGDesign:
    """:func:`lqg_design` of the configuration ``parts`` names (:func:`controllers.design_model.design_key`), cached."""
    config = design_config(parts)
    return lqg_design(config, payload, params)


#: Candidates of :func:`robust_design`: design payload (kg), ``r_offset`` (1/rad²); ``q_tip_rate``
#: 1e3 s²/rad² throughout.
ROBUST_CANDIDATES: tuple[tuple[float, float], ...] = tuple((m, r) for m in (1.0, 0.7, 1.5, 2.5) for r in (3.0e4, 1.0e5))


def robust_design(
    config: EnvConfig, span: tuple[float, float] = (0.5, 5.0), targets: LoopRequirements = DESIGN_TARGETS
) -> LQGDesign:
    """One LQG design that meets ``targets`` on the design model of every payload over ``span`` (kg).

    For a controller that does not know the payload (an estimate not yet valid, a change just
    detected). Of :data:`ROBUST_CANDIDATES`, each designed at its payload on ``config``'s model,
    the one with the largest least first-mode damping among those that meet ``targets`` (margins
    with the loop broken at the offset, first-mode damping) on the models at 8 payloads spread
    geometrically over ``span``, its ends included. :data:`~controllers.design.DESIGN_TARGETS` lie
    above the checked requirements, so the payloads between meet those.

    Raises
    ------
    ValueError
        If no candidate meets ``targets`` everywhere, naming the tier.
    """
    parts = design_key(config)
    return _robust_design(parts, (float(span[0]), float(span[1])), targets)


@lru_cache(maxsize=8)
def _robust_design(parts: DesignKey, span: tuple[float, float], targets: LoopRequirements) -> LQGDesign:
    config = design_config(parts)
    models = [design_model(config, float(m)) for m in np.geomspace(span[0], span[1], 8)]
    best: tuple[float, LQGDesign] | None = None
    for payload, r in ROBUST_CANDIDATES:
        design = lqg_design(config, payload, LQGParams(r_offset=r, q_tip_rate=1.0e3))
        worst = math.inf
        for model in models:
            check = design.check_on(model, 1200)
            if not check.meets(targets.gain_margin_db, targets.phase_margin, targets.damping):
                worst = -math.inf
                break
            worst = min(worst, check.damping)
        if worst > -math.inf and (best is None or worst > best[0]):
            best = (worst, design)
    if best is None:
        raise ValueError(
            f"no LQG of the robust candidates meets {targets} on every payload of {span[0]}–{span[1]} kg for this "
            f"configuration (control period {config.dt!r} s, frame_skip {config.frame_skip})"
        )
    return best[1]


def rest_relation(config: EnvConfig, payload: float) -> tuple[float, float]:
    """``(gauge_rest, compliance)`` of ``config`` at ``payload`` (kg), rounded to 0.01 kg (cached): the
    gauge at rest horizontal (N·m) and the encoder's angle above the tip per N·m at rest (rad/(N·m))."""
    parts = design_key(config)
    return _rest_relation(parts, round(max(0.01, round(check_mass(payload) / 0.01) * 0.01), 9))


@lru_cache(maxsize=1024)
def _rest_relation(parts: DesignKey, payload: float) -> tuple[float, float]:
    config = design_config(parts)
    lin = design_model(config, payload, 0.0).linear
    rest = lin.operating_point
    base = lin.states.index("theta_b") if "theta_b" in lin.states else lin.states.index("theta_m")
    tip = lin.states.index("theta_t")
    return float(lin.gauge), float((rest[base] - rest[tip]) / lin.gauge if lin.gauge else 0.0)


class LQGFilter:
    """The LQG compensator's state and its update, one control period at a time.

    ``feedback`` takes the measurements relative to the reference (see the module doc) and returns
    the offset ``−k ẑ[k|k]`` (rad); ``applied`` then predicts with the offset actually applied
    beyond the feed-forward. The state's layout is the same for every design of one configuration,
    so the design may change from one step to the next.

    Parameters
    ----------
    link : LinkParams
        The link (its length and damping give eq. (1)'s inertial terms of the reference).
    dt : float
        Control period (s).
    """

    def __init__(self, link: Any, dt: float) -> None:
        self.link, self.dt = link, float(dt)
        self.z: Array | None = None
        self._z_now: Array | None = None
        self._ref_rate_prev = 0.0

    def reference_acceleration(self, ref_rate: float, start: bool) -> float:
        """The reference's acceleration (rad/s²), by differencing its rate; 0 at the episode's start."""
        accel = 0.0 if start else (ref_rate - self._ref_rate_prev) / self.dt
        self._ref_rate_prev = ref_rate
        return accel

    def feedback(
        self,
        design: LQGDesign,
        rest: tuple[float, float],
        theta_m: float,
        rate: float,
        torque: float,
        ref: float,
        ref_rate: float,
        ref_accel: float,
        mass: float,
    ) -> float:
        """The feedback offset (rad) of ``design`` for one observation; ``rest`` is the static relation
        ``(gauge_rest, compliance)`` (:attr:`LQGDesign.gauge_rest`, :attr:`LQGDesign.compliance`) at
        the payload ``mass`` (kg) the reference is taken at."""
        if self.z is None:
            self.z = np.zeros(len(design.a))
        inertial = mass * self.link.length**2 * ref_accel + self.link.damping * ref_rate
        gauge_ref = rest[0] * math.cos(ref) + inertial
        encoder_ref = ref + rest[1] * gauge_ref
        dropout = math.isnan(torque)
        measured = np.array([theta_m - encoder_ref, rate - ref_rate, 0.0 if dropout else torque - gauge_ref])
        innovation = measured - design.c @ self.z
        if dropout:  # no gauge reading: no gauge update
            innovation[2] = 0.0
        self._z_now = self.z + design.m @ innovation
        return -float(design.k @ self._z_now)

    def applied(self, design: LQGDesign, offset: float) -> None:
        """Predict the next state with the ``offset`` (rad) applied beyond the feed-forward."""
        if self._z_now is None:
            raise RuntimeError("LQGFilter.applied before feedback")
        self.z = design.a @ self._z_now + design.b * offset
        self._z_now = None


__all__ = [
    "BIASED",
    "MEASURED",
    "ROBUST_CANDIDATES",
    "LQGDesign",
    "LQGFilter",
    "LQGParams",
    "augmented",
    "cached_design",
    "lqg_design",
    "rest_relation",
    "robust_design",
    "sensor_noise",
]
