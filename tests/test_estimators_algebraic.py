"""The paper's algebraic estimator (eqs. 4, 11, 13) on data with a known answer."""

import math

import numpy as np
import pytest
from _estimator_cases import NOISE_FREE, STEP_TIME, exact, exact_dt, noisy, step_scenario, swap_cycle_scenario

import estimators
from estimators import ChangeDetector
from estimators.algebraic import AlgebraicEstimator, AlgebraicTuning
from estimators.algebraic_equations import Window
from estimators.algebraic_offline import advance
from estimators.base import Tuning
from flexarm_env import record
from flexarm_env.params import LinkParams, SensorParams

CASES = [(s, p) for s in ("exp1", "exp2", "exp3") for p in ("m1", "m2", "m3")]


@pytest.mark.parametrize("scenario,payload", CASES)
def test_exact_data_within_half_percent_once_valid_and_tenth_of_percent_at_end(scenario, payload):
    rec = exact(scenario, payload)
    series = estimators.run(estimators.make("algebraic", **NOISE_FREE), rec.t, rec.theta_m, rec.torque)
    err = np.abs(series.mass / rec.payload[0] - 1.0)
    first = int(np.flatnonzero(series.valid)[0])
    # exp1 starts at rest pointing up (identified once it moves, by 0.31 s); the others by 0.14 s
    assert rec.t[first] < (0.35 if scenario == "exp1" else 0.15)
    assert err[first:].max() < 0.005  # the reported mass (fresh, or held) from the first valid estimate on
    assert err[-1] < 0.001
    assert series.valid[-1]
    # only exp3 re-identifies after its detector reset at the hammer hit
    assert series.valid[first:].mean() > (0.95 if scenario == "exp3" else 0.999)


def test_exp1_is_not_identified_at_rest_pointing_up():
    # exp1 starts at rest at 90°: Γ ≈ 0 and cos θ ≈ 0, nothing identifies the payload yet.
    rec = exact("exp1", "m2")
    series = estimators.run(estimators.make("algebraic"), rec.t, rec.theta_m, rec.torque)
    early = rec.t < 0.1
    assert not series.valid[early].any()
    assert np.isnan(series.mass[early]).all()  # NaN before the first valid estimate


def test_at_rest_mass_comes_from_gravity_with_damping_at_its_prior():
    # exp3 before the hammer hit: the arm is at rest at 0°, eq. (9) reduces to the static
    # gravity balance; ν is not identifiable and the fit falls back to m alone with ν = prior.
    rec = exact("exp3", "m3")
    est = estimators.make("algebraic", tuning=AlgebraicTuning(damping_prior=0.35), **NOISE_FREE)
    series = estimators.run(est, rec.t, rec.theta_m, rec.torque)
    first = int(np.flatnonzero(series.valid)[0])
    assert rec.t[first] < 0.12  # identified at rest (the encoder standing still counts as one correlated error)
    before = slice(first, int(np.searchsorted(rec.t, 0.2)))
    assert series.valid[before].all()
    np.testing.assert_allclose(series.mass[before], rec.payload[0], rtol=1e-9)
    assert (series.damping[before] == 0.35).all()


def test_eq10_holds_on_exact_data():
    # q = m (l² β + g l ξ) + ν η with the true m and ν, up to the trapezoidal error.
    rec = exact("exp2", "m2")
    link = LinkParams()
    theta = rec.theta_m - rec.torque / link.stiffness
    arr = advance(
        Window(0.0),
        rec.t - rec.t[0],
        theta,
        rec.torque,
        np.cos(theta),
        np.sin(theta),
        0.0,
        link.length**2,
        link.gravity * link.length,
    )
    resid = arr["q"] - rec.payload[0] * arr["a"] - link.damping * arr["e"]
    k = rec.t > 0.5
    # divided by ∫⁽²⁾τ² = τ⁴/12 the residual is a torque: below 0.1 mN·m (Γ is up to 20 N·m)
    assert np.max(np.abs(resid[k] / (rec.t[k] ** 4 / 12.0))) < 1e-4


def test_discretization_is_second_order():
    # Error at t = 0.6 s for dt = 4, 2, 1, 0.5 ms: each halving divides it by about 4.
    errors = []
    for dt in (4e-3, 2e-3, 1e-3, 5e-4):
        rec = exact_dt("exp2", dt, 0.6)
        est = estimators.make("algebraic", detector=None, tuning=AlgebraicTuning(fit_damping=False))
        series = estimators.run(est, rec.t, rec.theta_m, rec.torque)
        errors.append(abs(series.mass[-1] / rec.payload[0] - 1.0))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    np.testing.assert_allclose(ratios, 4.0, rtol=0.05)


def assert_same_series(a, b):
    """Offline and online outputs agree: mass, damping and std to 1e-9 relative, the flags exactly."""
    for name in ("mass", "damping", "std", "raw_mass", "raw_std"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=0, err_msg=name)
    for name in ("valid", "rejected", "reset", "alarm"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def corrupted(rec):
    """``t, θm, Γ, events, bad`` of a recording with 30 random samples made NaN or infinite."""
    t, th, g = rec.t.copy(), rec.theta_m.copy(), rec.torque.copy()
    rng = np.random.default_rng(0)
    bad = rng.choice(t.size, 30, replace=False)
    th[bad[:10]] = np.nan
    g[bad[10:20]] = np.inf
    t[bad[20:]] = np.nan
    events = np.r_[False, np.diff(rec.gripper) != 0]
    return t, th, g, events, bad


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"tuning": AlgebraicTuning(reset_period=1.3)},
        {"tuning": AlgebraicTuning(reset_period=None)},
        {"detector": None},
        {"detector": ChangeDetector(threshold=2.0, confirm=1, min_window=0.05)},
    ],
)
def test_offline_path_equals_online_path(kwargs):
    rec = record("pick_and_place", seed=3)
    t, th, g, events, bad = corrupted(rec)
    events[bad[:3]] = True  # events on rejected samples take effect at the next sample
    est_a, est_b = AlgebraicEstimator(**kwargs), AlgebraicEstimator(**kwargs)
    a = estimators.run(est_a, t, th, g, events)
    b = estimators.run(est_b, t, th, g, events, vectorized=False)
    assert_same_series(a, b)
    assert a.reset.sum() >= 4  # the events, at least
    np.testing.assert_allclose(est_a.alarm_times, est_b.alarm_times, rtol=0, atol=0)
    # both leave the estimator in the same state: the next samples give the same estimates
    for k in range(200):
        tk = rec.t[-1] + (k + 1) * 1e-3
        ea = est_a.update(tk, rec.theta_m[-1], rec.torque[-1])
        eb = est_b.update(tk, rec.theta_m[-1], rec.torque[-1])
        assert ea.valid == eb.valid and ea.reset == eb.reset
        assert ea.mass == pytest.approx(eb.mass, rel=1e-9, nan_ok=True)
        assert ea.std == pytest.approx(eb.std, rel=1e-9, nan_ok=True)


def test_offline_path_equals_online_path_through_detector_resets_on_clean_input():
    # All samples finite (the offline path's fast path), 60 s with a payload change every 5 s:
    # several detector alarms, each cutting a run of the offline path short.
    rec = record(swap_cycle_scenario(), seed=0)
    a = estimators.run(AlgebraicEstimator(), rec.t, rec.theta_m, rec.torque)
    b = estimators.run(AlgebraicEstimator(), rec.t, rec.theta_m, rec.torque, vectorized=False)
    assert a.reset.sum() >= 5
    assert_same_series(a, b)


def test_events_periodic_and_explicit_resets():
    rec = exact("exp2", "m2")
    est = estimators.make("algebraic", tuning=AlgebraicTuning(reset_period=2.0), detector=None)
    series = estimators.run(est, rec.t, rec.theta_m, rec.torque)
    # window B starts at 1 s, then each window restarts every 2 s: a new window every second
    np.testing.assert_allclose(rec.t[series.reset], [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0], atol=1.5e-3)
    # the other window, already identified, takes over: no gap at a periodic reset
    first = int(np.flatnonzero(series.valid)[0])
    assert series.valid[first:].all()
    # an event flag and reset() restart the pair: invalid until the new window identifies it
    est = estimators.make("algebraic", detector=None)
    for i in range(1000):
        est.update(rec.t[i], rec.theta_m[i], rec.torque[i])
    held = est.estimate.mass
    e = est.update(rec.t[1000], rec.theta_m[1000], rec.torque[1000], event=True)
    assert e.reset and not e.valid and e.mass == held
    assert est.windows[1] is None and est.windows[0].origin == rec.t[1000]
    est.reset()
    e = est.update(rec.t[1001], rec.theta_m[1001], rec.torque[1001])
    assert e.reset and not e.valid


def test_blind_detector_catches_the_hammer_hit():
    # The hit is an external impulse that eq. (5) does not contain: the window spanning it is
    # biased (about -10 % without a reset for m1); the detector restarts the window after it.
    rec = exact("exp3", "m1")
    one = {"tuning": AlgebraicTuning(reset_period=None), **NOISE_FREE}  # one window: every reset is the detector's
    with_det = estimators.run(estimators.make("algebraic", **one), rec.t, rec.theta_m, rec.torque)
    without = estimators.run(estimators.make("algebraic", detector=None, **one), rec.t, rec.theta_m, rec.torque)
    assert with_det.alarm.sum() == 1 and 0.2 < rec.t[with_det.alarm][0] < 0.22
    assert np.max(np.abs(without.mass[rec.t > 0.25] / rec.payload[0] - 1)) > 0.05
    assert np.max(np.abs(with_det.mass[rec.t > 0.25] / rec.payload[0] - 1)) < 0.005


@pytest.mark.parametrize("scenario", ["exp1", "exp2", "exp3"])
@pytest.mark.parametrize("payload", ["m1", "m3"])
def test_noisy_rig_data_end_within_two_percent(scenario, payload):
    rec = noisy(scenario, payload)
    series = estimators.run(estimators.make("algebraic"), rec.t, rec.theta_m, rec.torque)
    assert np.isfinite(series.mass[series.valid]).all()
    assert series.valid[-1]
    assert abs(series.mass[-1] / rec.payload[0] - 1.0) < 0.02


def test_large_windows_stay_well_conditioned():
    # Filters grow like τ⁴ and sums like τ⁹: a window of 2000 s (a static hold at 30°) still gives
    # the exact static mass; the normalised sums are O(1).
    link = LinkParams()
    m = 1.69
    from flexarm_env.dynamics import static_tip_angle

    theta_t = float(static_tip_angle(math.radians(30.0), m, link))
    gamma = m * link.gravity * link.length * math.cos(theta_t)
    t = np.arange(0.0, 2000.0, 0.01)
    series = estimators.run(
        estimators.make("algebraic", detector=None, **NOISE_FREE),
        t,
        np.full(t.size, math.radians(30.0)),
        np.full(t.size, gamma),
    )
    assert series.valid[-1]
    assert series.mass[-1] == pytest.approx(m, rel=1e-9)


# 64x the default strain-gauge noise (0.025 N·m); the tare bias stays at its default
LOUD = SensorParams(torque_noise_std=1.6)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_loud_strain_gauge_raises_no_false_alarms_and_ends_as_without_detector(seed):
    # With the fixed floor alone every window alarms about 0.1 s after it opens (75 resets on
    # exp2); the noise-adaptive floor scales with σ̂. The error bound is the physics': without a
    # detector the same recordings end within 0.8 % (seeds 0-9), and within 2 % here.
    rec = record("exp2", payload="m2", seed=seed, sensors=LOUD)
    with_det = estimators.run(
        AlgebraicEstimator(tuning=AlgebraicTuning(reset_period=None)), rec.t, rec.theta_m, rec.torque
    )
    without = estimators.run(
        AlgebraicEstimator(detector=None, tuning=AlgebraicTuning(reset_period=None)), rec.t, rec.theta_m, rec.torque
    )
    assert abs(without.mass[-1] / rec.payload[-1] - 1.0) < 0.02
    assert with_det.alarm.sum() <= 2
    assert with_det.valid[-1]
    assert abs(with_det.mass[-1] / rec.payload[-1] - 1.0) < 0.02


def test_fixed_floor_alone_alarms_on_loud_strain_gauge():
    # noise_floor_factor=0 is the fixed floor: the false alarms the adaptive floor removes. The
    # detector only tests valid estimates; at 64x the noise they are rarely within 2 %, so the
    # validity bound is opened here to keep the detector testing.
    rec = record("exp2", payload="m2", seed=0, sensors=LOUD)
    one = {"max_relative_std": 1.0, "reset_period": None}  # one window: every reset is the detector's
    fixed = estimators.run(
        AlgebraicEstimator(tuning=AlgebraicTuning(noise_floor_factor=0.0, **one)), rec.t, rec.theta_m, rec.torque
    )
    adaptive = estimators.run(AlgebraicEstimator(tuning=AlgebraicTuning(**one)), rec.t, rec.theta_m, rec.torque)
    assert fixed.alarm.sum() > 20 and adaptive.alarm.sum() <= 2


def test_payload_step_is_detected_within_one_second_on_loud_strain_gauge():
    # 1.15 -> 2.93 kg mid-move at σ = 1.6 N·m: no alarm before the step, the first within 1 s of it
    # (measured 0.19 s, seeds 0-9).
    rec = record(step_scenario(), seed=0, sensors=LOUD)
    series = estimators.run(
        AlgebraicEstimator(tuning=AlgebraicTuning(reset_period=None)), rec.t, rec.theta_m, rec.torque
    )
    t_alarm = rec.t[series.alarm]
    assert not (t_alarm < STEP_TIME).any()
    assert t_alarm.size and t_alarm[0] - STEP_TIME < 1.0


def test_offline_path_equals_online_path_with_the_noise_adaptive_floor():
    # Loud strain gauge, a sensitive detector (many alarms, most of them cleared by the adaptive
    # floor only), rejected samples and events: the two paths still agree, and leave the same state.
    rec = record("pick_and_place", seed=3, sensors=LOUD)
    t, th, g, events, _ = corrupted(rec)
    kwargs = {
        "detector": ChangeDetector(threshold=2.0, confirm=1, min_window=0.05),
        "tuning": AlgebraicTuning(max_relative_std=1.0),
    }
    est_a, est_b = AlgebraicEstimator(**kwargs), AlgebraicEstimator(**kwargs)
    a = estimators.run(est_a, t, th, g, events)
    b = estimators.run(est_b, t, th, g, events, vectorized=False)
    assert a.alarm.sum() > 20  # detector alarms, not only the events
    assert_same_series(a, b)
    noise = np.random.default_rng(1).normal(0.0, 1.6, 3000)
    for k in range(3000):
        tk = rec.t[-1] + (k + 1) * 1e-3
        ea = est_a.update(tk, rec.theta_m[-1], rec.torque[-1] + noise[k])
        eb = est_b.update(tk, rec.theta_m[-1], rec.torque[-1] + noise[k])
        assert ea.valid == eb.valid and ea.reset == eb.reset
        assert ea.mass == pytest.approx(eb.mass, rel=1e-9, nan_ok=True)
        assert ea.std == pytest.approx(eb.std, rel=1e-9, nan_ok=True)


def test_bad_arguments_name_the_value():
    with pytest.raises(ValueError, match="noise_floor_factor"):
        AlgebraicTuning(noise_floor_factor=-1.0)
    with pytest.raises(ValueError, match="reset_period"):
        AlgebraicTuning(reset_period=-1.0)
    with pytest.raises(ValueError, match="min_window"):
        AlgebraicTuning(min_window=math.nan)
    with pytest.raises(ValueError, match="AlgebraicTuning.fit_damping"):
        AlgebraicTuning(fit_damping=1)
    with pytest.raises(ValueError, match="tuning must be a AlgebraicTuning"):
        estimators.make("algebraic", tuning=Tuning())
    with pytest.raises(ValueError, match="reset_period"):  # the tuning is a dataclass, not loose arguments
        estimators.make("algebraic", reset_period=1.0)
    with pytest.raises(ValueError, match="threshold"):
        ChangeDetector(threshold=0.0)
    with pytest.raises(ValueError, match="confirm"):
        ChangeDetector(confirm=1.5)


def test_offline_path_equals_online_path_through_outliers_and_saturation():
    # Finite outliers (the gate), readings at full scale, non-finite samples, events on rejected
    # samples, periodic resets and alarms: the same outputs and the same state after.
    rec = record(swap_cycle_scenario(period=5.0, cycles=2), seed=2)
    t, th, g, events, bad = corrupted(rec)
    rng = np.random.default_rng(3)
    spikes = rng.choice(t.size, 12, replace=False)
    g[spikes[:6]] += rng.choice([-1, 1], 6) * rng.uniform(2.0, 40.0, 6)  # in range: the gate's
    g[spikes[6:9]] = 50.0  # the rail
    g[spikes[9:]] = -1e6
    events[spikes[:2]] = True
    kwargs = {
        "detector": ChangeDetector(threshold=2.0, confirm=1, min_window=0.05),
        "tuning": AlgebraicTuning(reset_period=1.3),
    }
    est_a, est_b = AlgebraicEstimator(**kwargs), AlgebraicEstimator(**kwargs)
    a = estimators.run(est_a, t, th, g, events)
    b = estimators.run(est_b, t, th, g, events, vectorized=False)
    assert_same_series(a, b)
    assert a.rejected[spikes].all() and len(est_a.alarm_times) >= 1
    assert est_a.alarm_times == pytest.approx(est_b.alarm_times)
    for k in range(300):  # the gate, the windows and the noise estimates continue alike
        tk = rec.t[-1] + (k + 1) * 1e-3
        gk = rec.torque[-1] + (30.0 if k == 100 else 0.0)
        ea, eb = est_a.update(tk, rec.theta_m[-1], gk), est_b.update(tk, rec.theta_m[-1], gk)
        assert (ea.valid, ea.rejected, ea.reset) == (eb.valid, eb.rejected, eb.reset)
        assert ea.mass == pytest.approx(eb.mass, rel=1e-9, nan_ok=True)
        assert ea.std == pytest.approx(eb.std, rel=1e-9, nan_ok=True)
