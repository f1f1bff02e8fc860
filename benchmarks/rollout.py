"""One rollout loop for every benchmark: :func:`run_episode` runs a predictor on one FlexArm-v0 episode.

A predictor is anything with SB3's ``predict(observation, state, episode_start, deterministic)``
(every controller of :func:`controllers.make`, an :class:`controllers.rl.RLPolicy`, SB3 models).
One that declares ``needs_info = True`` gets every ``info`` through ``observe_info(info)`` before
it acts (the oracle); one with a ``scheduled_payload`` attribute has it recorded (kg).
"""

from __future__ import annotations

import math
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
    """Run ``predictor`` on one episode of ``env`` (a FlexArm-v0 env, possibly wrapped) until it ends.

    Parameters
    ----------
    predictor : object
        ``predict(obs, state=None, episode_start=..., deterministic=...) -> (action, state)``; its
        recurrent ``state`` is carried from step to step. Optional: ``needs_info`` with
        ``observe_info(info)``, and ``scheduled_payload``.
    env : gymnasium.Env
        FlexArm-v0 (its ``info`` and ``unwrapped.scenario`` are read).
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
    data = np.array(rows, dtype=float)
    q, _, _ = scenario.reference(data[:, 0])
    return Episode(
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
        meta={
            "failure": info.get("failure"),
            "terminated": bool(terminated),
            "truncated": bool(truncated),
            "dt": float(base.dt),
            "offset_limit": offset_limit,
            "seed": seed,
            "scenario": scenario.name,
        },
    )


__all__ = ["Episode", "run_episode"]
