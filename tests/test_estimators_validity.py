"""``valid`` means identified: decided from ``std / mass``, never garbage, never off while right."""

import math

import numpy as np
import pytest

import estimators
from flexarm_env import record
from flexarm_env.scenarios import Scenario

NAMES = estimators.available()


class Cosine:
    """``θref(t) = c + A cos(2π t / T)``: a 90° ↔ 45° sinusoid as a new user would write it."""

    def __init__(self, period: float = 4.0) -> None:
        self.c, self.a = math.radians(67.5), math.radians(22.5)
        self.w = 2 * math.pi / period

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        x = self.w * t
        return self.c + self.a * np.cos(x), -self.a * self.w * np.sin(x), -self.a * self.w**2 * np.cos(x)

    def end(self) -> float:
        return self.c


@pytest.mark.parametrize("noise", [False, True])
def test_valid_does_not_switch_off_where_gravity_and_inertia_cancel(noise):
    # On this sinusoid the weighted-RMS excitation test flagged the estimate invalid
    # from 0.70 s to 0.755 s, where gravity and inertia torques cancel, while it was 0.004 % off.
    # The information about m only grows there: once identified, the estimate stays valid.
    rec = record(Scenario("cosine", 8.0, Cosine(), 1.69), seed=0, noise=noise)
    s = estimators.run(estimators.make("algebraic"), rec.t, rec.theta_m, rec.torque)
    assert s.valid[rec.t >= 0.25].all()
    stretch = (rec.t >= 0.70) & (rec.t <= 0.76)
    err = np.abs(s.mass[stretch] - 1.69)
    if noise:
        # With noise the error is the noise's, so it is judged against the estimator's own claim:
        # within three of its standard errors (the realisation changes with the noise stream).
        assert (err <= 3 * s.std[stretch]).all()
        assert s.std[stretch].max() < 0.01 * 1.69
    else:
        assert err.max() < 1e-4 * 1.69


@pytest.mark.parametrize("name", NAMES)
def test_no_estimate_is_valid_without_excitation(name):
    # At rest pointing straight up for 3 s: Γ ≈ 0 and cos θ ≈ 0, nothing identifies m.
    rec = record(Scenario("up", 3.0, Cosine(period=1e9), 1.69), seed=0)
    assert np.ptp(rec.theta_m) < 1e-3
    s = estimators.run(estimators.make(name), rec.t, rec.theta_m, rec.torque)
    assert not s.valid.any()
    assert np.isnan(s.mass).all()


@pytest.mark.parametrize("name", NAMES)
def test_valid_is_std_over_mass_below_a_configurable_bound(name):
    rec = record("exp2", payload="m2", seed=0)
    loose = estimators.run(estimators.make(name), rec.t, rec.theta_m, rec.torque)
    tight = estimators.run(
        estimators.make(name, tuning=estimators.classes()[name].tuning_type(max_relative_std=0.002)),
        rec.t,
        rec.theta_m,
        rec.torque,
    )
    for s, bound in ((loose, 0.02), (tight, 0.002)):
        assert (s.std[s.valid] <= bound * s.mass[s.valid]).all()
    assert tight.valid.sum() < loose.valid.sum()
    assert tight.valid.any()
    with pytest.raises(ValueError, match="max_relative_std"):
        estimators.classes()[name].tuning_type(max_relative_std=0.0)


@pytest.mark.parametrize("name", NAMES)
def test_invalid_samples_hold_the_last_valid_estimate(name):
    # after each grasp or release (events given, no detector), until the new payload is identified
    rec = record("pick_and_place", seed=0)
    events = np.r_[False, np.diff(rec.gripper) != 0]
    s = estimators.run(estimators.make(name, detector=None), rec.t, rec.theta_m, rec.torque, events)
    k = np.arange(s.t.size)
    prev = np.maximum.accumulate(np.where(s.valid, k, -1))
    held = ~s.valid & (prev >= 0)
    assert held.any()
    np.testing.assert_array_equal(s.mass[held], s.mass[prev[held]])
