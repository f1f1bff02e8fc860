"""A stable-baselines3 ``VecEnv`` over FlexArm-v1's native vector env, seen through the policy's observation.

:class:`FlexArmVecEnv` steps ``gym.make_vec("FlexArm-v1", num_envs=N,
vectorization_mode="vector_entry_point")`` — N arms in one batch — and turns its observations
into the policy's (:class:`controllers.rl.BatchedPolicyObservation`, the batched form of the
observation that :class:`controllers.rl.RLPolicy` builds at scoring time). It follows SB3's
``VecEnv`` semantics, as ``DummyVecEnv`` over single envs wrapped by
:func:`controllers.rl.wrap_env` does, and equals it for the same seeds:

- **same-step reset**: when sub-env ``i`` terminates or truncates, ``dones[i]`` is True, the
  returned observation is the first of its next episode (the native env's
  ``reset(options={"reset_mask": dones})``, instead of its next-step autoreset) and
  ``infos[i]["terminal_observation"]`` holds the last one; ``reset_infos[i]`` the reset's info;
- ``infos[i]["TimeLimit.truncated"]`` is ``truncated and not terminated`` at every step;
- ``infos[i]`` otherwise holds the single env's info (``time``, ``payload``, ``theta_t``, …,
  ``failure`` when it terminated);
- ``seed(s)`` then ``reset()`` seeds sub-env ``i`` with ``s + i``; ``set_options`` passes reset
  options (the same for every sub-env);
- rewards are float32 (the env's, less ``termination_penalty`` at a step that terminates, as
  :class:`controllers.rl.PolicyObservationWrapper` does), observations float32 of shape
  ``(N, 7)`` or ``(N, 9)``.

With ``obs="estimated"`` each sub-env runs its own online estimator.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from controllers.rl import BatchedPolicyObservation, check_penalty, check_variant


class FlexArmVecEnv(VecEnv):
    """``num_envs`` FlexArm-v1 arms as one SB3 ``VecEnv`` (see the module doc).

    Parameters
    ----------
    num_envs : int
        Sub-envs (>= 1).
    obs : str
        Observation variant of :mod:`controllers.rl`: ``"hidden"``, ``"estimated"`` or ``"oracle"``.
    estimator : str, optional
        For ``"estimated"``: the estimator name (:func:`estimators.available`); each sub-env gets one.
    termination_penalty : float
        Subtracted from the reward of a step that terminates a sub-env's episode (>= 0).
    **env_kwargs
        Arguments of FlexArm-v1's vector env (those of ``gym.make("FlexArm-v1", ...)`` and
        ``backend``).

    Attributes
    ----------
    venv : flexarm_env.vector_env.FlexArmVectorEnv
        The native vector env.
    builder : controllers.rl.BatchedPolicyObservation
        The policy's observation, one row per sub-env.
    """

    def __init__(
        self,
        num_envs: int,
        obs: str = "hidden",
        estimator: str | None = None,
        termination_penalty: float = 0.0,
        **env_kwargs: Any,
    ) -> None:
        import flexarm_env  # noqa: F401  (registers FlexArm-v1)
        from flexarm_env.vector_env import FlexArmVectorEnv

        check_variant(obs)
        self.termination_penalty = check_penalty(termination_penalty)
        venv = gym.make_vec("FlexArm-v1", num_envs=num_envs, vectorization_mode="vector_entry_point", **env_kwargs)
        if not isinstance(venv, FlexArmVectorEnv):  # the registration's vector entry point, unwrapped
            raise TypeError(f"FlexArm-v1's vector entry point gave {type(venv).__name__}, not FlexArmVectorEnv")
        self.venv = venv
        self.builder = BatchedPolicyObservation(
            obs, float(venv.dt), num_envs, estimator if obs == "estimated" else None, venv.link
        )
        self.obs_variant = obs
        self._actions: np.ndarray | None = None
        super().__init__(num_envs, self.builder.observation_space, venv.single_action_space)

    # ------------------------------------------------------------------ stepping
    def reset(self) -> VecEnvObs:
        """Reset every sub-env, with the seeds of :meth:`VecEnv.seed` and the options of :meth:`VecEnv.set_options`.

        Both apply to this reset only, as in SB3's ``VecEnv``.
        """
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = self._common_options()
        obs, info = self.venv.reset(seed=seeds, options=options)
        self._reset_seeds()
        self._reset_options()
        self.builder.reset()
        self.reset_infos = _unbatch(info, self.num_envs)
        return self.builder(obs, info.get("payload"), np.ones(self.num_envs, dtype=bool))

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_async(actions) must come before step_wait()")
        actions, self._actions = self._actions, None
        n = self.num_envs
        obs, rewards, terminated, truncated, info = self.venv.step(actions.reshape(n, -1))
        features = self.builder(obs, info.get("payload"))
        if self.termination_penalty and terminated.any():
            rewards = np.where(terminated, rewards - self.termination_penalty, rewards)
        rewards = rewards.astype(np.float32)
        dones = terminated | truncated
        infos = _unbatch(info, n)
        for i, flag in enumerate((truncated & ~terminated).tolist()):
            infos[i]["TimeLimit.truncated"] = flag
        if dones.any():
            for i in np.flatnonzero(dones).tolist():
                infos[i]["terminal_observation"] = features[i].copy()
            obs, reset_info = self.venv.reset(options={"reset_mask": dones})
            features[dones] = self.builder(obs, reset_info.get("payload"), dones, mask=dones)[dones]
            for i, entry in zip(np.flatnonzero(dones).tolist(), _unbatch(reset_info, n, dones)):
                self.reset_infos[i] = entry
        return features, rewards, dones, infos

    def _common_options(self) -> dict[str, Any] | None:
        first = self._options[0]
        if any(o != first for o in self._options[1:]):
            raise ValueError(f"FlexArmVecEnv takes the same reset options for every sub-env, got {self._options!r}")
        return dict(first) if first else None

    # ------------------------------------------------------------------ VecEnv plumbing
    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The vector env's attribute ``attr_name`` (the same for every sub-env), once per index."""
        value = getattr(self.venv.unwrapped, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the vector env; only for all sub-envs at once (they share it)."""
        if sorted(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError(f"set_attr({attr_name!r}) acts on every sub-env at once; got indices {indices!r}")
        setattr(self.venv.unwrapped, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call a method of the vector env once (all sub-envs at once); its result for each index."""
        if sorted(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError(f"env_method({method_name!r}) acts on every sub-env at once; got indices {indices!r}")
        result = getattr(self.venv.unwrapped, method_name)(*method_args, **method_kwargs)
        return [result for _ in range(self.num_envs)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """No sub-env is wrapped by a Gymnasium wrapper (use SB3's ``VecMonitor`` for episode statistics)."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render()
        return [None] * self.num_envs if frames is None else [frame for frame in frames]


def _unbatch(info: dict[str, Any], n: int, rows: np.ndarray | None = None) -> list[dict[str, Any]]:
    """The per-sub-env dicts of a batched Gymnasium info (a key only where its ``_key`` mask is True).

    With ``rows`` (a boolean mask), only the dicts of those sub-envs, in order.
    """
    keys, columns, partial = [], [], []
    for key, value in info.items():
        if key.startswith("_"):
            continue
        values = value.tolist() if isinstance(value, np.ndarray) else list(value)
        mask = info.get(f"_{key}")
        if mask is None or mask.all():
            keys.append(key)
            columns.append(values)
        else:
            partial.append((key, values, np.asarray(mask).tolist()))
    out = [dict(zip(keys, entry)) for entry in zip(*columns)] if columns else [{} for _ in range(n)]
    for key, values, flags in partial:
        for i, flag in enumerate(flags):
            if flag:
                out[i][key] = values[i]
    if rows is not None:
        return [out[i] for i in np.flatnonzero(rows).tolist()]
    return out


__all__ = ["FlexArmVecEnv"]
