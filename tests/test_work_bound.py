"""The work of one step is bounded: ``frame_skip`` and ``substeps`` are whole numbers, their product
is at most :data:`~flexarm_env.config.MAX_INTEGRATION_STEPS`, and one env step fits in the episode.

Each refusal is a ValueError that names the value, from every way in: the env, ``gym.make``,
``make_vec``, the vector env, ``record``, ``reset(options=...)`` and the command line.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import flexarm_env  # noqa: F401  (registers FlexArm-v1)
from benchmarks.cli import main
from flexarm_env import record
from flexarm_env.config import MAX_INTEGRATION_STEPS
from flexarm_env.env import FlexArmEnv
from flexarm_env.vector_env import FlexArmVectorEnv

HUGE = 22162064213094590  # the value hypothesis once drew: the first step ran for more than 15 minutes

BAD = [
    ({"frame_skip": HUGE, "substeps": HUGE, "scenario": "exp3"}, str(HUGE)),
    ({"frame_skip": 10**16}, "10000000000000000"),
    ({"frame_skip": 1e16}, "10000000000000000"),
    ({"substeps": 10**16}, "10000000000000000"),
    ({"substeps": 1e16}, "10000000000000000"),
    ({"frame_skip": 10.5}, "10.5"),
    ({"substeps": 2.5}, "2.5"),
    ({"frame_skip": 101, "substeps": 100}, "10100"),
    ({"frame_skip": 3001}, "3001"),  # one step longer than exp1's 3 s
]


@pytest.mark.parametrize(("kwargs", "named"), BAD)
@pytest.mark.parametrize(
    "build",
    [
        lambda kw: FlexArmEnv(**kw),
        lambda kw: gym.make("FlexArm-v1", **kw),
        lambda kw: gym.make_vec("FlexArm-v1", num_envs=2, vectorization_mode="vector_entry_point", **kw),
        lambda kw: FlexArmVectorEnv(2, preset="rig", **kw),
        lambda kw: record(kw.pop("scenario", "exp1"), payload="m2", **kw),
    ],
    ids=["env", "gym.make", "make_vec", "vector-rig", "record"],
)
def test_unbounded_work_per_step_is_refused_naming_the_value(build, kwargs, named):
    with pytest.raises(ValueError, match=named):
        build(dict(kwargs))


def test_the_bound_itself_is_allowed_and_integral_floats_stay_accepted():
    env = FlexArmEnv(frame_skip=float(MAX_INTEGRATION_STEPS // 4), substeps=4.0)
    assert (env.frame_skip, env.substeps) == (MAX_INTEGRATION_STEPS // 4, 4)
    obs, _ = env.reset(seed=0)
    obs, reward, *_ = env.step(np.zeros(1, np.float32))
    assert np.isfinite(reward) and np.all(np.isfinite(obs[[0, 1, 3, 4, 5]]))


@pytest.mark.parametrize("vector", [False, True])
def test_a_reset_to_a_shorter_scenario_than_one_step_is_refused_and_changes_nothing(vector):
    from flexarm_env.scenarios import Scenario
    from flexarm_env.trajectories import point_to_point

    short = Scenario("short", 0.5, point_to_point((0.0, 0.0), 0.2, 0.1), payload=1.69)
    env = FlexArmVectorEnv(1, frame_skip=1000) if vector else FlexArmEnv(frame_skip=1000)
    env.reset(seed=3)
    state = env.state.copy()
    with pytest.raises(ValueError, match="frame_skip 1000 .* longer than the episode of scenario 'short'"):
        env.reset(options={"scenario": short})
    np.testing.assert_array_equal(env.state, state)


def test_the_command_line_refuses_it_in_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:  # argparse's usage error
        main(["train-rl", "--frame-skip", "20000", "--steps", "64", "--out", str(tmp_path / "rl")])
    rc = stop.value.code
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "20000" in err, err
    assert not (tmp_path / "rl").exists()
