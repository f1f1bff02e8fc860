"""A native batched FlexArm-v0: N arms stepped together by the numpy kernels of :mod:`flexarm_env.dynamics`.

``gym.make_vec("FlexArm-v0", num_envs=N, vectorization_mode="vector_entry_point")`` builds a
:class:`FlexArmVectorEnv`. It runs the same kernels as :class:`~flexarm_env.env.FlexArmEnv`
(there with Python floats and ``xp=math``, here with arrays of shape ``(N,)`` and ``xp=numpy``)
and the same bookkeeping (:mod:`flexarm_env.episode`), so its trajectories equal those of N
single envs with the same seeds: sub-env ``i`` owns a generator seeded as
``FlexArmEnv.reset(seed=seed + i)`` seeds it, exactly as Gymnasium's ``SyncVectorEnv`` does,
and draws from it in the same order (scenario masses, strain-gauge bias, one noise sample per
sensor sample). Observations agree bit for bit; the float64 state, reward and ``info`` agree to
rounding (numpy's vectorised ``tanh`` may differ from libm's in the last bit).

``backend="compiled"`` (what the default ``"auto"`` picks where the kernel is built) replaces the
numpy kernels of a sample step by the optional C kernel of :mod:`flexarm_env.compiled` (a
transcription of the same functions, held to them by ``tests/test_compiled.py``); the
bookkeeping, seeding and noise streams are the same.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from flexarm_env import compiled, dynamics
from flexarm_env import sensors as sensor_model
from flexarm_env.env import FlexArmEnv, RewardParams, reward
from flexarm_env.episode import apply_events, initial_conditions, plan_episode, stage_table
from flexarm_env.params import LinkParams, MotorParams, SensorParams
from flexarm_env.scenarios import Scenario, make_scenario

#: Longest block of sensor-noise samples drawn at once per sub-env (samples).
NOISE_BLOCK = 4096
#: The info keys with their ``_key`` masks, in the order :meth:`FlexArmVectorEnv._infos` fills them.
_INFO_KEYS = tuple((key, f"_{key}") for key in (*compiled.INFO_ROWS, "payload_changed", "event"))


class FlexArmVectorEnv(VectorEnv):
    """``num_envs`` FlexArm-v0 arms in one batch, with next-step autoreset.

    ## Description

    The plant, sensors, scenarios, actions, observations, rewards and episode ends of
    :class:`~flexarm_env.env.FlexArmEnv`, for ``num_envs`` independent arms. Each sub-env
    has its own scenario draw (``pick_and_place`` draws its own masses), payload schedule,
    bias, noise and episode clock.

    ## Action Space

    ``Box(-1, 1, (num_envs, 1), float32)``; a ``(num_envs,)`` array is accepted too.

    ## Observation Space

    ``Box(float32, (num_envs, 6))``: the rows of the single env's observation.

    ## Autoreset

    ``metadata["autoreset_mode"]`` is ``AutoresetMode.NEXT_STEP``: the step after a sub-env
    terminates or truncates resets it (with the constructor's scenario and payload) and returns
    its first observation with reward 0 and both flags False, as ``SyncVectorEnv`` does.
    ``reset(options={"reset_mask": mask})`` resets only the sub-envs where ``mask`` is True.

    ## Info

    As ``SyncVectorEnv`` batches the single env's info: each key holds an ``(num_envs,)``
    array (``event`` and ``failure`` object arrays) and ``"_key"`` the boolean mask of the
    sub-envs that report it. The all-True mask of a step and the all-None ``event`` of a step
    without events are shared read-only arrays; every other array is new at each step.

    ## Arguments

    ``num_envs`` (>= 1), the arguments of :class:`~flexarm_env.env.FlexArmEnv`, and ``backend``:

    - ``"numpy"``: the reference, the kernels of :mod:`flexarm_env.dynamics` on arrays.
    - ``"compiled"``: the optional C kernel of :mod:`flexarm_env.compiled` for the sample step
      (drive, RK4, sensors, reward, observation), 4–5× faster at N = 1024, for every motor and
      control mode. Its observations, episode ends and events equal
      the numpy backend's; states, rewards and infos agree to rounding (its ``cos`` and ``tanh``
      are glibc's vector ones): ``tests/test_compiled.py`` measures how closely.
    - ``"auto"`` (default): ``"compiled"`` where it is built, else ``"numpy"``. The attribute
      ``backend`` tells which one runs.

    ## Version History

    - v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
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
        backend: str = "auto",
    ) -> None:
        if backend not in ("auto", "numpy", "compiled"):
            raise ValueError(f"backend must be 'auto', 'numpy' or 'compiled', got {backend!r}")
        if isinstance(num_envs, bool) or int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a whole number >= 1, got {num_envs!r}")
        # The single env validates the arguments and holds the resolved parameters and spaces.
        proto = FlexArmEnv(
            scenario,
            payload,
            motor,
            control_mode,
            noise,
            frame_skip,
            link=link,
            motor_params=motor_params,
            sensors=sensors,
            reward_weights=reward_weights,
            offset_limit=offset_limit,
            strain_limit=strain_limit,
            substeps=substeps,
            scenario_kwargs=scenario_kwargs,
            render_mode=render_mode,
        )
        self.num_envs = n = int(num_envs)
        self.link, self.motor_params, self.sensors = proto.link, proto.motor_params, proto.sensors
        self.reward_weights = proto.reward_weights
        self.motor, self.control_mode, self.noise = proto.motor, proto.control_mode, proto.noise
        self.frame_skip, self.substeps = proto.frame_skip, proto.substeps
        self.offset_limit, self.strain_limit = proto.offset_limit, proto.strain_limit
        self.render_mode = render_mode
        self.dt = proto.dt
        self._scenario_spec, self._payload_spec = scenario, payload
        self._scenario_kwargs = dict(scenario_kwargs or {})

        self.single_observation_space = proto.observation_space
        self.single_action_space = proto.action_space
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self._obs_low = proto._obs_low
        self._obs_high = proto._obs_high

        # Per sub-env episode data.
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._plans: list[Any] = [None] * n
        self.scenarios: list[Scenario | None] = [None] * n
        self._event_at = [np.empty(0, dtype=np.int64)] * n  # sample indices with events, per sub-env
        self._next_event = np.full(n, np.iinfo(np.int64).max)  # next such sample, per sub-env
        # Reference tables of all sub-envs, side by side: sub-env i reads column base[i] + step[i].
        self._tables: dict[int, tuple[int, np.ndarray]] = {}
        self._ref = np.zeros((3, 0))
        self._base = np.zeros(n, dtype=np.int64)
        # The ideal motor's reference at every RK4 stage (episode.stage_table), side by side likewise.
        self._stage_tables: dict[int, tuple[int, np.ndarray]] = {}
        self._stage = np.zeros((3, 0))
        self._stage_base = np.zeros(n, dtype=np.int64)
        # Noise: per sub-env a block of draws, read at flat index row * NOISE_BLOCK + cursor.
        self._block = NOISE_BLOCK
        self._noise = np.zeros((n, self._block) if self.noise else (0, 0))
        self._noise_flat = self._noise.reshape(-1)
        self._cursor = np.zeros(n, dtype=np.int64)
        self._block_len = np.zeros(n, dtype=np.int64)
        self._block_state: list[dict[str, Any] | None] = [None] * n
        self._drawn = np.zeros(n, dtype=np.int64)  # noise samples drawn from the generator this episode
        self._row_offset = np.arange(n, dtype=np.int64) * self._block
        self._refill_in = 0

        z = np.zeros(n)
        self._x = (z, z, z, z)
        self._mass, self._integral, self._gripper, self._bias = z.copy(), z.copy(), z.copy(), z.copy()
        self._theta_read, self._rate, self._torque_read, self._motor_torque = z, z, z, z
        self._step = np.zeros(n, dtype=np.int64)
        self._n_steps = np.ones(n, dtype=np.int64)
        self._autoreset = np.zeros(n, dtype=bool)
        self._any_autoreset = False
        self._countdown = 0  # samples before the first sub-env can be truncated (0: check)
        self._event_countdown = 0  # samples before the next payload event or hit (0: check)
        self._has_reset = False

        if backend == "auto":
            backend = "compiled" if compiled.available() else "numpy"
        #: The backend in use: ``"numpy"`` or ``"compiled"``.
        self.backend = backend
        self._kernel: compiled.Kernel | None = None
        self._stale = True  # the compiled kernel must be re-bound: arrays were replaced
        self._every: np.ndarray | None = None
        self._scenario_cache: dict[Any, Scenario] = {}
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
                self.strain_limit,
                self.reward_weights,
                self._obs_low,
                self._obs_high,
            )

    # ------------------------------------------------------------------ reset
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all sub-envs (or those of ``options["reset_mask"]``).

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
            ``(num_envs, 6)`` float32 and the batched info of the reset sub-envs.
        """
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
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
        if not self._has_reset and not mask.all():
            raise ValueError("the first reset must reset every sub-env (no reset_mask)")
        self._reset_envs(np.flatnonzero(mask), seeds, options)
        self._autoreset[mask] = False
        self._any_autoreset = bool(self._autoreset.any())
        self._has_reset = True
        return self._observations(), self._infos(mask, np.zeros(n, dtype=bool), None, None)

    def _reset_envs(self, indices: np.ndarray, seeds: list[int | None], options: dict[str, Any]) -> None:
        spec = options.get("scenario", self._scenario_spec)
        payload = options.get("payload", self._payload_spec)
        kwargs = self._scenario_kwargs if spec == self._scenario_spec else {}
        theta_m, theta_m_dot, theta_t, theta_t_dot = (c.copy() for c in self._x)
        theta_read, rate, torque_read, motor_torque = (
            c.copy() for c in (self._theta_read, self._rate, self._torque_read, self._motor_torque)
        )
        for i in indices.tolist():
            rng = self._generator(i, seeds[i])
            scenario = self._make_scenario(spec, payload, rng, kwargs)
            plan = plan_episode(scenario, self.sensors.dt)
            self.scenarios[i], self._plans[i] = scenario, plan
            self._base[i] = self._table_offset(plan.table)
            if self.motor == "ideal":
                stages = stage_table(scenario.reference, plan.n_steps, self.sensors.dt, self.substeps)
                self._stage_base[i] = self._stage_offset(stages)
            self._n_steps[i] = plan.n_steps
            steps = np.array(plan.event_steps, dtype=np.int64)
            self._event_at[i] = steps
            self._next_event[i] = steps[0] if steps.size else np.iinfo(np.int64).max
            mass = scenario.payload
            x, integral, gamma0 = initial_conditions(float(plan.table[0, 0]), mass, self.link, self.motor_params)
            theta_m[i], theta_m_dot[i], theta_t[i], theta_t_dot[i] = x
            self._mass[i], self._integral[i], self._gripper[i] = mass, integral, 0.0
            self._step[i] = 0
            self._bias[i] = float(rng.normal(0.0, self.sensors.torque_bias_std)) if self.noise else 0.0
            if self.noise:
                self._draw_block(i)
            theta_read[i] = sensor_model.read_encoder(x[0], self.sensors, math)
            rate[i] = 0.0
            motor_torque[i] = gamma0
        self._x = (theta_m, theta_m_dot, theta_t, theta_t_dot)
        self._theta_read, self._rate, self._motor_torque = theta_read, rate, motor_torque
        gamma = dynamics.coupling_torque(theta_m[indices], theta_t[indices], self.link)
        torque_read[indices] = sensor_model.read_torque(
            gamma, self._bias[indices], self._take_noise(indices), self.sensors, np
        )
        self._torque_read = torque_read
        self._stale = True
        self._countdown = int(np.min(self._n_steps - self._step))
        self._event_countdown = 0

    def _make_scenario(self, spec: Any, payload: Any, rng: np.random.Generator, kwargs: dict[str, Any]) -> Scenario:
        """:func:`make_scenario`, remembered for the arguments whose scenario draws nothing from ``rng``.

        A scenario that leaves the generator untouched depends on its arguments alone, so it is
        built once; one that draws (``pick_and_place``'s masses) is built at every reset.
        """
        try:
            key: Any = (spec, payload, tuple(sorted(kwargs.items())))
            hash(key)
        except TypeError:
            key = None
        if key is not None and key in self._scenario_cache:
            return self._scenario_cache[key]
        before = rng.bit_generator.state
        scenario = make_scenario(spec, payload, rng, **kwargs)
        if key is not None and rng.bit_generator.state == before:
            self._scenario_cache[key] = scenario
        return scenario

    def _generator(self, i: int, seed: int | None) -> np.random.Generator:
        """Sub-env ``i``'s generator, placed where a single env's would be after its draws so far."""
        if seed is not None:
            self._rngs[i], _ = seeding.np_random(seed)
        elif self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random()
        else:
            self._rewind(i)
        self._block_state[i] = None
        self._drawn[i] = 0
        return self._rngs[i]  # type: ignore[return-value]

    def _rewind(self, i: int) -> None:
        # The noise block was drawn ahead; put the generator back just after the samples used.
        state = self._block_state[i]
        if state is None or self._cursor[i] == self._block_len[i]:
            return
        rng = self._rngs[i]
        rng.bit_generator.state = state  # type: ignore[union-attr]
        rng.normal(0.0, self.sensors.torque_noise_std, size=int(self._cursor[i]))  # type: ignore[union-attr]

    def _draw_block(self, i: int) -> None:
        # One noise sample per sensor sample: n_steps + 1 in an episode (the reset reads once).
        rng = self._rngs[i]
        length = int(min(self._block, self._n_steps[i] + 1 - self._drawn[i]))
        self._block_state[i] = rng.bit_generator.state  # type: ignore[union-attr]
        self._noise[i, :length] = rng.normal(0.0, self.sensors.torque_noise_std, size=length)  # type: ignore[union-attr]
        self._drawn[i] += length
        self._block_len[i] = length
        self._cursor[i] = 0
        self._refill_in = 0  # recompute at the next read

    def _take_noise(self, live: np.ndarray | None) -> Any:
        """The next noise sample of each live sub-env (all when ``live`` is None), advancing their cursors."""
        if not self.noise:
            return 0.0
        self._ready_noise()
        if live is None:
            noise = self._noise_flat[self._row_offset + self._cursor]
            self._cursor += 1
        elif live.dtype == np.bool_:
            noise = self._noise_flat[self._row_offset + self._cursor]
            self._cursor += live
        else:  # indices
            noise = self._noise_flat[self._row_offset[live] + self._cursor[live]]
            self._cursor[live] += 1
        return noise

    def _table_offset(self, table: np.ndarray) -> int:
        key = id(table)
        if key not in self._tables:
            # Tables are cached per trajectory (episode.reference_table), so few distinct ones exist.
            self._tables[key] = (self._ref.shape[1], table)
            self._ref = np.concatenate([self._ref, table], axis=1)
        return self._tables[key][0]

    def _stage_offset(self, table: np.ndarray) -> int:
        key = id(table)
        if key not in self._stage_tables:
            self._stage_tables[key] = (self._stage.shape[1], table)
            self._stage = np.concatenate([self._stage, table], axis=1)
        return self._stage_tables[key][0]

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
            ``(num_envs, 6)`` float32, ``(num_envs,)`` float64, bool, bool and the batched info.
        """
        if not self._has_reset:
            raise RuntimeError("call reset() before step()")
        n = self.num_envs
        kernel = self._kernel
        a = np.asarray(actions, dtype=float)
        if a.shape not in ((n, 1), (n,)):
            raise ValueError(f"actions must have shape ({n}, 1) or ({n},), got shape {a.shape}")
        a = a.reshape(n)
        if kernel is None:
            if not np.isfinite(a).all():
                raise ValueError(f"actions must be finite, got {actions!r}")
            a = np.minimum(np.maximum(a, -1.0), 1.0)  # np.clip, with less overhead
        elif (
            self.frame_skip == 1
            and not self._any_autoreset
            and self._event_countdown > 0
            and not self._stale
            and (not self.noise or self._refill_in > 0)
        ):  # the common step: one sample, no reset, no event, no noise to draw: one call to the kernel
            flagged = kernel.step(a)
            if flagged < 0:
                raise ValueError(f"actions must be finite, got {actions!r}")
            self._refill_in -= 1
            self._event_countdown -= 1
            self._countdown -= 1
            obs, rewards, info_values = kernel.outputs()
            changed = np.zeros(n, dtype=bool)
            return self._end_step(
                obs, rewards, info_values, kernel.nonfinite, kernel.strained, flagged > 0, None, changed, None
            )
        elif not kernel.start(a):  # clips them, or refuses them unchanged
            raise ValueError(f"actions must be finite, got {actions!r}")

        resetting = self._autoreset
        any_reset = self._any_autoreset
        if any_reset:
            self._reset_envs(np.flatnonzero(resetting), [None] * n, {})
        changed = np.zeros(n, dtype=bool)
        kinds: np.ndarray | None = None
        if kernel is not None:
            nonfinite, strained = kernel.nonfinite, kernel.strained
        else:
            nonfinite = np.zeros(n, dtype=bool)
            strained = np.zeros(n, dtype=bool)
        flagged = False  # some sub-env has a flag in nonfinite or strained
        for sample in range(self.frame_skip):
            if sample == 0 and not any_reset:  # every sub-env runs (those that ended were reset)
                live, all_live = None, True
            else:
                live = ~(resetting | nonfinite | strained | (self._step >= self._n_steps))
                all_live = bool(live.all())
                if not all_live and not live.any():
                    break
            if self._event_countdown <= 0 or not all_live:  # some sub-env may have an event at this sample
                due = self._step == self._next_event
                if not all_live:
                    due &= live  # type: ignore[operator]
                if due.any():
                    kinds = self._apply_events(np.flatnonzero(due), changed, kinds)
                self._event_countdown = int(np.min(self._next_event - self._step))
            # Lower bounds on the samples left before the next event and before the first truncation.
            self._event_countdown -= 1
            self._countdown = self._countdown - 1 if all_live else 0
            if kernel is not None:
                if self._stale:
                    self._bind_kernel()
                self._ready_noise()
                flagged = kernel.advance(None if all_live else live) > 0
                continue
            with np.errstate(invalid="ignore", over="ignore"):  # a diverged arm is caught just below
                self._advance(a, None if all_live else live)
                theta_m, theta_m_dot, theta_t, theta_t_dot = self._x
                bad = ~np.isfinite(theta_m + theta_m_dot + theta_t + theta_t_dot)
                strain = np.abs(dynamics.coupling_torque(theta_m, theta_t, self.link))
            over = ~bad & (strain > self.strain_limit)
            if not all_live:
                bad &= live  # type: ignore[operator]
                over &= live  # type: ignore[operator]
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
            theta_m, theta_m_dot, theta_t, theta_t_dot = self._x
            index = self._base + self._step
            with np.errstate(invalid="ignore", over="ignore"):
                rewards = reward(theta_t - self._ref[0, index], theta_m_dot - theta_t_dot, a, self.reward_weights)
        return self._end_step(
            obs, rewards, info_values, nonfinite, strained, flagged, resetting if any_reset else None, changed, kinds
        )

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
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Episode ends, failure reasons, autoreset flags and info of a step (``obs`` None: compute it)."""
        n = self.num_envs
        any_nonfinite = flagged and bool(nonfinite.any())
        if any_nonfinite:
            rewards = np.where(nonfinite, -1e3, rewards)
        terminated = nonfinite | strained if flagged else np.zeros(n, dtype=bool)
        if self._countdown <= 0:
            truncated = ~terminated & (self._step >= self._n_steps)
            self._countdown = int(np.min(self._n_steps - self._step))
        else:
            truncated = np.zeros(n, dtype=bool)
        if resetting is not None:
            rewards[resetting] = 0.0
            terminated &= ~resetting
            truncated &= ~resetting
        self._autoreset = terminated | truncated
        self._any_autoreset = bool(self._autoreset.any()) if flagged or self._countdown <= 0 else False
        failure = None
        if flagged and terminated.any():
            failure = np.full(n, None, dtype=object)
            failure[strained] = "strain limit"
            failure[nonfinite] = "non-finite state"
        if obs is None:
            obs = self._observations(check=any_nonfinite)
        return obs, rewards, terminated, truncated, self._infos(None, changed, kinds, failure, info_values)

    def _apply_events(self, due: np.ndarray, changed: np.ndarray, kinds: np.ndarray | None) -> np.ndarray | None:
        theta_t_dot = self._x[3].copy()
        for i in due.tolist():
            plan, k = self._plans[i], int(self._step[i])
            theta_t_dot[i], self._mass[i], self._gripper[i], kind = apply_events(
                float(theta_t_dot[i]),
                float(self._mass[i]),
                float(self._gripper[i]),
                plan.hits.get(k, ()),
                plan.events.get(k, ()),
                self.link,
            )
            if kind is not None:
                changed[i] = True
                if kinds is None:
                    kinds = np.full(self.num_envs, None, dtype=object)
                kinds[i] = kind
            later = self._event_at[i][self._event_at[i] > k]
            self._next_event[i] = later[0] if later.size else np.iinfo(np.int64).max
        self._x = (self._x[0], self._x[1], self._x[2], theta_t_dot)
        self._stale = True
        return kinds

    def _advance(self, a: np.ndarray, live: np.ndarray | None) -> None:
        """One sensor sample of the live sub-envs (all when ``live`` is None): drive, RK4, sensors."""
        dt, motor, link, sensors = self.sensors.dt, self.motor_params, self.link, self.sensors
        index = self._base + self._step
        x, integral = self._x, self._integral
        if self.control_mode == "torque":
            torque = a * motor.torque_limit
            new_x = dynamics.step_torque_components(x, self._mass, torque, dt, link, motor, self.substeps, np)
        elif self.motor == "servo":
            ref = self._ref[:, index]
            torque, integral = dynamics.servo_torque(
                ref[0] + a * self.offset_limit, ref[1], ref[2], x[0], x[1], integral, dt, motor, np
            )
            new_x = dynamics.step_torque_components(x, self._mass, torque, dt, link, motor, self.substeps, np)
        else:
            start = self._stage_base + self._step * (3 * self.substeps + 1)
            new_x = dynamics.step_prescribed_stages(
                x, self._mass, self._stage[0], self._stage[1], start, a * self.offset_limit, dt, link, self.substeps, np
            )
            gamma = dynamics.coupling_torque(new_x[0], new_x[2], link)
            torque = dynamics.ideal_motor_torque(new_x[1], self._ref[2, index + 1], gamma, motor, np)
        theta_read = sensor_model.read_encoder(new_x[0], sensors, np)
        rate = sensor_model.filter_rate(self._rate, theta_read, self._theta_read, dt, sensors)
        gamma = dynamics.coupling_torque(new_x[0], new_x[2], link)
        torque_read = sensor_model.read_torque(gamma, self._bias, self._take_noise(live), sensors, np)
        if live is None:
            self._x, self._integral, self._motor_torque = new_x, integral, torque
            self._theta_read, self._rate, self._torque_read = theta_read, rate, torque_read
            self._step = self._step + 1
        else:
            self._x = tuple(np.where(live, new, old) for new, old in zip(new_x, x))  # type: ignore[assignment]
            self._integral = np.where(live, integral, self._integral)
            self._motor_torque = np.where(live, torque, self._motor_torque)
            self._theta_read = np.where(live, theta_read, self._theta_read)
            self._rate = np.where(live, rate, self._rate)
            self._torque_read = np.where(live, torque_read, self._torque_read)
            self._step = self._step + live

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        # Pickling copies views: the flat noise view must be a view of the unpickled block again,
        # and an unpickled kernel is not bound to the unpickled arrays yet.
        self._noise_flat = self._noise.reshape(-1)
        self._stale = True

    def _bind_kernel(self) -> None:
        """Give the compiled kernel contiguous arrays it may update in place, and point it at them."""
        x = np.array(self._x, dtype=float)  # (4, n), a fresh copy
        self._x = (x[0], x[1], x[2], x[3])
        arrays = {"x": x}
        for name in ("mass", "integral", "motor_torque", "theta_read", "rate", "torque_read", "bias", "gripper"):
            value = np.array(getattr(self, f"_{name}"), dtype=float)
            setattr(self, f"_{name}", value)
            arrays[name] = value
        self._ref = np.ascontiguousarray(self._ref, dtype=float)
        self._step = np.array(self._step, dtype=np.int64)
        arrays.update(ref=self._ref, base=self._base, step=self._step, cursor=self._cursor)
        if self.motor == "ideal" and self.control_mode != "torque":
            self._stage = np.ascontiguousarray(self._stage, dtype=float)
            arrays.update(stage=self._stage, stage_base=self._stage_base)
        self._kernel.bind(arrays, self._noise_flat if self.noise else None, self._row_offset)  # type: ignore[union-attr]
        self._stale = False

    def _ready_noise(self) -> None:
        """Refill the noise blocks that are used up, before one sample per live arm is read from them."""
        if not self.noise:
            return
        if self._refill_in <= 0:
            for i in np.flatnonzero(self._cursor >= self._block_len).tolist():
                self._draw_block(i)
            self._refill_in = int(np.min(self._block_len - self._cursor))
        self._refill_in -= 1

    # ------------------------------------------------------------------ outputs
    def _observations(self, check: bool = True) -> np.ndarray:
        index = self._base + self._step
        obs = np.stack(
            [self._theta_read, self._rate, self._torque_read, self._ref[0, index], self._ref[1, index], self._gripper],
            axis=1,
        )
        if check and not np.isfinite(obs).all():  # readings are finite while the states are
            obs = np.nan_to_num(obs, nan=0.0)
        return np.minimum(np.maximum(obs, self._obs_low), self._obs_high).astype(np.float32)

    def _infos(
        self,
        mask: np.ndarray | None,
        changed: np.ndarray,
        kinds: np.ndarray | None,
        failure: np.ndarray | None,
        values_block: np.ndarray | None = None,
    ) -> dict[str, Any]:
        """The single env's info batched as ``SyncVectorEnv`` batches it (``mask``: sub-envs reporting).

        ``values_block`` holds the float values in the rows of :data:`flexarm_env.compiled.INFO_ROWS`
        (the compiled kernel writes them); without it they are computed here.
        """
        n = self.num_envs
        theta_m, _, theta_t, theta_t_dot = self._x
        if self._every is None:  # shared, read-only: every sub-env reports / no event
            self._every, self._no_event = np.ones(n, dtype=bool), np.full(n, None, dtype=object)
            self._every.flags.writeable = self._no_event.flags.writeable = False
        every = self._every if mask is None else mask
        if values_block is not None:
            values: list[np.ndarray] = list(values_block)
        else:
            values = [
                self._step * self.sensors.dt,
                self._mass.copy(),
                theta_t.copy(),
                theta_t_dot.copy(),
                theta_m.copy(),
                dynamics.coupling_torque(theta_m, theta_t, self.link),
                self._motor_torque.copy(),
            ]
        values += [changed, self._no_event if kinds is None else kinds]
        info: dict[str, Any] = {}
        for (key, flag), value in zip(_INFO_KEYS, values):
            if mask is not None and value.dtype != object:
                value = np.where(mask, value, np.zeros_like(value))
            info[key] = value
            info[flag] = every
        if failure is not None:
            info["failure"], info["_failure"] = failure, failure != None  # noqa: E711
        return info

    @property
    def state(self) -> np.ndarray:
        """True plant states ``[θm, θm', θt, θt']`` (rad, rad/s), shape ``(num_envs, 4)``: an oracle."""
        return np.stack(self._x, axis=1)

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One ``rgb_array`` frame per sub-env, or None without ``render_mode="rgb_array"``."""
        if self.render_mode != "rgb_array":
            return None
        from flexarm_env.render import draw_arm

        index = self._base + self._step
        theta_m, _, theta_t, _ = self._x
        return tuple(
            draw_arm(
                float(theta_m[i]), float(theta_t[i]), float(self._ref[0, index[i]]), float(self._mass[i]), self.link
            )
            for i in range(self.num_envs)
        )
