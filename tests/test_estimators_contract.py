"""What every estimator of ``estimators.available()`` must do, and the baselines' accuracy."""

import ast
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from _estimator_cases import NOISE_FREE, STEP_MASSES, STEP_TIME, exact, noisy, recovery_time, step

import estimators
from estimators import Estimate, EstimateSeries
from estimators.ekf import EKFTuning
from flexarm_env.params import LinkParams

NAMES = estimators.available()


def test_registry_lists_the_three_estimators():
    assert NAMES == ["algebraic", "rls", "ekf"]
    with pytest.raises(ValueError, match="'kalman'"):
        estimators.make("kalman")
    with pytest.raises(ValueError, match="no_such_option"):
        estimators.make("rls", no_such_option=1.0)


def test_specs_name_each_estimator_and_each_one_that_takes_a_model():
    from flexarm_env import presets

    assert estimators.specs()[:3] == NAMES
    aware = [s for s in estimators.specs() if s.endswith("+model")]
    assert "algebraic+model" in aware
    rig = presets.get("rig")
    for spec in aware:
        assert getattr(estimators.from_spec(spec, rig), "model_aware", False), spec
    assert not estimators.from_spec("algebraic", rig).model_aware  # a name alone: the paper's
    for bad, match in [("algebraic+modle", "'algebraic\\+modle'"), ("kalman+model", "'kalman'")]:
        with pytest.raises(ValueError, match=match):
            estimators.from_spec(bad, rig)
    with pytest.raises(ValueError, match="needs the env's config"):
        estimators.from_spec("algebraic+model")


def test_the_spec_options_fit_and_sensors_in_either_order():
    from estimators.registry import Spec, parse_spec
    from flexarm_env import presets
    from flexarm_env.params import SensorParams

    rig = presets.get("rig")
    assert parse_spec("ekf") == Spec("ekf", model=False, fit=False)
    assert parse_spec("ekf+fit+model") == parse_spec("ekf+model+fit") == Spec("ekf", model=True, fit=True)
    assert str(parse_spec("rls+fit+model")) == "rls+model+fit"  # one canonical spelling
    for spec in ("algebraic+fit", "rls+model+fit"):
        est = estimators.from_spec(spec, rig)
        assert est.fit_check == estimators.FitCheck(), spec
        assert est.model_aware == spec.endswith("+model+fit"), spec
    assert estimators.from_spec("ekf", rig).fit_check is None  # off without the option
    custom = estimators.FitCheck(reject=16.0)
    assert estimators.from_spec("ekf+fit", rig, fit_check=custom).fit_check is custom
    massless = estimators.from_spec("algebraic+sensors+fit", rig)  # the paper's method, the rig's sensors
    assert not massless.model_aware and massless.sensors == rig.sensors and massless.link == rig.link
    assert massless.fit_check == estimators.FitCheck()
    assert str(parse_spec("algebraic+fit+sensors")) == "algebraic+sensors+fit"
    assert estimators.from_spec("algebraic", rig).sensors == SensorParams()  # without it, the paper's
    with pytest.raises(ValueError, match="needs the env's config for its sensors"):
        estimators.from_spec("ekf+sensors")
    for bad, match in [
        ("ekf+model+sensors", "drop \\+sensors"),
        ("ekf+fit+fit", "'fit' given twice"),
        ("ekf+model+model", "'model' given twice"),
        ("ekf+", "unknown option ''"),
        ("ekf+lof", "unknown option 'lof'"),
    ]:
        with pytest.raises(ValueError, match=match):
            parse_spec(bad)


def test_a_model_aware_adaptive_controller_needs_one_observation_per_sensor_sample():
    import controllers
    from flexarm_env import presets

    rig = presets.get("rig")
    ctrl = controllers.make("adaptive:algebraic+model", dt=rig.dt, config=rig)
    assert ctrl.estimator.model_aware
    skipped = rig.replace(frame_skip=2)
    with pytest.raises(ValueError, match="frame_skip=2"):
        controllers.make("adaptive:algebraic+model", dt=skipped.dt, config=skipped)
    assert not controllers.make("adaptive:algebraic", dt=skipped.dt, config=skipped).estimator.model_aware


@pytest.mark.parametrize("name", NAMES)
def test_the_raw_fit_is_the_mass_where_valid_and_nan_where_rejected(name):
    rec = noisy("exp1", "m2")
    torque = rec.torque.copy()
    torque[1500:1503] = np.nan
    s = estimators.run(estimators.make(name), rec.t, rec.theta_m, torque)
    v = s.valid
    assert v.sum() > 1000
    np.testing.assert_array_equal(s.raw_mass[v], s.mass[v])
    np.testing.assert_array_equal(s.raw_std[v], s.std[v])
    assert np.isnan(s.raw_mass[s.rejected]).all() and s.rejected[1500:1503].all()
    # before the first valid sample the held mass is NaN, the raw fit is already a number
    first = int(np.flatnonzero(v)[0])
    assert np.isnan(s.mass[:first]).all() and np.isfinite(s.raw_mass[first - 50 : first]).all()


def test_estimators_package_imports_no_gymnasium():
    # flexarm_env/__init__.py registers FlexArm-v1 and so imports gymnasium whenever
    # flexarm_env.params is imported; the estimators themselves must not import it.
    root = Path(estimators.__file__).parent
    for path in root.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            for name in names:
                assert not name.startswith("gymnasium"), f"{path.name} imports {name}"
                assert name not in ("flexarm_env.env", "flexarm_env.recording"), f"{path.name} imports {name}"


@pytest.mark.parametrize("name", NAMES)
def test_contract(name):
    rec = exact("exp2", "m2")
    n = 1500
    t, th, g = rec.t[:n], rec.theta_m[:n], rec.torque[:n]
    est = estimators.make(name)
    assert est.name == name
    assert math.isnan(est.estimate.mass)
    first = est.update(t[0], th[0], g[0])
    assert isinstance(first, Estimate) and not first.valid
    with pytest.raises(dataclasses.FrozenInstanceError):
        first.mass = 1.0  # type: ignore[misc]
    for k in range(1, n):
        e = est.update(t[k], th[k], g[k])
    assert e.valid and abs(e.mass / 1.69 - 1) < 0.03 and np.isfinite(e.damping)
    # time must increase; nothing changes on the error
    before = est.estimate
    with pytest.raises(ValueError, match=repr(float(t[n - 1]))):
        est.update(t[n - 1], th[n - 1], g[n - 1])
    assert est.estimate == before
    # whole-recording runs are deterministic and match the sample loop
    a = estimators.run(est, t, th, g)
    b = estimators.run(estimators.make(name), t, th, g, vectorized=False)
    assert isinstance(a, EstimateSeries) and len(a) == n and a.mass.shape == (n,)
    np.testing.assert_allclose(a.mass, b.mass, rtol=1e-9)
    assert a[n - 1].mass == pytest.approx(e.mass, rel=1e-9)
    # the link is configurable
    other = estimators.make(name, link=LinkParams(length=0.9))
    assert other.link.length == 0.9
    with pytest.raises(ValueError, match="link"):
        estimators.make(name, link="table1")


@pytest.mark.parametrize("name", NAMES)
def test_non_finite_samples_are_rejected_without_corrupting_the_state(name):
    rec = noisy("exp2", "m2")
    n = 2000
    t, th, g = rec.t[:n].copy(), rec.theta_m[:n].copy(), rec.torque[:n].copy()
    bad = np.array([5, 300, 301, 302, 900, 1500])
    th[bad[:2]] = np.nan
    g[bad[2:4]] = np.inf
    g[bad[4]] = -np.inf
    t[bad[5]] = np.nan
    dirty = estimators.run(estimators.make(name), t, th, g, vectorized=False)
    keep = np.setdiff1d(np.arange(n), bad)
    clean = estimators.run(estimators.make(name), t[keep], th[keep], g[keep], vectorized=False)
    # the rejected samples are flagged, invalid, and repeat the previous estimate
    assert dirty.rejected[bad].all() and not dirty.rejected[keep].any()
    assert not dirty.valid[bad].any()
    np.testing.assert_array_equal(dirty.mass[bad[1:]], dirty.mass[bad[1:] - 1])
    # every other sample gives exactly what the recording without them gives
    np.testing.assert_array_equal(dirty.mass[keep], clean.mass)
    np.testing.assert_array_equal(dirty.valid[keep], clean.valid)


@pytest.mark.parametrize("name", ["rls", "ekf"])
@pytest.mark.parametrize("scenario", ["exp1", "exp2", "exp3"])
@pytest.mark.parametrize("payload", ["m1", "m2", "m3"])
def test_baselines_on_exact_data_within_three_percent_at_the_end(name, scenario, payload):
    rec = exact(scenario, payload)
    series = estimators.run(estimators.make(name, **NOISE_FREE), rec.t, rec.theta_m, rec.torque)
    assert series.valid[-1]
    assert abs(series.mass[-1] / rec.payload[0] - 1.0) < 0.03


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("scenario", ["exp2", "exp3"])
def test_noisy_rig_data_give_finite_estimates(name, scenario):
    rec = noisy(scenario, "m1", seed=1)
    series = estimators.run(estimators.make(name), rec.t, rec.theta_m, rec.torque)
    assert np.isfinite(series.mass[series.valid]).all() and series.valid[-1]
    assert np.isfinite(series.damping[series.valid]).all()


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("noise", [False, True])
def test_payload_step_is_followed_within_one_second_without_an_oracle(name, noise):
    rec = step(noise)
    series = estimators.run(estimators.make(name), rec.t, rec.theta_m, rec.torque)  # no events passed
    before = (rec.t > 1.0) & (rec.t < STEP_TIME)
    assert np.max(np.abs(series.mass[before] / STEP_MASSES[0] - 1)) < 0.05
    assert recovery_time(rec.t, series.mass, rec.payload, STEP_TIME, 0.05) < 1.0


def test_ekf_analytic_jacobian_agrees_with_finite_differences():
    for augmented in (False, True):
        ekf = estimators.make("ekf", tuning=EKFTuning(estimate_damping=augmented))
        x = np.array([0.3, 0.2, math.log(1.7)] + ([0.25] if augmented else []) + [0.01])
        fd = ekf.jacobian_fd(x, 0.0, 1e-3, 17.3, 17.4)
        an = ekf.jacobian_analytic(x, 0.0, 1e-3, 17.3, 17.4)
        np.testing.assert_allclose(an, fd, rtol=1e-6, atol=1e-8)
        # the bias enters through the torque and the mass through ln m: neither column is zero
        assert abs(an[1, ekf.i_bias]) > 1e-4 and abs(an[1, 2]) > 1e-4
    rec = exact("exp3", "m2")
    analytic = estimators.make("ekf", tuning=EKFTuning(jacobian="analytic"), **NOISE_FREE)
    a = estimators.run(analytic, rec.t, rec.theta_m, rec.torque)
    b = estimators.run(estimators.make("ekf", **NOISE_FREE), rec.t, rec.theta_m, rec.torque)
    np.testing.assert_allclose(a.mass, b.mass, rtol=1e-5)


def test_ekf_internals_are_visible_and_joseph_form_keeps_p_symmetric_positive():
    rec = noisy("exp3", "m2")
    ekf = estimators.make("ekf", tuning=EKFTuning(estimate_damping=True))
    for k in range(600):
        ekf.update(rec.t[k], rec.theta_m[k], rec.torque[k])
    assert np.isfinite(ekf.innovation) and ekf.innovation_var > 0 and ekf.gain.shape == (5,)
    np.testing.assert_array_equal(ekf.P, ekf.P.T)
    assert np.all(np.linalg.eigvalsh(ekf.P) > 0)
    assert abs(ekf.mass / 1.69 - 1) < 0.02 and ekf.P[2, 2] < 1e-3
    # a reset re-initialises the mass state and its variance, uncorrelated with the rest
    ekf.reset()
    e = ekf.update(rec.t[600], rec.theta_m[600], rec.torque[600])
    assert e.reset and not e.valid
    assert ekf.P[2, 2] == pytest.approx((ekf.tuning.mass_std / ekf.tuning.mass_prior) ** 2, rel=0.05)
    assert abs(ekf.mass / ekf.tuning.mass_prior - 1) < 0.1


def test_rls_covariance_reset_on_event_once_the_filter_has_settled():
    rec = exact("exp2", "m2")
    rls = estimators.make("rls")
    for k in range(1000):
        rls.update(rec.t[k], rec.theta_m[k], rec.torque[k])
    p_before = rls.P[0, 0]
    assert p_before < 1e-4
    e = rls.update(rec.t[1000], rec.theta_m[1000], rec.torque[1000], event=True)
    assert e.reset and not e.valid
    # invalid at once; P back to P0 once the state-variable filter has forgotten the old payload
    settle = int(round(rls.tuning.warmup / 1e-3))
    for k in range(1001, 1000 + settle):
        assert not rls.update(rec.t[k], rec.theta_m[k], rec.torque[k]).valid
        assert rls.P[0, 0] < 100 * p_before
    rls.update(rec.t[1000 + settle], rec.theta_m[1000 + settle], rec.torque[1000 + settle])
    assert rls.P[0, 0] > 100 * p_before
