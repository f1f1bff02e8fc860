"""The FlexArm-v0 Gymnasium environment: a thin shell around :mod:`flexarm_env.dynamics`."""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import isfinite
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from flexarm_env import dynamics
from flexarm_env import sensors as sensor_model
from flexarm_env.episode import apply_events, initial_conditions, plan_episode, stage_table
from flexarm_env.params import LinkParams, MotorParams, SensorParams
from flexarm_env.scenarios import Scenario, make_scenario

MOTOR_MODELS = ("servo", "ideal")
CONTROL_MODES = ("motor_position", "torque")
OBS_NAMES = ("theta_m", "theta_m_rate", "torque", "theta_ref", "theta_ref_rate", "gripper")
#: Longest block of strain-gauge noise samples drawn from ``np_random`` at once (samples).
NOISE_BLOCK = 4096


@dataclass(frozen=True)
class RewardParams:
    """Weights and scales of the per-step reward (see :class:`FlexArmEnv`, Rewards).

    Parameters
    ----------
    tracking, vibration, effort : float
        Weights of the tip-tracking, tip-vibration and effort terms (>= 0).
    tracking_scale : float
        Tip error that costs 1 (rad).
    vibration_scale : float
        Deflection rate that costs 1 (rad/s).
    """

    tracking: float = 1.0
    vibration: float = 0.1
    effort: float = 0.01
    tracking_scale: float = 0.01
    vibration_scale: float = 0.1

    def __post_init__(self) -> None:
        for name in ("tracking", "vibration", "effort", "tracking_scale", "vibration_scale"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0 or (name.endswith("scale") and value == 0):
                raise ValueError(f"RewardParams.{name} must be finite and >= 0 (> 0 for scales), got {value!r}")


def reward(tip_error: float, deflection_rate: float, action: float, weights: RewardParams) -> float:
    """Per-step reward ``−[w_t (e/e0)² + w_v (δ'/v0)² + w_u a²]`` (dimensionless)."""
    return -(
        weights.tracking * (tip_error / weights.tracking_scale) ** 2
        + weights.vibration * (deflection_rate / weights.vibration_scale) ** 2
        + weights.effort * action**2
    )


def _action_value(action: Any) -> float:
    """The one action value as a float clipped to [-1, 1]; ValueError if not one finite number."""
    if isinstance(action, np.ndarray) and action.size == 1 and action.dtype.kind == "f":
        value = float(action.item())
    else:
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.size != 1:
            raise ValueError(f"action must hold one value, got {action!r}")
        value = float(a[0])
    if not math.isfinite(value):
        raise ValueError(f"action must be finite, got {action!r}")
    return min(max(value, -1.0), 1.0)


class FlexArmEnv(gym.Env):
    """Single-link flexible arm in a vertical plane under gravity, with a changing tip payload.

    ## Description

    A massless flexible beam of length ``l`` and stiffness ``c`` carries a point payload ``m``
    at its tip and is driven at its base by a geared DC motor behind a position drive (the
    paper's Maxon EPOS). The link obeys paper eq. (1),
    ``c (θm − θt) = m l² θt'' + ν θt' + m g l cos θt``; angles are from the horizontal,
    positive upward. The episode follows a scenario: one of the paper's three experiments
    (``exp1``, ``exp2``, ``exp3``) or ``pick_and_place`` with payload swaps at the dwells.
    The rig's sensors are simulated: the outer encoder (θm) and the strain gauge (Γ). The
    tip angle and the payload are not observed; they are in ``info`` for scoring.

    ## Action Space

    ``Box(-1, 1, (1,), float32)``; actions outside are clipped, NaN or infinite ones raise
    ValueError.

    - ``control_mode="motor_position"``: the servo's angle command relative to the scenario's
      reference, ``θcmd = θref + a · offset_limit`` (``offset_limit`` rad, default 0.1). With
      ``a = 0`` the arm runs the scenario open loop.
    - ``control_mode="torque"``: motor torque ``u = a · u_max`` (N·m), bypassing the drive's
      position loop (needs ``motor="servo"``, i.e. motor dynamics).

    ## Observation Space

    ``Box(float32, (6,))``, what the rig measures plus the reference, each clipped to its bounds:

    | Num | Observation      | Unit  | Bounds         | Source                                     |
    |-----|------------------|-------|----------------|--------------------------------------------|
    | 0   | ``theta_m``      | rad   | ±2π            | outer encoder, quantized                   |
    | 1   | ``theta_m_rate`` | rad/s | ±100           | encoder backward difference, low-pass      |
    | 2   | ``torque``       | N·m   | ±full scale    | strain gauge Γ: noise, bias, ADC           |
    | 3   | ``theta_ref``    | rad   | ±2π            | scenario reference                         |
    | 4   | ``theta_ref_rate`` | rad/s | ±100         | scenario reference rate                    |
    | 5   | ``gripper``      | –     | [0, 1]         | 1 after a grasp, 0 after a release         |

    ## Rewards

    ``r = −[w_t ((θt − θref)/e0)² + w_v ((θm' − θt')/v0)² + w_u a²]`` at the end of each
    control step: tip tracking error, tip vibration (deflection rate) and effort, with the
    weights and scales of :class:`RewardParams` (defaults 1, 0.1, 0.01; e0 = 0.01 rad,
    v0 = 0.1 rad/s).

    ## Starting State

    At rest in static equilibrium with the motor at ``θref(0)``, the drive's integrator
    already holding the gravity torque; the strain-gauge bias of the episode is drawn from
    ``N(0, torque_bias_std²)``.

    ## Episode End

    Terminated when the true coupling torque exceeds ``strain_limit`` (N·m; the beam's safe
    strain) or the state becomes non-finite (``info["failure"]`` says which). Truncated at
    the scenario's duration (no ``max_episode_steps`` in the registration: the scenario
    sets the length).

    ## Arguments

    ``gym.make("FlexArm-v0", scenario="exp1", payload=None, motor="servo",
    control_mode="motor_position", noise=True, frame_skip=1)``; also ``link``,
    ``motor_params``, ``sensors`` (parameter dataclasses), ``reward_weights``,
    ``offset_limit``, ``strain_limit``, ``substeps`` (RK4 substeps per sample),
    ``scenario_kwargs`` and ``render_mode="rgb_array"``. ``reset(options={"payload": m,
    "scenario": name_or_Scenario})`` sets an exact benchmark case.

    ## Version History

    - v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        scenario: str | Scenario = "exp1",
        payload: float | str | None = None,
        motor: str = "servo",
        control_mode: str = "motor_position",
        noise: bool = True,
        frame_skip: int = 1,
        *,
        link: LinkParams | None = None,
        motor_params: MotorParams | None = None,
        sensors: SensorParams | None = None,
        reward_weights: RewardParams | None = None,
        offset_limit: float = 0.1,
        strain_limit: float = 45.0,
        substeps: int = 1,
        scenario_kwargs: dict[str, Any] | None = None,
        render_mode: str | None = None,
    ) -> None:
        if motor not in MOTOR_MODELS:
            raise ValueError(f"motor must be one of {MOTOR_MODELS}, got {motor!r}")
        if control_mode not in CONTROL_MODES:
            raise ValueError(f"control_mode must be one of {CONTROL_MODES}, got {control_mode!r}")
        if motor == "ideal" and control_mode == "torque":
            raise ValueError("control_mode='torque' needs motor='servo': the ideal motor has no dynamics")
        if int(frame_skip) != frame_skip or frame_skip < 1:
            raise ValueError(f"frame_skip must be a whole number >= 1, got {frame_skip!r}")
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps must be a whole number >= 1, got {substeps!r}")
        if not (math.isfinite(offset_limit) and offset_limit > 0):
            raise ValueError(f"offset_limit must be finite and > 0 rad, got {offset_limit!r}")
        if not (math.isfinite(strain_limit) and strain_limit > 0):
            raise ValueError(f"strain_limit must be finite and > 0 N·m, got {strain_limit!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.link = link or LinkParams()
        self.motor_params = motor_params or MotorParams()
        base_sensors = sensors or SensorParams()
        self.sensors = base_sensors if noise else base_sensors.noiseless()
        self.reward_weights = reward_weights or RewardParams()
        self.motor = motor
        self.control_mode = control_mode
        self.noise = bool(noise)
        self.frame_skip = int(frame_skip)
        self.substeps = int(substeps)
        self.offset_limit = float(offset_limit)
        self.strain_limit = float(strain_limit)
        self.render_mode = render_mode
        self.dt = self.sensors.dt * self.frame_skip
        self._scenario_spec = scenario
        self._payload_spec = payload
        self._scenario_kwargs = dict(scenario_kwargs or {})
        # Validate the scenario arguments now rather than at the first reset.
        make_scenario(scenario, payload, np.random.default_rng(0), **self._scenario_kwargs)

        fs = self.sensors.torque_full_scale
        high = np.array([2 * math.pi, 100.0, fs, 2 * math.pi, 100.0, 1.0], dtype=np.float32)
        low = -high
        low[5] = 0.0
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._obs_low = low.astype(float)
        self._obs_high = high.astype(float)
        self._obs_bounds = tuple(zip(self._obs_low.tolist(), self._obs_high.tolist()))
        self.scenario: Scenario | None = None
        # Strain-gauge noise, drawn from np_random in blocks (see _noise_sample).
        self._noise_values: list[float] = []
        self._noise_pos = 0
        self._noise_state: dict[str, Any] | None = None
        self._noise_left = 0

    # ------------------------------------------------------------------ random numbers
    @property
    def np_random(self) -> np.random.Generator:
        """The env's generator, placed just after the draws used so far (noise drawn ahead is put back)."""
        self._sync_noise()
        return gym.Env.np_random.fget(self)  # type: ignore[attr-defined]

    @np_random.setter
    def np_random(self, value: np.random.Generator) -> None:
        self._drop_noise()
        gym.Env.np_random.fset(self, value)  # type: ignore[attr-defined]

    def _noise_sample(self) -> float:
        """The next strain-gauge noise sample (N·m).

        Drawn ahead in blocks of up to :data:`NOISE_BLOCK` (at most to the episode's end): numpy
        Generators give the same stream for ``normal(size=k)`` as for ``k`` single draws, so the
        values are those of one draw per sample, at a fraction of the cost.
        """
        pos = self._noise_pos
        if pos >= len(self._noise_values):
            rng = gym.Env.np_random.fget(self)  # type: ignore[attr-defined]
            length = max(1, min(NOISE_BLOCK, self._noise_left))
            self._noise_state = rng.bit_generator.state
            self._noise_values = rng.normal(0.0, self.sensors.torque_noise_std, size=length).tolist()
            self._noise_left -= length
            pos = 0
        self._noise_pos = pos + 1
        return self._noise_values[pos]

    def _sync_noise(self) -> None:
        """Put the generator back just after the noise samples used of the current block."""
        state, used, length = self._noise_state, self._noise_pos, len(self._noise_values)
        self._drop_noise()
        if state is None or used == length:
            return
        self._noise_left += length - used
        rng = gym.Env.np_random.fget(self)  # type: ignore[attr-defined]
        rng.bit_generator.state = state
        if used:
            rng.normal(0.0, self.sensors.torque_noise_std, size=used)

    def _drop_noise(self) -> None:
        self._noise_values, self._noise_pos, self._noise_state = [], 0, None

    # ------------------------------------------------------------------ reset
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        self._sync_noise()
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"payload", "scenario"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; use 'payload' and 'scenario'")
        spec = options.get("scenario", self._scenario_spec)
        payload = options.get("payload", self._payload_spec)
        kwargs = self._scenario_kwargs if spec == self._scenario_spec else {}
        scenario = make_scenario(spec, payload, self.np_random, **kwargs)
        self.scenario = scenario

        plan = plan_episode(scenario, self.sensors.dt)
        self._n_steps = plan.n_steps
        self._ref, self._ref_rate, self._ref_accel = plan.table.tolist()
        self._events = plan.events
        self._hits = plan.hits
        if self.motor == "ideal":  # the reference at every RK4 stage, looked up instead of evaluated
            stages = stage_table(scenario.reference, plan.n_steps, self.sensors.dt, self.substeps)
            self._stage_angle, self._stage_rate = stages[0].tolist(), stages[1].tolist()

        self._mass = scenario.payload
        self._x, self._integral, gamma0 = initial_conditions(self._ref[0], self._mass, self.link, self.motor_params)
        self._step = 0
        self._gripper = 0.0
        self._bias = float(self.np_random.normal(0.0, self.sensors.torque_bias_std)) if self.noise else 0.0
        self._noise_left = self._n_steps + 1  # one sample per sensor sample, the reset's included
        self._theta_read = sensor_model.read_encoder(self._x[0], self.sensors, math)
        self._rate = 0.0
        self._torque_read = self._read_torque()
        self._motor_torque = gamma0
        return self._observation(), self._info(False, None)

    # ------------------------------------------------------------------ step
    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.scenario is None:
            raise RuntimeError("call reset() before step()")
        a = _action_value(action)
        changed = False
        event_kind = None
        failure = None
        for _ in range(self.frame_skip):
            if self._step >= self._n_steps:
                break
            i = self._step
            if i in self._events or i in self._hits:
                kind = self._apply_events()
                if kind is not None:
                    changed, event_kind = True, kind
            self._advance(a)
            x = self._x
            if not (isfinite(x[0]) and isfinite(x[1]) and isfinite(x[2]) and isfinite(x[3])):
                failure = "non-finite state"
                break
            if abs(dynamics.coupling_torque(x[0], x[2], self.link)) > self.strain_limit:
                failure = "strain limit"
                break
        theta_m, theta_m_dot, theta_t, theta_t_dot = self._x
        if failure == "non-finite state":
            r = -1e3
        else:
            r = reward(theta_t - self._ref[self._step], theta_m_dot - theta_t_dot, a, self.reward_weights)
        terminated = failure is not None
        truncated = not terminated and self._step >= self._n_steps
        return self._observation(), float(r), terminated, truncated, self._info(changed, event_kind, failure)

    def _apply_events(self) -> str | None:
        x, i = self._x, self._step
        rate, self._mass, self._gripper, kind = apply_events(
            x[3], self._mass, self._gripper, self._hits.get(i, ()), self._events.get(i, ()), self.link
        )
        self._x = (x[0], x[1], x[2], rate)
        return kind

    def _advance(self, a: float) -> None:
        """One sensor sample: drive, RK4 over ``dt``, then the sensors read."""
        i, dt, motor = self._step, self.sensors.dt, self.motor_params
        if self.control_mode == "torque":
            torque = a * motor.torque_limit
            self._x = dynamics.step_torque_components(
                self._x, self._mass, torque, dt, self.link, motor, self.substeps, math
            )
        elif self.motor == "servo":
            torque, self._integral = dynamics.servo_torque(
                self._ref[i] + a * self.offset_limit,
                self._ref_rate[i],
                self._ref_accel[i],
                self._x[0],
                self._x[1],
                self._integral,
                dt,
                motor,
                math,
            )
            self._x = dynamics.step_torque_components(
                self._x, self._mass, torque, dt, self.link, motor, self.substeps, math
            )
        else:
            self._x = dynamics.step_prescribed_stages(
                self._x,
                self._mass,
                self._stage_angle,
                self._stage_rate,
                i * (3 * self.substeps + 1),
                a * self.offset_limit,
                dt,
                self.link,
                self.substeps,
                math,
            )
            gamma = dynamics.coupling_torque(self._x[0], self._x[2], self.link)
            torque = dynamics.ideal_motor_torque(self._x[1], self._ref_accel[i + 1], gamma, motor, math)
        self._motor_torque = torque
        self._step = i + 1
        previous = self._theta_read
        self._theta_read = sensor_model.read_encoder(self._x[0], self.sensors, math)
        self._rate = sensor_model.filter_rate(self._rate, self._theta_read, previous, dt, self.sensors)
        self._torque_read = self._read_torque()

    def _read_torque(self) -> float:
        gamma = dynamics.coupling_torque(self._x[0], self._x[2], self.link)
        noise = self._noise_sample() if self.noise else 0.0
        return sensor_model.read_torque(gamma, self._bias, noise, self.sensors, math)

    # ------------------------------------------------------------------ outputs
    @property
    def measurements(self) -> np.ndarray:
        """The current observation in float64, before the cast to the float32 space (units as the table)."""
        return np.array(self._measurement_values())

    def _measurement_values(self) -> list[float]:
        # Python floats, clipped to the bounds (inf lands on a bound); NaN (a non-finite state) -> 0.
        i = self._step
        (l0, h0), (l1, h1), (l2, h2), (l3, h3), (l4, h4), (l5, h5) = self._obs_bounds
        m, r, g = self._theta_read, self._rate, self._torque_read
        q, dq, grip = self._ref[i], self._ref_rate[i], self._gripper
        values = [
            h0 if m > h0 else (l0 if m < l0 else m),
            h1 if r > h1 else (l1 if r < l1 else r),
            h2 if g > h2 else (l2 if g < l2 else g),
            h3 if q > h3 else (l3 if q < l3 else q),
            h4 if dq > h4 else (l4 if dq < l4 else dq),
            h5 if grip > h5 else (l5 if grip < l5 else grip),
        ]
        if m != m or r != r or g != g:
            values = [0.0 if v != v else v for v in values]
        return values

    def _observation(self) -> np.ndarray:
        return np.array(self._measurement_values(), dtype=np.float32)

    def _info(self, changed: bool, kind: str | None, failure: str | None = None) -> dict[str, Any]:
        theta_m, theta_m_dot, theta_t, theta_t_dot = self._x
        info = {
            "time": self._step * self.sensors.dt,
            "payload": self._mass,
            "theta_t": theta_t,
            "theta_t_dot": theta_t_dot,
            "theta_m_true": theta_m,
            "torque_true": dynamics.coupling_torque(theta_m, theta_t, self.link),
            "motor_torque": self._motor_torque,
            "payload_changed": changed,
            "event": kind,
        }
        if failure is not None:
            info["failure"] = failure
        return info

    @property
    def state(self) -> np.ndarray:
        """True plant state ``[θm, θm', θt, θt']`` (rad, rad/s): an oracle, not an observation."""
        return np.array(self._x)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        from flexarm_env.render import draw_arm

        return draw_arm(self._x[0], self._x[2], self._ref[self._step], self._mass, self.link)
