"""The fast paths give what the plain ones give: block-drawn noise, the unrolled RK4, the ideal motor's lookup."""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_env import env as env_module
from flexarm_env.env import FlexArmEnv


def _rollout(monkeypatch: pytest.MonkeyPatch, block: int) -> list[np.ndarray]:
    """Observations, with a mid-episode reset, an outside draw from ``np_random`` and a reseed."""
    monkeypatch.setattr(env_module, "NOISE_BLOCK", block)
    env = FlexArmEnv("pick_and_place", scenario_kwargs={"move_time": 0.1, "dwell": 0.05}, strain_limit=1e3)
    out = [env.reset(seed=4)[0]]
    for k in range(1500):  # past one truncation (650 samples) and its reset
        obs, _, terminated, truncated, _ = env.step(np.zeros(1, np.float32))
        out.append(obs)
        if terminated or truncated:
            out.append(env.reset()[0])
        if k == 100:
            out.append(env.reset()[0])  # mid-episode: the block drawn ahead is put back
        if k == 300:
            out.append(np.array([env.np_random.normal()]))  # an outside draw sees the single-draw stream
    out.append(np.array([env.np_random.normal()]))
    out.append(env.reset(seed=5)[0])
    out.append(np.array([env.np_random.normal()]))
    return out


def test_noise_blocks_equal_one_draw_per_sample(monkeypatch: pytest.MonkeyPatch) -> None:
    single = _rollout(monkeypatch, 1)  # one generator call per sensor sample, as a plain env would do
    blocks = _rollout(monkeypatch, 64)
    assert len(single) == len(blocks)
    for a, b in zip(single, blocks):
        assert np.array_equal(a, b)
