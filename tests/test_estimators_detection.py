"""Blind change detection with the same :class:`ChangeDetector` semantics in every estimator."""

import numpy as np
import pytest
from _estimator_cases import STEP_MASSES, STEP_TIME, recovery_time, step

import estimators
from estimators import ChangeDetector
from flexarm_env import record

NAMES = estimators.available()


def test_threshold_and_confirm_semantics():
    det = ChangeDetector(threshold=1.0, confirm=3, min_window=0.0)
    over = [True, True, False, True, True, True, True]
    count, alarms = 0, []
    for o in over:
        count, alarm = det.step_exceedance(count, o)
        alarms.append(alarm)
    assert alarms == [False, False, False, False, False, True, True]  # the 3rd consecutive exceedance
    np.testing.assert_array_equal(det.count_runs(np.array(over)), [1, 2, 0, 1, 2, 3, 4])
    np.testing.assert_array_equal(det.count_runs(np.array(over), start=2), [3, 4, 0, 1, 2, 3, 4])
    for bad in ({"threshold": 0.0}, {"confirm": 0}, {"confirm": 1.5}, {"min_window": -1.0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            ChangeDetector(**bad)


@pytest.mark.parametrize("name", NAMES)
def test_blind_swap_is_detected_within_a_fifth_of_a_second(name):
    # 1.15 -> 2.93 kg in the middle of a 75° -> 60° move, no gripper signal given.
    for seed in (0, 1, 2):
        rec = step(True, seed)
        est = estimators.make(name)
        s = estimators.run(est, rec.t, rec.theta_m, rec.torque)
        alarms = est.alarm_times
        assert len(alarms) == 1 and 0.0 < alarms[0] - STEP_TIME < 0.2, alarms
        # invalid at once, then back within 5 % of the new payload (measured: algebraic 0.12 s,
        # EKF 0.11 s, RLS 0.17 s)
        k = int(np.searchsorted(rec.t, alarms[0]))
        assert not s.valid[k]
        # the alarm is marked on its sample, and on no other: every other reset is scheduled
        np.testing.assert_array_equal(np.flatnonzero(s.alarm), [k])
        assert s.reset[k] and not est.estimate.alarm
        mass = np.where(s.valid, s.mass, np.nan)
        assert recovery_time(rec.t, mass, rec.payload, STEP_TIME, 0.05) < 0.5
        assert rec.payload[-1] == STEP_MASSES[1]


def swap_free_episodes():
    """20 noisy paper-tier episodes without a payload change or a hammer hit."""
    out = [(sc, p, seed) for sc in ("exp1", "exp2") for p in ("m1", "m2", "m3") for seed in (0, 1, 2)]
    return out + [("pick_and_place", None, 0), ("pick_and_place", None, 1)]


@pytest.mark.parametrize("name", NAMES)
def test_no_false_alarm_on_twenty_swap_free_noisy_episodes(name):
    alarms = []
    for sc, payload, seed in swap_free_episodes():
        if payload is None:  # pick and place with grasps and releases of no mass: the same motion, no change
            rec = record(sc, seed=seed, scenario_kwargs={"payload_range": (1.15, 1.15)})
        else:
            rec = record(sc, payload=payload, seed=seed)
        est = estimators.make(name)
        estimators.run(est, rec.t, rec.theta_m, rec.torque)
        alarms += [(sc, payload, seed, t) for t in est.alarm_times]
    assert alarms == []


def test_the_ekf_resets_after_the_hammer_hit():
    # The hit is an external impulse that eq. (5) does not contain: the EKF's innovations show it.
    # (RLS does not alarm on it: at rest its predicted residual variance counts the encoder's
    # error as spanning many samples; its std covers the transient instead.)
    rec = record("exp3", payload="m2", seed=0)
    s = estimators.run(estimators.make("ekf"), rec.t, rec.theta_m, rec.torque)
    alarms = rec.t[s.alarm]
    assert s.reset[s.alarm].all()
    assert alarms.size >= 1 and 0.2 < alarms[0] < 0.25


@pytest.mark.parametrize("name", ["rls", "ekf"])
def test_detector_none_disables_it(name):
    rec = step(True, 0)
    s = estimators.run(estimators.make(name, detector=None), rec.t, rec.theta_m, rec.torque)
    assert not s.reset.any() and not s.alarm.any()
    with pytest.raises(ValueError, match="detector"):
        estimators.make(name, detector="yes")


@pytest.mark.parametrize("name", NAMES)
def test_scheduled_resets_and_events_are_not_alarms(name):
    # pick-and-place with its gripper events given and no detector: resets at every event (and
    # the algebraic windows' periodic restarts), never an alarm
    rec = record("pick_and_place", seed=0)
    events = np.r_[False, np.diff(rec.gripper) != 0]
    est = estimators.make(name, detector=None)
    s = estimators.run(est, rec.t, rec.theta_m, rec.torque, events)
    assert s.reset[events].all() and s.reset.sum() >= events.sum()
    assert not s.alarm.any() and est.alarm_times == []
