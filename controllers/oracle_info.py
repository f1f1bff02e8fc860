"""Feeding the env's ``info`` to a controller that reads it (the oracle), as a Gymnasium wrapper."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym


class OracleInfo(gym.Wrapper):
    """Pass every ``info`` of ``reset`` and ``step`` to ``controller.observe_info``.

    With it, stable-baselines3's ``evaluate_policy(controller, OracleInfo(env, controller))``
    scores the ``oracle`` controller, which schedules on the true payload in ``info`` — an
    oracle the rig does not have. Controllers that do not read ``info`` are unaffected.
    """

    def __init__(self, env: gym.Env, controller: Any) -> None:
        super().__init__(env)
        if not callable(getattr(controller, "observe_info", None)):
            raise ValueError(f"controller must have observe_info(info), got {controller!r}")
        self.controller = controller

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.controller.observe_info(info)
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.controller.observe_info(info)
        return obs, reward, terminated, truncated, info
