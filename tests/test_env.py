"""FlexArm-v1: API checks, determinism, pickling, sensors, events and bad input."""

import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import flexarm_env
from flexarm_env import dynamics as d
from flexarm_env import record
from flexarm_env.env import FlexArmEnv
from flexarm_env.params import LinkParams, SensorParams
from flexarm_env.scenarios import PayloadEvent, Scenario, make_scenario
from flexarm_env.trajectories import Move, Trajectory

SCENARIO_NAMES = sorted(flexarm_env.SCENARIOS)
MODES = ("motor_position", "torque")


@pytest.mark.parametrize("scenario", SCENARIO_NAMES)
@pytest.mark.parametrize("control_mode", MODES)
def test_gymnasium_and_sb3_env_checkers(scenario, control_mode):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("FlexArm-v1", scenario=scenario, control_mode=control_mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(FlexArmEnv(scenario, control_mode=control_mode), warn=True)


def _rollout(seed, scenario="pick_and_place", steps=800, **kwargs):
    env = gym.make("FlexArm-v1", scenario=scenario, **kwargs)
    obs, info = env.reset(seed=seed)
    actions = np.random.default_rng(99).uniform(-1, 1, size=(steps, 1)).astype(np.float32)
    out = [obs]
    payload = [info["payload"]]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append(np.append(obs, [r, info["theta_t"]]))
        payload.append(info["payload"])
        if term or trunc:
            break
    return out, payload, env.unwrapped.scenario


def test_same_seed_same_rollout_and_different_seed_differs():
    a, pa, sa = _rollout(7)
    b, pb, sb = _rollout(7)
    c, pc, sc = _rollout(8)
    assert len(a) == len(b)
    for u, v in zip(a, b):
        np.testing.assert_array_equal(u, v)
    assert sa == sb and pa == pb
    assert sa.events != sc.events  # the grasped masses are drawn from the seed
    assert any(not np.array_equal(u, v) for u, v in zip(a, c))


def test_env_pickles_mid_episode_and_continues_identically():
    env = FlexArmEnv("exp2")
    env.reset(seed=1)
    for _ in range(50):
        env.step(np.array([0.2], np.float32))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(50):
        o1, r1, *_ = env.step(np.array([-0.1], np.float32))
        o2, r2, *_ = clone.step(np.array([-0.1], np.float32))
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2


def test_observation_is_what_the_rig_measures():
    env = FlexArmEnv("exp3", noise=False, payload="m3")
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    theta_m, rate, torque, ref, ref_rate, gripper, fresh = env.measurements
    mass = info["payload"]
    assert mass == 2.930
    # At rest the strain gauge reads the gravity torque m g l cos θt (static equilibrium).
    assert torque == pytest.approx(mass * 9.81 * 1.045 * math.cos(info["theta_t"]), rel=1e-12)
    assert theta_m == 0.0 and rate == 0.0 and ref == 0.0 and gripper == 0.0 and fresh == 1.0
    for key in ("payload", "theta_t", "theta_t_dot", "time", "payload_changed"):
        assert key in info
    # Neither the payload nor the tip angle is in the observation.
    assert not np.any(np.isclose(env.measurements, mass)) and not np.any(np.isclose(env.measurements, info["theta_t"]))


def test_sensor_noise_quantization_and_bias():
    sensors = SensorParams()
    rec = record("exp3", payload="m2", seed=5, duration=0.19)  # at rest, before the hit
    err = rec.torque - rec.torque_true
    assert np.std(err) == pytest.approx(sensors.torque_noise_std, rel=0.15)
    lsb = sensors.torque_lsb
    np.testing.assert_allclose(rec.torque / lsb, np.round(rec.torque / lsb), atol=1e-6)
    step = sensors.encoder_resolution
    rec1 = record("exp1", payload="m2", seed=5)
    np.testing.assert_allclose(rec1.theta_m / step, np.round(rec1.theta_m / step), atol=1e-6)
    assert np.max(np.abs(rec1.theta_m - rec1.theta_ref)) < 2e-3  # the drive tracks within ~6 counts
    biases = [
        np.mean(
            record("exp3", seed=s, duration=0.19).torque - record("exp3", seed=s, noise=False, duration=0.19).torque
        )
        for s in range(12)
    ]
    assert 0.003 < np.std(biases) < 0.03  # tare residual ~ N(0, 0.01²) per episode


def test_noise_free_ideal_recording_is_exact():
    rec = record("exp1", payload="m1", motor="ideal", noise=False)
    np.testing.assert_array_equal(rec.torque, rec.torque_true)
    np.testing.assert_allclose(rec.torque_true, 2498.2 * (rec.theta_m - rec.theta_t), rtol=1e-12)
    assert rec.t.shape == (3001,) and rec.dt == pytest.approx(1e-3)
    assert rec.theta_m[0] == pytest.approx(math.pi / 2) and rec.theta_m[-1] == pytest.approx(math.pi / 4)


def test_payload_swap_in_env_conserves_momentum_and_flags_the_step():
    link = LinkParams()
    move = Move(0.0, 1.0, -0.5)
    scenario = Scenario("swap", 1.0, Trajectory(1.2, (move,)), 1.15, events=(PayloadEvent(0.5, 2.93, "grasp"),))
    # The 2.93 kg arm passes the 45 N·m strain limit at 0.616 s; the limit is raised so that the
    # episode runs to its end (a step after the end stays ended and no longer integrates).
    env = FlexArmEnv(scenario, motor="ideal", noise=False, strain_limit=1e3)
    obs, info = env.reset(seed=0)
    flags, x_manual = [], d.equilibrium_state(1.2, 1.15, link)

    def path(s):
        q, dq, ddq = scenario.reference(s)
        return float(q), float(dq), float(ddq)

    for k in range(1000):
        if k == 500:  # independent bookkeeping: swap by momentum conservation, then integrate
            x_manual = d.swap_payload(x_manual, 1.15, 2.93)
        x_manual = d.rk4_step_prescribed(x_manual, 2.93 if k >= 500 else 1.15, path, k * 1e-3, 1e-3, link)
        obs, _, _, _, info = env.step(np.zeros(1, np.float32))
        flags.append(info["payload_changed"])
        # atol 1e-13: the env reads the reference from its stage table (numpy's vectorised pow), the
        # manual path evaluates it per call; the rate differs by ~1e-14 rad/s (episode.stage_table).
        np.testing.assert_allclose(env.state, x_manual, rtol=1e-12, atol=1e-13)
        assert obs[5] == (1.0 if k >= 500 else 0.0)
    assert flags.index(True) == 500 and sum(flags) == 1
    assert info["payload"] == 2.93


def test_hammer_hit_in_env():
    env = FlexArmEnv("exp3", motor="ideal", noise=False, payload="m1")
    env.reset()
    rates = [env.step(np.zeros(1))[4]["theta_t_dot"] for _ in range(201)]
    assert abs(rates[199]) < 1e-9
    assert rates[200] == pytest.approx(0.2 / (1.15 * 1.045), rel=2e-2)  # one ms of ringing after the impulse


def test_actions_clipped_and_non_finite_rejected():
    def first_obs(action):
        # strain_limit raised: a full offset command strains the beam past 45 N·m at 17 ms, and the
        # 20 steps compared here must all move the arm
        env = FlexArmEnv("exp1", noise=False, strain_limit=1e3)
        env.reset(seed=0)
        for _ in range(20):
            obs, _, terminated, truncated, _ = env.step(action)
            assert not (terminated or truncated)
        return obs

    np.testing.assert_array_equal(first_obs(np.array([5.0])), first_obs(np.array([1.0])))
    assert not np.array_equal(first_obs(np.array([0.01])), first_obs(np.array([0.02])))
    env = FlexArmEnv("exp1")
    env.reset(seed=0)
    before = env.state.copy()
    for bad in (np.array([math.nan]), np.array([math.inf]), np.array([1.0, 2.0])):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
    np.testing.assert_array_equal(env.state, before)  # nothing half-changed


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"motor": "stepper"}, "motor"),
        ({"control_mode": "velocity"}, "control_mode"),
        ({"motor": "ideal", "control_mode": "torque"}, "ideal"),
        ({"frame_skip": 0}, "frame_skip"),
        ({"payload": -1.0}, "payload"),
        ({"payload": "m9"}, "payload"),
        ({"scenario": "exp9"}, "exp9"),
        ({"offset_limit": math.nan}, "offset_limit"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_bad_constructor_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FlexArmEnv(**kwargs)


def test_reset_options_select_exact_case():
    env = FlexArmEnv("exp1")
    _, info = env.reset(seed=0, options={"payload": 2.93, "scenario": "exp3"})
    assert info["payload"] == 2.93 and env.scenario.name == "exp3"
    with pytest.raises(ValueError, match="colour"):
        env.reset(options={"colour": 1})


def test_frame_skip_equals_repeated_steps():
    fast, slow = FlexArmEnv("exp2", frame_skip=10), FlexArmEnv("exp2")
    fast.reset(seed=4)
    slow.reset(seed=4)
    for _ in range(30):
        o_fast, *_ = fast.step(np.array([0.003]))
        for _ in range(10):
            o_slow, *_ = slow.step(np.array([0.003]))
        np.testing.assert_array_equal(o_fast, o_slow)
    assert fast.dt == pytest.approx(0.01)


def test_truncation_at_scenario_end_and_termination_on_strain():
    env = FlexArmEnv("exp1", frame_skip=100)
    env.reset(seed=0)
    results = [env.step(np.zeros(1)) for _ in range(30)]
    assert [r[3] for r in results] == [False] * 29 + [True]
    assert results[-1][4]["time"] == pytest.approx(3.0)
    env = FlexArmEnv("exp3", control_mode="torque")
    env.reset(seed=0)
    for _ in range(3000):
        *_, terminated, truncated, info = env.step(np.ones(1))
        if terminated:
            break
    assert terminated and info["failure"] == "strain limit"


def test_render_rgb_array():
    env = FlexArmEnv("exp1", render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    assert image.shape == (320, 320, 3) and image.dtype == np.uint8 and image.std() > 0


def test_pick_and_place_schedule_is_seeded_within_range():
    rng = np.random.default_rng(3)
    sc = make_scenario("pick_and_place", rng=rng)
    grasps = [e.mass for e in sc.events if e.kind == "grasp"]
    releases = [e.mass for e in sc.events if e.kind == "release"]
    assert len(grasps) == 2 and all(1.15 <= m <= 2.93 for m in grasps)
    assert releases == [sc.payload] * 2
    assert sc.duration == pytest.approx(15.5)  # 2 cycles of two 2 s moves and two 1.5 s dwells, then a dwell
    with pytest.raises(ValueError, match="payload_range"):
        make_scenario("pick_and_place", payload_range=(3.0, 1.0))


def test_mix_draws_each_kind_with_payloads_in_range():
    kinds, masses = set(), []
    for seed in range(60):
        sc = make_scenario("mix", rng=np.random.default_rng(seed))
        kinds.add(sc.name)
        masses.append(sc.payload if sc.name != "pick_and_place" else sc.events[0].mass)
    assert kinds == {"pick_and_place", "exp1", "exp2"}
    assert 1.15 <= min(masses) and max(masses) <= 2.93 and max(masses) - min(masses) > 1.0
    same = [make_scenario("mix", rng=np.random.default_rng(3)) for _ in range(2)]
    assert same[0] == same[1]
    with pytest.raises(ValueError, match="exp3"):
        make_scenario("mix", kinds=("exp3",))


def test_the_drives_offset_slews_at_its_rate_limit():
    # Ideal motor, reference held at 0, ideal sensors: the motor angle is the drive's offset itself.
    # The offset's step onto the beam at rest passes the 45 N·m strain limit at 27 ms; the limit is
    # raised so that the episode runs on (a step after the end stays ended and no longer moves).
    env = FlexArmEnv("exp3", motor="ideal", noise=False, offset_limit=0.02, offset_rate=0.5, strain_limit=1e3)
    env.reset(seed=0)
    angles = [env.step(np.ones(1, np.float32))[4]["theta_m_true"] for _ in range(60)]
    k = np.arange(1, 61)
    np.testing.assert_allclose(angles, np.minimum(0.02, 0.5e-3 * k), rtol=0, atol=1e-15)  # 0.5 rad/s, then held
    back = env.step(np.array([-0.01], np.float32))[4]["theta_m_true"]
    assert back == pytest.approx(0.02 - 0.5e-3)  # one sample's worth towards −0.2 mrad
    free = FlexArmEnv("exp3", motor="ideal", noise=False, offset_limit=0.02, offset_rate=float("inf"))
    free.reset(seed=0)
    assert free.step(np.ones(1, np.float32))[4]["theta_m_true"] == 0.02  # no limit: at once
    with pytest.raises(ValueError, match="offset_rate"):
        FlexArmEnv(offset_rate=0.0)


# ---------------------------------------------------------------------------- one engine on every tier
SHORT_HELD = Scenario("short_held", 0.02, Trajectory(0.3), 1.69)  # 20 samples, motor held
TIERS = ("paper", "rig", "hard")


@pytest.mark.parametrize("preset", TIERS)
@pytest.mark.parametrize(
    "kwargs", [{}, {"motor": "ideal"}, {"control_mode": "torque"}], ids=["servo", "ideal", "torque"]
)
def test_a_step_after_the_end_warns_once_and_stays_ended_on_every_tier(preset, kwargs):
    env = FlexArmEnv(SHORT_HELD, preset=preset, **kwargs)
    env.reset(seed=0)
    for k in range(20):
        obs, _, terminated, truncated, info = env.step(np.zeros(1, np.float32))
        assert not terminated and truncated == (k == 19)
    state = env.state.copy()
    with pytest.warns(UserWarning, match="already returned terminated = True or truncated = True") as caught:
        after = [env.step(np.array([0.5], np.float32)) for _ in range(3)]
    assert len(caught) == 1  # once per episode
    for obs2, reward, terminated2, truncated2, info2 in after:
        assert np.array_equal(obs2, obs) and reward == 0.0
        assert (terminated2, truncated2) == (False, True)
        assert info2 == info and info2["time"] == pytest.approx(0.02)  # no new episode at t = 0
    np.testing.assert_array_equal(env.state, state)  # the arm did not move
    obs3, info3 = env.reset(seed=0)  # a reset starts a new episode, which warns again once it ends
    assert info3["time"] == 0.0
    for _ in range(20):
        env.step(np.zeros(1, np.float32))
    with pytest.warns(UserWarning, match="already returned"):
        env.step(np.zeros(1, np.float32))


@pytest.mark.parametrize("preset", TIERS)
def test_a_step_after_a_termination_stays_terminated(preset):
    env = FlexArmEnv("exp3", preset=preset, strain_limit=1.0)  # the beam at rest already strains past 1 N·m
    env.reset(seed=0)
    obs, _, terminated, truncated, info = env.step(np.zeros(1, np.float32))
    assert terminated and not truncated and info["failure"] == "strain limit"
    with pytest.warns(UserWarning, match="already returned"):
        obs2, reward, terminated2, truncated2, info2 = env.step(np.zeros(1, np.float32))
    assert np.array_equal(obs2, obs) and reward == 0.0 and (terminated2, truncated2) == (True, False)
    assert info2["failure"] == "strain limit" and info2["time"] == info["time"]


@pytest.mark.parametrize("preset", TIERS)
def test_the_single_env_is_the_engine_with_one_arm_on_every_tier(preset):
    from flexarm_env import compiled
    from flexarm_env.vector_env import FlexArmVectorEnv

    env = FlexArmEnv("exp1", preset=preset)
    assert isinstance(env.engine, FlexArmVectorEnv) and env.engine.num_envs == 1
    expected = "compiled" if compiled.available() else "numpy"  # the kernel covers every tier
    assert env.backend == env.engine.backend == expected
    assert env.observation_space == env.engine.single_observation_space
    # the single env's episode is the one-arm vector env's, step for step
    vec = FlexArmVectorEnv(1, "exp1", preset=preset, backend=env.backend)
    obs, info = env.reset(seed=3)
    obs_v, info_v = vec.reset(seed=3)
    assert np.array_equal(obs, obs_v[0]) and info["payload"] == info_v["payload"][0]
    actions = np.random.default_rng(1).uniform(-1, 1, size=(200, 1)).astype(np.float32)
    for a in actions:
        obs, reward, _, _, info = env.step(a)
        obs_v, rewards_v, _, _, info_v = vec.step(a[None])
        assert np.array_equal(obs, obs_v[0]) and reward == rewards_v[0]
        assert info["theta_t"] == info_v["theta_t"][0] and info["torque_true"] == info_v["torque_true"][0]


def test_env_and_vector_env_do_not_import_each_other_and_env_holds_no_simulator():
    import ast
    import subprocess
    import sys
    from pathlib import Path

    code = "import sys, flexarm_env.vector_env; print('flexarm_env.env' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"  # the vector env (the engine) does not import the single env
    package = Path(flexarm_env.__file__).parent
    tree = ast.parse((package / "env.py").read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    # no physics, sensors, noise or episode bookkeeping of its own: the engine runs the episode
    for module in ("dynamics", "sensors", "noise", "episode", "plant", "beam"):
        assert f"flexarm_env.{module}" not in imported, module


@pytest.mark.parametrize("preset", TIERS)
def test_the_engines_read_api_agrees_with_its_steps(preset):
    from flexarm_env.task import observation_bounds
    from flexarm_env.vector_env import FlexArmVectorEnv

    envs = FlexArmVectorEnv(3, "pick_and_place", preset=preset, strain_limit=1e3)
    with pytest.raises(RuntimeError, match="reset"):
        envs.current_info()
    obs, info = envs.reset(seed=2)
    low, high = observation_bounds(envs.sensors)
    rng = np.random.default_rng(0)
    for k in range(300):
        assert np.array_equal(envs.measurements.astype(np.float32), obs)
        np.testing.assert_array_equal(envs.measurements[:, 0], np.clip(envs.encoder_reading, low[0], high[0]))
        fresh = obs[:, 6] == 1.0
        raw = np.clip(envs.gauge_reading, low[2], high[2])
        np.testing.assert_array_equal(envs.measurements[fresh, 2], raw[fresh])
        assert np.isnan(envs.gauge_reading[~fresh]).all()  # a dropout: the raw channel is NaN
        np.testing.assert_array_equal(envs.reference[:2].T, envs.measurements[:, 3:5])
        current = envs.current_info()
        for key in ("time", "payload", "theta_t", "theta_t_dot", "theta_m_true", "torque_true", "motor_torque"):
            np.testing.assert_array_equal(current[key], info[key], err_msg=f"{key} at step {k}")
        np.testing.assert_allclose(envs.sample_index * envs.sensors.dt, info["time"], rtol=0, atol=1e-12)
        obs, _, _, _, info = envs.step(rng.uniform(-0.05, 0.05, size=(3, 1)))
