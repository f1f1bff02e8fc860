"""The optional compiled kernel (``FlexArmVectorEnv(backend="compiled")``) against the numpy reference.

tests/test_vector_env.py runs every vector-env test with both backends, among them the comparison
with N single FlexArm-v1 envs (Gymnasium's SyncVectorEnv) step for step: the same float32
observations, episode ends and events, rewards and infos to 1e-9. Here: the compiled backend
against the numpy one over many episodes, its handling of a diverged arm and of bad actions, its
tanh, and how it refuses to run when it cannot.

``make test`` sets ``FLEXARM_REQUIRE_COMPILED=1``: there a kernel that failed to build is a failure,
not a skip.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pytest

import flexarm_env  # noqa: F401  (registers FlexArm-v1)
from flexarm_env import compiled
from flexarm_env.env import observation_bounds
from flexarm_env.noise import NoiseStreams
from flexarm_env.vector_env import FlexArmVectorEnv

REQUIRED = os.environ.get("FLEXARM_REQUIRE_COMPILED") == "1"
needs_kernel = pytest.mark.skipif(
    not compiled.available() and not REQUIRED, reason=f"compiled kernel not built: {compiled.unavailable_reason()}"
)


def test_kernel_is_built_where_required() -> None:
    if not REQUIRED:
        pytest.skip("FLEXARM_REQUIRE_COMPILED is not set")
    assert compiled.available(), compiled.unavailable_reason()


@needs_kernel
@pytest.mark.parametrize("motor", ["servo", "ideal"])
def test_compiled_follows_numpy_backend_over_many_episodes(motor: str) -> None:
    # 64 arms, 3.3 s of exp1 (3 s episodes): noise blocks, truncation and autoreset of every arm.
    envs = {b: FlexArmVectorEnv(64, motor=motor, backend=b) for b in ("numpy", "compiled")}
    for env in envs.values():
        env.reset(seed=3)
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(3300):
        actions = rng.uniform(-0.3, 0.3, size=(64, 1))
        (o_n, r_n, te_n, tr_n, _), (o_c, r_c, te_c, tr_c, _) = (env.step(actions) for env in envs.values())
        assert np.array_equal(o_n, o_c) and np.array_equal(te_n, te_c) and np.array_equal(tr_n, tr_c)
        np.testing.assert_allclose(r_c, r_n, rtol=1e-9, atol=1e-9)
        worst = max(worst, float(np.max(np.abs(envs["numpy"].state - envs["compiled"].state))))
    assert worst < 1e-12  # rad, rad/s: rounding only (measured 1.3e-15 to 2e-14)


@needs_kernel
def test_compiled_flags_a_non_finite_state_like_numpy() -> None:
    envs = {b: FlexArmVectorEnv(4, backend=b) for b in ("numpy", "compiled")}
    results = {}
    for backend, env in envs.items():
        env.reset(seed=0)
        env.step(np.zeros((4, 1)))
        x = list(env._x)  # a diverged arm: sub-env 2's tip rate becomes NaN
        x[3] = x[3].copy()
        x[3][2] = np.nan
        env._x, env._stale = tuple(x), True
        results[backend] = env.step(np.zeros((4, 1)))
    (o_n, r_n, te_n, _, i_n), (o_c, r_c, te_c, _, i_c) = results["numpy"], results["compiled"]
    assert np.array_equal(te_c, [False, False, True, False]) and np.array_equal(te_n, te_c)
    assert r_c[2] == r_n[2] == -1e3 and np.array_equal(o_n, o_c)
    assert i_c["failure"][2] == i_n["failure"][2] == "non-finite state"


@needs_kernel
def test_kernel_tanh_within_4_ulp_of_numpy() -> None:
    kernel = compiled.Kernel(1, "servo", 1, *_params())
    z = np.concatenate(
        [
            np.linspace(-40.0, 40.0, 200_001),
            np.geomspace(1e-300, 1.0, 4001),
            -np.geomspace(1e-300, 1.0, 4001),
            [0.0, -0.0, np.inf, -np.inf, 5e-324],
        ]
    )
    got, want = kernel.tanh(z), np.tanh(z)
    ulp = np.abs(got - want) / np.spacing(np.abs(want))
    assert np.max(ulp) <= 4.0  # measured 3 ulp
    assert np.array_equal(np.signbit(got[z == 0.0]), np.signbit(z[z == 0.0]))
    assert np.isnan(kernel.tanh(np.array([np.nan]))[0])


def _params() -> tuple[Any, ...]:
    env = FlexArmVectorEnv(1)
    low, high = observation_bounds(env.sensors)  # the bounds the env clips its observation to
    return (
        env.link,
        env.motor_params,
        env.sensors,
        env.offset_limit,
        env.offset_rate,
        env.strain_limit,
        env.reward_weights,
        low,
        high,
    )


@needs_kernel
def test_compiled_refuses_bad_actions_unchanged() -> None:
    envs = {b: FlexArmVectorEnv(2, backend=b) for b in ("numpy", "compiled")}
    for env in envs.values():
        env.reset(seed=0)
        env.step(np.full((2, 1), 0.2))
    before = envs["compiled"].state.copy()
    with pytest.raises(ValueError, match="finite"):
        envs["compiled"].step(np.array([[0.0], [np.inf]]))
    with pytest.raises(ValueError, match="shape"):
        envs["compiled"].step(np.zeros(3))
    assert np.array_equal(envs["compiled"].state, before)
    # and the next step is the numpy backend's next step
    (o_n, *_), (o_c, *_) = (env.step(np.array([5.0, -5.0])) for env in envs.values())  # clipped to ±1
    assert np.array_equal(o_n, o_c)
    np.testing.assert_allclose(envs["compiled"].state, envs["numpy"].state, rtol=0, atol=1e-15)


def test_bad_backend_arguments() -> None:
    with pytest.raises(ValueError, match="backend"):
        FlexArmVectorEnv(2, backend="numba")
    with pytest.raises(ValueError, match="mode"):
        compiled.Kernel(2, "stepper", 1, *_params())


def test_library_of_another_version_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    if compiled._library_path() is None:
        pytest.skip("compiled kernel not built")
    monkeypatch.setattr(compiled, "_LIBRARY", None)
    monkeypatch.setattr(compiled, "_ERROR", None)
    monkeypatch.setattr(compiled, "KERNEL_VERSION", compiled.KERNEL_VERSION + 1)
    assert not compiled.available()
    assert "another version" in str(compiled.unavailable_reason())
    with pytest.raises(RuntimeError, match="not available"):
        FlexArmVectorEnv(2, backend="compiled")


@needs_kernel
def test_bind_checks_every_array_before_changing_anything() -> None:
    kernel = compiled.Kernel(3, "servo", 1, *_params())
    good = {name: np.zeros(3) for name in (*compiled.ARM_FLOATS, "gamma")}
    good.update(
        x=np.zeros((4, 3)),
        ref=np.zeros((3, 10)),
        base=np.zeros(3, np.int64),
        step=np.zeros(3, np.int64),
        cursor=np.zeros(3, np.int64),
    )
    kernel.bind(good, None, np.zeros(3, np.int64))
    scalars = [name for name, _ in compiled._Batch._fields_ if name not in ("obs_low", "obs_high")]
    before = [getattr(kernel._batch, name) for name in scalars]
    bad_arrays = [("rate", np.zeros(4)), ("step", np.zeros(3)), ("ref", np.zeros((2, 10))), ("x", np.zeros((3, 3)))]
    for name, bad in bad_arrays:
        with pytest.raises(ValueError, match=name):
            kernel.bind({**good, name: bad}, None, np.zeros(3, np.int64))
        assert [getattr(kernel._batch, name) for name in scalars] == before


def test_streams_that_draw_nothing_never_advance() -> None:
    # A noise-free env still asks for draws at every reset; the cursors must stay 0 there, the only
    # index the compiled kernel's one-value stand-in block has.
    streams = NoiseStreams(3, ())
    rngs = [np.random.default_rng(i) for i in range(3)]
    assert streams.take(rngs).shape == (0, 3)
    assert streams.take(rngs, np.array([True, False, True])).shape == (0, 3)
    assert streams.take(rngs, np.array([2])).shape == (0, 1)
    assert streams.cursor.tolist() == [0, 0, 0]


@needs_kernel
def test_a_noise_free_kernel_reads_only_its_own_zero_block() -> None:
    # Whatever cursor the caller binds, a kernel without noise reads its one 0.0 at index 0: a
    # cursor of 2**40 would be an address far outside any allocation (a crash, or garbage read as NaN).
    envs = {b: FlexArmVectorEnv(3, backend=b, noise=False) for b in ("numpy", "compiled")}
    for env in envs.values():
        env.reset(seed=0)
    envs["compiled"].noise_streams.cursor[:] = 2**40
    envs["compiled"]._stale = True  # rebind with that cursor
    for _ in range(5):
        obs = {b: env.step(np.full((3, 1), 0.1))[0] for b, env in envs.items()}
        assert np.array_equal(obs["compiled"], obs["numpy"])
