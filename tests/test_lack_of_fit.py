"""The lack-of-fit test (estimators.lack_of_fit): a wrong model is rejected, a right one is not."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _estimator_cases import NOISE_FREE, exact

import estimators
from benchmarks.estimator_scores import MODEL_LIMIT, confident_and_wrong, gauge_recording
from estimators import FitCheck
from estimators.differentiation import StateVariableFilter
from estimators.lack_of_fit import white_noise_covariance

NAMES = ("algebraic", "rls", "ekf")
WRONG = ("wrong_model", "stiffness_30pct", "length_20pct")


def test_the_white_noise_covariance_is_the_filters_own():
    # The steady covariance of the filter's states under white input, from the discrete Lyapunov
    # equation, against the filter run on 200 000 samples of white noise.
    svf = StateVariableFilter(2 * math.pi * 2.0, 1)
    h = 1e-3
    p = white_noise_covariance(svf, h)
    rng = np.random.default_rng(0)
    u = rng.standard_normal(200_000)
    svf.reset(np.zeros(1))
    states = np.empty((u.size, 3))
    for k in range(1, u.size):
        states[k] = svf.step(h, u[k - 1 : k], u[k : k + 1])[:, 0]
    sample = np.cov(states[1000:].T)
    # 200 000 samples correlated over about 0.3 s (300 samples): a relative error of about 4 %
    np.testing.assert_allclose(np.diag(sample), np.diag(p), rtol=0.12)
    assert p[0, 0] > 0 and np.all(np.linalg.eigvalsh(p) > 0)


@pytest.mark.parametrize("case", WRONG)
def test_a_wrong_model_is_never_confident_and_wrong_for_long(case):
    # Issue 21's cases: an exp2 of another rig, the estimators built on Table 1's link. Without the
    # check, at least one estimator is valid and wrong for longer than the limit; with it, none is.
    rec = gauge_recording(case)
    longest = {}
    for name in NAMES:
        for check in (None, FitCheck()):
            s = estimators.run(estimators.make(name, fit_check=check), rec.t, rec.theta_m, rec.torque)
            longest[(name, check is not None)] = confident_and_wrong(s, rec.payload)
    assert max(longest[(n, False)] for n in NAMES) > MODEL_LIMIT
    for name in NAMES:
        assert longest[(name, True)] <= MODEL_LIMIT, (name, longest[(name, True)])


@pytest.mark.parametrize("scenario", ["exp1", "exp2"])
@pytest.mark.parametrize("payload", ["m1", "m3"])
def test_the_exact_model_on_exact_data_is_never_rejected(scenario, payload):
    rec = exact(scenario, payload)
    for name in NAMES:
        plain = estimators.run(estimators.make(name, **NOISE_FREE), rec.t, rec.theta_m, rec.torque)
        checked = estimators.run(
            estimators.make(name, fit_check=FitCheck(), **NOISE_FREE), rec.t, rec.theta_m, rec.torque
        )
        np.testing.assert_array_equal(checked.valid, plain.valid, err_msg=name)


def test_a_hammer_hit_is_rejected_until_its_residual_has_passed_the_filter():
    # The hit is a force the model does not have: an impulse in the residual. Through
    # ω³/(s + ω)³ (ω = 2π · 2 Hz) it peaks at 2/ω = 0.16 s and falls below the budget after about
    # 0.6 s; the power's exponential memory (0.1 s) then decays at 10/s. The fit is rejected from
    # the hit for 0.6 to 1.5 s, and valid again after.
    rec = exact("exp3", "m2")
    hit = rec.scenario.hits[0].time
    s = estimators.run(estimators.make("algebraic", fit_check=FitCheck(), **NOISE_FREE), rec.t, rec.theta_m, rec.torque)
    plain = estimators.run(estimators.make("algebraic", **NOISE_FREE), rec.t, rec.theta_m, rec.torque)
    lost = plain.valid & ~s.valid
    assert not lost[rec.t < hit].any()
    span = rec.t[np.flatnonzero(lost)[-1]] - hit
    assert 0.6 <= span <= 1.5
    assert s.valid[rec.t > hit + 1.5].all()


def test_the_offline_path_applies_the_check_as_the_online_loop_does():
    rec = gauge_recording("length_20pct")
    est = estimators.make("algebraic", fit_check=FitCheck())
    offline = estimators.run(est, rec.t, rec.theta_m, rec.torque)
    online = estimators.run(est, rec.t, rec.theta_m, rec.torque, vectorized=False)
    assert not offline.valid.all() and offline.valid.any()
    np.testing.assert_array_equal(offline.valid, online.valid)
    np.testing.assert_allclose(offline.mass, online.mass, rtol=1e-9)


@pytest.mark.parametrize(
    "kwargs, named",
    [({"bandwidth": 0.0}, "bandwidth"), ({"memory": math.nan}, "memory"), ({"accept": 10.0}, "accept")],
)
def test_bad_settings_name_the_value(kwargs, named):
    with pytest.raises(ValueError, match=named):
        FitCheck(**kwargs)
    with pytest.raises(ValueError, match="fit_check"):
        estimators.make("ekf", fit_check="on")
