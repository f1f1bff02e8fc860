"""Two staggered algebraic windows: no gap at a periodic reset, a clean restart after a change."""

import numpy as np
import pytest
from _estimator_cases import STEP_TIME, exact, recovery_time, step

import estimators
from estimators.algebraic import AlgebraicTuning


@pytest.mark.parametrize("scenario", ["exp1", "exp2"])
def test_periodic_resets_leave_no_gap(scenario):
    rec = exact(scenario, "m2")
    s = estimators.run(estimators.make("algebraic"), rec.t, rec.theta_m, rec.torque)
    assert s.reset.sum() >= (3 if scenario == "exp1" else 8)  # a window restarts every second
    first = int(np.flatnonzero(s.valid)[0])
    assert s.valid[first:].all()
    assert np.abs(s.mass[first:] / 1.69 - 1).max() < 0.005
    # one window, reset every 2 s, leaves a gap at every reset (the behaviour before)
    single = estimators.make("algebraic", tuning=AlgebraicTuning(reset_period=2.0))
    single_windows = estimators.run(_one_window(single), rec.t, rec.theta_m, rec.torque)
    assert not single_windows.valid[first:].all()


def _one_window(est):
    """The estimator with window B never started: every periodic reset restarts the only window."""

    class OneWindow(type(est)):
        def _step(self, t, theta_m, torque):
            out = super()._step(t, theta_m, torque)
            if self.windows[1] is not None:  # B's first start is A's reset instead
                self.windows = [self.windows[1], None]
                self.pair_origin = self.windows[0].origin
            return out

    one = OneWindow(tuning=est.tuning)
    one.batch = None  # the online path
    return one


def test_a_detected_change_is_invalid_at_once_and_the_new_window_takes_over():
    rec = step(True, 0)
    s = estimators.run(estimators.make("algebraic"), rec.t, rec.theta_m, rec.torque)
    after = rec.t >= STEP_TIME
    alarm = int(np.flatnonzero(s.alarm & after)[0])
    assert s.reset[alarm]  # an alarm restarts the windows
    # the younger window (restarted at 1.0 s) sees the change within 20 ms
    assert rec.t[alarm] - STEP_TIME < 0.05
    assert not s.valid[alarm]
    back = alarm + int(np.flatnonzero(s.valid[alarm:])[0])
    # the first valid estimate after the alarm is the new window's, within 5 % of the new payload
    assert abs(s.mass[back] / rec.payload[back] - 1) < 0.05
    assert rec.t[back] - rec.t[alarm] < 0.15
    assert recovery_time(rec.t, np.where(s.valid, s.mass, np.nan), rec.payload, STEP_TIME, 0.05) < 0.15
    # the old payload is flagged valid after the swap only until the alarm
    stale = s.valid & after & (np.abs(s.mass / rec.payload - 1) > 0.10)
    assert rec.t[stale].max() < rec.t[alarm] if stale.any() else True


def test_no_period_is_one_window():
    rec = exact("exp2", "m2")
    est = estimators.make("algebraic", tuning=AlgebraicTuning(reset_period=None))
    s = estimators.run(est, rec.t, rec.theta_m, rec.torque)
    assert est.windows[1] is None and not s.reset.any()
