"""The SB3 VecEnv over the native vector env: the batched policy observation and SB3's semantics.

References: the scalar :class:`PolicyObservation` per arm, and SB3's own ``DummyVecEnv`` over
single FlexArm-v1 envs wrapped by :func:`controllers.rl.wrap_env`, with the same seeds and actions.
"""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.env_checker import check_env  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan, VecMonitor  # noqa: E402

import flexarm_env  # noqa: E402, F401
from controllers.rl import BatchedPolicyObservation, PolicyObservation, feature_size, wrap_env  # noqa: E402
from controllers.rl_vec_env import FlexArmVecEnv  # noqa: E402
from flexarm_env import compiled  # noqa: E402

N = 4
STEPS = 320
#: pick_and_place at 100 Hz, cut to 1.2 s (past the first grasp at 0.75 s), 0.05 rad of offset.
# Large unlimited offsets (the first version's kind of scaling), so that episodes end at the strain limit often.
ENV = {
    "scenario": "pick_and_place",
    "frame_skip": 10,
    "offset_limit": 0.05,
    "offset_rate": float("inf"),
    "max_episode_steps": 120,
}
BACKENDS = ["numpy"] + (["compiled"] if compiled.available() else [])
VARIANTS = [("hidden", None), ("oracle", None), ("estimated", "algebraic")]


def _actions(k: int, rng: np.random.Generator) -> np.ndarray:
    """Arms 0–1: full-scale random actions (they break the beam within a few steps); arms 2–3: gentle."""
    a = np.empty((N, 1), dtype=np.float32)
    a[:2, 0] = rng.uniform(-1.0, 1.0, 2)
    a[2:, 0] = 0.05 * np.sin(0.3 * k + np.arange(2))
    return a


PENALTY = 50.0


def _dummy(obs: str, estimator: str | None) -> DummyVecEnv:
    def make() -> gym.Env:
        return wrap_env(gym.make("FlexArm-v1", **ENV), obs, estimator, PENALTY)

    return DummyVecEnv([make for _ in range(N)])


def _assert_info_equal(got: dict, want: dict) -> None:
    assert set(got) == set(want)
    for key, value in want.items():
        if key == "terminal_observation":
            np.testing.assert_array_equal(got[key], value)
        elif isinstance(value, float):
            assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
        else:
            assert got[key] == value, key


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(("obs", "estimator"), VARIANTS)
def test_equals_dummy_vec_env_over_single_envs_through_resets(backend: str, obs: str, estimator: str | None) -> None:
    ours = FlexArmVecEnv(N, obs, estimator, PENALTY, backend=backend, **ENV)
    ref = _dummy(obs, estimator)
    assert ours.observation_space == ref.observation_space and ours.action_space == ref.action_space
    for venv in (ours, ref):
        venv.seed(21)
    np.testing.assert_array_equal(ours.reset(), ref.reset())
    for a, b in zip(ours.reset_infos, ref.reset_infos):
        _assert_info_equal(a, b)
    rng = np.random.default_rng(0)
    ended = {"terminated": 0, "truncated": 0, "gripper": 0}
    for k in range(STEPS):
        actions = _actions(k, rng)
        o1, r1, d1, i1 = ours.step(actions)
        o2, r2, d2, i2 = ref.step(actions)
        np.testing.assert_array_equal(o1, o2, err_msg=f"step {k}")
        np.testing.assert_allclose(r1, r2, rtol=1e-6, err_msg=f"step {k}")
        assert r1.dtype == r2.dtype == np.float32
        np.testing.assert_array_equal(d1, d2, err_msg=f"step {k}")
        for a, b in zip(i1, i2):
            _assert_info_equal(a, b)
        for i in np.flatnonzero(d1):
            np.testing.assert_array_equal(ours.reset_infos[i]["payload"], ref.reset_infos[i]["payload"])
            ended["truncated" if i1[i]["TimeLimit.truncated"] else "terminated"] += 1
        ended["gripper"] += int(np.sum(o1[:, 5] == 1.0))
    # the run went through every kind of episode end and through grasps
    assert ended["terminated"] >= 10 and ended["truncated"] >= 2 and ended["gripper"] > 0, ended
    ours.close()
    ref.close()


@pytest.mark.parametrize(("obs", "estimator"), VARIANTS)
def test_batched_observation_equals_the_scalar_builder_per_arm(obs: str, estimator: str | None) -> None:
    """Arms that start episodes at different steps and grasp/release at different times, step by step."""
    venv = gym.make_vec("FlexArm-v1", num_envs=N, vectorization_mode="vector_entry_point", **ENV)
    dt = venv.unwrapped.dt
    batched = BatchedPolicyObservation(obs, dt, N, estimator)
    scalars = [PolicyObservation(obs, dt, estimator) for _ in range(N)]
    raw, info = venv.reset(seed=3)
    start = np.ones(N, dtype=bool)
    rng = np.random.default_rng(1)
    starts = changes = 0
    previous_gripper = raw[:, 5].copy()
    for k in range(STEPS):
        got = batched(raw, info["payload"], start)
        want = np.stack([s(raw[i], info["payload"][i], bool(start[i])) for i, s in enumerate(scalars)])
        np.testing.assert_array_equal(got, want, err_msg=f"step {k}")
        assert got.shape == (N, feature_size(obs)) and got.dtype == np.float32
        starts += int(start[1:].sum())
        changes += int(np.sum((raw[:, 5] != previous_gripper) & ~start))
        previous_gripper = raw[:, 5].copy()
        raw, _, terminated, truncated, info = venv.step(_actions(k, rng))
        start = terminated | truncated  # next-step autoreset: the step after an end starts an episode
    assert starts >= 10 and changes >= 2, (starts, changes)


def test_masked_call_touches_only_the_masked_arms() -> None:
    b = BatchedPolicyObservation("hidden", 0.01, 3)
    obs = np.zeros((3, 7))
    obs[:, 6] = 1.0  # fresh torque readings
    b(obs)
    obs[:, 2] = 2.4982  # deflection 1 mrad on every arm
    out = b(obs, mask=np.array([False, True, False]))
    np.testing.assert_array_equal(out[[0, 2]], 0.0)
    assert out[1, 2] == pytest.approx(0.1) and out[1, 6] == pytest.approx(1e-3 / 0.01 / 0.1)
    later = b(obs)  # the other two arms see the deflection change only now; arm 1 none
    assert later[0, 6] == later[2, 6] == pytest.approx(1.0) and later[1, 6] == 0.0


def test_features_by_hand() -> None:
    """Rows 0–6 against the module doc's formulas, from one observation and the one before."""
    b = PolicyObservation("hidden", 0.01)
    c = b.link.stiffness
    b(np.array([1.0, 0.0, 5.0, 1.0, 0.0, 0.0, 1.0]), start=True)
    o = b(np.array([1.003, -0.4, 7.5, 1.001, -0.5, 1.0, 1.0]))
    want = [(1.003 - 1.001) / 0.01, -0.4, 7.5 / c / 0.01, 1.001, -0.5, 1.0, (7.5 - 5.0) / c / 0.01 / 0.1]
    np.testing.assert_allclose(o, np.array(want, dtype=np.float32), rtol=1e-6)


def test_termination_penalty_only_at_terminations() -> None:
    runs = []
    for penalty in (0.0, 25.0):
        venv = FlexArmVecEnv(N, "hidden", None, penalty, **ENV)
        venv.seed(4)
        venv.reset()
        rng = np.random.default_rng(3)
        runs.append([venv.step(_actions(k, rng)) for k in range(200)])
    ends = {"terminated": 0, "truncated": 0}
    for (_, r0, d0, infos), (_, r1, _, _) in zip(*runs):
        for i in range(N):
            truncated = infos[i]["TimeLimit.truncated"]
            terminated = d0[i] and not truncated
            ends["terminated"] += terminated
            ends["truncated"] += truncated
            assert r1[i] == pytest.approx(r0[i] - (25.0 if terminated else 0.0), abs=1e-4)
    assert ends["terminated"] > 0 and ends["truncated"] > 0
    with pytest.raises(ValueError, match="termination_penalty"):
        FlexArmVecEnv(2, "hidden", None, -1.0)


def test_seeds_and_options_act_once_as_in_sb3() -> None:
    ours = FlexArmVecEnv(2, "oracle", scenario="exp1", frame_skip=10, offset_limit=0.05)

    def make() -> gym.Env:
        return wrap_env(gym.make("FlexArm-v1", scenario="exp1", frame_skip=10, offset_limit=0.05), "oracle")

    ref = DummyVecEnv([make, make])
    for venv in (ours, ref):
        venv.seed(5)
        venv.set_options({"payload": 2.5})
    np.testing.assert_array_equal(ours.reset(), ref.reset())
    assert [i["payload"] for i in ours.reset_infos] == [2.5, 2.5]
    np.testing.assert_array_equal(ours.reset(), ref.reset())  # no seed, no options: generators go on
    assert ours.reset_infos[0]["payload"] == ref.reset_infos[0]["payload"] != 2.5
    ours.set_options([{"payload": 2.5}, {}])
    with pytest.raises(ValueError, match="same reset options"):
        ours.reset()


def test_sb3_checkers_stay_clean() -> None:
    for obs, estimator in VARIANTS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "wrapped env" notices
            check_env(wrap_env(gym.make("FlexArm-v1", **ENV), obs, estimator))
        venv = VecCheckNan(VecMonitor(FlexArmVecEnv(N, obs, estimator, **ENV)), raise_exception=True)
        venv.seed(0)
        venv.reset()
        rng = np.random.default_rng(2)
        episodes = 0
        for k in range(150):
            _, rewards, dones, infos = venv.step(_actions(k, rng))
            assert np.all(np.isfinite(rewards))
            episodes += sum("episode" in info for info in infos)
        assert episodes >= 5  # VecMonitor sees the episodes end
        with pytest.raises(ValueError, match="actions must be finite"):
            venv.venv.step(np.full((N, 1), math.nan, dtype=np.float32))


def test_bad_arguments_are_named() -> None:
    with pytest.raises(ValueError, match="'visible'"):
        FlexArmVecEnv(2, "visible")
    with pytest.raises(ValueError, match="estimator"):
        FlexArmVecEnv(2, "estimated")
    with pytest.raises(ValueError, match="num_envs"):
        BatchedPolicyObservation("hidden", 0.01, 0)
    with pytest.raises(ValueError, match="shape"):
        BatchedPolicyObservation("hidden", 0.01, 2)(np.zeros((3, 6)))
    with pytest.raises(ValueError, match="info\\['payload'\\]"):
        BatchedPolicyObservation("oracle", 0.01, 2)(np.zeros((2, 7)), [1.0, math.nan])
    venv = FlexArmVecEnv(2, "hidden", scenario="exp1")
    with pytest.raises(ValueError, match="every sub-env"):
        venv.set_attr("offset_limit", 0.01, indices=[0])
    assert venv.get_attr("dt") == [venv.venvs[0].unwrapped.dt] * 2
    assert venv.env_is_wrapped(gym.Wrapper) == [False, False]


def test_a_mix_of_tiers_is_each_tier_side_by_side_through_resets() -> None:
    """``preset="rig,hard"`` splits the sub-envs between the tiers: equal to one FlexArmVecEnv per tier.

    Sub-env ``i`` is seeded ``s + i`` across the whole mix, so the hard block starts at ``s + N/2``.
    """
    kwargs = {**ENV, "max_episode_steps": 60}
    mix = FlexArmVecEnv(N, "estimated", "algebraic", PENALTY, preset="rig,hard", **kwargs)
    tiers = [FlexArmVecEnv(N // 2, "estimated", "algebraic", PENALTY, preset=p, **kwargs) for p in ("rig", "hard")]
    assert mix.presets == ("rig", "rig", "hard", "hard")
    mix.seed(5)
    tiers[0].seed(5)
    tiers[1].seed(5 + N // 2)
    np.testing.assert_array_equal(mix.reset(), np.concatenate([t.reset() for t in tiers]))
    rng = np.random.default_rng(1)
    done_in = {"rig": 0, "hard": 0}
    for k in range(150):
        actions = _actions(k, rng)
        got = mix.step(actions)
        want = [t.step(actions[2 * j : 2 * j + 2]) for j, t in enumerate(tiers)]
        for part in range(3):
            np.testing.assert_array_equal(got[part], np.concatenate([w[part] for w in want]), err_msg=f"step {k}")
        for a, b in zip(got[3], want[0][3] + want[1][3]):
            _assert_info_equal(a, b)
        done_in["rig"] += int(got[2][:2].sum())
        done_in["hard"] += int(got[2][2:].sum())
    assert done_in["rig"] >= 2 and done_in["hard"] >= 2, done_in  # resets in either block, apart and together
    assert [c.preset for c in mix.get_attr("config")] == ["rig", "rig", "hard", "hard"]


def test_a_mix_of_tiers_is_refused_where_it_cannot_be_split() -> None:
    with pytest.raises(ValueError, match="multiple of the 2 tiers"):
        FlexArmVecEnv(3, "hidden", preset="rig,hard")
    with pytest.raises(ValueError, match="'bogus'"):
        FlexArmVecEnv(2, "hidden", preset="rig,bogus")
    with pytest.raises(ValueError, match="twice"):
        FlexArmVecEnv(2, "hidden", preset="rig,rig")
