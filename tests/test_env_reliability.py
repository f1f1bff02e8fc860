"""The env's defects a probe found, each reproduced: nothing half-changed, bounded memory, SyncVectorEnv."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import flexarm_env  # noqa: F401  (registers FlexArm-v1)
from flexarm_env.env import FlexArmEnv
from flexarm_env.scenarios import make_scenario
from flexarm_env.vector_env import FlexArmVectorEnv


def _snapshot(envs: FlexArmVectorEnv) -> tuple:
    return (
        envs.state.copy(),
        envs._step.copy(),
        [None if r is None else r.bit_generator.state for r in envs._rngs],
        [s for s in envs.scenarios],
        envs.noise_streams.cursor.copy(),
    )


@pytest.mark.parametrize(
    ("seed", "options"),
    [
        ([7, 8, 9, -1], None),  # the fourth seed is bad
        ([7, 8, 9, 1.5], None),
        (None, {"scenario": "exp9"}),
        (None, {"payload": -2.0}),
        (None, {"scenario": "exp3", "payload": "m7"}),
    ],
)
def test_a_failing_vector_reset_changes_nothing(seed, options):
    envs = FlexArmVectorEnv(4, scenario="pick_and_place")
    envs.reset(seed=0)
    for _ in range(100):
        envs.step(np.full((4, 1), 0.01))
    before = _snapshot(envs)
    with pytest.raises(ValueError):
        envs.reset(seed=seed, options=options)
    after = _snapshot(envs)
    np.testing.assert_array_equal(after[0], before[0])
    np.testing.assert_array_equal(after[1], before[1])
    assert after[2] == before[2] and after[3] == before[3]
    np.testing.assert_array_equal(after[4], before[4])
    # and it goes on exactly as an untouched twin
    twin = FlexArmVectorEnv(4, scenario="pick_and_place")
    twin.reset(seed=0)
    for _ in range(100):
        twin.step(np.full((4, 1), 0.01))
    for _ in range(50):
        a, b = envs.step(np.zeros((4, 1))), twin.step(np.zeros((4, 1)))
        np.testing.assert_array_equal(a[0], b[0])


def test_a_failing_single_reset_leaves_the_generator_untouched():
    env = FlexArmEnv("pick_and_place")
    env.reset(seed=3)
    for _ in range(50):
        env.step(np.zeros(1, np.float32))
    state = env.np_random.bit_generator.state
    with pytest.raises(ValueError, match="exp9"):
        env.reset(options={"scenario": "exp9"})
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-4)
    assert env.np_random.bit_generator.state == state


def test_reference_tables_stay_bounded_for_many_distinct_scenarios():
    envs = FlexArmVectorEnv(2, scenario="exp1")
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    widths = []
    for _ in range(400):
        scenario = make_scenario("pick_and_place", rng=rng, move_time=float(rng.uniform(1.5, 2.5)))
        envs.reset(options={"scenario": scenario})
        widths.append(envs._ref.shape[1])
    in_use = sum(p.table.shape[1] for p in envs._plans)
    assert max(widths) < in_use + 2 * (1 << 16)  # compacted: never the 400 tables (~7 M columns)
    obs, *_ = envs.step(np.zeros((2, 1)))
    assert np.isfinite(obs).all()


def test_max_episode_steps_and_seeds_as_sync_vector_env():
    kwargs = {"scenario": "exp1", "max_episode_steps": 50}
    native = gym.make_vec("FlexArm-v1", num_envs=3, vectorization_mode="vector_entry_point", **kwargs)
    sync = gym.make_vec("FlexArm-v1", num_envs=3, vectorization_mode="sync", **kwargs)
    for env in (native, sync):
        env.reset(seed=0)
    assert native.unwrapped.np_random_seed == sync.np_random_seed == (0, 1, 2)
    for k in range(120):
        a = np.full((3, 1), 0.01 * (k % 7), np.float32)
        n, s = native.step(a), sync.step(a)
        np.testing.assert_array_equal(n[0], s[0])
        np.testing.assert_array_equal(n[2], s[2])
        np.testing.assert_array_equal(n[3], s[3])  # truncated after 50 steps, then autoreset, as TimeLimit does
    with pytest.raises(ValueError, match="seed"):
        native.reset(seed=1.5)
    with pytest.raises(ValueError, match="max_episode_steps"):
        FlexArmVectorEnv(2, max_episode_steps=0)
