"""One hour at 1 kHz with a payload change every 5 s: finite estimates, bounded numerics."""

import numpy as np
import pytest
from _estimator_cases import swap_cycle_scenario

import estimators
from estimators.algebraic import AlgebraicTuning
from flexarm_env import record

HOUR = 3600.0


def _hour():
    """60 copies of a 60 s rig recording (servo, noise) that starts and ends at rest at 75°, 1.15 kg."""
    rec = record(swap_cycle_scenario(period=5.0, cycles=6), seed=0)
    reps = int(HOUR / rec.t[-1])
    n = rec.t.size - 1

    def tile(a):
        return np.concatenate([np.tile(a[:-1], reps), a[-1:]])

    t = np.arange(reps * n + 1) * rec.dt
    return t, tile(rec.theta_m), tile(rec.torque), tile(rec.payload)


#: The copies join with a jump of the torque (about 1.3 N·m: each copy ends with the beam still
#: swinging from the last release and the next starts at rest), which the gauge screen rightly
#: takes for a step of the gauge's offset; these tests are of the numerics over an hour.
SEAMS = {"gauge_screen": None}


@pytest.fixture(scope="module")
def hour():
    return _hour()


def test_algebraic_follows_an_hour_of_swaps_blind(hour):
    t, th, g, payload = hour
    assert t[-1] == pytest.approx(HOUR) and t.size == 3_600_001
    series = estimators.run(estimators.make("algebraic", **SEAMS), t, th, g)  # the offline path (equal to online)
    assert np.isfinite(series.mass[series.valid]).all()
    assert series.valid.mean() > 0.95
    # valid and within 5 % most of the time (96 % on one 60 s copy)
    assert np.mean(series.valid & (np.abs(series.mass / payload - 1) < 0.05)) > 0.9
    # 720 changes; with one window (no periodic reset) the detector alone resets, on most of
    # them (a change of a few per cent, e.g. 1.15 -> 1.18 kg, can pass unnoticed)
    one = estimators.run(estimators.make("algebraic", tuning=AlgebraicTuning(reset_period=None), **SEAMS), t, th, g)
    assert 360 < one.alarm.sum() < 1000
    np.testing.assert_array_equal(one.alarm, one.reset)  # one window: every reset is an alarm


def test_algebraic_without_resets_stays_finite_over_an_hour(hour):
    # No reset for 3600 s: filters ~τ⁴ ~ 1e15, sums ~τ⁹ ~ 1e32, still finite and well conditioned.
    t, th, g, payload = hour
    series = estimators.run(
        estimators.make("algebraic", detector=None, tuning=AlgebraicTuning(reset_period=None), **SEAMS), t, th, g
    )
    assert np.isfinite(series.mass[series.valid]).all() and series.valid[-1]
    assert 1.15 < series.mass[-1] < 2.93  # a long-run average of the payloads


@pytest.mark.slow
@pytest.mark.parametrize("name", ["rls", "ekf"])
def test_baselines_run_an_hour_with_finite_estimates(hour, name):
    t, th, g, payload = hour
    series = estimators.run(estimators.make(name, **SEAMS), t, th, g)
    assert np.isfinite(series.mass[series.valid]).all()
    assert np.mean(np.abs(series.mass / payload - 1) < 0.05) > 0.8
