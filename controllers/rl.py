"""Reinforcement-learning baseline: the policy's observation and a saved-policy predictor.

One class, :class:`PolicyObservation`, turns what FlexArm-v0 observes into what the policy sees;
the training wrapper (:class:`PolicyObservationWrapper`, built by :func:`wrap_env`) and the
scoring predictor (:class:`RLPolicy`) both call it, so training and scoring cannot disagree.

The policy's observation, row by row (dimensionless; ``e0 = 0.01 rad``, ``w0 = 1 rad/s``,
``v0 = 0.1 rad/s``, ``m0 = 2 kg``, ``s0 = 1 kg``):

| Num | Feature                          | Source                                          |
|-----|----------------------------------|-------------------------------------------------|
| 0   | ``(θm − θref) / e0``             | encoder, reference                              |
| 1   | ``θm' / w0``                     | encoder rate                                    |
| 2   | ``(Γ / c) / e0``                 | strain gauge: the beam deflection ``θm − θt``   |
| 3   | ``θref`` (rad)                   | reference                                       |
| 4   | ``θref' / w0``                   | reference rate                                  |
| 5   | ``gripper``                      | 1 after a grasp, 0 after a release              |
| 6   | ``d(Γ/c)/dt / v0``               | backward difference over the control period     |
| 7   | ``(m̂ − m0) / s0``               | ``estimated`` / ``oracle`` only: the payload    |
| 8   | ``valid``                        | ``estimated``: the estimate's validity; ``oracle``: 1 |

Everything is clipped to ``±CLIP``. Variants (``obs``): ``hidden`` (rows 0–6, the payload is
not observed), ``estimated`` (an online estimator of :func:`estimators.available` runs on ``θm``
and ``Γ`` at the control rate, reset at each grasp or release seen on the gripper flag; row 7 is
0 before its first valid estimate) and ``oracle`` (the true payload from the env's ``info`` — an
oracle, named as such).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from flexarm_env.params import LinkParams, check_mass

OBS_VARIANTS = ("hidden", "estimated", "oracle")
ALGOS = ("ppo", "sac")
ENV_OBS_SIZE = 6
#: Scales of the features (see the module doc): rad, rad/s, rad/s, kg, kg.
ANGLE_SCALE = 0.01
RATE_SCALE = 1.0
DEFLECTION_RATE_SCALE = 0.1
PAYLOAD_CENTER = 2.0
PAYLOAD_SCALE = 1.0
CLIP = 100.0
#: The shipped model (trained by ``flexarm train-rl``; its JSON says how).
SHIPPED_MODEL = Path(__file__).resolve().parent.parent / "benchmarks" / "data" / "ppo_flexarm.zip"


class Estimate(Protocol):
    """What an estimator returns: payload (kg) and validity."""

    mass: float
    valid: bool


class Estimator(Protocol):
    """The online payload estimator interface of :mod:`estimators`."""

    def reset(self, t0: float | None = None) -> None: ...

    def update(self, t: float, theta_m: float, torque: float) -> Estimate: ...


def feature_size(obs: str) -> int:
    """Length of the policy's observation for variant ``obs``."""
    check_variant(obs)
    return 7 if obs == "hidden" else 9


def check_variant(obs: str) -> str:
    """Return ``obs`` or raise ValueError naming it if it is not one of :data:`OBS_VARIANTS`."""
    if obs not in OBS_VARIANTS:
        raise ValueError(f"obs must be one of {OBS_VARIANTS}, got {obs!r}")
    return obs


def make_estimator(name: str, **kwargs: Any) -> Estimator:
    """Build estimator ``name`` through :func:`estimators.make`, with a message naming bad names."""
    import estimators

    names = tuple(estimators.available())
    if name not in names:
        raise ValueError(f"unknown estimator {name!r}; choose one of {names}")
    return estimators.make(name, **kwargs)  # type: ignore[no-any-return]


def payload_feature(mass: float) -> float:
    """Normalised payload ``(m − m0) / s0`` (m in kg); 0 for a NaN (not yet estimated) mass."""
    m = float(mass)
    return 0.0 if not math.isfinite(m) else (m - PAYLOAD_CENTER) / PAYLOAD_SCALE


class PolicyObservation:
    """Builds the policy's observation from FlexArm-v0's, one control step at a time.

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
        check_variant(obs)
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite control period > 0 s, got {dt!r}")
        if (estimator is None) == (obs == "estimated"):
            raise ValueError(
                f"an estimator is needed for obs='estimated' and only for it; got obs={obs!r}, estimator={estimator!r}"
            )
        self.obs = obs
        self.dt = float(dt)
        self.estimator: Estimator | None = make_estimator(estimator) if isinstance(estimator, str) else estimator
        self.link = link or LinkParams()
        self.size = feature_size(obs)
        high = np.full(self.size, CLIP, dtype=np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.last_estimate: Estimate | None = None
        self._started = False

    def reset(self) -> None:
        """Forget the episode: the next call starts a new one at ``t = 0``."""
        self._started = False

    def _start_estimator(self) -> None:
        """New episode: a fresh estimator (``restart()`` when it has one) whose clock starts at 0.

        An estimator with only ``reset``/``update`` keeps one clock across episodes (its time must
        increase strictly); the episode then starts a new window one period after the last sample.
        """
        assert self.estimator is not None
        restart = getattr(self.estimator, "restart", None)
        if callable(restart):
            restart()
            self._t_origin = 0.0
        else:
            last = getattr(self, "_t_last_sample", None)
            self._t_origin = 0.0 if last is None else last + self.dt
        self.estimator.reset(t0=self._t_origin)

    def __call__(self, env_obs: Any, payload: float | None = None, start: bool = False) -> NDArray[np.float32]:
        """The policy's observation for one env observation.

        Parameters
        ----------
        env_obs : array_like, shape (6,)
            FlexArm-v0 observation ``[θm, θm', Γ, θref, θref', gripper]`` (rad, rad/s, N·m, rad,
            rad/s, –).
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
        theta_m, rate, torque, ref, ref_rate, gripper = (float(v) for v in o)
        deflection = torque / self.link.stiffness
        if start or not self._started:
            self._started = True
            self._t = 0.0
            self._deflection_prev = deflection
            self._gripper = gripper
            if self.estimator is not None:
                self._start_estimator()
        else:
            self._t += self.dt
        deflection_rate = (deflection - self._deflection_prev) / self.dt
        self._deflection_prev = deflection
        features = [
            (theta_m - ref) / ANGLE_SCALE,
            rate / RATE_SCALE,
            deflection / ANGLE_SCALE,
            ref,
            ref_rate / RATE_SCALE,
            gripper,
            deflection_rate / DEFLECTION_RATE_SCALE,
        ]
        if self.obs == "estimated":
            assert self.estimator is not None
            t = self._t_origin + self._t
            if gripper != self._gripper:  # grasp or release: the old estimate is stale
                self.estimator.reset(t0=t)
            est = self.estimator.update(t, theta_m, torque)
            self.last_estimate = est
            self._t_last_sample = t
            features += [payload_feature(est.mass), 1.0 if est.valid else 0.0]
        elif self.obs == "oracle":
            if payload is None:
                raise ValueError("obs='oracle' needs the true payload from info['payload'] at every step")
            features += [payload_feature(check_mass(payload, "info['payload']")), 1.0]
        self._gripper = gripper
        out = np.clip(np.nan_to_num(np.array(features), nan=0.0), -CLIP, CLIP)
        return out.astype(np.float32)


class PolicyObservationWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """FlexArm-v0 seen through :class:`PolicyObservation`: the policy's training env.

    Parameters
    ----------
    env : gymnasium.Env
        A FlexArm-v0 env (any wrappers that keep its 6-value observation and ``info["payload"]``);
        its ``dt`` (control period, s) and ``link`` set the builder's.
    obs : str
        ``"hidden"``, ``"estimated"`` or ``"oracle"``.
    estimator : Estimator or str, optional
        For ``"estimated"``: an estimator or a name for :func:`estimators.make`. Give a name
        when the env is to be re-created from its spec (each copy then builds its own).

    Attributes
    ----------
    builder : PolicyObservation
    """

    def __init__(self, env: gym.Env, obs: str, estimator: Estimator | str | None = None) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, obs=obs, estimator=estimator)
        super().__init__(env)
        base = env.unwrapped
        self.builder = PolicyObservation(obs, float(base.dt), estimator, getattr(base, "link", None))  # type: ignore[attr-defined]
        self.observation_space = self.builder.observation_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.builder.reset()
        return self.builder(obs, info.get("payload"), start=True), info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self.builder(obs, info.get("payload")), reward, terminated, truncated, info


def wrap_env(env: gym.Env, obs: str, estimator: Estimator | str | None = None) -> PolicyObservationWrapper:
    """Wrap a FlexArm-v0 env so that it returns the policy's observation of variant ``obs``.

    The one place where the training observation is built; :class:`RLPolicy` builds the same
    :class:`PolicyObservation` at scoring time.
    """
    return PolicyObservationWrapper(env, obs, estimator)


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
    """A saved stable-baselines3 policy as a FlexArm-v0 controller (SB3's predictor protocol).

    Loads ``PATH.zip`` and its ``PATH.json`` (algorithm, observation variant, estimator, control
    period, offset limit) and feeds the model the observation that :class:`PolicyObservation`
    builds from the env's raw 6-value observation.

    Parameters
    ----------
    path : str or Path, optional
        The saved model (``.zip``); default :data:`SHIPPED_MODEL`.
    dt : float, optional
        The caller's control period (s), default the policy's own. A caller that steps faster
        by a whole factor ``n`` (e.g. the 1 kHz env of ``flexarm vibration`` for a 100 Hz
        policy) gets the policy's action held for ``n`` calls, exactly what ``frame_skip = n``
        does: the policy sees every ``n``-th observation.
    offset_limit : float
        The caller's env ``offset_limit`` (rad; default 0.1, FlexArm-v0's). The action is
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
        offset_limit: float = 0.1,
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
        if not (math.isfinite(offset_limit) and offset_limit > 0):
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
        observation : array_like, shape (6,) or (1, 6)
            FlexArm-v0 observation ``[θm, θm', Γ, θref, θref', gripper]``.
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
            raise ValueError(f"observation must have shape (6,) or (1, 6), got {obs.shape}")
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
    "PolicyObservation",
    "PolicyObservationWrapper",
    "RLPolicy",
    "feature_size",
    "from_spec",
    "payload_feature",
    "save_metadata",
    "wrap_env",
]
