"""The tiers (paper, rig, hard): presets, the strain-gauge channel, faults, hard episodes, single = vector env."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import flexarm_env  # noqa: F401  (registers FlexArm-v1)
from flexarm_env import presets, record
from flexarm_env.config import EnvConfig
from flexarm_env.env import FlexArmEnv
from flexarm_env.params import FaultParams, LinkParams, SensorParams
from flexarm_env.scenarios import make_scenario
from flexarm_env.sensors import TorqueChannel
from flexarm_env.vector_env import FlexArmVectorEnv

SHORT_PNP: dict[str, Any] = {"scenario": "pick_and_place", "scenario_kwargs": {"move_time": 0.6, "dwell": 0.3}}


def test_presets_are_named_configs_and_bad_names_are_refused():
    assert presets.names() == ("paper", "rig", "hard")
    paper, rig, hard = (presets.get(name) for name in presets.names())
    assert paper == EnvConfig() and paper.lumped and paper.paper_sensors
    assert not rig.lumped and not rig.paper_sensors and not rig.faults.active and rig.link.beam_mass > 0
    assert (
        hard.faults.active
        and hard.link == rig.link
        and hard.scenario_defaults["pick_and_place"]["payload_range"]
        == (
            0.5,
            5.0,
        )
    )
    with pytest.raises(ValueError, match="'lab'"):
        presets.get("lab")
    with pytest.raises(ValueError, match="'lab'"):
        gym.make("FlexArm-v1", preset="lab")
    with pytest.raises(ValueError, match="sensors.noise_level"):
        rig.with_values({"sensors.noise_level": 1.0})
    assert rig.with_values({"sensors.torque_noise_std": 0.4}).sensors.torque_noise_std == 0.4
    env = gym.make("FlexArm-v1", preset="rig", scenario="exp2")
    assert env.unwrapped.config.preset == "rig" and env.unwrapped.substeps == rig.min_substeps


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"noise": "False"}, "noise"),
        ({"noise": math.nan}, "noise"),
        ({"payload": True}, "payload"),
        ({"payload": "m9"}, "m9"),
        ({"frame_skip": 1.5}, "frame_skip"),
        ({"offset_limit": -1.0}, "offset_limit"),
        ({"link": "stiff"}, "link"),
        ({"scenario": "exp9"}, "exp9"),
        ({"scenario": "exp3", "scenario_kwargs": {"hit_time": 5.0}}, "after the episode"),
        ({"control_mode": "torque", "motor": "ideal"}, "torque"),
    ],
)
def test_bad_env_arguments_name_the_value(kwargs: dict[str, Any], match: str):
    with pytest.raises(ValueError, match=match):
        FlexArmEnv(**kwargs)
    with pytest.raises(ValueError, match=match):
        FlexArmVectorEnv(2, **kwargs)


@pytest.mark.parametrize(
    ("cls", "kwargs", "match"),
    [
        (LinkParams, {"length": "1"}, "length"),
        (SensorParams, {"adc_bits": 2000}, "adc_bits"),
        (SensorParams, {"quantize": 1}, "quantize"),
        (SensorParams, {"torque_bandwidth": 0.0}, "torque_bandwidth"),
        (FaultParams, {"dropout_rate": -1.0}, "dropout_rate"),
    ],
)
def test_bad_parameters_name_the_field(cls: type, kwargs: dict[str, Any], match: str):
    with pytest.raises(ValueError, match=match):
        cls(**kwargs)


def test_actions_must_be_numbers():
    env = FlexArmEnv()
    env.reset(seed=0)
    for bad in ("0.5", [0.1, 0.2], np.array([np.inf])):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)


def _pair(preset: str, n: int, **kwargs: Any) -> tuple[Any, Any]:
    native = FlexArmVectorEnv(n, preset=preset, **kwargs)
    sync = gym.vector.SyncVectorEnv([lambda: FlexArmEnv(preset=preset, **kwargs) for _ in range(n)])
    return native, sync


@pytest.mark.parametrize("preset", ["rig", "hard"])
@pytest.mark.parametrize("scenario", ["pick_and_place", "exp3"])
def test_vector_env_equals_single_envs(preset: str, scenario: str):
    kwargs = SHORT_PNP if scenario == "pick_and_place" else {"scenario": "exp3"}
    native, sync = _pair(preset, 3, **kwargs)
    obs_n, info_n = native.reset(seed=5)
    obs_s, info_s = sync.reset(seed=5)
    np.testing.assert_array_equal(obs_n, obs_s)
    rng = np.random.default_rng(2)
    ends = 0
    for k in range(1500 if scenario == "pick_and_place" else 700):
        actions = rng.uniform(-0.05, 0.05, size=(3, 1)) * (k % 200 < 100)
        obs_n, rew_n, te_n, tr_n, info_n = native.step(actions)
        obs_s, rew_s, te_s, tr_s, info_s = sync.step(actions)
        np.testing.assert_array_equal(obs_n, obs_s)  # NaN where a dropout is, in both
        np.testing.assert_allclose(rew_n, rew_s, rtol=1e-9, atol=1e-9)
        assert np.array_equal(te_n, te_s) and np.array_equal(tr_n, tr_s)
        for key in ("payload", "theta_t", "torque_true", "motor_torque"):
            np.testing.assert_allclose(info_n[key], info_s[key], rtol=1e-9, atol=1e-9, err_msg=key)
        ends += int(np.sum(te_n | tr_n))
    assert ends >= (3 if scenario == "pick_and_place" else 0)  # autoresets happened (pick_and_place: 4.2 s)


@pytest.mark.parametrize("preset", ["paper", "rig", "hard"])
def test_same_seed_same_rollout_on_every_tier(preset: str):
    def run(seed: int) -> np.ndarray:
        env = FlexArmEnv(preset=preset, **SHORT_PNP)
        out = [env.reset(seed=seed)[0]]
        for _ in range(400):
            out.append(env.step(np.array([0.02], np.float32))[0])
        return np.array(out)

    a, b, c = run(3), run(3), run(4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(np.nan_to_num(a), np.nan_to_num(c))


def test_hard_faults_dropouts_stuck_readings_and_bias_jumps():
    faults = FaultParams(dropout_rate=20.0, dropout_duration=0.004, stuck_rate=10.0, stuck_duration=0.02)
    env = FlexArmEnv(preset="rig", scenario="exp2", faults=faults)
    env.reset(seed=1)
    obs = np.array([env.step(np.zeros(1, np.float32))[0] for _ in range(4000)])
    torque, fresh = obs[:, 2], obs[:, 6]
    dropped = fresh == 0.0  # a dropout: the observation holds the last reading, torque_fresh 0
    assert 0.02 < dropped.mean() < 0.15  # about 20/s × 4 ms of 4 s, overlaps aside
    assert np.isfinite(torque).all()  # never NaN, a stuck reading that starts in a dropout included
    held = np.flatnonzero(dropped[1:]) + 1
    assert np.array_equal(torque[held], torque[held - 1])  # held: the reading before it
    live = torque[~dropped]
    repeats = np.mean(live[1:] == live[:-1])
    assert repeats > 0.05  # stuck readings repeat their value (a live reading almost never does)
    jumps = FlexArmEnv(
        preset="rig", scenario="exp3", noise=False, faults=FaultParams(bias_jump_rate=3.0, bias_jump_std=1.0)
    )
    jumps.reset(seed=2)
    clean = FlexArmEnv(preset="rig", scenario="exp3", noise=False)
    clean.reset(seed=2)
    offsets = []
    for _ in range(3000):
        offsets.append(jumps.step(np.zeros(1, np.float32))[0][2] - clean.step(np.zeros(1, np.float32))[0][2])
    steps = np.flatnonzero(np.abs(np.diff(offsets)) > 0.05)
    assert steps.size >= 2 and np.ptp(offsets) > 0.3  # the offset changes for good at each jump


def test_hard_episodes_blind_swaps_motion_swaps_and_leaks():
    rng = np.random.default_rng(0)
    kinds = {"blind": 0, "motion": 0, "leak": 0}
    for _ in range(40):
        sc = make_scenario("pick_and_place", rng=rng, **presets.HARD_EPISODES["pick_and_place"])
        masses = [e.mass for e in sc.events if e.kind == "grasp"]
        assert all(0.5 <= m <= 5.0 for m in masses)
        kinds["blind"] += sum(e.blind for e in sc.events)
        kinds["leak"] += sum(e.kind == "leak" for e in sc.events)
        moves = sc.reference.moves
        kinds["motion"] += sum(
            any(m.t0 < e.time < m.t0 + m.duration for m in moves) for e in sc.events if e.kind != "leak"
        )
    assert all(v > 5 for v in kinds.values()), kinds
    # In the env: a blind grasp changes the payload but not the gripper flag; a leak ramps the payload.
    env = FlexArmEnv(preset="hard", scenario="pick_and_place")
    for seed in range(50):
        env.reset(seed=seed)
        events = env.unwrapped.scenario.events if hasattr(env, "unwrapped") else env.scenario.events
        if any(e.blind and e.kind == "grasp" for e in events) and any(e.kind == "leak" for e in events):
            break
    flags, payloads, times = [], [], []
    done = False
    while not done:
        obs, _, te, tr, info = env.step(np.zeros(1, np.float32))
        flags.append(obs[5])
        payloads.append(info["payload"])
        times.append(info["time"])
        done = te or tr
    assert not te
    scenario = env.scenario
    for event in scenario.events:
        k = int(round(event.time / 1e-3))
        if event.kind == "grasp":
            assert flags[k + 2] == (0.0 if event.blind else 1.0)
        if event.kind == "leak":
            mid = k + int(event.duration / 2e-3)
            per_sample = abs(scenario.payload_at(event.time) - event.mass) * 1e-3 / event.duration
            # the sampled ramp: within two samples' change of the scenario's continuous one
            assert payloads[mid] == pytest.approx(scenario.payload_at(times[mid]), abs=2 * per_sample)
            assert payloads[k - 1] > payloads[mid] > payloads[k + int(event.duration / 1e-3) + 2] - 1e-9


def test_torque_channel_filter_delay_and_mains_pickup():
    dt = 1e-3
    sensors = SensorParams(
        torque_noise_std=0.0, torque_bias_std=0.0, quantize=False, torque_bandwidth=20.0, torque_delay=0.0025
    )
    channel = TorqueChannel(1, sensors, FaultParams())
    channel.start(0, np.random.default_rng(0), 1000, noise=False)
    channel.prime(np.array([0]), np.array([0.0]))
    steps = np.arange(1, 400)
    out = np.array([channel.read(np.array([1.0]), np.array([k]), np.zeros((1, 1)))[0] for k in steps])
    # a unit step through the exact first-order low-pass (held input), delayed by 2.5 samples
    alpha = 1 - math.exp(-2 * math.pi * 20.0 * dt)
    filtered = 1 - (1 - alpha) ** (steps.astype(float))
    delayed = np.interp(steps - 2.5, np.r_[0, steps], np.r_[0.0, filtered])
    np.testing.assert_allclose(out, delayed, atol=1e-12)
    # mains pickup: 50 Hz at an amplitude within [0.5, 1.5] of the nominal one
    mains = TorqueChannel(
        1, SensorParams(torque_noise_std=0.0, torque_bias_std=0.0, quantize=False, mains_amplitude=0.2), FaultParams()
    )
    mains.start(0, np.random.default_rng(3), 2000, noise=True)
    mains.prime(np.array([0]), np.array([0.0]))
    y = np.array([mains.read(np.array([0.0]), np.array([k]), np.zeros((1, 1)))[0] for k in range(1, 2001)])
    spectrum = np.abs(np.fft.rfft(y))
    assert np.argmax(spectrum) * (1 / (2000 * dt)) == pytest.approx(50.0)
    assert 0.1 <= np.ptp(y) / 2 <= 0.3


def test_torque_channel_episode_draws_are_the_documented_ones():
    # TorqueChannel.start's draws in its documented order, each as Generator.uniform / poisson / normal draws it
    # from a twin generator: the mains' amplitude factor U(0.5, 1.5) and phase U(0, 2π), then per fault kind its
    # Poisson count over the episode and start times U(0, T) (sorted), and the bias jumps' sizes.
    faults = FaultParams(
        dropout_rate=3.0,
        dropout_duration=0.01,
        stuck_rate=2.0,
        stuck_duration=0.05,
        bias_jump_rate=2.0,
        bias_jump_std=0.3,
    )
    sensors = SensorParams(mains_amplitude=0.2)
    channel = TorqueChannel(1, sensors, faults)
    for seed in range(40):
        rng, twin = np.random.default_rng(seed), np.random.default_rng(seed)
        channel.start(0, rng, 3000, noise=True)
        assert channel.amplitude[0] == 0.2 * float(twin.uniform(0.5, 1.5))
        assert channel.phase[0] == float(twin.uniform(0.0, 2 * math.pi))
        expected = []
        for kind, rate, length in (("dropout", 3.0, 0.01), ("stuck", 2.0, 0.05), ("bias", 2.0, 0.0)):
            count = int(twin.poisson(rate * 3.0))
            times = np.sort(twin.uniform(0.0, 3.0, size=count))
            sizes = twin.normal(0.0, 0.3, size=count) if kind == "bias" else np.zeros(count)
            for t0, size in zip(times.tolist(), sizes.tolist()):
                k0 = max(1, math.ceil(t0 / sensors.dt))
                expected.append((k0, k0 + max(1, round(length / sensors.dt)), kind, size))
        assert channel.schedule[0] == sorted(expected)
        assert rng.bit_generator.state == twin.bit_generator.state  # nothing more drawn, nothing less


def test_tare_drift_is_a_random_walk():
    sensors = SensorParams(torque_noise_std=0.0, torque_bias_std=0.0, quantize=False, torque_drift=0.1)
    n = 400
    channel = TorqueChannel(n, sensors, FaultParams())
    rng = np.random.default_rng(0)
    for i in range(n):
        channel.start(i, rng, 2000, noise=True)
    channel.prime(np.arange(n), np.zeros(n))
    assert channel.noise_scales[1] == pytest.approx(0.1 * math.sqrt(1e-3))  # one increment's σ
    for k in range(1, 1001):
        draws = np.vstack([np.zeros(n), rng.standard_normal(n)])  # the sensor stream's standard normals
        values = channel.read(np.zeros(n), np.full(n, k), draws)
    assert np.std(values) == pytest.approx(0.1 * math.sqrt(1.0), rel=0.1)  # σ sqrt(t) after 1 s


@pytest.mark.parametrize("preset", ["paper", "rig", "hard"])
def test_pick_and_place_is_feasible_open_loop(preset: str):
    # Every payload of the range stays below the 45 N·m strain limit with action 0 (1.5 s moves did not).
    n = 1024 if preset == "paper" else 128
    env = FlexArmVectorEnv(n, preset=preset, scenario="pick_and_place")
    env.reset(seed=0)
    done = np.zeros(n, dtype=bool)
    while not done.all():
        _, _, terminated, truncated, _ = env.step(np.zeros((n, 1)))
        assert not (terminated & ~done).any()
        done |= truncated


def test_recordings_on_the_rig_equal_single_env_recordings():
    cases = [("exp1", "m1", 0), ("exp3", "m3", 1), ("exp1", "m1", 2), ("exp2", None, 3)]
    batch = flexarm_env.record_batch(cases, preset="rig", duration=3.5)
    for rec, (scenario, payload, seed) in zip(batch, cases):
        single = record(scenario, payload=payload, seed=seed, preset="rig", duration=3.5)
        for name in ("t", "theta_m", "torque", "torque_true", "theta_t", "payload", "theta_ref", "gripper"):
            np.testing.assert_allclose(getattr(rec, name), getattr(single, name), rtol=1e-9, atol=1e-9, err_msg=name)
        # the recording's scenario is its case's, not the one its arm autoreset to after the episode
        assert rec.scenario == single.scenario


def test_the_paper_and_rig_gauge_channels_share_one_interface():
    from flexarm_env.sensors import PaperChannel, read_torque

    paper = FlexArmVectorEnv(2, preset="paper", backend="numpy").channel
    rig = FlexArmVectorEnv(2, preset="rig").channel
    assert isinstance(paper, PaperChannel) and isinstance(rig, TorqueChannel)
    for channel in (paper, rig):
        for name in ("noise_scales", "bias", "start", "prime", "read", "observed"):
            assert hasattr(channel, name), (type(channel).__name__, name)
    sensors = SensorParams()
    channel = PaperChannel(3, sensors)
    assert channel.noise_scales == (sensors.torque_noise_std,)
    channel.bias[:] = [0.1, -0.2, 0.0]
    channel.start(1, np.random.default_rng(0), 100, True)  # a new episode clears arm 1's bias, draws nothing
    assert channel.bias.tolist() == [0.1, 0.0, 0.0]
    gamma, draws = np.array([1.0, 2.0, 1e4]), np.array([[0.5, -1.0, 0.0]])
    raw = channel.read(gamma, np.array([5, 5, 5]), draws)
    expected = read_torque(gamma, channel.bias, sensors.torque_noise_std * draws[0], sensors, np)
    np.testing.assert_array_equal(raw, expected)
    assert raw[2] == sensors.torque_full_scale  # saturated by the ADC
    torque, fresh = channel.observed(raw)
    assert torque is raw and fresh.tolist() == [1.0, 1.0, 1.0]  # the paper's gauge never drops out
    noiseless = channel.read(gamma, np.array([5, 5, 5]), np.zeros((0, 3)))
    np.testing.assert_array_equal(noiseless, read_torque(gamma, channel.bias, 0.0, sensors, np))


def test_a_partial_reset_leaves_the_other_arms_gauge_readings_on_every_backend():
    from flexarm_env import compiled

    for backend in ["numpy"] + (["compiled"] if compiled.available() else []):
        envs = FlexArmVectorEnv(4, "exp1", backend=backend)
        envs.reset(seed=0)
        for _ in range(30):
            envs.step(np.full((4, 1), 0.3))
        before = envs.gauge_reading
        mask = np.array([False, True, False, False])
        envs.reset(seed=[None, 9, None, None], options={"reset_mask": mask})
        after = envs.gauge_reading
        np.testing.assert_array_equal(after[~mask], before[~mask])
        single = FlexArmEnv("exp1", backend=backend)
        single.reset(seed=9)
        assert after[1] == single.engine.gauge_reading[0]  # the reset arm reads as a fresh env seeded alike
