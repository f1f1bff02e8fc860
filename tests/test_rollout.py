"""benchmarks.rollout.run_episode: what vibration.rollout records, and the predictor protocol."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import controllers
import flexarm_env  # noqa: F401
from benchmarks import vibration
from benchmarks.rollout import run_episode
from flexarm_env.env import FlexArmEnv


@pytest.mark.parametrize(
    ("spec", "scenario", "payload", "kwargs"),
    [
        ("oracle", "pick_and_place", None, (("cycles", 1),)),
        ("adaptive:algebraic", "exp1", "m3", ()),
        ("open_loop", "exp1", "m1", ()),
    ],
)
def test_records_what_vibration_rollout_records(spec: str, scenario: str, payload: str | None, kwargs: tuple) -> None:
    case = vibration.Case("x", scenario, payload, (3, 4), (spec,), 1e-3, kwargs)
    (trace, _), (other, _) = vibration.rollouts(spec, case)  # two seeds side by side in the vector env
    env = FlexArmEnv(scenario=scenario, payload=payload, scenario_kwargs=dict(kwargs))
    episode = run_episode(controllers.make(spec, dt=env.dt, config=env.config), env, seed=3)  # as vibration builds it
    for name in ("t", "theta_ref", "offset", "payload"):
        np.testing.assert_array_equal(getattr(episode, name), getattr(trace, name), err_msg=name)
    for name in ("theta_t", "theta_m", "torque", "scheduled"):  # the vector env's states: to rounding
        np.testing.assert_allclose(getattr(episode, name), getattr(trace, name), rtol=1e-9, atol=1e-9, err_msg=name)
    assert other.meta["seed"] == 4 and trace.meta["seed"] == 3
    assert episode.meta["failure"] == trace.meta["failure"] and episode.meta["dt"] == trace.meta["dt"]
    assert episode.meta["truncated"] and not episode.meta["terminated"]
    assert episode.steps == round(env.scenario.duration / env.dt)


class Recorder:
    """A predictor that acts from a fixed sequence and records what it is given."""

    needs_info = True

    def __init__(self) -> None:
        self.calls: list[tuple[bool, object]] = []
        self.infos: list[dict] = []
        self.scheduled_payload: float | None = None

    def observe_info(self, info: dict) -> None:
        self.infos.append(info)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):  # type: ignore[no-untyped-def]
        self.calls.append((bool(episode_start[0]), state))
        k = len(self.calls)
        self.scheduled_payload = float(k)
        return np.array([0.5 * np.sin(k)], dtype=np.float32), k


def test_protocol_state_info_rewards_and_offsets() -> None:
    env = gym.make("FlexArm-v1", scenario="exp1", frame_skip=10, offset_limit=0.02)
    rec = Recorder()
    episode = run_episode(rec, env, seed=1)
    steps = episode.steps
    assert steps == 300 and len(rec.calls) == steps and len(rec.infos) == steps
    assert [start for start, _ in rec.calls] == [True] + [False] * (steps - 1)
    assert [state for _, state in rec.calls] == [None, *range(1, steps)]  # the recurrent state is carried
    assert rec.infos[0]["time"] == 0.0 and rec.infos[1]["time"] == pytest.approx(0.01)  # the info it acts on
    k = np.arange(1, steps + 1)
    np.testing.assert_allclose(episode.action[1:], np.float32(0.5 * np.sin(k)), rtol=0, atol=0)
    np.testing.assert_allclose(episode.offset[1:], 0.02 * episode.action[1:], rtol=1e-12)
    np.testing.assert_array_equal(episode.scheduled[1:], k.astype(float))
    assert np.isnan(episode.scheduled[0]) and np.isnan(episode.reward[0]) and episode.offset[0] == 0.0
    # the same actions by hand give the same rewards
    env.reset(seed=1)
    rewards = [env.step(np.array([a], dtype=np.float32))[1] for a in episode.action[1:]]
    assert episode.total_reward == pytest.approx(float(np.sum(rewards)), rel=1e-12)
    np.testing.assert_allclose(episode.tip_error, episode.theta_t - episode.theta_ref)


def test_a_terminated_episode_says_why() -> None:
    class FullScale:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):  # type: ignore[no-untyped-def]
            return np.ones(1, dtype=np.float32), state

    # the first version's scaling: a 0.1 rad step of the command, c · 0.1 ≈ 250 N·m ≫ 45 N·m
    env = gym.make("FlexArm-v1", scenario="exp1", offset_limit=0.1, offset_rate=float("inf"))
    episode = run_episode(FullScale(), env, seed=0)
    assert episode.meta["terminated"] and episode.meta["failure"] == "strain limit"
    assert abs(episode.torque[-1]) > 45.0 and np.all(np.abs(episode.torque[:-1]) <= 45.0)
