"""The two-loop controller: the drive's motor loop inside, a payload-scheduled tip loop outside.

Motor loop: the servo drive (the paper's EPOS) follows ``θcmd = θref + δ`` with its own PID;
the controller acts through the command offset ``δ = a · offset_limit`` (``control_mode=
"motor_position"``). Tip loop, every control period ``dt``:

- tip estimate from the sensors only (paper eq. 4): ``θt_e = θm − Γ / c`` and its rate ``r``
  (backward difference through low-pass stages);
- feed-forward: the motor angle that makes the reference the tip's own trajectory under
  paper eq. (1) at the scheduled payload ``m̂`` — static sag ``m̂ g l cos θref / c`` plus the
  inertial and damping terms (``θref''`` by differencing the observed ``θref'``);
  solved through :func:`flexarm_env.dynamics.tip_acceleration`, not re-derived;
- feedback: ``−K(m̂) · [θt_e − θref, r − θref']`` with ``K`` from the gain schedule.

Given the env's ``config``, the gains are designed on that tier's own model (``model_design``,
the default): at every grid payload the rate loop of
:func:`controllers.design.design_rate_schedule` on the
:func:`~controllers.design_model.design_model` of ``config`` (the beam with its mass and modes,
the gear, the drive, the gauge channel), rolled off by two low-pass stages and checked for its
margins with the loop broken at the offset. Without a config, or with ``model_design=False``, the
paper's own design: the tip rows of eq. (1) (:func:`controllers.design.design_gain`) and one
low-pass stage of ``rate_tau``.

Where ``m̂`` comes from names the variant: ``open_loop`` (no tip loop: action 0), ``fixed``
(the nominal payload), ``oracle`` (the true payload from the env's ``info`` — an oracle,
fed through :meth:`TwoLoopController.observe_info`) and ``adaptive`` (an online estimator's
estimate while it is valid, the nominal payload before).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from controllers.design import DESIGN_TARGETS, DesignParams, LoopRequirements, design_rate_schedule, tip_model
from controllers.design_model import DesignKey, design_config, design_key, design_model
from controllers.lqg_design import LQGFilter, rest_relation, robust_design
from controllers.schedule import DEFAULT_GRID, GainSchedule
from controllers.shaping import ReferenceShaper, zvd
from flexarm_env import dynamics
from flexarm_env.config import EnvConfig
from flexarm_env.params import TABLE1_PAYLOADS, LinkParams, MotorParams, check_mass
from flexarm_env.plant import make_plant

if TYPE_CHECKING:
    from estimators.base import Estimate, Estimator

PAYLOAD_SOURCES = ("open_loop", "fixed", "oracle", "adaptive")
INVALID_PAYLOAD = ("hold", "nominal", "gauge")
SHAPINGS = ("none", "zvd")
OBS_SIZE = 6
#: Observation lengths accepted: without and with the ``torque_fresh`` flag (index 6), whose 0 marks
#: a held torque reading, taken as a dropout.
OBS_SIZES = (6, 7)


@dataclass(frozen=True)
class TwoLoopParams:
    """Tuning of the two-loop controller.

    Parameters
    ----------
    design : DesignParams
        How the tip-loop gain is designed at each grid payload with ``model_design=False`` (the
        paper's model); its ``theta`` is the pose of the tier's design models too.
    grid : tuple of float
        Payload grid (kg) of the gain schedule; scheduled payloads are also clipped to its
        range before the feed-forward uses them.
    nominal_payload : float
        Payload (kg) of ``fixed``, and of ``adaptive`` while its estimate is not valid.
    rate_tau : float
        Time constant (s) of the low-pass on the tip-rate estimate with ``model_design=False``
        (>= 0); the tier's design schedules its own.
    dynamic_feedforward : bool
        Include the inertial and damping terms of eq. (1) in the feed-forward (else the
        static sag only).
    invalid_payload : str
        What ``adaptive`` schedules on while the estimate is not valid: ``"gauge"`` (the
        default: the payload whose static load the gauge reads at the reference's pose,
        :meth:`TwoLoopController.gauge_payload`, through ``schedule_tau``'s lag, which also
        smooths the beam's ringing out of it; near vertical, as ``"hold"``), ``"hold"`` (the
        last valid estimate since the episode start or the last grasp or release, the nominal
        payload before one) or ``"nominal"`` (always the nominal payload).
    raw_fit_rel_std : float, optional
        ``adaptive`` only: while the estimate is not valid, schedule on the estimator's raw fit
        (:class:`~estimators.base.Estimate`'s ``raw_mass``) once its relative standard error
        ``raw_std / raw_mass`` is at most this, before ``invalid_payload``'s rule (None: never).
        The estimators' ``valid`` asks for 2 %, which a fit reaches only after the motion has
        excited it (1–1.4 s into exp1 at 0.5 kg on ``rig``); a schedule needs far less: the
        default, 0.2, errs by a fifth of the payload where the nominal errs by up to 3.4× (1.69
        against 0.5 kg). The raw fit replaces the nominal in the first period of motion and the
        gauge's static inversion where the motion's inertia loads the gauge.
    model_design : bool
        With a ``config``, design the tip loop on that tier's own model (True) or on the paper's
        massless link (False); without one the controller does not know the tier and designs as
        the paper would.
    targets : LoopRequirements
        What the tier's design meets at every grid payload (margins with the loop broken at the
        offset, first-mode damping).
    robust_while_invalid : bool, optional
        ``adaptive`` on the tier's design only (None, the default: wherever that is the design;
        True: required, ValueError otherwise; False: never): while the estimate is not valid, and for
        ``robust_hold`` after a detected change (``Estimate.alarm``) or a grasp or release, act with
        :func:`controllers.lqg_design.robust_design`'s compensator, which meets the margins and the damping
        floor at every payload over 0.5–5 kg, instead of the schedule's loop at a payload not known.
        The feed-forward stays at the scheduled payload. The compensator's filter runs at every step.
    robust_hold : float
        Time (s) after a detected change or a gripper event during which the robust compensator acts.
    schedule_tau : float
        ``adaptive`` only: time constant (s) of the first-order lag through which the scheduled
        payload follows the estimator's (>= 0; 0 for none). An estimate that arrives late jumps
        by up to the whole payload range; taken in one control period, that jump steps the
        feed-forward's static sag (``Δm g l cos θref / c``, up to 15 mrad on ``hard``) and
        rings the beam past the strain limit. The default, 0.05 s, is about ``1/ω1`` of the
        slowest first mode on ``rig`` and ``hard`` (19.6 rad/s at 5 kg), so the step reaches the
        plant no faster than that mode can follow. ``oracle`` and ``fixed`` schedule with no lag:
        their payload changes when the plant's does.
    shaping : str
        ``"none"`` or ``"zvd"``: shape the observed reference with the ZVD shaper
        (:func:`controllers.shaping.zvd`) of the first mode at the scheduled payload
        (:meth:`TwoLoopController.first_mode`) before the feed-forward and the loop follow it.
        The drive follows ``θref + δ``, so the shaped motion is carried by the offset: ``δ``
        includes the shaper's lag ``θshaped − θref`` (:attr:`TwoLoopController.shaping_shift`).
    shaping_budget : float
        Largest share of ``offset_limit`` that the shaper's lag may take (in (0, 1]); the rest is
        the feed-forward's and the loop's. A ZVD lag on a ramp is ``rate · T_d / 2`` (``T_d`` the
        first mode's period): 84 mrad for the paper's 30°/s moves at 5 kg on ``rig``, beyond the
        whole ±25 mrad offset. Beyond the budget the lag is clipped and the reference followed at
        its own rate until the shaped one comes back within it.
    """

    design: DesignParams = field(default_factory=DesignParams)
    grid: tuple[float, ...] = DEFAULT_GRID
    nominal_payload: float = TABLE1_PAYLOADS["m2"]
    rate_tau: float = 0.005
    dynamic_feedforward: bool = True
    invalid_payload: str = "gauge"
    raw_fit_rel_std: float | None = 0.2
    model_design: bool = True
    targets: LoopRequirements = field(default_factory=lambda: DESIGN_TARGETS)
    robust_while_invalid: bool | None = None
    robust_hold: float = 0.5
    schedule_tau: float = 0.05
    shaping: str = "none"
    shaping_budget: float = 0.5

    def __post_init__(self) -> None:
        if self.shaping not in SHAPINGS:
            raise ValueError(f"TwoLoopParams.shaping must be one of {SHAPINGS}, got {self.shaping!r}")
        if not (math.isfinite(self.shaping_budget) and 0 < self.shaping_budget <= 1):
            raise ValueError(f"TwoLoopParams.shaping_budget must be in (0, 1], got {self.shaping_budget!r}")
        if not (math.isfinite(self.robust_hold) and self.robust_hold >= 0):
            raise ValueError(f"TwoLoopParams.robust_hold must be finite and >= 0 s, got {self.robust_hold!r}")
        if not (math.isfinite(self.schedule_tau) and self.schedule_tau >= 0):
            raise ValueError(f"TwoLoopParams.schedule_tau must be finite and >= 0 s, got {self.schedule_tau!r}")
        if self.invalid_payload not in INVALID_PAYLOAD:
            raise ValueError(
                f"TwoLoopParams.invalid_payload must be one of {INVALID_PAYLOAD}, got {self.invalid_payload!r}"
            )
        if self.raw_fit_rel_std is not None and not (
            math.isfinite(self.raw_fit_rel_std) and 0 < self.raw_fit_rel_std < 1
        ):
            raise ValueError(f"TwoLoopParams.raw_fit_rel_std must be in (0, 1) or None, got {self.raw_fit_rel_std!r}")
        check_mass(self.nominal_payload, "nominal_payload")
        if not (math.isfinite(self.rate_tau) and self.rate_tau >= 0):
            raise ValueError(f"TwoLoopParams.rate_tau must be finite and >= 0 s, got {self.rate_tau!r}")
        object.__setattr__(self, "grid", tuple(float(m) for m in self.grid))


class TwoLoopController:
    """Payload-scheduled tip loop around the servo drive; a stable-baselines3 predictor.

    Parameters
    ----------
    payload_source : str
        ``"open_loop"``, ``"fixed"``, ``"oracle"`` or ``"adaptive"`` (see the module doc).
    dt : float
        Control period (s): the env's ``dt = sensors.dt · frame_skip``. The controller
        keeps its own clock, ``t = k · dt`` after the ``k``-th observation of an episode.
    estimator : estimators.base.Estimator, optional
        Required for (and only for) ``"adaptive"``; reset at each episode start and at each
        grasp or release (the observed gripper flag changes).
    params : TwoLoopParams, optional
    link, motor : LinkParams, MotorParams, optional
        The model the controller is designed on (defaults: Table 1, documented motor), when no
        ``config`` is given.
    offset_limit : float, optional
        The env's ``offset_limit`` (rad): action ``a = δ / offset_limit``, clipped to ±1; default
        the ``config``'s (FlexArm-v1's default without one).
    config : EnvConfig, optional
        The env's configuration (``env.config``): the tier whose model the tip loop is designed
        on (``dt`` must be a whole number of its sensor samples, the design model's
        ``frame_skip``). Without it, the paper's design on ``link`` and ``motor``.
    name : str, optional
        Label used by the benchmarks (default: ``payload_source``).

    Notes
    -----
    One env at a time: ``predict`` takes an observation of shape ``(6,)`` or ``(1, 6)``.
    ``episode_start`` (or the first call) resets the clock, the filters and the estimator.
    """

    def __init__(
        self,
        payload_source: str,
        dt: float,
        *,
        estimator: Estimator | None = None,
        params: TwoLoopParams | None = None,
        link: LinkParams | None = None,
        motor: MotorParams | None = None,
        offset_limit: float | None = None,
        name: str | None = None,
        config: EnvConfig | None = None,
    ) -> None:
        if payload_source not in PAYLOAD_SOURCES:
            raise ValueError(f"payload_source must be one of {PAYLOAD_SOURCES}, got {payload_source!r}")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite control period > 0 s, got {dt!r}")
        if config is not None and not isinstance(config, EnvConfig):
            raise ValueError(f"config must be an EnvConfig, got {config!r}")
        if config is not None and (link is not None or motor is not None):
            raise ValueError("give either config= or link=/motor=, not both")
        if offset_limit is None:
            offset_limit = (config or EnvConfig()).offset_limit
        if not (isinstance(offset_limit, (int, float)) and math.isfinite(offset_limit) and offset_limit > 0):
            raise ValueError(f"offset_limit must be finite and > 0 rad, got {offset_limit!r}")
        if (estimator is None) == (payload_source == "adaptive"):
            raise ValueError(
                f"an estimator is needed for payload_source='adaptive' and only for it; got "
                f"payload_source={payload_source!r}, estimator={estimator!r}"
            )
        self.payload_source = payload_source
        self.dt = float(dt)
        self.estimator = estimator
        self.params = params or TwoLoopParams()
        self.link = config.link if config is not None else link or LinkParams()
        self.motor = config.motor_params if config is not None else motor or MotorParams()
        self.offset_limit = float(offset_limit)
        self.name = name or payload_source
        p = self.params
        if p.model_design and config is not None and payload_source != "open_loop":  # open loop acts 0
            sensors = config.sensors
            skip = round(self.dt / sensors.dt)
            if skip < 1 or abs(skip * sensors.dt - self.dt) > 1e-9 * self.dt:
                raise ValueError(
                    f"dt must be a whole number of sensor samples ({sensors.dt} s) to design on the tier's model, "
                    f"got {dt!r}"
                )
            key = (self.link, self.motor, sensors, int(skip), float(self.offset_limit), float(config.offset_rate))
            rows = _model_schedule(key, p.grid, p.design.theta, p.targets)
            self.schedule = GainSchedule(p.grid, rows)
            self._stages = 2
            self._half_backlash = 0.5 * self.motor.backlash
        else:
            paper = GainSchedule.tip_loop(p.grid, p.design, self.link, self.motor)
            columns = np.zeros((len(p.grid), 2))
            columns[:, 0] = p.rate_tau
            self.schedule = GainSchedule(p.grid, np.concatenate([paper.gains, columns], axis=1))
            self._stages = 1
            self._half_backlash = 0.0
        self._robust: Any = None
        tier_adaptive = payload_source == "adaptive" and config is not None and p.model_design
        if p.robust_while_invalid or (p.robust_while_invalid is None and tier_adaptive):
            if not tier_adaptive:
                raise ValueError(
                    "robust_while_invalid needs payload_source='adaptive' and the tier's design (config=, "
                    f"model_design=True); got {payload_source!r}, config={'given' if config else None}, "
                    f"model_design={p.model_design!r}"
                )
            assert config is not None
            self._config = config.replace(offset_limit=self.offset_limit)
            self._robust = robust_design(self._config)
        self._design_config = config
        # The gauge at rest, horizontal, is affine in the payload: Γ = rest + slope · m (N·m, N·m/kg).
        if config is not None and p.model_design:
            lo, hi = self.schedule.bounds
            tier = config.replace(offset_limit=self.offset_limit)
            g_lo, g_hi = rest_relation(tier, lo)[0], rest_relation(tier, hi)[0]
            self._gauge_slope = (g_hi - g_lo) / (hi - lo)
            self._gauge_rest = g_lo - self._gauge_slope * lo
        else:  # the paper's massless link: Γ = m g l cos θ
            self._gauge_slope, self._gauge_rest = self.link.gravity * self.link.length, 0.0
        self._shaped_rate_prev = 0.0
        self._shaper: ReferenceShaper | None = None
        if p.shaping == "zvd" and payload_source != "open_loop":
            slowest = self.first_mode(p.grid[-1])[0]
            self._shaper = ReferenceShaper(self.dt, 1.5 * 2.0 * math.pi / slowest)
        #: The shaped reference's lag behind the observed one, ``θshaped − θref`` (rad), in the last
        #: action's offset (0 without shaping).
        self.shaping_shift = 0.0
        #: True when the last action came from the robust compensator (``robust_while_invalid``).
        self.robust_active = False
        self.needs_info = payload_source == "oracle"
        self._oracle_payload: float | None = None
        self._torque_held: float | None = None  # the last torque reading (N·m): a dropout holds it
        self._started = False
        #: Payload (kg) the last action was scheduled on (None for open_loop); for logging.
        self.scheduled_payload: float | None = None
        #: The estimator's last estimate (adaptive only).
        self.last_estimate: Estimate | None = None

    # ------------------------------------------------------------------ oracle feed
    def observe_info(self, info: dict[str, Any]) -> None:
        """Give the controller the env's ``info`` after ``reset`` or ``step`` (oracle access).

        Only ``oracle`` reads it (``info["payload"]``, the true payload in kg); the other
        variants ignore it, so a benchmark may call it for every controller.
        """
        if self.needs_info:
            self._oracle_payload = check_mass(info["payload"], "info['payload']")

    # ------------------------------------------------------------------ protocol
    def reset(self) -> None:
        """Forget the episode: the next ``predict`` starts a new one at ``t = 0``."""
        self._started = False

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """Action for one observation (stable-baselines3's predictor protocol).

        Parameters
        ----------
        observation : array_like, shape (6,), (7,), (1, 6) or (1, 7)
            FlexArm-v1 observation ``[θm, θm', Γ, θref, θref', gripper(, torque_fresh)]``.
        state : any
            Recurrent state; unused (returned as is).
        episode_start : bool or array_like of one bool, optional
            True at the first observation of an episode.
        deterministic : bool
            Unused: the controller is deterministic.

        Returns
        -------
        action : ndarray of float32, shape (1,) or (1, 1)
            ``a = δ / offset_limit`` in [-1, 1].
        state : any
            ``state`` unchanged.
        """
        obs = np.asarray(observation, dtype=float)
        batched = obs.ndim == 2
        size = obs.shape[-1] if obs.ndim in (1, 2) else 0
        if size not in OBS_SIZES or obs.shape not in ((size,), (1, size)):
            raise ValueError(f"observation must have shape (6,), (7,), (1, 6) or (1, 7), got {obs.shape}")
        flat = obs.reshape(size)
        finite = np.isfinite(flat)
        # A strain-gauge dropout (the hard tier's NaN torque) is the one non-finite value allowed.
        if not (finite.all() or (finite.sum() == size - 1 and np.isnan(flat[2]))):
            raise ValueError(f"observation must be finite (a NaN torque, a dropout, aside), got {observation!r}")
        if size == 7 and flat[6] == 0:  # the torque is the last reading held: no new sample, as a dropout
            flat = flat.copy()
            flat[2] = np.nan
        start = bool(np.any(episode_start)) if episode_start is not None else False
        a = self._act(flat[:OBS_SIZE], start or not self._started)
        action = np.array([a], dtype=np.float32)
        return (action.reshape(1, 1) if batched else action), state

    # ------------------------------------------------------------------ internals
    def _start(self, theta_t: float, ref_rate: float, gripper: float) -> None:
        self._started = True
        self._t = 0.0
        self._y_prev = theta_t
        self._rates = [ref_rate] * self._stages
        self._slope = ref_rate
        self._ref_rate_prev = ref_rate
        self._gripper = gripper
        if self._shaper is not None:
            self._shaper.reset()
        if self.estimator is not None:
            # A new episode restarts the clock at 0: the estimator forgets everything.
            self.estimator.restart()
            self.last_estimate = None
            self._window_mass: float | None = None
            self._raw_fit = (math.nan, math.nan)  # the last raw fit of an accepted sample (kg, kg)
            self._changed_at = 0.0  # the last detected change or gripper event (s): the episode's start
            self._lagged_mass: float | None = None  # the scheduled payload behind schedule_tau's lag (kg)
        if self._robust is not None:
            self._robust_filter = LQGFilter(self.link, self.dt)
            self._robust_filter.reference_acceleration(ref_rate, True)

    def gauge_payload(self, reading: float, ref: float) -> float | None:
        """The payload (kg) whose static load the gauge ``reading`` (N·m) is at the pose ``ref`` (rad).

        The inverse of the gauge at rest, ``Γ = (rest + slope · m) cos θ``, of the tier's design
        model (the beam's own weight, the gear and hub included; eq. (1)'s ``m g l cos θ`` without
        a tier). None within 72.5° of vertical (``|cos θ| < 0.3``), where the load says little.
        """
        cos = math.cos(ref)
        if abs(cos) < 0.3:
            return None
        return (reading / cos - self._gauge_rest) / self._gauge_slope

    def _payload(self, theta_m: float, torque: float, gripper: float, reading: float, ref: float) -> float:
        p = self.params
        if self.payload_source == "oracle":
            if self._oracle_payload is None:
                raise RuntimeError(
                    "the oracle controller needs the env's info: call observe_info(info) after reset "
                    "and every step (or wrap the env in controllers.OracleInfo)"
                )
            mass = self._oracle_payload
        elif self.payload_source == "adaptive":
            assert self.estimator is not None
            # A grasp or release (the observed gripper flag changes) makes the old estimate stale.
            event = gripper != self._gripper
            estimate = self.estimator.update(self._t, theta_m, torque, event=event)
            self.last_estimate = estimate
            if event:
                self._window_mass = None
                self._raw_fit = (math.nan, math.nan)
            if not estimate.rejected:  # a rejected sample (a dropout) has no fit: the last one holds
                self._raw_fit = (estimate.raw_mass, estimate.raw_std)
            if event or estimate.alarm:
                self._changed_at = self._t
            self.robust_active = self._robust is not None and (
                not estimate.valid or self._t - self._changed_at < p.robust_hold
            )
            usable = math.isfinite(estimate.mass) and estimate.mass > 0
            raw, raw_std = self._raw_fit
            if usable and estimate.valid:
                self._window_mass = float(estimate.mass)
                mass = self._window_mass
            elif p.raw_fit_rel_std is not None and raw > 0 and raw_std <= p.raw_fit_rel_std * raw:
                mass = float(raw)  # NaN fails both comparisons
            elif p.invalid_payload == "gauge" and (loaded := self.gauge_payload(reading, ref)) is not None:
                lo, hi = self.schedule.bounds
                mass = min(max(loaded, lo), hi)
            elif p.invalid_payload != "nominal" and self._window_mass is not None:
                mass = self._window_mass
            else:
                mass = p.nominal_payload
            if self._lagged_mass is None or p.schedule_tau == 0:
                self._lagged_mass = mass
            else:  # bumpless: a late estimate's jump reaches the feed-forward and the gains through a lag
                self._lagged_mass += self.dt / (p.schedule_tau + self.dt) * (mass - self._lagged_mass)
            mass = self._lagged_mass
        else:
            mass = p.nominal_payload
        lo, hi = self.schedule.bounds
        return min(max(mass, lo), hi)

    def _act(self, obs: NDArray[np.float64], start: bool) -> float:
        theta_m, _, torque, ref, ref_rate, gripper = (float(v) for v in obs)
        link = self.link
        if math.isnan(torque):  # a dropout: the tip is estimated from the last reading; the estimator rejects it
            if start or self._torque_held is None:
                raise ValueError("the first observation of an episode needs a torque reading, got a dropout (NaN)")
            reading = self._torque_held
        else:
            reading = self._torque_held = torque
        theta_t = theta_m - reading / link.stiffness  # paper eq. (4)
        if start:
            self._start(theta_t, ref_rate, gripper)
        else:
            self._t += self.dt
            self._slope = (theta_t - self._y_prev) / self.dt
        self._y_prev = theta_t
        ref_accel = 0.0 if start else (ref_rate - self._ref_rate_prev) / self.dt
        self._ref_rate_prev = ref_rate
        if self.payload_source == "open_loop":
            self._gripper = gripper
            return 0.0
        mass = self._payload(theta_m, torque, gripper, reading, ref)
        self._gripper = gripper
        shift = 0.0  # the motor follows θref + δ: a shaped motion needs δ to carry ref_shaped − θref
        if self._shaper is not None:  # the reference, shaped at the scheduled payload's first mode
            amplitudes, times = zvd(*self.first_mode(mass))
            shaped, shaped_rate = self._shaper(ref, ref_rate, amplitudes, times)
            budget = self.params.shaping_budget * self.offset_limit
            shift = min(max(shaped - ref, -budget), budget)
            if shift == shaped - ref:
                ref_rate = shaped_rate
            ref = ref + shift
            ref_accel = 0.0 if start else (ref_rate - self._shaped_rate_prev) / self.dt
            self._shaped_rate_prev = ref_rate
        k = self.schedule(mass)
        if not start:  # the rate's low-pass stages, of the scheduled time constant
            alpha = self.dt / (k[2] + self.dt)
            value = self._slope
            for i in range(self._stages):
                self._rates[i] += alpha * (value - self._rates[i])
                value = self._rates[i]
        self.scheduled_payload = mass
        self.shaping_shift = shift
        feedforward = shift + self._feedforward(ref, ref_rate, ref_accel, mass, k)
        offset = feedforward - (k[0] * (theta_t - ref) + k[1] * (self._rates[-1] - ref_rate))
        if self._robust is None:
            return min(max(offset / self.offset_limit, -1.0), 1.0)
        robust = self._robust_filter
        robust.reference_acceleration(ref_rate, start)
        theta_rate = float(obs[1])
        rest = rest_relation(self._config, mass)
        fb = robust.feedback(self._robust, rest, theta_m, theta_rate, torque, ref, ref_rate, ref_accel, mass)
        if self.robust_active:
            offset = feedforward + fb
        action = min(max(offset / self.offset_limit, -1.0), 1.0)
        robust.applied(self._robust, action * self.offset_limit - feedforward)
        return action

    def first_mode(self, mass: float) -> tuple[float, float]:
        """The first mode (rad/s, damping ratio) at payload ``mass`` (kg) that the shaper is tuned to:
        the tier's design model's (:meth:`~controllers.design_model.DesignModel.first_mode`, at the
        design pose, rounded to 0.05 kg) with a ``config``; without, eq. (1)'s ``sqrt(c / (m l²))``
        at the paper's damping."""
        m = check_mass(mass)
        config = self._design_config
        if config is None or not self.params.model_design:
            a, _ = tip_model(m, self.link, self.motor, self.params.design.theta)
            w = math.sqrt(-a[1, 0])
            return w, min(max(-a[1, 1] / (2.0 * w), 0.0), 0.99)
        parts = design_key(config, self.offset_limit)
        return _first_mode(parts, round(max(0.05, round(m / 0.05) * 0.05), 9), float(self.params.design.theta))

    def feedforward(self, ref: float, ref_rate: float, ref_accel: float, mass: float) -> float:
        """The feed-forward offset (rad) for the reference ``ref`` (rad), its rate (rad/s) and
        acceleration (rad/s²) at payload ``mass`` (kg, clipped to the grid as the schedule is).

        The motor angle above ``θref`` that makes eq. (1) give the tip the reference's acceleration
        (the static sag ``m g l cos θref / c`` alone with ``dynamic_feedforward=False``), plus, on
        the tier's design, the sag eq. (1) misses (the gear's compression and backlash, the beam's
        own weight).
        """
        lo, hi = self.schedule.bounds
        mass = min(max(check_mass(mass), lo), hi)
        return self._feedforward(float(ref), float(ref_rate), float(ref_accel), mass, self.schedule(mass))

    def _feedforward(self, ref: float, ref_rate: float, ref_accel: float, mass: float, k: NDArray[np.float64]) -> float:
        link = self.link
        # Feed-forward: θm such that eq. (1) gives the tip the reference's acceleration.
        if self.params.dynamic_feedforward:
            tip_rate, accel = ref_rate, ref_accel
        else:
            tip_rate, accel = 0.0, 0.0
        free = dynamics.tip_acceleration(ref, ref, tip_rate, mass, link, math)  # at θm = θref
        slope = dynamics.tip_acceleration(ref + 1.0, ref, tip_rate, mass, link, math) - free  # c/(m l²)
        offset = (accel - free) / slope
        # The tier's static sag beyond eq. (1)'s: the gear's compression and backlash, the beam's own weight.
        cos = math.cos(ref)
        return float(offset + (k[3] * cos + math.copysign(self._half_backlash, cos)))


__all__ = ["PAYLOAD_SOURCES", "TwoLoopParams", "TwoLoopController"]


@lru_cache(maxsize=512)
def _first_mode(parts: DesignKey, mass: float, theta: float) -> tuple[float, float]:
    return design_model(design_config(parts), mass, theta).first_mode()


@lru_cache(maxsize=32)
def _model_schedule(
    key: DesignKey, grid: tuple[float, ...], theta: float, targets: LoopRequirements
) -> NDArray[np.float64]:
    """Rows ``[K0, K1, tau, sag]`` of the tier's tip loops over ``grid`` (cached: the design takes seconds).

    ``sag`` (rad) is the tier's static sag of the tip below the motor, horizontal, beyond eq. (1)'s
    ``m g l / c`` and half the backlash: the gear's compression and the beam's own weight, from the
    simulation's own equilibrium. The feed-forward adds ``sag cos θref`` and the backlash's half
    width on the side gravity loads.
    """
    config = design_config(key)
    link, motor = config.link, config.motor_params
    loops = design_rate_schedule(config, grid, theta, targets)
    plant = make_plant(link, motor)
    sags = []
    for m in grid:
        state, _, _ = plant.equilibrium(0.0, m)
        loaded = (state[0] - state[2] - 0.5 * motor.backlash) / math.cos(state[2])  # per unit of cos θt
        sags.append(loaded - m * link.gravity * link.length / link.stiffness)
    rows = np.concatenate([np.array([loop.row for loop in loops]), np.array(sags)[:, None]], axis=1)
    rows.setflags(write=False)
    return rows
