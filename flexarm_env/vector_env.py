"""A native batched FlexArm-v1: N arms stepped together by the batched kernels of the plant.

``gym.make_vec("FlexArm-v1", num_envs=N, vectorization_mode="vector_entry_point")`` builds a
:class:`FlexArmVectorEnv`. Its configuration is an :class:`~flexarm_env.config.EnvConfig` (a tier of
:mod:`flexarm_env.presets` plus explicit arguments), the same as the single env's. It runs the
plant of :mod:`flexarm_env.plant`, the sensors of :mod:`flexarm_env.sensors`, the noise streams of
:mod:`flexarm_env.noise` and the bookkeeping of :mod:`flexarm_env.episode` on arrays of shape
``(N,)``, so its trajectories equal those of N single envs with the same seeds: sub-env ``i`` owns a
generator seeded as ``FlexArmEnv.reset(seed=seed + i)`` seeds it, exactly as Gymnasium's
``SyncVectorEnv`` does, and draws from it in the same order (scenario draws, the sensors'
per-episode draws, one noise sample per sensor sample). It is the engine of the single env too:
:class:`~flexarm_env.env.FlexArmEnv` is this env with one arm, on every tier. Recordings and
rollouts read it through its public read API, never its private fields:
:attr:`~flexarm_env.vector_env.FlexArmVectorEnv.measurements`,
:attr:`~flexarm_env.vector_env.FlexArmVectorEnv.encoder_reading`,
:attr:`~flexarm_env.vector_env.FlexArmVectorEnv.gauge_reading`,
:attr:`~flexarm_env.vector_env.FlexArmVectorEnv.reference`,
:attr:`~flexarm_env.vector_env.FlexArmVectorEnv.sample_index` and
:meth:`~flexarm_env.vector_env.FlexArmVectorEnv.current_info`.

``backend="compiled"`` (what the default ``"auto"`` picks where the kernel is built, on every tier)
replaces the numpy kernels of a sample step by the optional C kernel of :mod:`flexarm_env.compiled`
(a transcription of the same functions, held to them by ``tests/test_compiled.py``); the
bookkeeping, seeding, noise streams, events and the gauge's fault schedules are the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from flexarm_env import compiled, dynamics
from flexarm_env import sensors as sensor_model
from flexarm_env.config import INTEGER_TYPES, EnvConfig, check_payload
from flexarm_env.episode import ScenarioCache, check_frame_skip, plan_episode, stage_table
from flexarm_env.noise import NoiseStreams, sensor_generator
from flexarm_env.plant import LumpedPlant, make_plant
from flexarm_env.presets import build_config
from flexarm_env.scenarios import Scenario
from flexarm_env.task import ActionBox, observation_bounds, reward

#: The info keys with their ``_key`` masks, in the order :meth:`FlexArmVectorEnv._infos` fills them.
_INFO_KEYS = tuple((key, f"_{key}") for key in (*compiled.INFO_ROWS, "payload_changed", "event"))
#: Columns of reference tables kept beyond those in use before they are compacted (~2 MB).
_TABLE_SLACK = 1 << 16
_NEVER = np.iinfo(np.int64).max
#: Episode starts (:class:`_EpisodeStart`) a vector env keeps before it forgets them all.
_STARTS_KEPT = 256


@dataclass(frozen=True)
class _EpisodeStart:
    """What an episode's start takes from its reference and payload alone, for every arm that starts so.

    ``table`` and ``stages`` are the episode's reference and stage tables (kept, so that the
    ``id`` of ``table`` keys this start while it lives); ``state``, ``integral`` (rad·s) and
    ``torque`` (N·m) the plant's rest (:meth:`~flexarm_env.plant.LumpedPlant.equilibrium`);
    ``theta_read`` the encoder's reading there (rad); ``data`` the plant's per-arm data of one arm
    of ``payload`` (kg); ``gamma`` the true gauge torque at rest (N·m); ``template`` all of
    those values of one arm in the compiled kernel's order (:meth:`~flexarm_env.compiled.Kernel.reset`).
    """

    table: np.ndarray
    stages: np.ndarray | None
    payload: float
    state: tuple[float, ...]
    integral: float
    torque: float
    theta_read: float
    data: Any
    gamma: float
    template: np.ndarray


BACKENDS = ("auto", "numpy", "compiled")


def _failures(terminated: np.ndarray, nonfinite: np.ndarray) -> np.ndarray:
    """The info's ``failure`` of a step: the reason of each terminated arm (a few), None elsewhere."""
    failure = np.empty(terminated.size, dtype=object)  # None everywhere (an object array starts so)
    for i in terminated.nonzero()[0].tolist():
        failure[i] = "non-finite state" if nonfinite[i] else "strain limit"
    return failure


def check_seed(seed: Any, name: str = "seed") -> int | None:
    """``seed`` as an int >= 0, or None; ValueError naming it otherwise."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, INTEGER_TYPES) or int(seed) < 0:
        raise ValueError(f"{name} must be None or a whole number >= 0, got {seed!r}")
    return int(seed)


class FlexArmVectorEnv(VectorEnv):
    """``num_envs`` FlexArm-v1 arms in one batch, with next-step autoreset.

    ## Description

    The plant, sensors, scenarios, actions, observations, rewards and episode ends of
    :class:`~flexarm_env.env.FlexArmEnv`, for ``num_envs`` independent arms. Each sub-env
    has its own scenario draw (``pick_and_place`` draws its own masses), payload schedule,
    sensor errors and episode clock.

    ## Action Space

    ``Box(-1, 1, (num_envs, 1), float32)``; a ``(num_envs,)`` array is accepted too.

    ## Observation Space

    ``Box(float32, (num_envs, 7))``: the rows of the single env's observation (the gauge's
    torque through a sample-and-hold and its ``torque_fresh`` flag; the gripper's commanded
    state).

    ## Autoreset

    ``metadata["autoreset_mode"]`` is ``AutoresetMode.NEXT_STEP``: the step after a sub-env
    terminates or truncates resets it (with the constructor's scenario and payload) and returns
    its first observation with reward 0 and both flags False, as ``SyncVectorEnv`` does.
    ``reset(options={"reset_mask": mask})`` resets only the sub-envs where ``mask`` is True.
    ``max_episode_steps`` truncates as Gymnasium's ``TimeLimit`` does each sub-env of a
    ``SyncVectorEnv``.

    ## Info

    As ``SyncVectorEnv`` batches the single env's info: each key holds an ``(num_envs,)``
    array (``event`` and ``failure`` object arrays) and ``"_key"`` the boolean mask of the
    sub-envs that report it. The all-True mask of a step and the all-None ``event`` of a step
    without events are shared read-only arrays; every other array is new at each step.

    ## Arguments

    ``num_envs`` (>= 1), the arguments of :class:`~flexarm_env.env.FlexArmEnv` (``preset``,
    ``config`` or any :class:`~flexarm_env.config.EnvConfig` field), ``max_episode_steps`` and
    ``backend``:

    - ``"numpy"``: the reference, the plant's batched kernels; every tier.
    - ``"compiled"``: the optional C kernel of :mod:`flexarm_env.compiled` for the sample step
      (drive, RK4, sensors, reward, observation) of both plants (the paper's lumped one, the
      beam with mass and the gear with backlash) and both gauge channels (the paper's, the
      rig's with its faults), for every motor and control mode. Its observations, episode
      ends and events equal the numpy backend's, and so do states, rewards and infos, bit for
      bit (both compute ``cos``, ``sin`` and ``tanh`` with :mod:`flexarm_env.elementary`'s
      operations): ``tests/test_compiled.py`` checks it.
    - ``"auto"`` (default): ``"compiled"`` where it is built and covers the configuration
      (every configuration today), else ``"numpy"``. The attribute ``backend`` tells which one runs.

    ## Version History

    - v1: as :class:`~flexarm_env.env.FlexArmEnv`'s v1: seven observation entries, the torque
      held during a dropout, blind swaps blind from an object's grasp to its release.
    - v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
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
        max_episode_steps: int | None = None,
        **fields: Any,
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        if isinstance(num_envs, bool) or not isinstance(num_envs, INTEGER_TYPES) or num_envs < 1:
            raise ValueError(f"num_envs must be a whole number >= 1, got {num_envs!r}")
        if max_episode_steps is not None and (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, INTEGER_TYPES)
            or max_episode_steps < 1
        ):
            raise ValueError(f"max_episode_steps must be None or a whole number >= 1, got {max_episode_steps!r}")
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
        self.num_envs = n = int(num_envs)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.link, self.motor_params, self.sensors = cfg.link, cfg.motor_params, cfg.effective_sensors
        self.reward_weights = cfg.reward_weights
        self.motor, self.control_mode, self.noise = cfg.motor, cfg.control_mode, cfg.noise
        self.frame_skip, self.substeps = cfg.frame_skip, cfg.rk4_substeps
        self.offset_limit, self.strain_limit = cfg.offset_limit, cfg.strain_limit
        self.offset_rate = cfg.offset_rate
        self._max_step = cfg.offset_rate * cfg.sensors.dt  # the offset's largest change per sample (rad)
        self.render_mode = cfg.render_mode
        self.dt = cfg.dt
        self.plant = make_plant(cfg.link, cfg.motor_params, prescribed=cfg.motor == "ideal")
        self._ideal = cfg.motor == "ideal"
        # The strain-gauge channel: the paper's (white noise, bias, ADC) or the rig's; one interface.
        self.channel: sensor_model.PaperChannel | sensor_model.TorqueChannel = (
            sensor_model.PaperChannel(n, self.sensors)
            if cfg.paper_sensors
            else sensor_model.TorqueChannel(n, self.sensors, cfg.faults)
        )
        self.noise_streams = NoiseStreams(n, self.channel.noise_scales if cfg.noise else ())

        low, high = observation_bounds(self.sensors)
        from gymnasium import spaces

        self.single_observation_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        self.single_action_space = ActionBox(-1.0, 1.0, (1,))
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self._obs_low, self._obs_high = low, high

        # Per sub-env episode data.
        self._rngs: list[np.random.Generator | None] = [None] * n  # episode generators (np_random)
        self._sensor_rngs: list[np.random.Generator | None] = [None] * n  # the sensor streams' generators
        self._seeds: list[int | None] = [None] * n
        self._plans: list[Any] = [None] * n
        self.scenarios: list[Scenario | None] = [None] * n
        self._event_at = [np.empty(0, dtype=np.int64)] * n  # sample indices with events, per sub-env
        self._next_event = np.full(n, _NEVER)  # next such sample, per sub-env
        # Reference tables of all sub-envs, side by side: sub-env i reads column base[i] + step[i].
        self._tables: dict[int, tuple[int, np.ndarray]] = {}
        self._ref = np.zeros((3, 0))
        self._base = np.zeros(n, dtype=np.int64)
        # The ideal motor's reference at every RK4 stage (episode.stage_table), side by side likewise.
        self._stage_tables: dict[int, tuple[int, np.ndarray]] = {}
        self._stage = np.zeros((3, 0))
        self._stage_base = np.zeros(n, dtype=np.int64)
        self._stage_of: list[np.ndarray | None] = [None] * n

        self._x: tuple[np.ndarray, ...] = tuple(np.zeros(n) for _ in range(self.plant.n_state))
        self._mass, self._integral, self._gripper, self._offset = (np.zeros(n) for _ in range(4))
        self._data: Any = None  # the plant's per-arm data (payload_data), from the first reset
        self._theta_read, self._rate, self._torque_read, self._motor_torque, self._gamma = (
            np.zeros(n) for _ in range(5)
        )
        self._step = np.zeros(n, dtype=np.int64)
        self._n_steps = np.ones(n, dtype=np.int64)  # samples after which a sub-env is truncated
        self._env_steps = np.zeros(n, dtype=np.int64)  # env steps of the episode (for max_episode_steps)
        self._ramp_until = np.full(n, -1, dtype=np.int64)  # a leak runs until this sample
        self._ramp_rate = np.zeros(n)  # payload change per sample of a leak (kg)
        self._any_ramp = False
        self._autoreset = np.zeros(n, dtype=bool)
        self._any_autoreset = False
        self._countdown = 0  # samples before the first sub-env can be truncated (0: check)
        self._event_countdown = 0  # samples before the next payload event or hit (0: check)
        self._faults = isinstance(self.channel, sensor_model.TorqueChannel) and self.channel.faults.active
        self._fault_countdown = 0 if self._faults else _NEVER  # samples before a gauge fault may start (0: check)
        self._has_reset = False
        self._one_action = np.zeros(1)  # step_arm's action

        uncovered = self._kernel_uncovered()
        if backend == "auto":
            backend = "compiled" if compiled.available() and uncovered is None else "numpy"
        elif backend == "compiled" and uncovered is not None:
            raise ValueError(
                f"backend='compiled' does not cover {uncovered} (preset {cfg.preset!r}); "
                "use backend='numpy' (or 'auto')"
            )
        #: The backend in use: ``"numpy"`` or ``"compiled"``.
        self.backend = backend
        self._kernel: compiled.Kernel | None = None
        self._stale = True  # the compiled kernel must be re-bound: arrays were replaced
        self._every: np.ndarray | None = None
        self._scenarios = ScenarioCache()
        self._starts: dict[tuple[int, float], _EpisodeStart] = {}  # by id(reference table), payload
        self._own_plan: tuple[Scenario, Any] | None = None  # the config's scenario and plan, if it draws nothing
        self._uniform = False  # every arm runs _own_plan's episodes (since a reset of all of them)
        self._paper_channel = not isinstance(self.channel, sensor_model.TorqueChannel)  # draws nothing at a start
        # Validate the scenario arguments now rather than at the first reset.
        self._check_scenario(cfg.scenario, cfg.payload, cfg.scenario_arguments(cfg.scenario))
        self._no_event: np.ndarray | None = None
        if backend == "compiled":
            mode = "torque" if self.control_mode == "torque" else self.motor
            self._kernel = compiled.Kernel(
                n,
                mode,
                self.substeps,
                self.link,
                self.motor_params,
                self.sensors,
                self.offset_limit,
                self.offset_rate,
                self.strain_limit,
                self.reward_weights,
                self._obs_low,
                self._obs_high,
                model=getattr(self.plant, "model", None),  # the BeamPlant's BeamModel; None for the lumped plant
                channel=self.channel if isinstance(self.channel, sensor_model.TorqueChannel) else None,
            )

    def _kernel_uncovered(self) -> str | None:
        """What of this configuration the compiled kernel does not run (None: it runs all of it).

        The kernel covers the lumped plant with the paper's gauge channel, and the beam (any number
        of modes, with or without backlash) with either channel (the rig's with its faults), for
        every motor and control mode. It does not run the lumped plant with the rig's channel.
        """
        if isinstance(self.plant, LumpedPlant) and isinstance(self.channel, sensor_model.TorqueChannel):
            return "the lumped plant with the rig's gauge channel (drift, mains, bandwidth, delay or faults)"
        return None

    def generator(self, i: int) -> np.random.Generator:
        """Sub-env ``i``'s episode generator (its ``np_random``), a fresh one if it has none yet."""
        rng = self._rngs[i]
        if rng is None:
            self._seed_arm(i, None)
            rng = self._rngs[i]
        assert rng is not None  # set by _seed_arm
        return rng

    def set_generator(self, i: int, rng: np.random.Generator) -> None:
        """Give sub-env ``i`` the episode generator ``rng`` (its seed then reads -1) and a sensor stream from it."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"the generator must be a numpy Generator, got {rng!r}")
        self._rngs[i], self._seeds[i] = rng, None
        self._sensor_rngs[i] = sensor_generator(rng)
        self.noise_streams.restart(i)

    @property
    def np_random_seed(self) -> tuple[int, ...]:  # type: ignore[override]
        """The seed of each sub-env's generator, as ``SyncVectorEnv`` reports them (-1 for an assigned one)."""
        for i, rng in enumerate(self._rngs):
            if rng is None:
                self._seed_arm(i, None)
        return tuple(self._np_random_seed_of(i) for i in range(self.num_envs))

    def _np_random_seed_of(self, i: int) -> int:
        seed = self._seeds[i]
        return -1 if seed is None else int(seed)

    # ------------------------------------------------------------------ reset
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all sub-envs (or those of ``options["reset_mask"]``).

        Everything is validated first: a bad seed, option or scenario raises ValueError and
        changes nothing (generators and noise streams included).

        Parameters
        ----------
        seed : int or list of int or None
            ``int``: sub-env ``i`` is reset with seed ``seed + i``; a list gives one seed (or
            None) per sub-env; None keeps each sub-env's generator (a fresh one the first time).
        options : dict, optional
            ``"payload"`` (kg or a Table 1 name) and ``"scenario"`` as for the single env, and
            ``"reset_mask"``: a boolean array of shape ``(num_envs,)``.

        Returns
        -------
        observations, infos
            ``(num_envs, 7)`` float32 and the batched info of the reset sub-envs.
        """
        mask = self._reset_checked(seed, options)
        return self._observations(), self._infos(mask, np.zeros(self.num_envs, dtype=bool), None, None)

    def reset_arm(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """:meth:`reset` of a one-arm env, its outputs unbatched: what :class:`~flexarm_env.env.FlexArmEnv` returns.

        Parameters
        ----------
        seed : int or None
            The arm's seed (None keeps its generator).
        options : dict, optional
            ``"payload"`` and ``"scenario"`` as for :meth:`reset`.

        Returns
        -------
        observation, info
            ``(7,)`` float32 and the single env's info (Python floats, ``payload_changed``, ``event``).
        """
        if self.num_envs != 1:
            raise ValueError(f"reset_arm resets a one-arm env, this one has num_envs={self.num_envs}")
        if options and "reset_mask" in options:
            raise ValueError("reset_arm takes no 'reset_mask': it resets the one arm")
        self._reset_checked(None if seed is None else [seed], options)
        floats = [float(v[0]) for v in self._info_values(None)]
        info: dict[str, Any] = dict(zip(compiled.INFO_ROWS, floats))
        info["payload_changed"], info["event"] = False, None
        return self._observations()[0], info

    def _reset_checked(self, seed: Any, options: dict[str, Any] | None) -> np.ndarray:
        """Check the arguments of :meth:`reset`, then reset the sub-envs; returns the mask of those reset."""
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, INTEGER_TYPES) and not isinstance(seed, bool):
            first = check_seed(seed)
            seeds = [first + i for i in range(n)]  # type: ignore[operator]
        elif isinstance(seed, (list, tuple, np.ndarray)):
            seeds = [check_seed(s, "each seed") for s in seed]
            if len(seeds) != n:
                raise ValueError(f"seed must be an int, None or a list of {n} seeds, got {seed!r}")
        else:
            raise ValueError(f"seed must be an int, None or a list of {n} seeds, got {seed!r}")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=bool)
        else:
            mask = np.asarray(mask)
            if mask.shape != (n,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(f"reset_mask must be a boolean array of shape ({n},) with a True, got {mask!r}")
        unknown = set(options) - {"payload", "scenario"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; use 'payload', 'scenario' and 'reset_mask'")
        if "payload" in options:
            check_payload(options["payload"], link=self.link)
        if not self._has_reset and not mask.all():
            raise ValueError("the first reset must reset every sub-env (no reset_mask)")
        self._reset_envs(np.flatnonzero(mask), seeds, options)
        self._autoreset[mask] = False
        self._any_autoreset = bool(self._autoreset.any())
        self._has_reset = True
        return mask

    def _check_scenario(self, spec: Any, payload: Any, kwargs: dict[str, Any]) -> None:
        """Build the scenario once with a throwaway generator and solve its start: ValueError if it cannot be run."""
        probe = self._scenarios.get(spec, payload, np.random.default_rng(0), kwargs)
        plan = plan_episode(probe, self.sensors.dt)
        check_frame_skip(plan, self.frame_skip, probe, self.sensors.dt)
        self.plant.equilibrium(float(plan.table[0, 0]), probe.payload)

    def _seed_arm(self, i: int, seed: int | None) -> None:
        """Give sub-env ``i`` fresh generators from ``seed`` (random when None): episode and sensor stream."""
        self._rngs[i], self._seeds[i] = seeding.np_random(seed)
        self._sensor_rngs[i] = sensor_generator(self._rngs[i])  # type: ignore[arg-type]
        self.noise_streams.restart(i)

    def _reset_envs(self, indices: np.ndarray, seeds: list[int | None], options: dict[str, Any]) -> None:
        """Reset the sub-envs ``indices`` in one batched pass: everything is checked before anything changes.

        Only the scenario draws are per arm (each arm draws from its own generator, as a single env
        would); a scenario that draws nothing (every autoreset of ``exp1``, say) is not built again.
        Everything an episode's start takes from its reference and its payload alone (the rest state,
        the plant's data, the true gauge torque at rest: :meth:`_episode_start`) is computed once per
        reference and payload, and every array is written once for all the arms, in place, so that a
        bound compiled kernel stays bound.
        """
        own = not options  # the config's own scenario (every autoreset): its plan is remembered if it draws nothing
        arms = indices.tolist()
        if own and self._own_plan is not None:
            for i in arms:
                if seeds[i] is not None or self._rngs[i] is None:
                    self._seed_arm(i, seeds[i])
            self._start_episodes(indices, [self._own_plan[0]], [self._own_plan[1]])
            self._reset_bounds(indices, one_plan=True)
            return
        cfg = self.config
        spec = options.get("scenario", cfg.scenario)
        payload = options.get("payload", cfg.payload)
        kwargs = cfg.scenario_arguments(spec) if isinstance(spec, (str, Scenario)) else {}
        if (spec, payload) != (cfg.scenario, cfg.payload):  # the constructor checked its own arguments
            self._check_scenario(spec, payload, kwargs)
        for i in arms:  # new generators only now: nothing above can fail on their account
            if seeds[i] is not None or self._rngs[i] is None:
                self._seed_arm(i, seeds[i])
        cached = self._scenarios.cached(spec, payload, kwargs)
        if cached is not None:  # a scenario that draws nothing: one scenario and one plan for all
            scenarios = [cached]
            plans = [plan_episode(cached, self.sensors.dt)]
            if own:
                self._own_plan = (cached, plans[0])
            self._uniform = own and indices.size == self.num_envs
        else:
            self._uniform = False
            scenarios = [self._scenarios.get(spec, payload, self._rngs[i], kwargs) for i in arms]
            plans = [plan_episode(scenario, self.sensors.dt) for scenario in scenarios]
            for scenario, plan in zip(scenarios, plans):
                check_frame_skip(plan, self.frame_skip, scenario, self.sensors.dt)
        self._start_episodes(indices, scenarios, plans)
        self._reset_bounds(indices)

    def _reset_bounds(self, indices: np.ndarray, one_plan: bool = False) -> None:
        """The bounds and flags kept for all arms, after the arms ``indices`` started an episode (``one_plan``: all
        of them the same episode plan)."""
        # The flags and bounds kept for all arms stay valid for the others: only the reset arms' part is
        # new (they start at step 0 with no ramp), so no pass over all the arms (a lower bound that is now
        # too low is refreshed where it runs out, in _end_step and _ramp).
        self._any_ramp = self._any_ramp and bool((self._ramp_until > self._step).any())
        if not one_plan:
            ends, firsts = int(self._n_steps[indices].min()), int(self._next_event[indices].min())
        else:  # (the values _start_episodes wrote)
            ends, firsts = int(self._n_steps[indices[0]]), int(self._next_event[indices[0]])
        self._countdown = min(self._countdown, ends)
        # The reset arms' first event and first fault, into the lower bounds kept for all arms (their step is 0).
        self._event_countdown = min(self._event_countdown, firsts)
        if self._faults:
            first_fault = int(self.channel.next_fault[indices].min()) - 1  # type: ignore[union-attr]
            self._fault_countdown = min(self._fault_countdown, first_fault)
        self._compact_tables()

    def _episode_start(self, scenario: Scenario, plan: Any) -> _EpisodeStart:
        """What an episode's start takes from its reference and payload alone; computed once for each."""
        key = (id(plan.table), scenario.payload)
        start = self._starts.get(key)
        if start is not None and start.table is plan.table:
            return start
        stages = stage_table(scenario.reference, plan.n_steps, self.sensors.dt, self.substeps) if self._ideal else None
        state, integral, torque = self.plant.equilibrium(float(plan.table[0, 0]), scenario.payload)
        data = self.plant.payload_data(np.array([scenario.payload], dtype=float))
        x = tuple(np.array([value]) for value in state)
        if stages is not None:
            gamma = self.plant.gauge(x, data, path=tuple(stages[row, :1] for row in range(3)))
        elif isinstance(self.plant, LumpedPlant):
            gamma = self.plant.gauge(x, data, torque=np.array([torque]))
        else:  # the beam at rest in static equilibrium: no rates, no accelerations
            gamma = self.plant.rest_gauge(state, data)
        theta_read = sensor_model.read_encoder(state[self.plant.base_index], self.sensors, math)
        if len(self._starts) >= _STARTS_KEPT:
            self._starts.clear()
        gamma = float(np.ravel(gamma)[0])
        template = np.array([*state, integral, torque, theta_read, gamma, scenario.payload], dtype=float)
        if isinstance(data, tuple):  # the beam's tip mass and inverse mass matrix
            template = np.concatenate([template, *(np.ravel(part[..., 0]) for part in data)])
        start = _EpisodeStart(
            plan.table, stages, scenario.payload, state, integral, torque, theta_read, data, gamma, template
        )
        self._starts[key] = start
        return start

    def _start_episodes(self, idx: np.ndarray, scenarios: list[Scenario], plans: list[Any]) -> None:
        """Sub-envs ``idx`` start an episode each, of ``scenarios[k]`` laid out as ``plans[k]`` (one of each: all
        of them the same one), in one pass over all of them, in place (a bound kernel stays bound).

        Draw order per arm, as a single env's: the tare bias from the sensor stream, the channel's
        episode draws from the episode generator (:meth:`~flexarm_env.sensors.TorqueChannel.start`),
        then the first reading's noise sample. Arms that all start from one start (the autoresets of a
        scenario that draws nothing, or of one arm) are started by the compiled kernel when it runs and
        their noise blocks hold both samples (:meth:`_start_compiled`): the same values.
        """
        starts = [self._episode_start(scenario, plan) for scenario, plan in zip(scenarios, plans)]
        streams = self.noise_streams
        if (
            len(starts) == 1
            and self._kernel is not None
            and self._data is not None
            and self.noise
            and streams.active
            and streams.refill_in >= 2
        ):
            self._start_compiled(idx, scenarios[0], plans[0], starts[0])
            return
        arms = idx.tolist()
        # One arm (the common autoreset): its scalars are written at an integer index, a third of the cost of
        # an index array's; the arrays (plant data, the channel's readings) keep idx.
        at: Any = arms[0] if len(arms) == 1 else idx
        one_plan = len(plans) == 1
        if one_plan:
            scenarios, plans, starts = scenarios * len(arms), plans * len(arms), starts * len(arms)
        one = len({id(start) for start in starts}) == 1  # one start for all: scalars, broadcast

        def values(get: Any, dtype: Any = float) -> Any:
            return get(starts[0]) if one else np.array([get(start) for start in starts], dtype=dtype)

        self._keep_plans(arms, scenarios, plans, starts)
        self._base[at] = values(lambda s: self._table_offset(s.table), np.int64)
        if self._ideal:
            self._stage_base[at] = values(lambda s: self._stage_offset(s.stages), np.int64)
        bounds = [self._plan_bounds(plan) for plan in (plans[:1] if one_plan else plans)]
        ends, firsts = [end for end, _ in bounds], [first for _, first in bounds]
        self._n_steps[at], self._next_event[at] = (ends[0], firsts[0]) if one_plan else (ends, firsts)
        states = values(lambda s: s.state)
        for row, component in enumerate(self._x):
            component[at] = states[row] if one else states[:, row]
        self._mass[at], self._integral[at] = values(lambda s: s.payload), values(lambda s: s.integral)
        self._gripper[at] = self._offset[at] = 0.0
        self._step[at] = self._env_steps[at] = 0
        self._ramp_until[at] = -1
        self._theta_read[at], self._rate[at] = values(lambda s: s.theta_read), 0.0
        self._motor_torque[at] = values(lambda s: s.torque)
        if self._data is None:  # the first reset (of every arm)
            self._data = self.plant.payload_data(self._mass.copy())
        elif one:
            self.plant.put_data(self._data, idx, starts[0].data)
        else:
            columns = [start.data for start in starts]
            if isinstance(columns[0], tuple):  # the beam's tip masses and inverse mass matrices, arms last
                parts = range(len(columns[0]))
                self.plant.put_data(self._data, idx, tuple(np.concatenate([c[p] for c in columns], -1) for p in parts))
            else:
                self.plant.put_data(self._data, idx, np.concatenate(columns))
        gamma = values(lambda s: s.gamma)
        self._gamma[at] = gamma
        # The sensor stream's next two samples: the first's first value times its standard deviation is the
        # tare bias, the second is the first reading's (the channel's episode draws come from np_random).
        draws = streams.take(self._sensor_rngs, idx, count=2)
        width = streams.width
        bias = self.sensors.torque_bias_std * draws[0] if self.noise else 0.0
        channel = self.channel
        for i, plan in zip(arms, plans):
            channel.start(i, self._rngs[i], plan.n_steps, self.noise)
        channel.bias[idx] += bias
        # The gauge's first reading, at rest (held motor torque), at sample 0; the other arms keep their readings.
        channel.prime(idx, gamma)
        self._torque_read[idx] = channel.read_arms(idx, gamma, 0, draws[width:])

    def _keep_plans(self, arms: list[int], scenarios: list[Scenario], plans: list[Any], starts: list[Any]) -> None:
        """Arm ``arms[k]`` runs ``scenarios[k]`` laid out as ``plans[k]``, from ``starts[k]``: the per-arm lists."""
        for i, scenario, plan, start in zip(arms, scenarios, plans, starts):
            self.scenarios[i], self._plans[i] = scenario, plan
            self._event_at[i] = plan.event_array
            if start.stages is not None:
                self._stage_of[i] = start.stages

    def _plan_bounds(self, plan: Any) -> tuple[int, int]:
        """The sample at which an episode of ``plan`` ends (its length, or the env's step limit) and its first event."""
        end = plan.n_steps
        if self.max_episode_steps is not None:
            end = min(end, self.max_episode_steps * self.frame_skip)
        return end, (plan.event_steps[0] if plan.event_steps else _NEVER)

    def _start_compiled(self, idx: np.ndarray, scenario: Scenario, plan: Any, start: _EpisodeStart) -> None:
        """:meth:`_start_episodes` of arms that all start from ``start``, the arrays written by the compiled kernel.

        The same values in the same draw order: the channel's episode draws here, from each arm's
        episode generator, then the kernel's pass (:meth:`~flexarm_env.compiled.Kernel.reset`), which
        takes each arm's two noise samples from blocks that hold them (the caller checked).
        """
        arms = idx.tolist()
        self._keep_plans(arms, [scenario] * len(arms), [plan] * len(arms), [start] * len(arms))
        base = self._table_offset(start.table)
        if start.stages is not None:  # the ideal motor's
            self._stage_base[idx] = self._stage_offset(start.stages)
        self._n_steps[idx], self._next_event[idx] = self._plan_bounds(plan)
        self._env_steps[idx] = 0
        self._ramp_until[idx] = -1
        channel = self.channel
        for i in arms:
            channel.start(i, self._rngs[i], plan.n_steps, self.noise)
        if self._stale:  # the kernel writes the arrays it is bound to: those of the env now
            self._bind_kernel()
        self.noise_streams.refill_in -= 2
        self._kernel.reset(idx, start.template, base, self.sensors.torque_bias_std)  # type: ignore[union-attr]

    def _table_offset(self, table: np.ndarray) -> int:
        key = id(table)
        if key not in self._tables:
            self._tables[key] = (self._ref.shape[1], table)
            self._ref = np.concatenate([self._ref, table], axis=1)
            self._stale = True  # a new array: the compiled kernel must be pointed at it
        return self._tables[key][0]

    def _stage_offset(self, table: np.ndarray) -> int:
        key = id(table)
        if key not in self._stage_tables:
            self._stage_tables[key] = (self._stage.shape[1], table)
            self._stage = np.concatenate([self._stage, table], axis=1)
            self._stale = True
        return self._stage_tables[key][0]

    def _compact_tables(self) -> None:
        """Drop the reference tables no sub-env reads once they hold more than :data:`_TABLE_SLACK` columns."""
        if self._ref.shape[1] <= _TABLE_SLACK and (not self._ideal or self._stage.shape[1] <= _TABLE_SLACK):
            return  # small: nothing worth freeing (and no pass over the sub-envs' plans)
        used = {id(p.table): p.table for p in self._plans if p is not None}
        in_use = sum(t.shape[1] for t in used.values())
        if self._ref.shape[1] > in_use + _TABLE_SLACK:
            self._tables, self._ref = {}, np.zeros((3, 0))
            for i, plan in enumerate(self._plans):
                if plan is not None:
                    self._base[i] = self._table_offset(plan.table)
            self._stale = True
        if self._ideal:
            stages = {id(s): s for s in self._stage_of if s is not None}
            if self._stage.shape[1] > sum(s.shape[1] for s in stages.values()) + _TABLE_SLACK:
                self._stage_tables, self._stage = {}, np.zeros((3, 0))
                for i, table in enumerate(self._stage_of):
                    if table is not None:
                        self._stage_base[i] = self._stage_offset(table)
                self._stale = True

    # ------------------------------------------------------------------ step
    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every sub-env by ``frame_skip`` samples; autoreset those that ended last step.

        Parameters
        ----------
        actions : array_like, shape (num_envs, 1) or (num_envs,)
            One action in [-1, 1] per sub-env (clipped); NaN or infinite values raise ValueError.

        Returns
        -------
        observations, rewards, terminations, truncations, infos
            ``(num_envs, 7)`` float32, ``(num_envs,)`` float64, bool, bool and the batched info.
        """
        obs, rewards, terminated, truncated, values, changed, kinds, failure = self._step_batch(actions)
        # a failure reason is given exactly where a sub-env terminated (flagged; never one reset this step)
        failed = None if failure is None else terminated.copy()
        return obs, rewards, terminated, truncated, self._infos(None, changed, kinds, failure, values, failed)

    def step_arm(self, action: float) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """:meth:`step` of a one-arm env, its outputs unbatched: what :class:`~flexarm_env.env.FlexArmEnv` returns.

        Parameters
        ----------
        action : float
            The arm's action, already checked finite and clipped to [-1, 1].

        Returns
        -------
        observation, reward, terminated, truncated, info
            ``(7,)`` float32, and the single env's info: Python floats, ``payload_changed``, ``event``
            and, at a termination, ``failure``.
        """
        if self.num_envs != 1:
            raise ValueError(f"step_arm steps a one-arm env, this one has num_envs={self.num_envs}")
        self._one_action[0] = action
        obs, rewards, terminated, truncated, values, changed, kinds, failure = self._step_batch(self._one_action)
        if isinstance(values, np.ndarray):
            floats = values[:, 0].tolist()
        else:
            floats = [float(v[0]) for v in self._info_values(values)]
        info: dict[str, Any] = dict(zip(compiled.INFO_ROWS, floats))
        info["payload_changed"] = bool(changed[0])
        info["event"] = None if kinds is None else kinds[0]
        if failure is not None and failure[0] is not None:
            info["failure"] = failure[0]
        return obs[0], float(rewards[0]), bool(terminated[0]), bool(truncated[0]), info

    def _step_batch(self, actions: Any) -> tuple[Any, ...]:
        """The step itself: observations, rewards, flags, the info's float values and its events.

        The info's float values are the compiled kernel's block (:data:`compiled.INFO_ROWS`, n) or
        None (:meth:`_info_values` computes them).
        """
        if not self._has_reset:
            raise RuntimeError("call reset() before step()")
        n = self.num_envs
        kernel = self._kernel
        try:
            a = np.asarray(actions, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"actions must be numbers, got {actions!r}") from None
        if a.shape not in ((n, 1), (n,)):
            raise ValueError(f"actions must have shape ({n}, 1) or ({n},), got shape {a.shape}")
        a = a.reshape(n)
        if kernel is None:
            if not np.isfinite(a).all():
                raise ValueError(f"actions must be finite, got {actions!r}")
            a = np.minimum(np.maximum(a, -1.0), 1.0)  # np.clip, with less overhead
        resetting = self._autoreset
        any_reset = self._any_autoreset
        in_step: tuple[_EpisodeStart, int] | None = None  # the start of the arms the kernel's step call resets
        if any_reset:  # the sub-envs that ended last step start again, and sit this step's first sample out
            if kernel is not None and not np.isfinite(a).all():  # refused before anything changes
                raise ValueError(f"actions must be finite, got {actions!r}")
            in_step = self._step_resets()
            if in_step is None:
                self._reset_envs(np.flatnonzero(resetting), [None] * n, {})
        k = self.frame_skip
        if kernel is not None and self._one_call(self._event_countdown, k):
            # the common step: no event, leak, noise refill or gauge fault (after its first sample): one kernel call
            live = ~resetting if any_reset else None
            if self._faults and self._fault_countdown >= k:  # none due in the step (_due_faults' k calls)
                self._fault_countdown -= k
            elif self._faults:  # one sample: the faults change the channel, the actions are checked before
                if not np.isfinite(a).all():
                    raise ValueError(f"actions must be finite, got {actions!r}")
                self._due_faults(live)
            if in_step is None:
                flagged = kernel.step(a, live, samples=k)
            else:
                start, base = in_step
                flagged = kernel.step(a, live, resetting, start.template, base, self.sensors.torque_bias_std)
                self.noise_streams.refill_in -= 1  # the reset arms took two samples (the step's one counted below)
            if flagged < 0:
                raise ValueError(f"actions must be finite, got {actions!r}")
            # Lower bounds, for every arm: those reset above (counted in by _reset_envs) did not run.
            self.noise_streams.refill_in -= k
            self._event_countdown -= k
            return self._end_kernel_step(flagged > 0)
        assert in_step is None, "the kernel's step call resets arms only where its step conditions hold"
        if kernel is not None and not kernel.start(a):  # clips them, or refuses them unchanged
            raise ValueError(f"actions must be finite, got {actions!r}")
        changed = np.zeros(n, dtype=bool)
        kinds: np.ndarray | None = None
        if kernel is not None:
            nonfinite, strained = kernel.nonfinite, kernel.strained
        else:
            nonfinite = np.zeros(n, dtype=bool)
            strained = np.zeros(n, dtype=bool)
        flagged = False  # some sub-env has a flag in nonfinite or strained
        self._env_steps += 1
        sample = -1
        while sample + 1 < self.frame_skip:
            sample += 1
            if sample == 0 and not any_reset:  # every sub-env runs (those that ended were reset)
                live, all_live = None, True
            elif sample == 0:  # the sub-envs reset above sit this sample out; no other one has ended
                live, all_live = ~resetting, False
                if not live.any():
                    break
            elif all_live and not flagged and self._countdown > 0:
                pass  # every sub-env ran the last sample, none was flagged and none can be at its end: all run
            else:
                live = ~(resetting | nonfinite | strained | (self._step >= self._n_steps))
                all_live = bool(live.all())
                if not all_live and not live.any():
                    break
            # Some sub-env may have an event at this sample (the countdown holds for the sub-envs reset above too).
            if self._event_countdown <= 0 or (not all_live and sample > 0):
                due = self._step == self._next_event
                if not all_live:
                    due &= live
                if due.any():
                    kinds = self._apply_events(np.flatnonzero(due), changed, kinds)
                self._event_countdown = int(np.min(self._next_event - self._step))
            if self._any_ramp:
                self._ramp(live)
            # Lower bounds on the samples left before the next event and before the first truncation.
            self._event_countdown -= 1
            # (at sample 0 the arms that sit out are those reset above, counted in by _reset_envs)
            self._countdown = self._countdown - 1 if all_live or sample == 0 else 0
            if kernel is not None:
                if self._faults:
                    self._due_faults(live)
                if self._stale:
                    self._bind_kernel()
                self.noise_streams.ready(self._sensor_rngs)
                flagged = kernel.advance(None if all_live else live) > 0
                # The samples left in which every sub-env runs and nothing is due (event, fault, noise refill,
                # episode end, leak): in one call to the kernel, which stops after a sample that flags an arm.
                run = self.frame_skip - sample - 1
                if run > 1 and all_live and not flagged and not self._any_ramp and not self._stale:
                    run = min(run, self._event_countdown, self._countdown, self.noise_streams.refill_in)
                    if self._faults:
                        run = min(run, self._fault_countdown)
                    if run > 1:
                        done, flags = kernel.advance_run(run)
                        sample += done
                        self._event_countdown -= done
                        self._countdown -= done
                        self.noise_streams.refill_in -= done
                        if self._faults:
                            self._fault_countdown -= done
                        flagged = flags > 0
                continue
            with np.errstate(invalid="ignore", over="ignore"):  # a diverged arm is caught just below
                self._advance(a, None if all_live else live)
                bad = ~np.isfinite(sum(self._x[1:], self._x[0]))
                strain = np.abs(self._gamma)
            over = ~bad & (strain > self.strain_limit)
            if not all_live:
                bad &= live
                over &= live
            nonfinite |= bad
            strained |= over
            flagged = flagged or bool(bad.any() or over.any())

        obs: np.ndarray | None = None  # the numpy backend computes it at the end
        if kernel is not None:
            if self._stale:
                self._bind_kernel()
            obs, rewards, info_values = kernel.finish()
        else:
            info_values = None
            x = self._x
            index = self._base + self._step
            base_rate = x[self.plant.base_index + 1]
            with np.errstate(invalid="ignore", over="ignore"):
                rewards = reward(x[2] - self._ref[0, index], base_rate - x[3], a, self.reward_weights)
        return self._end_step(
            obs, rewards, info_values, nonfinite, strained, flagged, resetting if any_reset else None, changed, kinds
        )

    def _one_call(self, event_countdown: int, samples: int) -> bool:
        """Whether a step can run in one call to the compiled kernel (:meth:`_step_batch`'s fast path).

        It can when no event (``event_countdown``: the samples before the next one, a lower bound), leak,
        step limit or gauge fault (after its first sample) falls in its ``frame_skip`` samples, the kernel
        is bound to the env's arrays, and every noise block holds ``samples`` more samples.
        """
        k = self.frame_skip
        return (
            self._kernel is not None
            and event_countdown >= k
            and not self._stale
            and not self._any_ramp
            and (not self.noise or self.noise_streams.refill_in >= samples)
            and self.max_episode_steps is None
            and (not self._faults or k == 1 or self._fault_countdown >= k)
        )

    def _step_resets(self) -> tuple[_EpisodeStart, int] | None:
        """The start and reference offset of this step's autoresets, if the compiled kernel's step call can run
        them (None: :meth:`_reset_envs` runs them first), with the bounds kept for all arms updated.

        It can when every arm runs the config's own episode (a scenario that draws nothing) on the paper's
        channel, whose start draws nothing, and the step is the one-call step (:meth:`_one_call`, counting
        the reset arms' first event and their two noise samples): the arms then start from one template,
        as :meth:`_start_compiled` starts them, and their per-arm plans are already this one.
        """
        plan = self._own_plan
        if not (
            self._uniform
            and self._paper_channel
            and plan is not None
            and self.noise
            and self.noise_streams.active
            and self._data is not None
            and self.frame_skip == 1
        ):
            return None
        end, first = self._plan_bounds(plan[1])
        if not self._one_call(min(self._event_countdown, first), 2):  # (the reset arms take two noise samples)
            return None
        start = self._episode_start(*plan)
        base = self._table_offset(start.table)
        if self._stale:  # a new table (the start was computed again): the env's own start binds the kernel
            return None
        self._countdown = min(self._countdown, end)
        self._event_countdown = min(self._event_countdown, first)
        if first != _NEVER:  # the arms' events and leaks start again (with none, they are those of the last reset)
            self._next_event[self._autoreset] = first
            self._ramp_until[self._autoreset] = -1
        return start, base

    def _end_step(
        self,
        obs: np.ndarray | None,
        rewards: np.ndarray,
        info_values: np.ndarray | None,
        nonfinite: np.ndarray,
        strained: np.ndarray,
        flagged: bool,
        resetting: np.ndarray | None,
        changed: np.ndarray,
        kinds: np.ndarray | None,
    ) -> tuple[Any, ...]:
        """Episode ends, failure reasons, autoreset flags of a step (``obs`` None: compute it): :meth:`_step_batch`."""
        n = self.num_envs
        any_nonfinite = flagged and bool(nonfinite.any())
        if any_nonfinite:
            rewards = np.where(nonfinite, -1e3, rewards)
        terminated = nonfinite | strained if flagged else np.zeros(n, dtype=bool)
        if self._countdown <= 0:
            truncated = ~terminated & (self._step >= self._n_steps)
            if self.max_episode_steps is not None:  # as TimeLimit: truncated at the limit, terminated or not
                truncated |= self._env_steps >= self.max_episode_steps
            self._countdown = int(np.min(self._n_steps - self._step))
        else:
            truncated = np.zeros(n, dtype=bool)
        # The arms in resetting (reset before this step's first sample) sat it out: not flagged, at sample 0 of
        # an episode, neither terminated nor truncated; their reward is 0 and their env steps start again.
        if resetting is not None:
            rewards[resetting] = 0.0
            self._env_steps[resetting] = 0
        self._autoreset = terminated | truncated
        self._any_autoreset = bool(self._autoreset.any()) if flagged or self._countdown <= 0 else False
        failure = _failures(terminated, nonfinite) if flagged and terminated.any() else None
        if obs is None:
            obs = self._observations(nonfinite if any_nonfinite else None)
        return obs, rewards, terminated, truncated, info_values, changed, kinds, failure

    def _end_kernel_step(self, flagged: bool) -> tuple[Any, ...]:
        """:meth:`_end_step` of the one-call kernel step, from the episode ends the kernel found.

        The kernel gave the arms that sat the sample out (reset before it) a reward of 0 and the
        diverged ones -1e3, and found the truncations (``Kernel.truncated``); the env step count is
        not kept (no step limit here).
        """
        kernel = self._kernel
        assert kernel is not None
        n = self.num_envs
        obs, rewards, values = kernel.outputs()
        truncations, fewest = kernel.ends.tolist()
        self._countdown = fewest  # the samples left before the first truncation, exact
        truncated = kernel.truncated.copy() if truncations else np.zeros(n, dtype=bool)
        failure = None
        if flagged:
            terminated = kernel.nonfinite | kernel.strained
            failure = _failures(terminated, kernel.nonfinite)
        else:
            terminated = np.zeros(n, dtype=bool)
        self._autoreset = terminated | truncated
        self._any_autoreset = flagged or truncations > 0
        return obs, rewards, terminated, truncated, values, np.zeros(n, dtype=bool), None, failure

    def _due_faults(self, live: np.ndarray | None) -> None:
        """The gauge faults due at the coming sample of the arms ``live`` (None: all), as TorqueChannel.read applies
        them first; the compiled kernel runs the rest of the channel."""
        if self._fault_countdown <= 0:
            due_step = self._step + 1
            if live is not None:  # the arms that do not run have no fault due
                due_step = np.where(live, due_step, -1)
            self.channel.apply_faults(due_step)  # type: ignore[union-attr]
            self._fault_countdown = int(np.min(self.channel.next_fault - self._step)) - 1  # type: ignore[union-attr]
        self._fault_countdown -= 1

    def _apply_events(self, due: np.ndarray, changed: np.ndarray, kinds: np.ndarray | None) -> np.ndarray | None:
        x = [c.copy() for c in self._x]
        touched = []
        for i in due.tolist():
            plan, k = self._plans[i], int(self._step[i])
            arm = tuple(float(c[i]) for c in x)
            events = plan.events.get(k, ())
            arm, self._mass[i], self._gripper[i], kind = self.plant.events(
                arm, float(self._mass[i]), float(self._gripper[i]), plan.hits.get(k, ()), events
            )
            for c, value in zip(x, arm):
                c[i] = value
            for event in events:
                if event.kind == "leak":
                    samples = max(1, int(round(event.duration / self.sensors.dt)))
                    self._ramp_until[i] = k + samples
                    self._ramp_rate[i] = (event.mass - self._mass[i]) / samples
                    self._any_ramp = True
            if kind is not None:
                touched.append(i)
                if kind != "leak":
                    changed[i] = True
                    if kinds is None:
                        kinds = np.full(self.num_envs, None, dtype=object)
                    kinds[i] = kind
            later = self._event_at[i][self._event_at[i] > k]
            self._next_event[i] = later[0] if later.size else _NEVER
        self._x = tuple(x)
        if touched:
            index = np.array(touched)
            self._data = self.plant.update_data(self._data, index, self._mass[index])
        self._stale = True
        return kinds

    def _ramp(self, live: np.ndarray | None) -> None:
        """One sample of the leaks in progress: the payload moves by its rate, the velocities stay."""
        ramping = self._step < self._ramp_until
        if live is not None:
            ramping &= live
        if not ramping.any():
            self._any_ramp = bool((self._ramp_until > self._step).any())
            return
        index = np.flatnonzero(ramping)
        self._mass = self._mass.copy()
        self._mass[index] += self._ramp_rate[index]
        self._data = self.plant.update_data(self._data, index, self._mass[index])
        self._stale = True

    def _advance(self, a: np.ndarray, live: np.ndarray | None) -> None:
        """One sensor sample of the live sub-envs (all when ``live`` is None): drive, RK4, sensors."""
        dt, motor, sensors, plant = self.sensors.dt, self.motor_params, self.sensors, self.plant
        index = self._base + self._step
        step_of_table = self._step
        if live is not None:
            # The arms that do not run are computed and discarded; an arm at its episode's end would read its
            # tables past their last entry (an IndexError at the last table): they read their first samples.
            index = np.where(live, index, self._base)
            step_of_table = np.where(live, self._step, 0)
        x, integral = self._x, self._integral
        path = None
        if self.control_mode == "torque":
            torque = a * motor.torque_limit
            new_x = plant.step(x, self._data, dt, self.substeps, torque=torque)
        elif self.motor == "servo":
            ref = self._ref[:, index]
            offset = dynamics.slew_offset(self._offset, a * self.offset_limit, self._max_step, np)
            torque, integral = dynamics.servo_torque(
                ref[0] + offset, ref[1], ref[2], x[0], x[1], integral, dt, motor, np
            )
            new_x = plant.step(x, self._data, dt, self.substeps, torque=torque)
        else:
            start = self._stage_base + step_of_table * (3 * self.substeps + 1)
            offset = dynamics.slew_offset(self._offset, a * self.offset_limit, self._max_step, np)
            new_x = plant.step(x, self._data, dt, self.substeps, stages=self._stage, start=start, offset=offset)
            end = start + 3 * self.substeps
            path = (self._stage[0, end] + offset, self._stage[1, end], self._stage[2, end])
            torque = None
        gamma = plant.gauge(new_x, self._data, torque=torque, path=path)
        if torque is None:
            torque = dynamics.ideal_motor_torque(new_x[1], self._ref[2, index + 1], gamma, motor, np)
        theta_read = sensor_model.read_encoder(new_x[plant.base_index], sensors, np)
        rate = sensor_model.filter_rate(self._rate, theta_read, self._theta_read, dt, sensors)
        step = self._step + (1 if live is None else live)
        draws = self.noise_streams.take(self._sensor_rngs, live)
        torque_read = self.channel.read(gamma, step, draws, live)
        if self.control_mode == "torque":
            offset = self._offset
        if live is None:
            self._x, self._integral, self._motor_torque, self._gamma = new_x, integral, torque, gamma
            self._offset = offset
            self._theta_read, self._rate, self._torque_read = theta_read, rate, torque_read
        else:
            self._x = tuple(np.where(live, new, old) for new, old in zip(new_x, x))
            self._integral = np.where(live, integral, self._integral)
            self._offset = np.where(live, offset, self._offset)
            self._motor_torque = np.where(live, torque, self._motor_torque)
            self._gamma = np.where(live, gamma, self._gamma)
            self._theta_read = np.where(live, theta_read, self._theta_read)
            self._rate = np.where(live, rate, self._rate)
            self._torque_read = np.where(live, torque_read, self._torque_read)
        self._step = step

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._stale = True  # an unpickled kernel is not bound to the unpickled arrays yet

    def _bind_kernel(self) -> None:
        """Give the compiled kernel contiguous arrays it may update in place, and point it at them."""
        x = np.array(self._x, dtype=float)  # (n_state, n), a fresh copy
        self._x = tuple(x)
        arrays = {"x": x}
        for name in (*compiled.ARM_FLOATS, "gamma"):
            if name == "bias":  # the gauge channel's own array, updated in place at resets
                arrays[name] = self.channel.bias
                continue
            value = np.array(getattr(self, f"_{name}"), dtype=float)
            setattr(self, f"_{name}", value)
            arrays[name] = value
        if isinstance(self._data, tuple):  # the beam's tip masses and inverse mass matrices
            tip, inverse = (np.ascontiguousarray(d, dtype=float) for d in self._data)
            self._data = (tip, inverse)
            arrays.update(tip=tip, inverse=inverse)
        else:
            self._data = self._mass  # the lumped plant's data is the payload itself
        if isinstance(self.channel, sensor_model.TorqueChannel):  # its state, updated in place by the kernel
            channel = self.channel
            for name in (*compiled.CHANNEL_FLOATS, "history"):
                setattr(channel, name, np.ascontiguousarray(getattr(channel, name), dtype=float))
            for name in compiled.CHANNEL_INTS:
                setattr(channel, name, np.ascontiguousarray(getattr(channel, name), dtype=np.int64))
            arrays.update({name: getattr(channel, name) for name in (*compiled.CHANNEL_FLOATS, "history")})
            arrays.update({name: getattr(channel, name) for name in compiled.CHANNEL_INTS})
        self._ref = np.ascontiguousarray(self._ref, dtype=float)
        self._step = np.array(self._step, dtype=np.int64)
        streams = self.noise_streams
        arrays.update(ref=self._ref, base=self._base, step=self._step, cursor=streams.cursor, n_steps=self._n_steps)
        if self._ideal and self.control_mode != "torque":
            self._stage = np.ascontiguousarray(self._stage, dtype=float)
            arrays.update(stage=self._stage, stage_base=self._stage_base)
        self._kernel.bind(  # type: ignore[union-attr]
            arrays, streams.flat if streams.active else None, streams.offset, streams.width
        )
        self._stale = False

    # ------------------------------------------------------------------ public read API
    @property
    def kernel(self) -> compiled.Kernel | None:
        """The compiled kernel that steps the arms (None on the numpy backend), for measuring it
        (:func:`flexarm_env.compiled.count_flops`); the env owns its arrays."""
        return self._kernel

    @property
    def measurements(self) -> np.ndarray:
        """The current observations in float64, before the cast to float32, shape ``(num_envs, 7)``.

        Units as :data:`flexarm_env.task.OBS_NAMES`, clipped to the bounds; the readings of an arm
        whose state is not finite are 0. The torque is held during a dropout (see
        :attr:`gauge_reading` for the raw channel). A new array.
        """
        finite = np.isfinite(sum(self._x[1:], self._x[0]))
        return self._observation_values(None if finite.all() else ~finite)

    @property
    def encoder_reading(self) -> np.ndarray:
        """The encoder's current reading of each arm (rad), unclipped, shape ``(num_envs,)``; a new array."""
        return np.array(self._theta_read, dtype=float)

    @property
    def gauge_reading(self) -> np.ndarray:
        """The strain gauge's raw current reading of each arm (N·m), NaN during a dropout, shape ``(num_envs,)``.

        Unclipped to the observation's bounds (the ADC saturates it at full scale); a new array.
        """
        return np.array(self._torque_read, dtype=float)

    @property
    def reference(self) -> np.ndarray:
        """The scenario's reference at each arm's current sample, shape ``(3, num_envs)``; a new array.

        Rows: angle (rad), rate (rad/s), acceleration (rad/s²).
        """
        return self._ref[:, self._base + self._step]

    @property
    def sample_index(self) -> np.ndarray:
        """Sensor samples since each arm's episode started (its time is ``sample_index * dt``); a new array."""
        return np.array(self._step, dtype=np.int64)

    def current_info(self) -> dict[str, Any]:
        """The batched info of the current sample, as a step without events would report it.

        Raises
        ------
        RuntimeError
            Before the first :meth:`reset`.
        """
        if not self._has_reset:
            raise RuntimeError("call reset() before current_info()")
        return self._infos(None, np.zeros(self.num_envs, dtype=bool), None, None)

    # ------------------------------------------------------------------ outputs
    def _observation_values(self, nonfinite: np.ndarray | None = None) -> np.ndarray:
        """The observations in float64, shape ``(num_envs, 7)``, clipped to the bounds.

        The torque is the gauge's reading through a sample-and-hold: during a dropout it is the
        last reading before it, and ``torque_fresh`` is 0 (the raw channel, NaN there, is
        ``_torque_read``). The readings of sub-envs whose state is not finite (``nonfinite``) are 0.
        """
        index = self._base + self._step
        torque, fresh = self.channel.observed(self._torque_read)
        obs = np.stack(
            [self._theta_read, self._rate, torque, self._ref[0, index], self._ref[1, index], self._gripper, fresh],
            axis=1,
        )
        if nonfinite is not None:
            obs[nonfinite] = np.nan_to_num(obs[nonfinite], nan=0.0)
        return np.minimum(np.maximum(obs, self._obs_low), self._obs_high)

    def _observations(self, nonfinite: np.ndarray | None = None) -> np.ndarray:
        """The float32 observations of :meth:`_observation_values`."""
        return self._observation_values(nonfinite).astype(np.float32)

    def _infos(
        self,
        mask: np.ndarray | None,
        changed: np.ndarray,
        kinds: np.ndarray | None,
        failure: np.ndarray | None,
        values_block: np.ndarray | None = None,
        failed: np.ndarray | None = None,
    ) -> dict[str, Any]:
        """The single env's info batched as ``SyncVectorEnv`` batches it (``mask``: sub-envs reporting).

        ``values_block`` holds the float values in the rows of :data:`flexarm_env.compiled.INFO_ROWS`
        (the compiled kernel writes them); without it they are computed here. ``failed`` is
        ``failure``'s mask of sub-envs with a reason, where the caller knows it (else it is computed).
        """
        n = self.num_envs
        if self._every is None:  # shared, read-only: every sub-env reports / no event
            self._every, self._no_event = np.ones(n, dtype=bool), np.full(n, None, dtype=object)
            self._every.flags.writeable = self._no_event.flags.writeable = False
        every = self._every if mask is None else mask
        values = self._info_values(values_block)
        no_event = self._no_event
        assert no_event is not None  # set with self._every above
        values += [changed, no_event if kinds is None else kinds]
        info: dict[str, Any] = {}
        for (key, flag), value in zip(_INFO_KEYS, values):
            if mask is not None and value.dtype != object:
                value = np.where(mask, value, np.zeros_like(value))
            info[key] = value
            info[flag] = every
        if failure is not None:
            info["failure"], info["_failure"] = failure, failure != None if failed is None else failed  # noqa: E711
        return info

    def _info_values(self, values_block: np.ndarray | None) -> list[np.ndarray]:
        """The info's float values (:data:`flexarm_env.compiled.INFO_ROWS`): the kernel's block, or computed."""
        if values_block is not None:
            return list(values_block)
        x = self._x
        return [
            self._step * self.sensors.dt,
            self._mass.copy(),
            x[2].copy(),
            x[3].copy(),
            x[self.plant.base_index].copy(),
            np.array(self._gamma, dtype=float),
            np.array(self._motor_torque, dtype=float),
        ]

    @property
    def state(self) -> np.ndarray:
        """True plant states (the plant's components, see :mod:`flexarm_env.beam`), shape ``(num_envs, n_state)``."""
        return np.stack(self._x, axis=1)

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One ``rgb_array`` frame per sub-env, or None without ``render_mode="rgb_array"``."""
        if self.render_mode != "rgb_array":
            return None
        from flexarm_env.render import draw_arm

        index = self._base + self._step
        x = self._x
        return tuple(
            draw_arm(
                float(x[self.plant.base_index][i]),
                float(x[2][i]),
                float(self._ref[0, index[i]]),
                float(self._mass[i]),
                self.link,
            )
            for i in range(self.num_envs)
        )
