"""The action space (:class:`flexarm_env.task.ActionBox`): Gymnasium's Box, its samples draw for draw."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

import flexarm_env  # noqa: F401  (registers FlexArm-v1)
from flexarm_env.task import ActionBox
from flexarm_env.vector_env import FlexArmVectorEnv


@pytest.mark.parametrize("shape", [(1,), (64, 1), (3, 2)])
@pytest.mark.parametrize("bounds", [(-1.0, 1.0), (0.1, 0.3), (-7.0, -2.5)])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_samples_are_gymnasium_box_samples_from_the_same_seed(shape, bounds, dtype) -> None:
    reference, fast = spaces.Box(*bounds, shape=shape, dtype=dtype), ActionBox(*bounds, shape, dtype)
    reference.seed(11)
    fast.seed(11)
    for _ in range(200):
        a, b = reference.sample(), fast.sample()
        assert a.dtype == b.dtype == dtype and a.shape == b.shape == shape
        assert np.array_equal(a, b)
    # and the generators are left in the same state: the next draw of any kind agrees
    assert reference.np_random.random() == fast.np_random.random()


def test_it_is_the_box_gymnasium_compares_and_batches() -> None:
    fast = ActionBox(-1.0, 1.0, (1,), seed=5)
    assert fast == spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
    batched = batch_space(fast, 8)
    assert isinstance(batched, ActionBox) and batched.shape == (8, 1)
    assert batched == batch_space(spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32), 8)
    # batch_space copies the generator, as for a Box: the batched space's draws are the single one's
    reference = batch_space(spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32, seed=5), 8)
    assert np.array_equal(batched.sample(), reference.sample())
    with pytest.raises(gym.error.Error, match="mask"):
        fast.sample(mask=np.ones(1, dtype=np.int8))


@pytest.mark.parametrize(
    "low, high, dtype, match",
    [(1.0, -1.0, np.float32, "low < high"), (-np.inf, 1.0, np.float32, "finite"), (-1.0, 1.0, np.int64, "float")],
)
def test_bad_bounds_are_refused_by_name(low, high, dtype, match) -> None:
    with pytest.raises(ValueError, match=match):
        ActionBox(low, high, (1,), dtype)


def test_both_envs_use_it() -> None:
    env = gym.make("FlexArm-v1")
    assert isinstance(env.action_space, ActionBox)
    vec = FlexArmVectorEnv(4)
    assert isinstance(vec.single_action_space, ActionBox) and isinstance(vec.action_space, ActionBox)
    assert vec.action_space.shape == (4, 1)
    env.close()
    vec.close()
