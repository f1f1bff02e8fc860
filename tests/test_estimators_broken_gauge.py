"""A broken strain gauge is never trusted: stuck, dead, constant, offset step, burst.

Each case is the paper tier's exp2 (or a rest) with the torque channel replaced, as a new user
would try it. The rule, for every estimator: no run of samples longer than 50 ms that are valid
while the estimate is more than 3 std and more than 5 % off the true payload.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

import estimators
from benchmarks import estimator_scores as scores
from estimators.robust import GaugeScreen
from flexarm_env import record
from flexarm_env.recording import Recording
from flexarm_env.scenarios import Scenario
from flexarm_env.trajectories import Trajectory

NAMES = estimators.available()
LONGEST = 0.05  # s: the longest run of confident, wrong estimates allowed
STEP_TIME = 3.0  # s: the offset step and the burst start here


@cache
def exp2() -> Recording:
    return record("exp2", payload="m2", seed=0)


@cache
def horizontal() -> Recording:
    return record("exp3", payload="m2", seed=0)


@cache
def up() -> Recording:
    return record(Scenario("up", 8.0, Trajectory(math.radians(90.0)), 1.69), seed=0)


def confident_and_wrong(s: estimators.EstimateSeries, truth: np.ndarray) -> float:
    """The longest run (s) of samples valid while more than 3 std and more than 5 % off ``truth``
    (``flexarm estimators``' broken-gauge figure)."""
    return scores.confident_and_wrong(s, truth)


def run(name: str, rec: Recording, torque: np.ndarray) -> tuple[estimators.Estimator, estimators.EstimateSeries]:
    est = estimators.make(name)
    return est, estimators.run(est, rec.t, rec.theta_m, torque)


def test_the_rule_fails_on_a_confident_wrong_run():
    # the measure itself: 60 valid samples 10 % off with a 1 % std is a 60 ms run; 40 are not enough
    t = np.arange(200) * 1e-3
    truth = np.full(200, 2.0)
    mass = np.where((t >= 0.05) & (t < 0.11), 2.2, 2.0)
    s = estimators.EstimateSeries(
        t, mass, t * 0, np.ones(200, bool), np.zeros(200, bool), np.zeros(200, bool), 0.02 * mass
    )
    assert confident_and_wrong(s, truth) == pytest.approx(0.06)
    mass[(t >= 0.09)] = 2.0
    assert confident_and_wrong(s, truth) == pytest.approx(0.04)


@pytest.mark.parametrize("name", NAMES)
def test_torque_stuck_at_ten_throughout_is_never_valid(name):
    # exp2 swings 90° ↔ 45° while the gauge reads 10 N·m: before, valid at 1.2 kg (29 % off)
    # with a 0.1 % std for up to 1 s; the frozen reading is rejected from its fifth sample on.
    rec = exp2()
    est, s = run(name, rec, np.full(rec.t.size, 10.0))
    assert confident_and_wrong(s, rec.payload) <= LONGEST
    assert not s.valid.any()
    assert s.rejected[est.gauge_screen.stuck_samples - 1 :].all()


@pytest.mark.parametrize("name", NAMES)
def test_a_dead_gauge_on_the_horizontal_arm_is_never_valid(name):
    # exp3: motor held at 0°, a hammer hit at 0.2 s, the gauge disconnected (zeros). Before, the
    # EKF was valid at 0.058 kg (97 % off) with a 1 % std from 1.4 s to the end.
    rec = horizontal()
    _, s = run(name, rec, np.zeros(rec.t.size))
    assert confident_and_wrong(s, rec.payload) <= LONGEST
    assert not s.valid.any()


@pytest.mark.parametrize("name", NAMES)
def test_a_constant_torque_pointing_up_is_never_valid(name):
    # At rest at 90°, a constant 5 N·m: the massless model explains it with m = c / (g l) ≈ 244 kg;
    # before, RLS was valid there at 244 kg and the EKF at 30.6 kg.
    rec = up()
    _, s = run(name, rec, np.full(rec.t.size, 5.0))
    assert confident_and_wrong(s, rec.payload) <= LONGEST
    assert not s.valid.any()


@pytest.mark.parametrize("name", NAMES)
def test_an_offset_step_is_measured_and_taken_out(name):
    # +1 N·m from 3 s on: before, valid while 40 / 21 / 119 % off (algebraic / RLS / EKF) for
    # 1.2-1.9 s. The step is found at its edge, measured from straight lines on either side and
    # subtracted; the two samples of the edge are lost, and the estimates stay valid after it.
    rec = exp2()
    torque = rec.torque + np.where(rec.t >= STEP_TIME, 1.0, 0.0)
    est, s = run(name, rec, torque)
    assert confident_and_wrong(s, rec.payload) <= LONGEST
    assert est.torque_offset == pytest.approx(1.0, abs=0.05)
    assert s.rejected.sum() == 2 and s.rejected[rec.t >= STEP_TIME][:2].all()
    after = rec.t >= STEP_TIME
    assert s.valid[after].mean() > 0.9  # not silence: still identified after the step


@pytest.mark.parametrize("name", NAMES)
def test_a_fifty_sample_burst_is_two_steps_and_leaves_no_offset(name):
    # +10 N·m on 50 samples from 3 s: before, the algebraic estimator and the EKF were valid and
    # more than 10 % off for about 40 ms. Its two edges are two opposite steps.
    rec = exp2()
    k = int(np.searchsorted(rec.t, STEP_TIME))
    torque = rec.torque.copy()
    torque[k : k + 50] += 10.0
    est, s = run(name, rec, torque)
    assert confident_and_wrong(s, rec.payload) <= LONGEST
    steps = [size for _, size in est._screen.steps]
    assert steps == [pytest.approx(10.0, abs=0.05), pytest.approx(-10.0, abs=0.05)]
    assert abs(est.torque_offset) < 0.05
    assert s.valid[rec.t >= STEP_TIME].mean() > 0.9


@pytest.mark.parametrize("name", NAMES)
def test_the_clean_recording_is_untouched_by_the_screen(name):
    # The screen finds nothing on the clean exp2: same estimates as without it.
    rec = exp2()
    est, s = run(name, rec, rec.torque)
    bare = estimators.run(estimators.make(name, gauge_screen=None), rec.t, rec.theta_m, rec.torque)
    assert est._screen.steps == [] and not s.rejected.any()
    np.testing.assert_array_equal(s.valid, bare.valid)
    np.testing.assert_array_equal(s.mass, bare.mass)


def test_small_offset_steps_are_found_by_the_cubic_and_step_fit_when_asked():
    # +0.3 N·m from 3 s is below the gate's limit (about 0.5 N·m here): the default screen does
    # not see it; GaugeScreen(small_steps=True) measures it from 32 samples around the step.
    rec = exp2()
    torque = rec.torque + np.where(rec.t >= STEP_TIME, 0.3, 0.0)
    default = estimators.make("algebraic")
    estimators.run(default, rec.t, rec.theta_m, torque)
    assert default.torque_offset == 0.0
    small = estimators.make("algebraic", gauge_screen=GaugeScreen(small_steps=True))
    s = estimators.run(small, rec.t, rec.theta_m, torque)
    assert [t for t, _ in small._screen.steps] == [pytest.approx(STEP_TIME - 0.0005)]
    assert small.torque_offset == pytest.approx(0.3, abs=0.03)
    assert confident_and_wrong(s, rec.payload) <= LONGEST
    # the same estimates online
    online = estimators.run(small, rec.t, rec.theta_m, torque, vectorized=False)
    np.testing.assert_array_equal(online.valid, s.valid)
    np.testing.assert_allclose(online.mass, s.mass, rtol=1e-9)
