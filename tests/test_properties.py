"""Property-based tests (hypothesis) over what users send: env arguments, actions, estimator inputs.

Whatever comes in, the package answers with a result or a ValueError naming the value; nothing
non-finite comes out silently, and a refused input leaves the state as it was.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import estimators
from flexarm_env.env import FlexArmEnv
from flexarm_env.vector_env import FlexArmVectorEnv

ANYTHING = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 1000),  # frame_skip × substeps up to 10⁶: refused above MAX_INTEGRATION_STEPS
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=6),
    st.just("m2"),
    st.just("exp3"),
    st.lists(st.floats(-2, 2), max_size=3),
)
FIELDS = (
    "scenario",
    "payload",
    "motor",
    "control_mode",
    "noise",
    "frame_skip",
    "offset_limit",
    "offset_rate",
    "strain_limit",
    "substeps",
    "preset",
)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(st.sampled_from(FIELDS), ANYTHING, max_size=3))
def test_env_arguments_give_an_env_or_a_value_error(kwargs: dict[str, Any]) -> None:
    try:
        env = FlexArmEnv(**kwargs)
    except ValueError:
        return
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, reward, *_ = env.step(np.zeros(1, np.float32))
    assert np.isfinite(reward) and np.all(np.isfinite(obs[[0, 1, 3, 4, 5]]))


ACTIONS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**9), 10**9),
    st.text(max_size=4),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=3),
    st.booleans(),
    st.none(),
)


@pytest.fixture(scope="module")
def envs() -> tuple[FlexArmEnv, FlexArmVectorEnv]:
    single, vector = FlexArmEnv("pick_and_place"), FlexArmVectorEnv(2, scenario="pick_and_place")
    single.reset(seed=0)
    vector.reset(seed=0)
    return single, vector


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ACTIONS)
def test_actions_give_a_step_or_a_value_error_and_a_refused_one_changes_nothing(envs, action: Any) -> None:
    single, vector = envs
    before = single.state.copy(), single.measurements.copy()
    try:
        obs, reward, terminated, truncated, info = single.step(action)
    except ValueError:
        np.testing.assert_array_equal(single.state, before[0])
        np.testing.assert_array_equal(single.measurements, before[1])
    else:
        assert np.isfinite(reward) and single.observation_space.contains(obs)
        if terminated or truncated:
            single.reset()
    state = vector.state.copy()
    try:
        obs, rewards, terminated, truncated, _ = vector.step(np.full((2, 1), action, dtype=object))
    except (ValueError, TypeError) as err:
        assert isinstance(err, ValueError), err  # never a TypeError: a bad action is a value error
        np.testing.assert_array_equal(vector.state, state)
    else:
        assert np.all(np.isfinite(rewards)) and vector.observation_space.contains(obs)


SAMPLES = st.lists(
    st.tuples(
        st.one_of(st.floats(-1e3, 1e3), st.just(math.nan), st.just(math.inf)),  # θm (rad)
        st.floats(allow_nan=True, allow_infinity=True),  # Γ (N·m), anything
    ),
    min_size=1,
    max_size=300,
)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(["algebraic", "rls", "ekf"]), SAMPLES)
def test_estimators_never_emit_garbage_as_valid(name: str, samples: list[tuple[float, float]]) -> None:
    est = estimators.make(name)
    accepted = None
    for k, (theta, torque) in enumerate(samples):
        e = est.update(1e-3 * (k + 1), theta, torque)
        if e.valid:
            assert math.isfinite(e.mass) and e.mass > 0, e
        assert not (math.isinf(e.mass)), e  # finite, or NaN before the first valid estimate
        if not e.rejected:
            accepted = e.t
    if accepted is not None:
        with pytest.raises(ValueError, match="increase"):
            est.update(accepted, 0.0, 0.0)  # time standing still or going back is a logging error, refused


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.3, 5.0))
def test_a_recording_through_every_estimator_is_finite_or_flagged(seed: int, payload: float) -> None:
    from flexarm_env import record

    rec = record("exp3", payload=payload, seed=seed, duration=0.6, strain_limit=1e3)
    for name in estimators.available():
        out = estimators.run(estimators.make(name), rec.t, rec.theta_m, rec.torque)
        assert np.all(np.isfinite(out.mass[out.valid])) and np.all(out.mass[out.valid] > 0)
