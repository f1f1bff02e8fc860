"""The FlexArm-v1 Gymnasium environment: a thin shell around the plant, the sensors and the scenarios."""

from __future__ import annotations

import math
from math import isfinite
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from flexarm_env import dynamics
from flexarm_env import sensors as sensor_model
from flexarm_env.config import EnvConfig, build_config, check_payload
from flexarm_env.episode import ScenarioCache, check_frame_skip, initial_conditions, plan_episode, stage_lists
from flexarm_env.noise import NoiseStreams, sensor_generator
from flexarm_env.params import RewardParams, SensorParams
from flexarm_env.scenarios import Scenario, make_scenario

OBS_NAMES = ("theta_m", "theta_m_rate", "torque", "theta_ref", "theta_ref_rate", "gripper", "torque_fresh")


def observation_bounds(sensors: SensorParams) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of the observation (float64, units of :data:`OBS_NAMES`)."""
    fs = sensors.torque_full_scale
    high = np.array([2 * math.pi, 100.0, fs, 2 * math.pi, 100.0, 1.0, 1.0])
    low = -high
    low[5] = low[6] = 0.0
    return low, high


def reward(tip_error: Any, deflection_rate: Any, action: Any, weights: RewardParams) -> Any:
    """Per-step reward ``−[w_t (e/e0)² + w_v (δ'/v0)² + w_u a²]`` (dimensionless), floats or arrays."""
    return -(
        weights.tracking * (tip_error / weights.tracking_scale) ** 2
        + weights.vibration * (deflection_rate / weights.vibration_scale) ** 2
        + weights.effort * action**2
    )


def action_value(action: Any) -> float:
    """The one action value as a float clipped to [-1, 1]; ValueError if not one finite number."""
    if isinstance(action, np.ndarray) and action.size == 1 and action.dtype.kind == "f":
        value = float(action.item())
    else:
        a = np.asarray(action)
        if a.dtype.kind not in "iuf" or a.size != 1:
            raise ValueError(f"action must hold one number, got {action!r}")
        value = float(a.reshape(-1)[0])
    if not math.isfinite(value):
        raise ValueError(f"action must be finite, got {action!r}")
    return min(max(value, -1.0), 1.0)


class FlexArmEnv(gym.Env):
    """Single-link flexible arm in a vertical plane under gravity, with a changing tip payload.

    ## Description

    A flexible beam of length ``l`` and stiffness ``c`` carries a payload ``m`` at its tip and is
    driven at its base by a geared DC motor behind a position drive (the paper's Maxon EPOS). On the
    ``paper`` tier the beam is massless and obeys paper eq. (1),
    ``c (θm − θt) = m l² θt'' + ν θt' + m g l cos θt``; on the ``rig`` and ``hard`` tiers it has
    its own mass and higher modes, the gear has backlash and the strain gauge's channel drifts,
    picks up mains and lags (:mod:`flexarm_env.presets`). Angles are from the horizontal,
    positive upward. The episode follows a scenario: one of the paper's three experiments
    (``exp1``, ``exp2``, ``exp3``), ``pick_and_place`` with payload swaps, or ``mix``. The rig's
    sensors are simulated: the outer encoder (θm, the link base) and the strain gauge (Γ). The
    tip angle and the payload are not observed; they are in ``info`` for scoring.

    ## Action Space

    ``Box(-1, 1, (1,), float32)``; actions outside are clipped, NaN, infinite or non-numeric
    ones raise ValueError.

    - ``control_mode="motor_position"``: the drive's angle command relative to the scenario's
      reference, ``θcmd = θref + δ``, the offset ``δ`` moving towards ``a · offset_limit``
      (``offset_limit`` rad, default 0.025) by at most ``offset_rate`` (rad/s, default 2). With
      ``a = 0`` the arm runs the scenario open loop.
    - ``control_mode="torque"``: motor torque ``u = a · u_max`` (N·m), bypassing the drive's
      position loop (needs ``motor="servo"``, i.e. motor dynamics).

    ## Observation Space

    ``Box(float32, (7,))``, what the rig measures plus the reference, each clipped to its
    bounds; every observation lies in the space, on every tier:

    | Num | Observation        | Unit  | Bounds      | Source                                         |
    |-----|--------------------|-------|-------------|------------------------------------------------|
    | 0   | ``theta_m``        | rad   | ±2π         | outer encoder (link base), quantized           |
    | 1   | ``theta_m_rate``   | rad/s | ±100        | encoder backward difference, low-pass          |
    | 2   | ``torque``         | N·m   | ±full scale | strain gauge Γ, sample-and-hold (see below)    |
    | 3   | ``theta_ref``      | rad   | ±2π         | scenario reference                             |
    | 4   | ``theta_ref_rate`` | rad/s | ±100        | scenario reference rate                        |
    | 5   | ``gripper``        | –     | [0, 1]      | the gripper as commanded, 0 or 1 (see below)   |
    | 6   | ``torque_fresh``   | –     | [0, 1]      | 1 when ``torque`` is a new reading, 0 when held |

    ``torque`` reads the strain gauge through a sample-and-hold, as a DAQ does: during a dropout
    of the gauge's channel (the ``hard`` tier's faults) it holds the last reading before the
    dropout and ``torque_fresh`` is 0. An estimator must not take a held value for a sample:
    :class:`~flexarm_env.Recording` and ``record`` keep the raw channel, NaN during a dropout.
    A stuck reading (another fault) is fresh: the DAQ cannot tell it.

    ``gripper`` is the gripper's state as commanded: 1 while it holds a payload it took (from a
    shown grasp to the release that follows), 0 otherwise. A grasp or release that is not
    ``blind`` changes it; a blind one (an object taken or put down without the gripper, see
    :func:`~flexarm_env.scenarios.pick_and_place`) does not. A leak never changes it.

    ## Rewards

    ``r = −[w_t ((θt − θref)/e0)² + w_v ((θb' − θt')/v0)² + w_u a²]`` at the end of each
    control step: tip tracking error, tip vibration (deflection rate, ``θb`` the link base) and
    effort, with the weights and scales of :class:`~flexarm_env.params.RewardParams` (defaults
    1, 0.1, 0.01; e0 = 0.01 rad, v0 = 0.1 rad/s).

    ## Starting State

    At rest in static equilibrium with the motor at ``θref(0)``, the drive's integrator
    already holding the gravity torque; the strain gauge's tare bias of the episode is drawn from
    ``N(0, torque_bias_std²)``.

    ## Episode End

    Terminated when the true base torque exceeds ``strain_limit`` (N·m; the beam's safe
    strain) or the state becomes non-finite (``info["failure"]`` says which). Truncated at
    the scenario's duration (no ``max_episode_steps`` in the registration: the scenario
    sets the length).

    ## Arguments

    ``gym.make("FlexArm-v1", scenario="exp1", payload=None, motor="servo",
    control_mode="motor_position", noise=True, frame_skip=1, preset="paper")``; or
    ``config=EnvConfig(...)``; and any other :class:`~flexarm_env.config.EnvConfig` field
    (``link``, ``motor_params``, ``sensors``, ``faults``, ``reward_weights``, ``offset_limit``,
    ``strain_limit``, ``substeps``, ``scenario_kwargs``, ``render_mode``), each replacing the
    preset's. ``reset(options={"payload": m, "scenario": name_or_Scenario})`` sets an exact
    benchmark case.

    ## Version History

    - v1: the observation has a seventh entry, ``torque_fresh``, and its torque holds the last
      reading during a gauge dropout (it was NaN, outside the observation space). The ``hard``
      tier's blind swaps hide an object from the gripper flag from its grasp to its release (a
      grasp and its release were blind independently, so that a shown release could leave the
      flag at 0 and a blind one at 1 with no payload).
    - v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        scenario: str | Scenario | None = None,
        payload: float | str | None = None,
        motor: str | None = None,
        control_mode: str | None = None,
        noise: bool | None = None,
        frame_skip: int | None = None,
        *,
        config: EnvConfig | None = None,
        preset: str | None = None,
        **fields: Any,
    ) -> None:
        cfg = build_config(
            config,
            preset,
            scenario=scenario,
            payload=payload,
            motor=motor,
            control_mode=control_mode,
            noise=noise,
            frame_skip=frame_skip,
            **fields,
        )
        #: The validated configuration.
        self.config = cfg
        self.link, self.motor_params, self.sensors = cfg.link, cfg.motor_params, cfg.effective_sensors
        self.reward_weights = cfg.reward_weights
        self.motor, self.control_mode, self.noise = cfg.motor, cfg.control_mode, cfg.noise
        self.frame_skip, self.substeps = cfg.frame_skip, cfg.rk4_substeps
        self.offset_limit, self.strain_limit = cfg.offset_limit, cfg.strain_limit
        self.offset_rate = cfg.offset_rate
        self._max_step = cfg.offset_rate * cfg.sensors.dt  # the offset's largest change per sample (rad)
        self.render_mode = cfg.render_mode
        self.dt = cfg.dt
        low, high = observation_bounds(self.sensors)
        self.observation_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._obs_bounds = tuple(zip(low.tolist(), high.tolist()))
        self.scenario: Scenario | None = None
        if cfg.lumped and cfg.paper_sensors:
            # The paper tier on Python floats: the kernels of dynamics.py with xp=math.
            self._batch = None
            probe = make_scenario(
                cfg.scenario, cfg.payload, np.random.default_rng(0), **cfg.scenario_arguments(cfg.scenario)
            )
            probe_plan = plan_episode(probe, self.sensors.dt)
            check_frame_skip(probe_plan, self.frame_skip, probe, self.sensors.dt)
            initial_conditions(
                float(probe_plan.table[0, 0]), probe.payload, self.link, self.motor_params
            )  # ValueError now, if the beam cannot hold the payload at rest
            self._sigma = self.sensors.torque_noise_std
            self._sensor_rng: np.random.Generator | None = None
            self._scenarios = ScenarioCache()
        else:
            # Every other tier is the vector env with one arm: one code path for both.
            from flexarm_env.vector_env import FlexArmVectorEnv

            self._batch = FlexArmVectorEnv(1, config=cfg, backend="numpy")
        self._noise = NoiseStreams(1, (self.sensors.torque_noise_std,) if cfg.noise else ())

    # ------------------------------------------------------------------ random numbers
    @property
    def np_random(self) -> np.random.Generator:
        """The env's episode generator: scenario and per-episode sensor draws (the sensor stream is its own)."""
        if self._batch is not None:
            rng = self._batch._rngs[0]
            if rng is None:
                self._batch._seed_arm(0, None)
                rng = self._batch._rngs[0]
            return rng  # type: ignore[return-value]
        if self._np_random is None:
            self._np_random, self._np_random_seed = seeding.np_random()
            self._sensor_rng = sensor_generator(self._np_random)
            self._noise.restart(0)
        return self._np_random

    @np_random.setter
    def np_random(self, value: np.random.Generator) -> None:
        if self._batch is not None:
            self._batch._rngs[0], self._batch._seeds[0] = value, None
            self._batch._sensor_rngs[0] = sensor_generator(value)
            self._batch.noise_streams.restart(0)
        self._np_random, self._np_random_seed = value, -1
        self._sensor_rng = sensor_generator(value)
        self._noise.restart(0)

    # ------------------------------------------------------------------ reset
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        options = dict(options or {})
        unknown = set(options) - {"payload", "scenario"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; use 'payload' and 'scenario'")
        if "payload" in options:
            check_payload(options["payload"], link=self.link)
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed must be None or a whole number >= 0, got {seed!r}")
        if self._batch is not None:
            obs, info = self._batch.reset(seed=None if seed is None else [int(seed)], options=options)
            self._np_random, self._np_random_seed = self._batch._rngs[0], self._batch._np_random_seed_of(0)
            self.scenario = self._batch.scenarios[0]
            return obs[0], self._unbatch(info)
        cfg = self.config
        spec = options.get("scenario", cfg.scenario)
        payload = options.get("payload", cfg.payload)
        kwargs = cfg.scenario_arguments(spec) if isinstance(spec, (str, Scenario)) else {}
        fresh = seed is not None or self._np_random is None
        if fresh:
            rng, new_seed = seeding.np_random(None if seed is None else int(seed))
            sensor_rng = sensor_generator(rng)
        else:
            # Set with self._np_random, which is not None here.
            assert self._np_random is not None and self._np_random_seed is not None and self._sensor_rng is not None
            rng, new_seed, sensor_rng = self._np_random, self._np_random_seed, self._sensor_rng
            state = rng.bit_generator.state
        try:
            scenario = self._scenarios.get(spec, payload, rng, kwargs)
            plan = plan_episode(scenario, self.sensors.dt)
            check_frame_skip(plan, self.frame_skip, scenario, self.sensors.dt)
            start = initial_conditions(plan.lists[0][0], scenario.payload, self.link, self.motor_params)
        except Exception:
            if not fresh:
                rng.bit_generator.state = state  # a failing reset changes nothing
            raise
        if sensor_rng is not self._sensor_rng:
            self._sensor_rng = sensor_rng
            self._noise.restart(0)
        self._np_random, self._np_random_seed = rng, new_seed
        self.scenario = scenario
        self._n_steps = plan.n_steps
        self._ref, self._ref_rate, self._ref_accel = plan.lists
        self._events = plan.events
        self._hits = plan.hits
        if self.motor == "ideal":  # the reference at every RK4 stage, looked up instead of evaluated
            self._stage_angle, self._stage_rate = stage_lists(
                scenario.reference, plan.n_steps, self.sensors.dt, self.substeps
            )

        self._mass = scenario.payload
        self._x, self._integral, gamma0 = start
        self._step = 0
        self._gripper = 0.0
        self._ramp_until, self._ramp_rate = -1, 0.0
        self._offset = 0.0
        # the tare bias: the sensor stream's next value, in units of its standard deviation
        self._bias = self.sensors.torque_bias_std * self._noise.take_one(sensor_rng) if self.noise else 0.0
        self._theta_read = sensor_model.read_encoder(self._x[0], self.sensors, math)
        self._rate = 0.0
        self._torque_read = self._read_torque()
        self._motor_torque = gamma0
        return self._observation(), self._info(False, None)

    def _unbatch(self, info: dict[str, Any]) -> dict[str, Any]:
        """The single env's info from the one-arm vector env's batched info."""
        out = {}
        for key, value in info.items():
            if key.startswith("_"):
                continue
            item = value[0]
            if key == "failure" and item is None:
                continue
            out[key] = item.item() if isinstance(item, np.generic) else item
        return out

    # ------------------------------------------------------------------ step
    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.scenario is None:
            raise RuntimeError("call reset() before step()")
        a = action_value(action)
        if self._batch is not None:
            obs, rewards, ended, cut, info = self._batch.step(np.array([[a]]))
            return obs[0], float(rewards[0]), bool(ended[0]), bool(cut[0]), self._unbatch(info)
        changed = False
        event_kind = None
        failure = None
        for _ in range(self.frame_skip):
            if self._step >= self._n_steps:
                break
            i = self._step
            if i in self._events or i in self._hits:
                kind = self._apply_events()
                if kind is not None and kind != "leak":
                    changed, event_kind = True, kind
            if i < self._ramp_until:
                self._mass += self._ramp_rate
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
        from flexarm_env.episode import apply_events

        x, i = self._x, self._step
        events = self._events.get(i, ())
        rate, self._mass, self._gripper, kind = apply_events(
            x[3], self._mass, self._gripper, self._hits.get(i, ()), events, self.link
        )
        self._x = (x[0], x[1], x[2], rate)
        for event in events:
            if event.kind == "leak":
                samples = max(1, int(round(event.duration / self.sensors.dt)))
                self._ramp_until, self._ramp_rate = i + samples, (event.mass - self._mass) / samples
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
            self._offset = dynamics.slew_offset(self._offset, a * self.offset_limit, self._max_step, math)
            torque, self._integral = dynamics.servo_torque(
                self._ref[i] + self._offset,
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
            self._offset = dynamics.slew_offset(self._offset, a * self.offset_limit, self._max_step, math)
            self._x = dynamics.step_prescribed_stages(
                self._x,
                self._mass,
                self._stage_angle,
                self._stage_rate,
                i * (3 * self.substeps + 1),
                self._offset,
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
        if not self.noise:
            return sensor_model.read_torque(gamma, self._bias, 0.0, self.sensors, math)
        assert self._sensor_rng is not None  # drawn at every reset
        noise = self._sigma * self._noise.take_one(self._sensor_rng)
        return sensor_model.read_torque(gamma, self._bias, noise, self.sensors, math)

    # ------------------------------------------------------------------ outputs
    @property
    def measurements(self) -> np.ndarray:
        """The current observation in float64, before the cast to the float32 space (units as the table).

        Its torque is held during a dropout, as the observation's is: where ``torque_fresh``
        (entry 6) is 0, the raw gauge reading is NaN.
        """
        if self._batch is not None:
            b = self._batch
            x = b.state[0]
            nonfinite = None if np.isfinite(x).all() else np.ones(1, dtype=bool)
            return b._observation_values(nonfinite)[0]
        return np.array(self._measurement_values())

    def _measurement_values(self) -> list[float]:
        # Python floats, clipped to the bounds (inf lands on a bound); NaN (a non-finite state) -> 0.
        # The paper tier's gauge never drops out: its torque is always fresh.
        i = self._step
        (l0, h0), (l1, h1), (l2, h2), (l3, h3), (l4, h4), (l5, h5), _ = self._obs_bounds
        m, r, g = self._theta_read, self._rate, self._torque_read
        q, dq, grip = self._ref[i], self._ref_rate[i], self._gripper
        values = [
            h0 if m > h0 else (l0 if m < l0 else m),
            h1 if r > h1 else (l1 if r < l1 else r),
            h2 if g > h2 else (l2 if g < l2 else g),
            h3 if q > h3 else (l3 if q < l3 else q),
            h4 if dq > h4 else (l4 if dq < l4 else dq),
            h5 if grip > h5 else (l5 if grip < l5 else grip),
            1.0,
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
        """True plant state (``[θm, θm', θt, θt']`` on the paper tier; see :mod:`flexarm_env.beam`): an oracle."""
        if self._batch is not None:
            return self._batch.state[0]
        return np.array(self._x)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        if self._batch is not None:
            return self._batch.render()[0]  # type: ignore[index]
        from flexarm_env.render import draw_arm

        return draw_arm(self._x[0], self._x[2], self._ref[self._step], self._mass, self.link)


__all__ = ["OBS_NAMES", "FlexArmEnv", "RewardParams", "action_value", "observation_bounds", "reward"]
