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

**A mix of tiers.** ``preset`` may name several tiers (``"rig,hard"`` or a sequence): the
``num_envs`` sub-envs are split evenly between them, in order, each tier one native vector env
(sub-envs ``0 … N/k − 1`` on the first tier, and so on). The tiers must share the control period
and the link (the policy's features read the link's stiffness), as ``rig`` and ``hard`` do.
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
        ``backend``). ``preset`` may name several tiers (see the module doc).

    Attributes
    ----------
    venvs : list of flexarm_env.vector_env.FlexArmVectorEnv
        The native vector envs, one per tier, in the order of ``preset``.
    presets : tuple of str
        Each sub-env's tier.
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
        from flexarm_env import presets
        from flexarm_env.vector_env import FlexArmVectorEnv

        check_variant(obs)
        self.termination_penalty = check_penalty(termination_penalty)
        tiers = presets.parse(env_kwargs.pop("preset", "paper"))
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs % len(tiers):
            raise ValueError(f"num_envs must be a whole multiple of the {len(tiers)} tiers {tiers}, got {num_envs!r}")
        per_tier = num_envs // len(tiers)
        self.venvs: list[FlexArmVectorEnv] = []
        for tier in tiers:
            venv = gym.make_vec(
                "FlexArm-v1", num_envs=per_tier, vectorization_mode="vector_entry_point", preset=tier, **env_kwargs
            )
            if not isinstance(venv, FlexArmVectorEnv):  # the registration's vector entry point, unwrapped
                raise TypeError(f"FlexArm-v1's vector entry point gave {type(venv).__name__}, not FlexArmVectorEnv")
            self.venvs.append(venv)
        first = self.venvs[0]
        for tier, venv in zip(tiers[1:], self.venvs[1:]):
            if venv.dt != first.dt or venv.link != first.link:
                raise ValueError(
                    f"a mix of tiers needs one control period and one link; {tier!r} differs from {tiers[0]!r}"
                )
        self.presets = tuple(t for t in tiers for _ in range(per_tier))
        self._slices = [slice(k * per_tier, (k + 1) * per_tier) for k in range(len(tiers))]
        self.builder = BatchedPolicyObservation(
            obs, float(first.dt), num_envs, estimator if obs == "estimated" else None, first.link
        )
        self.obs_variant = obs
        self._actions: np.ndarray | None = None
        super().__init__(num_envs, self.builder.observation_space, first.single_action_space)

    # ------------------------------------------------------------------ stepping
    def reset(self) -> VecEnvObs:
        """Reset every sub-env, with the seeds of :meth:`VecEnv.seed` and the options of :meth:`VecEnv.set_options`.

        Both apply to this reset only, as in SB3's ``VecEnv``.
        """
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = self._common_options()
        obs, info = self._batched(
            lambda venv, rows: venv.reset(seed=None if seeds is None else seeds[rows], options=options)
        )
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
        actions = actions.reshape(n, -1)
        obs, rewards, terminated, truncated, info = self._batched(lambda venv, rows: venv.step(actions[rows]))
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
            obs, reset_info = self._reset_done(dones, obs)
            features[dones] = self.builder(obs, reset_info.get("payload"), dones, mask=dones)[dones]
            for i, entry in zip(np.flatnonzero(dones).tolist(), _unbatch(reset_info, n, dones)):
                self.reset_infos[i] = entry
        return features, rewards, dones, infos

    def _batched(self, call: Any) -> tuple[Any, ...]:
        """``call(venv, rows)`` on each tier's vector env, its results joined along the sub-envs.

        Arrays are concatenated; the info dicts are merged key by key (a key one tier lacks is
        masked off there, in Gymnasium's ``_key`` convention).
        """
        if len(self.venvs) == 1:
            return tuple(call(self.venvs[0], self._slices[0]))
        parts = [call(venv, rows) for venv, rows in zip(self.venvs, self._slices)]
        joined: list[Any] = [np.concatenate([p[j] for p in parts]) for j in range(len(parts[0]) - 1)]
        joined.append(_join_infos([p[-1] for p in parts], [rows.stop - rows.start for rows in self._slices]))
        return tuple(joined)

    def _reset_done(self, dones: np.ndarray, obs: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the sub-envs in ``dones`` (same-step reset); the others keep their rows of ``obs``.

        Joined as :meth:`_batched` joins a step: a tier with no sub-env done is not reset (its rows
        of ``obs`` and an empty info stand for it). Returns the observations (the reset rows
        replaced) and the reset's batched info.
        """

        def reset(venv: Any, rows: slice) -> tuple[np.ndarray, dict[str, Any]]:
            mask = dones[rows]
            if not mask.any():
                return obs[rows], {}
            return venv.reset(options={"reset_mask": mask})

        return self._batched(reset)

    def _common_options(self) -> dict[str, Any] | None:
        first = self._options[0]
        if any(o != first for o in self._options[1:]):
            raise ValueError(f"FlexArmVecEnv takes the same reset options for every sub-env, got {self._options!r}")
        return dict(first) if first else None

    # ------------------------------------------------------------------ VecEnv plumbing
    def close(self) -> None:
        for venv in self.venvs:
            venv.close()

    def _tier_of(self, index: int) -> Any:
        return self.venvs[index // (self.num_envs // len(self.venvs))].unwrapped

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute ``attr_name`` of each index's vector env (its tier's; the same within a tier)."""
        return [getattr(self._tier_of(i), attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the vector envs; only for all sub-envs at once (they share it)."""
        if sorted(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError(f"set_attr({attr_name!r}) acts on every sub-env at once; got indices {indices!r}")
        for venv in self.venvs:
            setattr(venv.unwrapped, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call a method of each tier's vector env once (all sub-envs at once); its result for each index."""
        if sorted(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError(f"env_method({method_name!r}) acts on every sub-env at once; got indices {indices!r}")
        results = [getattr(venv.unwrapped, method_name)(*method_args, **method_kwargs) for venv in self.venvs]
        return [results[k] for k, rows in enumerate(self._slices) for _ in range(rows.start, rows.stop)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """No sub-env is wrapped by a Gymnasium wrapper (use SB3's ``VecMonitor`` for episode statistics)."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        images: list[np.ndarray | None] = []
        for venv, rows in zip(self.venvs, self._slices):
            frames = venv.render()
            images.extend([None] * (rows.stop - rows.start) if frames is None else list(frames))
        return images


def _join_infos(infos: list[dict[str, Any]], sizes: list[int]) -> dict[str, Any]:
    """Batched Gymnasium infos of consecutive sub-env blocks as one (a missing key is masked off)."""
    keys = dict.fromkeys(k for info in infos for k in info if not k.startswith("_"))
    out: dict[str, Any] = {}
    for key in keys:
        values: list[np.ndarray | None] = []
        masks: list[np.ndarray] = []
        for info, size in zip(infos, sizes):
            if key in info:
                values.append(np.asarray(info[key]))
                masks.append(np.asarray(info.get(f"_{key}", np.ones(size, dtype=bool))))
            else:
                values.append(None)
                masks.append(np.zeros(size, dtype=bool))
        like = next(v for v in values if v is not None)
        filled = [np.zeros(size, dtype=like.dtype) if v is None else v for v, size in zip(values, sizes)]
        out[key] = np.concatenate(filled)
        out[f"_{key}"] = np.concatenate(masks)
    return out


def _unbatch(info: dict[str, Any], n: int, rows: np.ndarray | None = None) -> list[dict[str, Any]]:
    """The per-sub-env dicts of a batched Gymnasium info (a key only where its ``_key`` mask is True).

    With ``rows`` (a boolean mask), only the dicts of those sub-envs, in order.
    """
    keys, columns, partial = [], [], []
    whole: dict[int, bool] = {}  # mask id -> all True (the engine shares one mask among its keys)
    for key, value in info.items():
        if key.startswith("_"):
            continue
        values = value.tolist() if isinstance(value, np.ndarray) else list(value)
        mask = info.get(f"_{key}")
        if mask is not None and id(mask) not in whole:
            whole[id(mask)] = bool(mask.all())
        if mask is None or whole[id(mask)]:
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
