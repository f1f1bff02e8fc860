"""Reinforcement-learning baseline: the policy's observation and a saved-policy predictor.

One class, :class:`PolicyObservation`, turns what FlexArm-v1 observes into what the policy sees;
the training wrapper (:class:`PolicyObservationWrapper`, built by :func:`wrap_env`) and the
scoring predictor (:class:`RLPolicy`) both call it, so training and scoring cannot disagree.

The policy's observation, row by row (dimensionless; ``e0 = 0.01 rad``, ``w0 = 1 rad/s``,
``v0 = 0.1 rad/s``, ``m0 = 2 kg``, ``s0 = 1 kg``):

| Num | Feature                          | Source                                          |
|-----|----------------------------------|-------------------------------------------------|
| 0   | ``(θm − θref) / e0``             | encoder, reference                              |
| 1   | ``θm' / w0``                     | encoder rate                                    |
| 2   | ``(Γ / c) / e0``                 | strain gauge (held in a dropout): ``θm − θt``   |
| 3   | ``θref`` (rad)                   | reference                                       |
| 4   | ``θref' / w0``                   | reference rate                                  |
| 5   | ``gripper``                      | the gripper's commanded state                   |
| 6   | ``d(Γ/c)/dt / v0``               | backward difference over the control period     |
| 7   | ``(m̂ − m0) / s0``               | ``estimated`` / ``oracle`` only: the payload    |
| 8   | ``valid``                        | ``estimated``: the estimate's validity; ``oracle``: 1 |

The env's ``torque_fresh`` flag is not a feature (the shipped policy was trained without it):
during a gauge dropout rows 2 and 6 see the env's held reading (row 6 is 0 while it stays held),
and the ``estimated`` variant's estimator is fed NaN for the torque, the raw channel, which it
rejects. Everything is clipped to ``±CLIP`` (NaN, only from a non-finite state, to 0). Variants
(``obs``): ``hidden`` (rows 0–6, the payload is not observed), ``estimated`` (an online
estimator of :func:`estimators.available` runs on ``θm`` and ``Γ`` at the control rate, reset at
each grasp or release seen on the gripper flag; row 7 is 0 before its first valid estimate) and
``oracle`` (the true payload from the env's ``info`` — an oracle, named as such).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from flexarm_env.params import LinkParams, check_mass

if TYPE_CHECKING:
    from estimators.base import Estimate, Estimator

OBS_VARIANTS = ("hidden", "estimated", "oracle")
ALGOS = ("ppo", "sac")
ENV_OBS_SIZE = 7
#: Scales of the features (see the module doc): rad, rad/s, rad/s, kg, kg.
ANGLE_SCALE = 0.01
RATE_SCALE = 1.0
DEFLECTION_RATE_SCALE = 0.1
PAYLOAD_CENTER = 2.0
PAYLOAD_SCALE = 1.0
CLIP = 100.0
#: The shipped model (trained by ``flexarm train-rl``; its JSON says how).
SHIPPED_MODEL = Path(__file__).resolve().parent.parent / "benchmarks" / "data" / "ppo_flexarm.zip"


def feature_size(obs: str) -> int:
    """Length of the policy's observation for variant ``obs``."""
    check_variant(obs)
    return 7 if obs == "hidden" else 9


def check_variant(obs: str) -> str:
    """Return ``obs`` or raise ValueError naming it if it is not one of :data:`OBS_VARIANTS`."""
    if obs not in OBS_VARIANTS:
        raise ValueError(f"obs must be one of {OBS_VARIANTS}, got {obs!r}")
    return obs


def payload_feature(mass: float) -> float:
    """Normalised payload ``(m − m0) / s0`` (m in kg); 0 for a NaN (not yet estimated) mass."""
    m = float(mass)
    return 0.0 if not math.isfinite(m) else (m - PAYLOAD_CENTER) / PAYLOAD_SCALE


def policy_features(
    env_obs: NDArray[np.float64], deflection_prev: NDArray[np.float64], dt: float, stiffness: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rows 0–6 of the policy's observation (see the module doc) for a batch of env observations.

    Parameters
    ----------
    env_obs : ndarray, shape (n, 7)
        FlexArm-v1 observations ``[θm, θm', Γ, θref, θref', gripper, torque_fresh]`` (rad, rad/s,
        N·m, rad, rad/s, –, –); the held ``Γ`` of a dropout is used as a reading.
    deflection_prev : ndarray, shape (n,)
        The beam deflection ``Γ / c`` (rad) one control period earlier.
    dt : float
        Control period (s).
    stiffness : float
        The link's ``c`` (N·m/rad).

    Returns
    -------
    features : ndarray, shape (n, 7)
        Unclipped.
    deflection : ndarray, shape (n,)
        ``Γ / c`` now (rad), the next call's ``deflection_prev``.
    """
    deflection = env_obs[:, 2] / stiffness
    features = np.empty((env_obs.shape[0], 7))
    features[:, 0] = (env_obs[:, 0] - env_obs[:, 3]) / ANGLE_SCALE
    features[:, 1] = env_obs[:, 1] / RATE_SCALE
    features[:, 2] = deflection / ANGLE_SCALE
    features[:, 3] = env_obs[:, 3]
    features[:, 4] = env_obs[:, 4] / RATE_SCALE
    features[:, 5] = env_obs[:, 5]
    features[:, 6] = (deflection - deflection_prev) / dt / DEFLECTION_RATE_SCALE
    return features, deflection


class BatchedPolicyObservation:
    """Builds the policy's observation for ``num_envs`` arms at once, one control step at a time.

    Each arm keeps its own episode: its clock ``t = k · dt`` at its ``k``-th observation, the
    previous deflection, the gripper flag and (``estimated``) its own online estimator, fed
    ``(t, θm, Γ)`` at every control step, restarted at each episode start and reset at each grasp
    or release (gripper flag change). :class:`PolicyObservation` is this class with one arm.

    Parameters
    ----------
    obs : str
        ``"hidden"``, ``"estimated"`` or ``"oracle"`` (see the module doc).
    dt : float
        Control period (s): the env's ``sensors.dt · frame_skip``.
    num_envs : int
        Arms (>= 1).
    estimator : str or sequence of Estimator, optional
        Required for (and only for) ``"estimated"``: a name for :func:`estimators.make` (each arm
        gets its own), or one estimator per arm.
    link : LinkParams, optional
        The link whose stiffness ``c`` turns ``Γ`` into a deflection (default: Table 1).

    Attributes
    ----------
    last_estimates : list of Estimate or None
        Each arm's estimator output at its last step (``estimated`` only).
    observation_space : gymnasium.spaces.Box
        One arm's observation space, ``(7,)`` or ``(9,)`` within ``±CLIP``.
    """

    def __init__(
        self,
        obs: str,
        dt: float,
        num_envs: int,
        estimator: str | Sequence[Estimator] | None = None,
        link: LinkParams | None = None,
    ) -> None:
        check_variant(obs)
        if not (isinstance(dt, (int, float)) and not isinstance(dt, bool) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite control period > 0 s, got {dt!r}")
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a whole number >= 1, got {num_envs!r}")
        if (estimator is None) == (obs == "estimated"):
            raise ValueError(
                f"an estimator is needed for obs='estimated' and only for it; got obs={obs!r}, estimator={estimator!r}"
            )
        n = num_envs
        if isinstance(estimator, str):
            import estimators as registry  # estimators.make raises ValueError naming a bad name

            estimators: list[Estimator] | None = [registry.make(estimator) for _ in range(n)]
        elif estimator is not None:
            estimators = list(estimator)
            if len(estimators) != n:
                raise ValueError(f"estimator must be a name or {n} estimators (one per arm), got {len(estimators)}")
        else:
            estimators = None
        self.obs = obs
        self.dt = float(dt)
        self.num_envs = n
        self.estimators = estimators
        self.link = link or LinkParams()
        self.size = feature_size(obs)
        high = np.full(self.size, CLIP, dtype=np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.last_estimates: list[Estimate | None] = [None] * n
        self._started = np.zeros(n, dtype=bool)
        self._all = np.arange(n)
        self._k = np.zeros(n, dtype=np.int64)
        self._deflection_prev = np.zeros(n)
        self._gripper = np.zeros(n)
        self._t_origin = np.zeros(n)
        self._t_last_sample = np.full(n, math.nan)  # the last time fed to each estimator (NaN: none yet)

    def reset(self, mask: Any = None) -> None:
        """Forget the episodes of the arms in ``mask`` (all by default): their next call starts one at ``t = 0``."""
        self._started[self._indices(mask)] = False

    def _indices(self, mask: Any) -> NDArray[np.int64]:
        if mask is None:
            return np.arange(self.num_envs)
        m = np.asarray(mask)
        if m.shape != (self.num_envs,) or m.dtype != np.bool_:
            raise ValueError(f"mask must be a boolean array of shape ({self.num_envs},), got {mask!r}")
        return np.flatnonzero(m)

    def _start_estimator(self, i: int) -> None:
        """New episode of arm ``i``: a fresh estimator (``restart()`` when it has one) whose clock starts at 0.

        An estimator with only ``reset``/``update`` keeps one clock across episodes (its time must
        increase strictly); the episode then starts a new window one period after the last sample.
        """
        assert self.estimators is not None
        est = self.estimators[i]
        restart = getattr(est, "restart", None)
        if callable(restart):
            restart()
            self._t_origin[i] = 0.0
        else:
            last = self._t_last_sample[i]
            self._t_origin[i] = 0.0 if math.isnan(last) else last + self.dt
        est.reset(t0=float(self._t_origin[i]))

    def __call__(self, env_obs: Any, payload: Any = None, start: Any = None, mask: Any = None) -> NDArray[np.float32]:
        """The policy's observations for one env observation per arm.

        Parameters
        ----------
        env_obs : array_like, shape (num_envs, 7)
            FlexArm-v1 observations ``[θm, θm', Γ, θref, θref', gripper, torque_fresh]`` (rad,
            rad/s, N·m, rad, rad/s, –, –).
        payload : array_like, shape (num_envs,), optional
            The true payloads (kg) from ``info``; required for (and only read by) ``"oracle"``.
        start : array_like of bool, shape (num_envs,), optional
            First observation of an episode (also implied by an arm's first call after :meth:`reset`).
        mask : array_like of bool, shape (num_envs,), optional
            Only these arms take the step (default all); the others keep their state and get rows of 0.

        Returns
        -------
        ndarray of float32, shape (num_envs, 7) or (num_envs, 9)
        """
        n = self.num_envs
        o = np.asarray(env_obs, dtype=float)
        if o.shape != (n, ENV_OBS_SIZE):
            raise ValueError(f"env observations must have shape ({n}, {ENV_OBS_SIZE}), got {np.shape(env_obs)}")
        whole = mask is None  # every arm: views and whole-array updates instead of index arrays
        idx = self._all if whole else self._indices(mask)
        rows = o if whole else o[idx]
        new = ~self._started if whole else ~self._started[idx]
        if start is not None:
            s = np.asarray(start)
            if s.shape != (n,) or s.dtype != np.bool_:
                raise ValueError(f"start must be a boolean array of shape ({n},), got {start!r}")
            new |= s if whole else s[idx]
        payloads = None
        if self.obs == "oracle":
            if payload is None:
                raise ValueError("obs='oracle' needs the true payload from info['payload'] at every step")
            p = np.asarray(payload, dtype=float).reshape(-1)
            if p.shape != (n,):
                raise ValueError(f"payload must have shape ({n},), got {np.shape(payload)}")
            payloads = p[idx]
            bad = ~(np.isfinite(payloads) & (payloads > 0))
            if bad.any():
                raise ValueError(f"info['payload'] must be a finite mass > 0 kg, got {payloads[bad][0]!r}")
        if new.any():
            begin, going = idx[new], idx[~new]
            self._k[going] += 1
            self._k[begin] = 0
            self._started[begin] = True
            self._deflection_prev[begin] = rows[new, 2] / self.link.stiffness
            self._gripper[begin] = rows[new, 5]
            if self.estimators is not None:
                for i in begin.tolist():
                    self._start_estimator(i)
        elif whole:
            self._k += 1
        else:
            self._k[idx] += 1
        previous = self._deflection_prev if whole else self._deflection_prev[idx]
        features, deflection = policy_features(rows, previous, self.dt, self.link.stiffness)
        if whole:
            self._deflection_prev[:] = deflection
        else:
            self._deflection_prev[idx] = deflection
        if self.obs == "estimated":
            extra = np.empty((idx.size, 2))
            assert self.estimators is not None
            for j, i in enumerate(idx.tolist()):
                est = self.estimators[i]
                t = float(self._t_origin[i] + self._k[i] * self.dt)
                if rows[j, 5] != self._gripper[i]:  # grasp or release: the old estimate is stale
                    est.reset(t0=t)
                torque = float(rows[j, 2]) if rows[j, 6] else math.nan  # a held reading is no sample
                e = est.update(t, float(rows[j, 0]), torque)
                self.last_estimates[i] = e
                self._t_last_sample[i] = t
                extra[j] = payload_feature(e.mass), 1.0 if e.valid else 0.0
            features = np.concatenate([features, extra], axis=1)
        elif payloads is not None:
            extra = np.stack([(payloads - PAYLOAD_CENTER) / PAYLOAD_SCALE, np.ones(idx.size)], axis=1)
            features = np.concatenate([features, extra], axis=1)
        if whole:
            self._gripper[:] = rows[:, 5]
        else:
            self._gripper[idx] = rows[:, 5]
        features[np.isnan(features)] = 0.0  # ±inf land on ±CLIP
        np.clip(features, -CLIP, CLIP, out=features)
        if idx.size == n:
            return features.astype(np.float32)
        out = np.zeros((n, self.size), dtype=np.float32)
        out[idx] = features
        return out


class PolicyObservation:
    """Builds the policy's observation from FlexArm-v1's, one control step at a time, for one env.

    :class:`BatchedPolicyObservation` with one arm (one implementation for both).

    Parameters
    ----------
    obs : str
        ``"hidden"``, ``"estimated"`` or ``"oracle"`` (see the module doc).
    dt : float
        Control period (s): the env's ``sensors.dt · frame_skip``. The builder keeps its own
        clock, ``t = k · dt`` at the ``k``-th observation of an episode.
    estimator : Estimator or str, optional
        Required for (and only for) ``"estimated"``: an estimator, or a name for
        :func:`estimators.make`. It is fed ``(t, θm, Γ)`` at every control step, restarted
        at each episode start and reset at each grasp or release (gripper flag change).
    link : LinkParams, optional
        The link whose stiffness ``c`` turns ``Γ`` into a deflection (default: Table 1).

    Attributes
    ----------
    last_estimate : Estimate or None
        The estimator's output at the last step (``estimated`` only).
    """

    def __init__(
        self, obs: str, dt: float, estimator: Estimator | str | None = None, link: LinkParams | None = None
    ) -> None:
        spec = estimator if isinstance(estimator, str) or estimator is None else [estimator]
        self._batch = BatchedPolicyObservation(obs, dt, 1, spec, link)
        self.obs, self.dt, self.link, self.size = obs, self._batch.dt, self._batch.link, self._batch.size
        self.observation_space = self._batch.observation_space
        self._true = np.ones(1, dtype=bool)

    @property
    def estimator(self) -> Estimator | None:
        """The estimator (``estimated`` only)."""
        return None if self._batch.estimators is None else self._batch.estimators[0]

    @property
    def last_estimate(self) -> Estimate | None:
        return self._batch.last_estimates[0]

    def reset(self) -> None:
        """Forget the episode: the next call starts a new one at ``t = 0``."""
        self._batch.reset()

    def __call__(self, env_obs: Any, payload: float | None = None, start: bool = False) -> NDArray[np.float32]:
        """The policy's observation for one env observation.

        Parameters
        ----------
        env_obs : array_like, shape (7,)
            FlexArm-v1 observation ``[θm, θm', Γ, θref, θref', gripper, torque_fresh]`` (rad,
            rad/s, N·m, rad, rad/s, –, –).
        payload : float, optional
            The true payload (kg) from ``info``; required for (and only read by) ``"oracle"``.
        start : bool
            First observation of an episode (also implied by the first call after ``reset``).

        Returns
        -------
        ndarray of float32, shape (7,) or (9,)
        """
        o = np.asarray(env_obs, dtype=float).reshape(-1)
        if o.shape != (ENV_OBS_SIZE,):
            raise ValueError(f"env observation must have {ENV_OBS_SIZE} values, got shape {np.shape(env_obs)}")
        payloads = [check_mass(payload, "info['payload']")] if payload is not None and self.obs == "oracle" else None
        return self._batch(o[None, :], payloads, self._true if start else None)[0]


def check_penalty(value: Any) -> float:
    """``value`` as a float if it is a finite number >= 0 (a termination penalty); ValueError naming it otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value >= 0):
        raise ValueError(f"termination_penalty must be a finite number >= 0, got {value!r}")
    return float(value)


class PolicyObservationWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """FlexArm-v1 seen through :class:`PolicyObservation`: the policy's training env.

    Parameters
    ----------
    env : gymnasium.Env
        A FlexArm-v1 env (any wrappers that keep its 7-value observation and ``info["payload"]``);
        its ``dt`` (control period, s) and ``link`` set the builder's.
    obs : str
        ``"hidden"``, ``"estimated"`` or ``"oracle"``.
    estimator : Estimator or str, optional
        For ``"estimated"``: an estimator or a name for :func:`estimators.make`. Give a name
        when the env is to be re-created from its spec (each copy then builds its own).
    termination_penalty : float
        Subtracted from the reward of a step that terminates the episode (the strain limit or a
        non-finite state); 0 leaves the env's reward as it is. The env's rewards are all
        negative, so without a penalty an agent is paid to end the episode early.

    Attributes
    ----------
    builder : PolicyObservation
    """

    def __init__(
        self, env: gym.Env, obs: str, estimator: Estimator | str | None = None, termination_penalty: float = 0.0
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, obs=obs, estimator=estimator, termination_penalty=termination_penalty
        )
        super().__init__(env)
        base = env.unwrapped
        self.builder = PolicyObservation(obs, float(base.dt), estimator, getattr(base, "link", None))  # type: ignore[attr-defined]
        self.observation_space = self.builder.observation_space
        self.termination_penalty = check_penalty(termination_penalty)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.builder.reset()
        return self.builder(obs, info.get("payload"), start=True), info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated:
            reward = float(reward) - self.termination_penalty
        return self.builder(obs, info.get("payload")), reward, terminated, truncated, info


def wrap_env(
    env: gym.Env, obs: str, estimator: Estimator | str | None = None, termination_penalty: float = 0.0
) -> PolicyObservationWrapper:
    """Wrap a FlexArm-v1 env so that it returns the policy's observation of variant ``obs``.

    The one place where the training observation is built; :class:`RLPolicy` builds the same
    :class:`PolicyObservation` at scoring time. ``termination_penalty``: see
    :class:`PolicyObservationWrapper`.
    """
    return PolicyObservationWrapper(env, obs, estimator, termination_penalty)


def metadata_path(model_path: str | Path) -> Path:
    """The JSON written beside a saved model: ``policy.zip`` → ``policy.json``."""
    p = Path(model_path)
    return p.with_suffix(".json") if p.suffix == ".zip" else p.with_name(p.name + ".json")


def save_metadata(model_path: str | Path, **fields: Any) -> Path:
    """Write what :class:`RLPolicy` needs to rebuild the observation (and how the model was made)."""
    required = ("algo", "obs", "estimator", "dt", "offset_limit")
    missing = [k for k in required if k not in fields]
    if missing:
        raise ValueError(f"policy metadata needs {missing}")
    path = metadata_path(model_path)
    path.write_text(json.dumps(fields, indent=2, default=str) + "\n")
    return path


class RLPolicy:
    """A saved stable-baselines3 policy as a FlexArm-v1 controller (SB3's predictor protocol).

    Loads ``PATH.zip`` and its ``PATH.json`` (algorithm, observation variant, estimator, control
    period, offset limit) and feeds the model the observation that :class:`PolicyObservation`
    builds from the env's raw 7-value observation.

    Parameters
    ----------
    path : str or Path, optional
        The saved model (``.zip``); default :data:`SHIPPED_MODEL`.
    dt : float, optional
        The caller's control period (s), default the policy's own. A caller that steps faster
        by a whole factor ``n`` (e.g. the 1 kHz env of ``flexarm vibration`` for a 100 Hz
        policy) gets the policy's action held for ``n`` calls, exactly what ``frame_skip = n``
        does: the policy sees every ``n``-th observation.
    offset_limit : float, optional
        The caller's env ``offset_limit`` (rad; default FlexArm-v1's default). The action is
        rescaled so that the servo offset in rad is the one the policy was trained to give.
    estimator : Estimator or str, optional
        Override the estimator named in the JSON (``estimated`` only).
    name : str, optional
        Label used by the benchmarks (default ``rl:<file name>``).

    Attributes
    ----------
    scheduled_payload : float or None
        The payload (kg) in the policy's last observation (``estimated``: the estimate; ``oracle``:
        the true payload; None for ``hidden``), for logging.

    Notes
    -----
    One env at a time. ``episode_start`` (or the first call, or :meth:`reset`) starts an
    episode. The ``oracle`` variant needs :meth:`observe_info` after ``reset`` and every step.
    """

    def __init__(
        self,
        path: str | Path | None = None,
        *,
        dt: float | None = None,
        offset_limit: float | None = None,
        estimator: Estimator | str | None = None,
        name: str | None = None,
    ) -> None:
        model_path = Path(path) if path is not None else SHIPPED_MODEL
        if not model_path.exists() and model_path.with_suffix(".zip").exists():
            model_path = model_path.with_suffix(".zip")
        if not model_path.is_file():
            raise ValueError(f"no saved model at {str(model_path)!r}")
        meta_file = metadata_path(model_path)
        if not meta_file.is_file():
            raise ValueError(f"no policy metadata {str(meta_file)!r} beside the model {str(model_path)!r}")
        self.metadata: dict[str, Any] = json.loads(meta_file.read_text())
        algo = self.metadata["algo"]
        if algo not in ALGOS:
            raise ValueError(f"metadata algo must be one of {ALGOS}, got {algo!r}")
        self.obs = check_variant(self.metadata["obs"])
        self.policy_dt = float(self.metadata["dt"])
        self.dt = self.policy_dt if dt is None else float(dt)
        hold = self.policy_dt / self.dt if math.isfinite(self.dt) and self.dt > 0 else math.nan
        if not (math.isfinite(hold) and hold >= 1 - 1e-9 and abs(hold - round(hold)) < 1e-6):
            raise ValueError(
                f"the policy {model_path.name} acts every {self.policy_dt} s; the caller's dt={dt!r} s must divide it"
            )
        self.hold = int(round(hold))
        self.trained_offset_limit = float(self.metadata["offset_limit"])
        if offset_limit is None:
            from flexarm_env.config import EnvConfig

            offset_limit = EnvConfig().offset_limit
        if not (isinstance(offset_limit, (int, float)) and math.isfinite(offset_limit) and offset_limit > 0):
            raise ValueError(f"offset_limit must be finite and > 0 rad, got {offset_limit!r}")
        self.offset_limit = float(offset_limit)
        self._action_scale = self.trained_offset_limit / self.offset_limit
        est = estimator if estimator is not None else self.metadata.get("estimator")
        self.builder = PolicyObservation(self.obs, self.policy_dt, est if self.obs == "estimated" else None)
        self.name = name or f"rl:{model_path.name}"
        self.path = model_path
        self.needs_info = self.obs == "oracle"
        self.scheduled_payload: float | None = None
        self._payload: float | None = None
        self._calls = 0
        self._action = 0.0
        self.model = _load_model(algo, model_path)

    def observe_info(self, info: dict[str, Any]) -> None:
        """Give the policy the env's ``info`` (only the ``oracle`` variant reads ``info["payload"]``)."""
        if self.needs_info:
            self._payload = check_mass(info["payload"], "info['payload']")

    def reset(self) -> None:
        """Forget the episode: the next ``predict`` starts a new one."""
        self.builder.reset()
        self._calls = 0

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """Action for one env observation (stable-baselines3's predictor protocol).

        Parameters
        ----------
        observation : array_like, shape (7,) or (1, 7)
            FlexArm-v1 observation ``[θm, θm', Γ, θref, θref', gripper, torque_fresh]``.
        state : any
            Recurrent state; unused (returned as is).
        episode_start : bool or array_like of one bool, optional
            True at the first observation of an episode.
        deterministic : bool
            Passed to the model (the mean action when True).

        Returns
        -------
        action : ndarray of float32, shape (1,) or (1, 1)
            In [-1, 1], scaled to the caller's ``offset_limit``.
        state : any
            ``state`` unchanged.
        """
        obs = np.asarray(observation, dtype=float)
        if obs.shape not in ((ENV_OBS_SIZE,), (1, ENV_OBS_SIZE)):
            raise ValueError(f"observation must have shape ({ENV_OBS_SIZE},) or (1, {ENV_OBS_SIZE}), got {obs.shape}")
        start = bool(np.any(episode_start)) if episode_start is not None else False
        if start:
            self.reset()
        if self._calls % self.hold == 0:
            if self.needs_info and self._payload is None:
                raise RuntimeError("the oracle RL policy needs info: call observe_info(info) after each reset and step")
            features = self.builder(obs.reshape(ENV_OBS_SIZE), self._payload, start=self._calls == 0)
            action, _ = self.model.predict(features, deterministic=deterministic)
            a = float(np.clip(np.asarray(action, dtype=float).reshape(-1)[0], -1.0, 1.0)) * self._action_scale
            self._action = min(max(a, -1.0), 1.0)
            if self.obs == "oracle":
                self.scheduled_payload = self._payload
            elif self.obs == "estimated" and self.builder.last_estimate is not None:
                self.scheduled_payload = float(self.builder.last_estimate.mass)
        self._calls += 1
        out = np.array([self._action], dtype=np.float32)
        return (out.reshape(1, 1) if obs.ndim == 2 else out), state


def _load_model(algo: str, path: Path) -> Any:
    from stable_baselines3 import PPO, SAC

    cls: dict[str, Callable[..., Any]] = {"ppo": PPO.load, "sac": SAC.load}
    return cls[algo](str(path), device="cpu")


def from_spec(path: str | None, **kwargs: Any) -> RLPolicy:
    """The ``rl:PATH`` family of :func:`controllers.make`: an :class:`RLPolicy` named ``rl:PATH``.

    Parameters
    ----------
    path : str
        The saved model (``.zip``, with its ``.json`` beside it).
    **kwargs
        Those of :class:`RLPolicy` (``dt``, ``offset_limit``, ``estimator``, ``name``).
    """
    if not path:
        raise ValueError(f"an RL controller spec is 'rl:PATH', got path {path!r}")
    kwargs.setdefault("name", f"rl:{path}")
    return RLPolicy(path, **kwargs)


__all__ = [
    "OBS_VARIANTS",
    "SHIPPED_MODEL",
    "BatchedPolicyObservation",
    "PolicyObservation",
    "PolicyObservationWrapper",
    "RLPolicy",
    "feature_size",
    "from_spec",
    "payload_feature",
    "policy_features",
    "save_metadata",
    "wrap_env",
]
