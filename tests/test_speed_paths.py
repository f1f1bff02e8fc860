"""The fast paths give what the plain ones give: block-drawn noise, the unrolled RK4, the ideal motor's lookup."""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_env import noise as noise_module
from flexarm_env.env import FlexArmEnv


def _rollout(monkeypatch: pytest.MonkeyPatch, block: int) -> list[np.ndarray]:
    """Observations, with a mid-episode reset, an outside draw from ``np_random`` and a reseed."""
    monkeypatch.setattr(noise_module, "NOISE_BLOCK", block)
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


@pytest.mark.parametrize("substeps", [1, 3])
@pytest.mark.parametrize("name", ["exp1", "exp2", "exp3", "pick_and_place"])
def test_stage_table_equals_direct_evaluation(name: str, substeps: int) -> None:
    """The ideal motor's looked-up reference equals the trajectory evaluated at each stage time.

    Not bit for bit: numpy evaluates the table's polynomials with its vectorised ``pow``, a call on
    one time with the scalar one, and the poly7 rate and acceleration cancel terms; the angle
    agrees to 4e-15 rad, the rate and acceleration to 1e-13 relative.
    """
    from flexarm_env.episode import episode_steps, stage_table
    from flexarm_env.scenarios import make_scenario

    scenario = make_scenario(name, None, np.random.default_rng(0))
    dt = 1e-3
    n = episode_steps(scenario.duration, dt)
    table = stage_table(scenario.reference, n, dt, substeps)
    width, h = 3 * substeps + 1, dt / substeps
    assert table.shape == (3, n * width) and not table.flags.writeable
    for i in range(0, n, 37):
        t = i * dt  # the stage times exactly as the integrator forms them
        times = [s for k in range(substeps) for s in (t + k * h, t + k * h + 0.5 * h, t + k * h + h)] + [t + dt]
        for j, s in enumerate(times):
            direct = np.array([float(v) for v in scenario.reference(s)])
            looked_up = table[:, i * width + j]
            assert abs(looked_up[0] - direct[0]) <= 4e-15
            np.testing.assert_allclose(looked_up[1:], direct[1:], rtol=1e-13, atol=1e-13)
