"""FlexArm-v1's observation: in its space on every tier, the gauge's sample-and-hold, the gripper flag.

- Every observation lies in ``observation_space`` (random actions, every tier, several
  scenarios, the single env and the vector env); on ``hard`` the gauge's dropouts are among them.
- A dropout holds the last reading and clears ``torque_fresh``; the raw channel (recordings) is
  NaN exactly there, so an estimator can still tell it.
- Plain stable-baselines3 PPO learns on ``hard`` (it raised on the NaN torque of v0).
- The gripper flag is the gripper's commanded state: every shown grasp or release changes it and
  no blind one does, so the share of swaps that change it is 1 − the blind fraction.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import DeprecatedEnv

import flexarm_env  # noqa: F401  (registers FlexArm-v1)
from flexarm_env import compiled, presets, record_batch
from flexarm_env.env import OBS_NAMES, FlexArmEnv
from flexarm_env.scenarios import PayloadEvent, Scenario
from flexarm_env.trajectories import Trajectory
from flexarm_env.vector_env import FlexArmVectorEnv

FRESH = OBS_NAMES.index("torque_fresh")
TORQUE = OBS_NAMES.index("torque")
GRIPPER = OBS_NAMES.index("gripper")


def _run_vector(envs: FlexArmVectorEnv, samples: int, seed: int) -> int:
    """Random actions for ``samples`` env steps, ``contains`` at every one; the observations held."""
    low, high = envs.observation_space.low, envs.observation_space.high
    assert (low == envs.single_observation_space.low).all() and (high == envs.single_observation_space.high).all()
    rng = np.random.default_rng(seed)
    obs, _ = envs.reset(seed=seed)
    assert envs.observation_space.contains(obs)
    held = 0
    for _ in range(samples):
        actions = rng.uniform(-1.0, 1.0, size=(envs.num_envs, 1)).astype(np.float32)
        obs, _, _, _, _ = envs.step(actions)
        assert envs.observation_space.contains(obs), obs
        held += int(np.count_nonzero(obs[:, FRESH] == 0.0))
    return held


def _run_single(env: FlexArmEnv, samples: int, seed: int) -> int:
    """Random actions (the env's own action space, seeded) for ``samples`` steps; the observations held."""
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    assert env.observation_space.contains(obs)
    held = 0
    for _ in range(samples):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs), obs
        assert env.observation_space.contains(env.measurements.astype(np.float32))
        held += int(obs[FRESH] == 0.0)
        if terminated or truncated:
            obs, _ = env.reset()
            assert env.observation_space.contains(obs)
    return held


@pytest.mark.parametrize("scenario", ["exp1", "exp3", "pick_and_place"])
def test_paper_observations_lie_in_the_space_over_whole_episodes(scenario):
    # Past the end of the episode (3 s, or 15.5 s of pick-and-place): autoresets and resets included.
    samples = 16_000 if scenario == "pick_and_place" else 3_500
    for backend in ("numpy", "compiled") if compiled.available() else ("numpy",):
        held = _run_vector(FlexArmVectorEnv(4, scenario=scenario, backend=backend), samples, seed=11)
        assert held == 0  # the paper tier's gauge never drops out
    assert _run_single(FlexArmEnv(scenario=scenario), samples, seed=11) == 0


def _early_dropout_seed(env: FlexArmEnv, before: int) -> int:
    """The first seed whose episode has a dropout ending before sample ``before``."""
    return next(s for s in range(100) if (d := _first_dropout(env, s)) is not None and d[1] < before)


@pytest.mark.parametrize("preset", ["rig", "hard"])
@pytest.mark.parametrize("scenario", ["exp3", "pick_and_place"])
def test_rig_and_hard_observations_lie_in_the_space(preset, scenario):
    # 2 s of 4 arms (pick_and_place: its first grasp, on hard often during the move that follows).
    held = _run_vector(FlexArmVectorEnv(4, preset=preset, scenario=scenario), 2000, seed=5)
    single = FlexArmEnv(preset=preset, scenario=scenario)
    seed = _early_dropout_seed(FlexArmEnv(preset="hard", scenario=scenario), 1000)
    single_held = _run_single(single, 1000, seed=seed)
    if preset == "hard":
        # Dropouts at 0.5 /s of 10 ms, each held for 10 samples: some among the observations checked.
        assert held >= 10 and single_held >= 10, (held, single_held)
    else:
        assert held == single_held == 0


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["rig", "hard"])
@pytest.mark.parametrize("scenario", ["exp2", "pick_and_place", "mix"])
def test_rig_and_hard_observations_lie_in_the_space_over_whole_episodes(preset, scenario):
    envs = FlexArmVectorEnv(8, preset=preset, scenario=scenario, frame_skip=10)
    held = _run_vector(envs, 1700, seed=3)  # 17 s: past every episode's end, autoresets included
    assert (held > 0) == (preset == "hard")


def test_a_dropout_holds_the_last_reading_and_the_recording_keeps_its_nan():
    env = FlexArmEnv(preset="hard", scenario="exp1")
    seed = _early_dropout_seed(env, 1000)
    start, end = _first_dropout(env, seed)
    env.reset(seed=seed)
    torques, fresh = [], []
    for _ in range(end + 5):
        obs, *_ = env.step(np.zeros(1, np.float32))
        torques.append(obs[TORQUE])
        fresh.append(obs[FRESH])
    # Observation k follows sample k + 1; the dropout covers samples start … end - 1.
    k0, k1 = start - 1, end - 1
    assert fresh[:k0] == [1.0] * k0 and fresh[k0:k1] == [0.0] * (k1 - k0) and fresh[k1:] == [1.0] * 6
    assert torques[k0:k1] == [torques[k0 - 1]] * (k1 - k0)  # held: the reading before the dropout
    assert torques[k1] != torques[k0 - 1]  # a new reading again (noise alone makes it differ)
    rec = record_batch([("exp1", None, seed)], preset="hard", duration=(end + 5) * 1e-3)[0]
    single = flexarm_env.record("exp1", seed=seed, preset="hard", duration=(end + 5) * 1e-3)
    for r in (rec, single):  # row k is sample k: NaN exactly in the dropout, the observed value elsewhere
        assert np.isnan(r.torque[start:end]).all() and np.isfinite(r.torque[:start]).all()
        np.testing.assert_array_equal(r.torque[1:start].astype(np.float32), torques[: start - 1])
    np.testing.assert_array_equal(rec.torque, single.torque)


def _first_dropout(env: FlexArmEnv, seed: int) -> tuple[int, int] | None:
    """The first dropout's samples ``(start, end)`` of the episode of ``seed``, if it ends before sample 2500."""
    env.reset(seed=seed)
    channel = env.engine.channel
    for start, end, kind, _ in channel.schedule[0]:
        if kind == "dropout":
            return (start, end) if 50 < start and end < 2500 else None
    return None


class _CountHeld(gym.Wrapper):
    """Counts the observations whose torque is held; passes everything through unchanged."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.held = 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.held += int(obs[FRESH] == 0.0)
        return obs, reward, terminated, truncated, info


def test_plain_ppo_learns_on_hard():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    env = _CountHeld(gym.make("FlexArm-v1", preset="hard"))
    model = PPO("MlpPolicy", env, n_steps=256, batch_size=64, n_epochs=2, seed=9, device="cpu")
    model.learn(1024)
    # The first episode (seed 9) drops out at samples 17 and 196, 10 samples each: v0's NaN torque
    # made PPO raise there; random actions end episodes early, and the next ones have theirs.
    assert env.held >= 20
    assert model.num_timesteps == 1024
    params = np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])
    assert np.isfinite(params).all()


def test_v0_is_no_longer_registered():
    with pytest.raises(DeprecatedEnv, match="FlexArm-v1"):
        gym.make("FlexArm-v0")
    assert gym.spec("FlexArm-v1").entry_point == "flexarm_env.env:FlexArmEnv"


# --------------------------------------------------------------------------- the gripper flag
def _flag_changes(envs: FlexArmVectorEnv, seed: int) -> list[tuple[bool, bool, float, float]]:
    """Each grasp or release of every arm's first episode: (blind, flag changed, payload, flag after)."""
    n = envs.num_envs
    obs, _ = envs.reset(seed=seed)
    flag = obs[:, GRIPPER].copy()
    plans = list(envs._plans)
    out = []
    done = np.zeros(n, dtype=bool)
    zero = np.zeros((n, 1), np.float32)
    while not done.all():
        step = envs._step.copy()  # the sample at which this env step's events act
        obs, _, terminated, truncated, info = envs.step(zero)
        for k in np.flatnonzero(~done).tolist():
            for event in plans[k].events.get(int(step[k]), ()):
                if event.kind != "leak":
                    out.append(
                        (event.blind, bool(obs[k, GRIPPER] != flag[k]), float(info["payload"][k]), obs[k, GRIPPER])
                    )
        assert not terminated.any()
        flag = obs[:, GRIPPER].copy()
        done |= terminated | truncated
    return out


def test_shown_swaps_change_the_gripper_flag_and_blind_ones_do_not():
    # The hard tier's pick-and-place episodes (blind_swaps 0.5), on the paper plant: many episodes fast.
    kwargs = presets.HARD_EPISODES["pick_and_place"]
    envs = FlexArmVectorEnv(64, scenario="pick_and_place", scenario_kwargs=kwargs)
    swaps = _flag_changes(envs, seed=100) + _flag_changes(envs, seed=200)
    assert len(swaps) == 2 * 64 * 4
    blind = np.array([s[0] for s in swaps])
    changed = np.array([s[1] for s in swaps])
    # Each swap: a shown one changes the flag, a blind one does not.
    np.testing.assert_array_equal(changed, ~blind)
    # So the share that changes it is 1 − the blind fraction, and that fraction is the tier's 0.5
    # (within 3 standard errors of a coin per object: 256 objects, each grasped and released).
    assert changed.mean() == pytest.approx(1.0 - blind.mean())
    assert abs(blind.mean() - kwargs["blind_swaps"]) < 3 * math.sqrt(0.25 / 256)
    # The flag is 1 only while a payload the gripper took is held: never above the empty gripper.
    base = presets.HARD_EPISODES["pick_and_place"]["payload_range"][0]
    for _, _, payload, flag in swaps:
        assert not (flag == 1.0 and payload == base)


def test_the_beam_plant_sets_the_gripper_flag_as_commanded():
    # hard: the beam plant's own event code. A shown pair, a blind pair, a shown pair again.
    kinds = [("grasp", False), ("release", False), ("grasp", True), ("release", True), ("grasp", False)]
    events = tuple(
        PayloadEvent(0.1 * (i + 1), 2.0 if kind == "grasp" else 1.0, kind, blind)
        for i, (kind, blind) in enumerate(kinds)
    )
    scenario = Scenario("swaps", 0.6, Trajectory(math.radians(80.0)), 1.0, events)
    envs = FlexArmVectorEnv(2, preset="hard", scenario=scenario, noise=False)
    envs.reset(seed=0)
    flags = []
    for _ in range(600):
        obs, _, terminated, _, _ = envs.step(np.zeros((2, 1), np.float32))
        assert not terminated.any()
        flags.append(obs[0, GRIPPER])
    at = [flags[int(round(0.1 * (i + 1) * 1e3)) + 1] for i in range(len(kinds))]
    assert at == [1.0, 0.0, 0.0, 0.0, 1.0]


# --------------------------------------------------------------------------- the RL features
class _Spy:
    """An estimator that records the torques it is fed."""

    def __init__(self) -> None:
        self.torques: list[float] = []

    def reset(self, t0: float | None = None) -> None:
        pass

    def update(self, t: float, theta_m: float, torque: float) -> Any:
        self.torques.append(torque)
        return SimpleNamespace(mass=2.0, valid=True)


def test_policy_features_use_the_held_torque_and_feed_the_estimator_nan():
    from controllers.rl import PolicyObservation

    spy = _Spy()
    builder = PolicyObservation("estimated", 0.01, spy)
    c = builder.link.stiffness
    rows = [
        [0.5, 0.0, 5.0, 0.5, 0.0, 0.0, 1.0],
        [0.5, 0.0, 5.0, 0.5, 0.0, 0.0, 0.0],
        [0.5, 0.0, 6.0, 0.5, 0.0, 0.0, 1.0],
    ]
    out = [builder(np.array(r, dtype=np.float32), start=k == 0) for k, r in enumerate(rows)]
    assert spy.torques[0] == 5.0 and math.isnan(spy.torques[1]) and spy.torques[2] == 6.0  # NaN: rejected
    assert out[1][2] == np.float32(5.0 / c / 0.01) and out[1][6] == 0.0  # the held deflection, no rate
    assert out[2][6] == np.float32((6.0 - 5.0) / c / 0.01 / 0.1)


def test_a_stuck_reading_that_starts_in_a_dropout_repeats_the_last_good_reading():
    """A stuck fault that begins while the channel drops out repeats the reading held before the dropout:
    never the dropout's NaN, which would leave the observation space with torque_fresh = 1."""
    from flexarm_env import presets
    from flexarm_env.sensors import TorqueChannel

    cfg = presets.get("hard")
    channel = TorqueChannel(1, cfg.sensors, cfg.faults)
    channel.start(0, np.random.default_rng(0), 100, noise=False)
    channel.schedule[0] = [(10, 20, "dropout", 0.0), (15, 30, "stuck", 0.0)]
    channel.next_fault[0] = 10
    channel.prime(np.array([0]), np.array([5.0]))
    draws = np.zeros((len(channel.noise_scales), 1))
    readings, held, fresh = [], [], []
    for k in range(1, 40):
        readings.append(float(channel.read(np.array([5.0 + 0.01 * k]), np.array([k]), draws)[0]))
        h, f = channel.observed(np.array(readings[-1:]))
        held.append(float(h[0]))
        fresh.append(float(f[0]))
    before = readings[8]  # step 9, the last reading before the dropout
    assert all(math.isnan(r) for r in readings[9:19]) and all(f == 0.0 for f in fresh[9:19])
    assert readings[19:29] == [before] * 10  # stuck to step 29 on the last good reading
    assert all(math.isfinite(h) for h in held) and fresh[19:] == [1.0] * 20
