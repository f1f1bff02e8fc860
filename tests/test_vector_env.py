"""FlexArmVectorEnv against N single FlexArm-v1 envs, Gymnasium's vector-env conventions and bad input."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode
from test_compiled import Agreement

import flexarm_env  # noqa: F401  (registers FlexArm-v1)
from flexarm_env import compiled
from flexarm_env.scenarios import HammerHit, Scenario
from flexarm_env.trajectories import Trajectory
from flexarm_env.vector_env import FlexArmVectorEnv

# Every test runs with the numpy backend (the reference) and, where it is built, the compiled one.
BACKENDS = ["numpy"] + (["compiled"] if compiled.available() else [])


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> str:
    return str(request.param)


# A short pick-and-place (0.65 s): grasps with per-env random masses, releases, truncation, autoreset.
# Its 0.1 s moves bend the beam far past the rig's strain limit, so the limit is raised here.
SHORT_PNP: dict[str, Any] = {
    "scenario": "pick_and_place",
    "strain_limit": 1e3,
    "scenario_kwargs": {"move_time": 0.1, "dwell": 0.05},
}
# A 0.3 s custom scenario: motor held horizontal, a hammer hit at 10 ms.
SHORT_HIT = Scenario("short_hit", 0.3, Trajectory(0.0), 1.69, hits=(HammerHit(0.01, 0.2),))


def make_pair(num_envs: int, backend: str, **kwargs: Any) -> tuple[gym.vector.VectorEnv, gym.vector.VectorEnv]:
    """The native vector env and Gymnasium's SyncVectorEnv of single FlexArm-v1 envs, same arguments.

    The single envs run the numpy backend, the reference: a native compiled env is held to it
    across backends, a native numpy env across batch sizes (one arm against N).
    """
    native = gym.make_vec(
        "FlexArm-v1", num_envs=num_envs, vectorization_mode="vector_entry_point", backend=backend, **kwargs
    )
    sync = gym.make_vec("FlexArm-v1", num_envs=num_envs, vectorization_mode="sync", backend="numpy", **kwargs)
    return native, sync


def assert_infos_match(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        x, y = np.asarray(a[key]), np.asarray(b[key])
        if x.dtype.kind in "bO" or key in ("payload", "time"):
            assert np.array_equal(x, y), key
        else:
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12 * float(np.max(np.abs(y))), err_msg=key)


@pytest.mark.parametrize("preset", ["paper", "rig", "hard"])
@pytest.mark.parametrize(
    ("kwargs", "steps", "scale"),
    [
        (SHORT_PNP, 800, 0.02),
        ({**SHORT_PNP, "motor": "ideal", "frame_skip": 3}, 400, 0.02),
        # large commands at the first version's scaling (no rate limit): strain-limit terminations
        ({"scenario": "exp3", "offset_limit": 0.1, "offset_rate": float("inf")}, 600, 0.5),
        ({"scenario": SHORT_HIT, "control_mode": "torque"}, 700, 0.3),
        ({**SHORT_PNP, "noise": False, "substeps": 2}, 700, 0.02),
    ],
    ids=["pick_and_place", "ideal_frame_skip", "strain_terminations", "torque_hammer", "noiseless"],
)
def test_matches_single_envs_step_for_step(
    kwargs: dict[str, Any], steps: int, scale: float, preset: str, backend: str
) -> None:
    # Every tier, both backends against single numpy envs: test_compiled.Agreement's tolerances (observations,
    # flags, events, time and payload bit for bit, every other quantity to 1e-12 of its largest magnitude).
    native, sync = make_pair(3, backend, preset=preset, **kwargs)
    assert native.unwrapped.backend == backend
    obs_n, info_n = native.reset(seed=11)
    obs_s, info_s = sync.reset(seed=11)
    assert np.array_equal(obs_n, obs_s, equal_nan=True)
    assert_infos_match(info_n, info_s)
    agreement = Agreement()
    rng = np.random.default_rng(0)
    ends = 0
    for k in range(steps):
        actions = (rng.uniform(-1, 1, size=(3, 1)) * (scale if k % 100 < 50 else 0.0)).astype(np.float32)
        outcome = native.step(actions)
        agreement.add_step(sync.step(actions), outcome)
        ends += int(outcome[2].sum() + outcome[3].sum())
    agreement.check()
    assert ends > 0  # the comparison went through at least one autoreset


def test_registration_spaces_and_metadata() -> None:
    envs = gym.make_vec("FlexArm-v1", num_envs=4, vectorization_mode="vector_entry_point")
    assert isinstance(envs.unwrapped, FlexArmVectorEnv)
    assert envs.unwrapped.backend == ("compiled" if compiled.available() else "numpy")  # backend="auto"
    assert envs.spec is not None and envs.spec.id == "FlexArm-v1"
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    single = gym.make("FlexArm-v1")
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    assert envs.observation_space.shape == (4, 7) and envs.observation_space.dtype == np.float32
    assert envs.action_space.shape == (4, 1) and envs.action_space.dtype == np.float32


def test_batch_shapes_dtypes_and_bounds(backend: str) -> None:
    envs = FlexArmVectorEnv(5, backend=backend, **SHORT_PNP)
    obs, info = envs.reset(seed=0)
    assert obs.dtype == np.float32 and envs.observation_space.contains(obs)
    assert all(np.asarray(info[f"_{k}"]).shape == (5,) for k in ("time", "payload", "theta_t"))
    envs.action_space.seed(0)
    for _ in range(60):
        obs, rewards, terminated, truncated, info = envs.step(envs.action_space.sample())
        assert envs.observation_space.contains(obs)
        assert rewards.shape == (5,) and rewards.dtype == np.float64
        assert terminated.shape == truncated.shape == (5,) and terminated.dtype == truncated.dtype == np.bool_
        assert info["payload"].shape == (5,) and info["event"].dtype == object
    np.testing.assert_array_equal(envs.state[:, 2], info["theta_t"])


def test_seeding_determinism(backend: str) -> None:
    def rollout(seed: int) -> list[Any]:
        envs = FlexArmVectorEnv(3, backend=backend, **SHORT_PNP)
        out: list[Any] = [envs.reset(seed=seed)]
        for _ in range(700):  # past one truncation: autoreset draws continue each sub-env's generator
            out.append(envs.step(np.zeros((3, 1), np.float32)))
        return out

    first, again, other = rollout(5), rollout(5), rollout(6)
    assert data_equivalence(first, again, exact=True)
    assert not np.array_equal(first[1][0], other[1][0])
    # sub-envs differ from one another (seeds 5, 6, 7), and sub-env i of seed 5 is sub-env i-1 of seed 6
    assert not np.array_equal(first[1][0][0], first[1][0][1])
    assert np.array_equal(first[1][0][1], other[1][0][0])


def test_per_env_payload_schedules_equal_single_env_draws(backend: str) -> None:
    envs = FlexArmVectorEnv(4, backend=backend, **SHORT_PNP)
    envs.reset(seed=3)
    grasped = [s.events[0].mass for s in envs.scenarios]  # type: ignore[union-attr]
    assert len(set(grasped)) == 4
    for i, scenario in enumerate(envs.scenarios):
        single = gym.make("FlexArm-v1", **SHORT_PNP)
        single.reset(seed=3 + i)
        assert single.unwrapped.scenario == scenario
    # the payload in info follows each sub-env's own schedule
    payloads = []
    for _ in range(100):  # the first grasp is at 25 ms, the first release at 175 ms
        *_, info = envs.step(np.zeros((4, 1), np.float32))
        payloads.append(info["payload"])
    assert np.array_equal(payloads[-1], grasped)


def test_autoreset_next_step(backend: str) -> None:
    envs = FlexArmVectorEnv(2, backend=backend, **SHORT_PNP)
    envs.reset(seed=0)
    before = [s.events[0].mass for s in envs.scenarios]  # type: ignore[union-attr]
    zero = np.zeros((2, 1), np.float32)
    steps = 0
    while steps < 1000:
        obs, rewards, terminated, truncated, info = envs.step(zero)
        steps += 1
        if truncated.any() or terminated.any():
            break
    assert truncated.all() and not terminated.any() and steps == 650
    assert np.allclose(info["time"], 0.65)
    obs, rewards, terminated, truncated, info = envs.step(zero)  # the autoreset step
    assert np.array_equal(rewards, [0.0, 0.0]) and not terminated.any() and not truncated.any()
    assert np.array_equal(info["time"], [0.0, 0.0]) and not info["payload_changed"].any()
    # a new episode, with new masses drawn from the continuing generators, as a single env's reset() draws them
    after = [s.events[0].mass for s in envs.scenarios]  # type: ignore[union-attr]
    assert after[0] != before[0] and after[1] != before[1]
    single = gym.make("FlexArm-v1", **SHORT_PNP)
    single.reset(seed=1)
    for _ in range(650):
        single.step(zero[0])
    single_obs, _ = single.reset()
    assert single.unwrapped.scenario == envs.scenarios[1] and np.array_equal(single_obs, obs[1])


def test_reset_mask_and_options(backend: str) -> None:
    envs = FlexArmVectorEnv(3, backend=backend, scenario="exp1")
    obs0, _ = envs.reset(seed=0, options={"payload": "m3"})
    assert np.all(envs.state[:, 0] == envs.state[0, 0])
    for _ in range(20):
        obs, *_ = envs.step(np.zeros((3, 1), np.float32))
    mask = np.array([False, True, False])
    obs_m, info = envs.reset(options={"reset_mask": mask, "scenario": "exp3"})
    assert np.array_equal(obs_m[[0, 2]], obs[[0, 2]])
    assert np.array_equal(info["_time"], mask) and info["time"][1] == 0.0
    assert envs.scenarios[1].name == "exp3" and envs.scenarios[0].name == "exp1"  # type: ignore[union-attr]
    assert info["payload"][1] == envs.scenarios[1].payload  # type: ignore[union-attr]


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: FlexArmVectorEnv(0), "num_envs"),
        (lambda: FlexArmVectorEnv(2.5), "num_envs"),  # type: ignore[arg-type]
        (lambda: FlexArmVectorEnv(2, motor="stepper"), "motor"),
        (lambda: FlexArmVectorEnv(2).reset(seed=[1, 2, 3]), "seed"),
        (lambda: FlexArmVectorEnv(2).reset(options={"speed": 1}), "speed"),
        (lambda: FlexArmVectorEnv(2).reset(options={"reset_mask": np.array([1, 0])}), "reset_mask"),
    ],
)
def test_bad_construction_and_reset(call: Any, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        call()


def test_bad_actions(backend: str) -> None:
    envs = FlexArmVectorEnv(2, backend=backend)
    with pytest.raises(RuntimeError, match="reset"):
        envs.step(np.zeros((2, 1)))
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        envs.step(np.zeros((3, 1)))
    with pytest.raises(ValueError, match="finite"):
        envs.step(np.array([[0.0], [np.nan]]))
    obs, *_ = envs.step(np.array([5.0, -5.0]))  # clipped like the single env
    assert envs.observation_space.contains(obs)


def test_pickled_mid_episode_continues_identically(backend: str) -> None:
    import pickle

    envs = FlexArmVectorEnv(3, backend=backend, **SHORT_PNP)
    envs.reset(seed=2)
    for _ in range(30):
        envs.step(np.full((3, 1), 0.01))
    copy = pickle.loads(pickle.dumps(envs))
    for _ in range(700):  # through events, the truncation and the autoreset
        a, b = envs.step(np.full((3, 1), 0.01)), copy.step(np.full((3, 1), 0.01))
        assert data_equivalence(a, b, exact=True)
