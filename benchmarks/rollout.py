"""One rollout loop for every benchmark: :func:`run_episode` runs a predictor on one FlexArm-v1 episode.

A predictor is anything with SB3's ``predict(observation, state, episode_start, deterministic)``
(every controller of :func:`controllers.make`, an :class:`controllers.rl.RLPolicy`, SB3 models).
One that declares ``needs_info = True`` gets every ``info`` through ``observe_info(info)`` before
it acts (the oracle); one with a ``scheduled_payload`` attribute has it recorded (kg).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Episode:
    """One rollout, one row per env step, the reset first (SI units).

    Attributes
    ----------
    t : ndarray
        Time (s) of the row: ``info["time"]``.
    theta_t, theta_m : ndarray
        True tip and motor angles (rad): ``info["theta_t"]``, ``info["theta_m_true"]`` (oracles).
    theta_ref : ndarray
        The scenario's reference ``θref(t)`` (rad), in float64.
    torque : ndarray
        True base torque ``Γ`` (N·m): ``info["torque_true"]``.
    offset : ndarray
        The command offset ``δ = a · offset_limit`` (rad) applied during the step that ends at
        the row (0 for the reset row).
    action : ndarray
        The action in [-1, 1] of that step (0 for the reset row).
    reward : ndarray
        The env's reward of that step (NaN for the reset row).
    payload : ndarray
        True payload (kg): ``info["payload"]``.
    scheduled : ndarray
        The predictor's ``scheduled_payload`` (kg) after it acted, NaN when it has none.
    meta : dict
        ``failure`` (``info["failure"]`` or None), ``terminated``, ``truncated``, ``dt`` (s, the
        env's control period), ``offset_limit`` (rad), ``seed`` and ``scenario`` (its name).
    """

    t: np.ndarray
    theta_t: np.ndarray
    theta_ref: np.ndarray
    theta_m: np.ndarray
    torque: np.ndarray
    offset: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    payload: np.ndarray
    scheduled: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_rows(cls, rows: Sequence[Sequence[float]], scenario: Any, meta: dict[str, Any]) -> Episode:
        """An episode from its rows ``[t, θt, θm, Γ, δ, a, reward, payload, scheduled]``.

        ``θref`` is the scenario's reference at the rows' times; ``meta`` gets the scenario's name.
        """
        data = np.array(rows, dtype=float)
        q, _, _ = scenario.reference(data[:, 0])
        return cls(
            t=data[:, 0],
            theta_t=data[:, 1],
            theta_ref=np.asarray(q, dtype=float),
            theta_m=data[:, 2],
            torque=data[:, 3],
            offset=data[:, 4],
            action=data[:, 5],
            reward=data[:, 6],
            payload=data[:, 7],
            scheduled=data[:, 8],
            meta={**meta, "scenario": scenario.name},
        )

    @property
    def steps(self) -> int:
        """Env steps taken (rows after the reset)."""
        return int(self.t.size - 1)

    @property
    def total_reward(self) -> float:
        """Sum of the env's rewards over the episode."""
        return float(np.sum(self.reward[1:]))

    @property
    def tip_error(self) -> np.ndarray:
        """``θt − θref`` (rad) at every row."""
        return self.theta_t - self.theta_ref


def run_episode(
    predictor: Any,
    env: Any,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
    deterministic: bool = True,
) -> Episode:
    """Run ``predictor`` on one episode of ``env`` (a FlexArm-v1 env, possibly wrapped) until it ends.

    Parameters
    ----------
    predictor : object
        ``predict(obs, state=None, episode_start=..., deterministic=...) -> (action, state)``; its
        recurrent ``state`` is carried from step to step. Optional: ``needs_info`` with
        ``observe_info(info)``, and ``scheduled_payload``.
    env : gymnasium.Env
        FlexArm-v1 (its ``info`` and ``unwrapped.scenario`` are read).
    seed : int, optional
        Seed of ``env.reset``.
    options : dict, optional
        Options of ``env.reset`` (``payload``, ``scenario``).
    deterministic : bool
        Passed to ``predict``.

    Returns
    -------
    Episode
    """
    base = env.unwrapped
    offset_limit = float(getattr(base, "offset_limit", math.nan))
    feed = getattr(predictor, "observe_info", None) if getattr(predictor, "needs_info", False) else None
    obs, info = env.reset(seed=seed, options=options)
    scenario = base.scenario
    rows: list[tuple[float, ...]] = []

    def record(info: dict[str, Any], action: float, reward: float) -> None:
        scheduled = getattr(predictor, "scheduled_payload", None)
        rows.append(
            (
                info["time"],
                info["theta_t"],
                info["theta_m_true"],
                info["torque_true"],
                action * offset_limit,
                action,
                reward,
                info["payload"],
                math.nan if scheduled is None else float(scheduled),
            )
        )

    record(info, 0.0, math.nan)
    state: Any = None
    start, terminated, truncated = True, False, False
    while not (terminated or truncated):
        if feed is not None:
            feed(info)
        action, state = predictor.predict(
            obs, state=state, episode_start=np.array([start]), deterministic=deterministic
        )
        start = False
        a = float(np.clip(np.asarray(action, dtype=float).reshape(-1)[0], -1.0, 1.0))
        obs, reward, terminated, truncated, info = env.step(np.array([a], dtype=np.float32))
        record(info, a, float(reward))
    return Episode.from_rows(
        rows,
        scenario,
        {
            "failure": info.get("failure"),
            "terminated": bool(terminated),
            "truncated": bool(truncated),
            "dt": float(base.dt),
            "offset_limit": offset_limit,
            "seed": seed,
        },
    )


def run_episodes(
    predictors: Sequence[Any],
    envs: Any,
    seeds: Sequence[int | None],
    options: dict[str, Any] | None = None,
    deterministic: bool = True,
) -> list[Episode]:
    """:func:`run_episode` of one predictor per arm of a FlexArm vector env, side by side.

    Arm ``k`` runs ``predictors[k]`` on the episode a single env would run with ``seeds[k]`` (the
    vector env equals single envs), until it ends; arms that end first wait (their autoresets are
    not recorded). Same rows and meta as :func:`run_episode`.

    Parameters
    ----------
    predictors : sequence of objects
        One per arm, as for :func:`run_episode`.
    envs : FlexArmVectorEnv
        With ``num_envs == len(predictors)``.
    seeds : sequence of int or None
        One reset seed per arm.
    options : dict, optional
        Options of the vector env's reset (``payload``, ``scenario``).
    deterministic : bool
        Passed to ``predict``.
    """
    base = envs.unwrapped
    n = base.num_envs
    if len(predictors) != n or len(seeds) != n:
        raise ValueError(f"need one predictor and one seed per arm ({n}), got {len(predictors)} and {len(seeds)}")
    offset_limit = float(base.offset_limit)
    feeds = [p.observe_info if getattr(p, "needs_info", False) else None for p in predictors]
    obs, info = envs.reset(seed=list(seeds), options=options)
    scenarios = list(base.scenarios)
    rows: list[list[tuple[float, ...]]] = [[] for _ in range(n)]
    done = np.zeros(n, dtype=bool)
    ends: list[tuple[Any, bool, bool]] = [(None, False, False)] * n
    states: list[Any] = [None] * n
    keys = ("time", "theta_t", "theta_m_true", "torque_true", "payload")

    def record(k: int, action: float, reward: float) -> None:
        scheduled = getattr(predictors[k], "scheduled_payload", None)
        t, theta_t, theta_m, torque, payload = (float(info[key][k]) for key in keys)
        rows[k].append(
            (
                t,
                theta_t,
                theta_m,
                torque,
                action * offset_limit,
                action,
                reward,
                payload,
                math.nan if scheduled is None else float(scheduled),
            )
        )

    for k in range(n):
        record(k, 0.0, math.nan)
    start = True
    actions = np.zeros((n, 1), dtype=np.float32)
    while not done.all():
        for k in np.flatnonzero(~done).tolist():
            if feeds[k] is not None:
                feeds[k]({key: info[key][k] for key in info if not key.startswith("_")})
            action, states[k] = predictors[k].predict(
                obs[k], state=states[k], episode_start=np.array([start]), deterministic=deterministic
            )
            actions[k, 0] = float(np.clip(np.asarray(action, dtype=float).reshape(-1)[0], -1.0, 1.0))
        start = False
        obs, rewards, terminated, truncated, info = envs.step(actions)
        for k in np.flatnonzero(~done).tolist():
            record(k, float(actions[k, 0]), float(rewards[k]))
            if terminated[k] or truncated[k]:
                failure = info["failure"][k] if "failure" in info else None
                ends[k] = (failure, bool(terminated[k]), bool(truncated[k]))
                done[k] = True
                actions[k, 0] = 0.0
    out = []
    for k in range(n):
        failure, terminated, truncated = ends[k]
        meta = {
            "failure": failure,
            "terminated": terminated,
            "truncated": truncated,
            "dt": float(base.dt),
            "offset_limit": offset_limit,
            "seed": seeds[k],
        }
        out.append(Episode.from_rows(rows[k], scenarios[k], meta))
    return out


__all__ = ["Episode", "run_episode", "run_episodes"]
