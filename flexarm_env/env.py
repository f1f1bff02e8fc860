"""The FlexArm-v1 Gymnasium environment: the one-arm view of the engine.

The engine is :class:`~flexarm_env.vector_env.FlexArmVectorEnv` (plant, sensors, scenarios,
episode bookkeeping, with a numpy and a compiled sample step); the task (observation bounds,
action, reward) is :mod:`flexarm_env.task`. This module holds no simulator of its own.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import logger

from flexarm_env.config import EnvConfig, check_payload
from flexarm_env.params import RewardParams
from flexarm_env.presets import build_config
from flexarm_env.scenarios import Scenario
from flexarm_env.task import OBS_NAMES, action_value, observation_bounds, reward
from flexarm_env.vector_env import FlexArmVectorEnv, check_seed

#: The warning of a step after the episode's end (once per episode).
ENDED_WARNING = (
    "You are calling 'step()' even though this environment has already returned terminated = True or "
    "truncated = True. The episode stays ended (reward 0, the last observation); call 'reset()' to start "
    "a new one."
)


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

    A ``step()`` after the episode has ended (either flag True) warns, once per episode, as
    Gymnasium's classic-control envs do, and stays ended: the arm does not move, and the step
    returns the last observation, reward 0 and the same flags and info, on every tier. Call
    ``reset()`` to start a new episode.

    ## Arguments

    ``gym.make("FlexArm-v1", scenario="exp1", payload=None, motor="servo",
    control_mode="motor_position", noise=True, frame_skip=1, preset="paper")``; or
    ``config=EnvConfig(...)``; and any other :class:`~flexarm_env.config.EnvConfig` field
    (``link``, ``motor_params``, ``sensors``, ``faults``, ``reward_weights``, ``offset_limit``,
    ``strain_limit``, ``substeps``, ``scenario_kwargs``, ``render_mode``), each replacing the
    preset's. ``reset(options={"payload": m, "scenario": name_or_Scenario})`` sets an exact
    benchmark case. ``backend`` (``"auto"``, ``"numpy"`` or ``"compiled"``) picks the
    engine's sample step as for :class:`~flexarm_env.vector_env.FlexArmVectorEnv`; the
    attribute ``backend`` tells which one runs.

    ## Engine

    The env is :class:`~flexarm_env.vector_env.FlexArmVectorEnv` with one arm (the attribute
    ``engine``), on every tier: one code path for the episode, whose backends differ only in
    the sample step. This shell unbatches its outputs and keeps an ended episode ended.

    ## Version History

    - v1 (later still): the compiled kernel on every tier; on ``rig`` and ``hard`` the beam's
      friction and sums are computed in a fixed order (results change below 1e-13 of a state,
      which closed loops with quantized sensors can carry to the noise level of small metrics);
      on ``hard`` a stuck reading that starts during a dropout repeats the last good reading (it
      repeated the dropout's NaN, outside the observation space).
    - v1 (later): one engine on every tier. A step after the episode's end warns and stays
      ended on every tier (on ``rig`` and ``hard`` it silently started a new episode).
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
        backend: str = "auto",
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
        #: The engine: the vector env with one arm.
        self.engine = engine = FlexArmVectorEnv(1, config=cfg, backend=backend)
        #: The validated configuration.
        self.config = cfg
        self.link, self.motor_params, self.sensors = cfg.link, cfg.motor_params, cfg.effective_sensors
        self.reward_weights = cfg.reward_weights
        self.motor, self.control_mode, self.noise = cfg.motor, cfg.control_mode, cfg.noise
        self.frame_skip, self.substeps = cfg.frame_skip, cfg.rk4_substeps
        self.offset_limit, self.strain_limit = cfg.offset_limit, cfg.strain_limit
        self.offset_rate = cfg.offset_rate
        self.render_mode = cfg.render_mode
        self.dt = cfg.dt
        #: The engine's backend: ``"numpy"`` or ``"compiled"``.
        self.backend = engine.backend
        self.observation_space = engine.single_observation_space
        self.action_space = engine.single_action_space
        self.scenario: Scenario | None = None
        # The last step's outputs once the episode has ended (None while it runs), and whether it warned.
        self._ended: tuple[np.ndarray, bool, bool, dict[str, Any]] | None = None
        self._warned = False

    # ------------------------------------------------------------------ random numbers
    @property
    def np_random(self) -> np.random.Generator:
        """The env's episode generator: scenario and per-episode sensor draws (the sensor stream is its own)."""
        return self.engine.generator(0)

    @np_random.setter
    def np_random(self, value: np.random.Generator) -> None:
        self.engine.set_generator(0, value)
        self._np_random, self._np_random_seed = value, -1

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
        seed = check_seed(seed)
        engine = self.engine
        obs, info = engine.reset_arm(seed, options)
        self._np_random, self._np_random_seed = engine.generator(0), engine.np_random_seed[0]
        self.scenario = engine.scenarios[0]
        self._ended, self._warned = None, False
        return obs, info

    # ------------------------------------------------------------------ step
    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.scenario is None:
            raise RuntimeError("call reset() before step()")
        a = action_value(action)
        if self._ended is not None:
            if not self._warned:
                logger.warn(ENDED_WARNING)
                self._warned = True
            obs, terminated, truncated, info = self._ended
            return obs.copy(), 0.0, terminated, truncated, dict(info)
        obs, r, terminated, truncated, info = self.engine.step_arm(a)
        if terminated or truncated:
            self._ended = (obs.copy(), terminated, truncated, dict(info))
        return obs, r, terminated, truncated, info

    # ------------------------------------------------------------------ outputs
    @property
    def measurements(self) -> np.ndarray:
        """The current observation in float64, before the cast to the float32 space (units as the table).

        Its torque is held during a dropout, as the observation's is: where ``torque_fresh``
        (entry 6) is 0, the raw gauge reading
        (:attr:`~flexarm_env.vector_env.FlexArmVectorEnv.gauge_reading`) is NaN.
        """
        return self.engine.measurements[0]

    @property
    def state(self) -> np.ndarray:
        """True plant state (``[θm, θm', θt, θt']`` on the paper tier; see :mod:`flexarm_env.beam`): an oracle."""
        return self.engine.state[0]

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self.engine.render()[0]  # type: ignore[index]


__all__ = ["OBS_NAMES", "FlexArmEnv", "RewardParams", "action_value", "observation_bounds", "reward"]
