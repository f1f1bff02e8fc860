"""The EKF's offset after an alarm, and the payload's rate for a model whose payloads leak.

Against theory: the leaks' random walk equals its second moment computed by hand for a routine
whose every object leaks the same; tiers without leaks keep the filter without the rate state;
the analytic tangent with the rate state equals its finite differences; the rate state follows a
linear leak's ``(ln m)'`` where the mass random walk alone falls tens of standard errors behind;
an alarm after a blind grasp at rest takes back the offset the change had pulled along.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import estimators
from benchmarks.estimator_scores import confident_and_wrong, gripper_events
from estimators.ekf import EKFTuning
from estimators.payload_process import leak_rate_variance
from flexarm_env import presets, record
from flexarm_env.scenarios import PayloadEvent, make_scenario

HARD = presets.get("hard")


def test_the_leaks_random_walk_is_their_second_moment():
    # Every grasp leaks (leaks 1), losing 20 % of what the object adds to the 0.5 kg gripper, no
    # swap in motion: each leak starts 0.01 s into its 2 s move and ends with it, so an object of
    # total mass M gives rho = ln(1 − 0.2 (M − 0.5) / M) / 1.99, two leaks per 15.5 s episode,
    # each an on and an off step: q = E[2 · 2 rho²] / 15.5, M uniform in (0.5, 3) kg, the
    # expectation by quadrature. The function draws 1000 episodes (2000 masses): a sampling error
    # of 1.05 % (measured 0.37 % off).
    routine = {"payload_range": (0.5, 3.0), "leaks": 1.0, "leak_fraction": (0.2, 0.2)}
    config = dataclasses.replace(HARD, scenario_defaults={"pick_and_place": routine})
    masses = np.linspace(0.5, 3.0, 200001)
    rho = np.log(1.0 - 0.2 * (masses - 0.5) / masses) / 1.99
    expected = 4.0 * np.mean(rho**2) / 15.5
    assert leak_rate_variance(config) == pytest.approx(expected, rel=0.035)
    # no leaks: a routine without them, or no routine at all
    no_leaks = dataclasses.replace(HARD, scenario_defaults={"pick_and_place": {**routine, "leaks": 0.0}})
    assert leak_rate_variance(no_leaks) == 0.0
    assert leak_rate_variance(dataclasses.replace(HARD, scenario_defaults={})) == 0.0


def test_tiers_without_leaks_keep_the_filter_without_the_rate_state():
    for tier in ("paper", "rig"):
        assert leak_rate_variance(presets.get(tier)) == 0.0
        est = estimators.make("ekf", model=presets.get(tier))
        assert est.i_rate is None and est.n == 4 and est.leak_rate_variance == 0.0
    hard = estimators.make("ekf", model=HARD)
    assert hard.n == 5 and hard.i_rate == 3 and hard.i_bias == 4
    assert hard.leak_rate_variance == leak_rate_variance(HARD) > 0.0
    assert estimators.make("ekf", model=HARD, tuning=EKFTuning(mass_rate_random_walk=0.0)).i_rate is None
    damped = estimators.make("ekf", tuning=EKFTuning(mass_rate_random_walk=0.1, estimate_damping=True))
    assert (damped.n, damped.i_rate, damped.i_bias) == (6, 4, 5) and damped.leak_rate_variance == pytest.approx(0.01)
    with pytest.raises(ValueError, match="EKFTuning.mass_rate_random_walk"):
        EKFTuning(mass_rate_random_walk=-0.1)


@pytest.mark.parametrize("estimate_damping", [False, True])
def test_the_analytic_tangent_with_the_rate_state_equals_its_finite_differences(estimate_damping):
    est = estimators.make("ekf", model=HARD, tuning=EKFTuning(estimate_damping=estimate_damping, mass_prior=0.8))
    x = est.x.copy()
    x[0], x[1], x[2], x[est.i_rate], x[est.i_bias] = 0.7, 0.4, math.log(0.8), -0.1, 0.2
    if estimate_damping:
        x[3] = 0.05
    args = (x, 0.0, 1e-3, 6.0, 6.3)
    analytic = est.jacobian_analytic(*args)
    np.testing.assert_allclose(analytic, est.jacobian_fd(*args), rtol=1e-5, atol=1e-8)
    assert analytic[2, est.i_rate] == 1e-3  # μ ← μ + h ρ
    assert est.transition(*args)[2] == pytest.approx(math.log(0.8) - 1e-4, abs=1e-15)


def test_the_rate_state_follows_a_linear_leak():
    # Paper tier exp2 with m3 (2.93 kg), losing 30 % linearly from 1 s to 4 s through two moves:
    # ρ = (ln m)' = −0.293 / (2.93 − 0.293 (t − 1)), −0.105/s to −0.143/s. With the hard tier's
    # leaks' random walk (0.025/s/√s) the filter's ρ follows it within 0.01/s on average from
    # 1.5 s (measured 0.004) and its std covers the error throughout (measured max 1.6 std).
    # Without the rate state the mass random walk falls behind: 27 % of the valid samples within
    # 2 std, up to 48 std off, valid while more than 3 std and 5 % off for 0.107 s.
    scenario = make_scenario("exp2", "m3")
    m0 = scenario.payload
    scenario = dataclasses.replace(scenario, events=(PayloadEvent(1.0, 0.7 * m0, "leak", duration=3.0),))
    rec = record(scenario, seed=0)
    leak = (rec.t > 1.5) & (rec.t < 4.0)
    true_rate = -0.3 * m0 / 3.0 / rec.payload
    q = math.sqrt(leak_rate_variance(HARD))
    est = estimators.make("ekf", tuning=EKFTuning(mass_rate_random_walk=q))
    rates = np.empty(rec.t.size)
    series = []
    for i in range(rec.t.size):
        series.append(est.update(rec.t[i], rec.theta_m[i], rec.torque[i]))
        rates[i] = est.x[est.i_rate]
    mass = np.array([e.mass for e in series])
    std = np.array([e.std for e in series])
    valid = np.array([e.valid for e in series])
    assert valid[leak].all()
    assert np.mean(np.abs(rates[leak] - true_rate[leak])) < 0.01
    assert np.max(np.abs(mass - rec.payload)[leak] / std[leak]) < 2.5
    plain = estimators.run(estimators.make("ekf"), rec.t, rec.theta_m, rec.torque)
    v = plain.valid & leak
    assert np.mean(np.abs(plain.mass - rec.payload)[v] <= 2.0 * plain.std[v]) < 0.5
    assert confident_and_wrong(plain, rec.payload) > 0.05


def test_an_alarm_takes_back_the_offset_the_change_pulled_along():
    # hard pick-and-place, seed 39: a blind grasp (0.5 → 2.758 kg) at 0.75 s, at rest at 80°,
    # where the weight's lever is short and the gauge cannot tell the payload from its offset.
    # The alarm comes 0.127 s later; by then the filter has put part of the step into b.
    # Restored, the filter is never valid while more than 3 std and 5 % off for longer than the
    # broken-gauge limit of 0.05 s before the release at 4.25 s (measured 0.006 s); with the
    # restoration switched off (every sample counts as settled) it is, for 0.171 s. The massless
    # filter's offset is a constant and is not restored (EKFEstimator._restore_bias).
    rec = record("pick_and_place", seed=39, preset="hard")
    grasp = rec.scenario.events[0]
    assert grasp.kind == "grasp" and grasp.blind and grasp.time == pytest.approx(0.75)
    flags = gripper_events(rec)
    later = rec.t >= 4.2
    wrong = {}
    for settled in (EKFTuning().settled_statistic, 1e9):
        est = estimators.make("ekf", model=HARD, tuning=EKFTuning(settled_statistic=settled))
        s = estimators.run(est, rec.t, rec.theta_m, rec.torque, flags)
        assert 0.75 < est.alarm_times[0] < 1.0
        wrong[settled] = confident_and_wrong(s, rec.payload, later)
    assert wrong[3.0] <= 0.05 < 0.1 <= wrong[1e9], wrong
    # a constant offset (the massless filter: no drift, no jumps) is not restored
    massless = [
        estimators.run(
            estimators.make("ekf", tuning=EKFTuning(settled_statistic=k)), rec.t, rec.theta_m, rec.torque, flags
        )
        for k in (3.0, 1e9)
    ]
    assert massless[0].alarm.any()  # it alarms at the blind grasp too
    np.testing.assert_array_equal(massless[0].mass, massless[1].mass)
    np.testing.assert_array_equal(massless[0].std, massless[1].std)


def test_on_hard_pick_and_place_the_model_aware_std_covers_the_leaks():
    # Six hard pick-and-place episodes (seeds 1000-1005, none of the docs' runs), with their
    # blind swaps, leaks and gauge faults, the gripper flag given: the share of valid samples
    # within 2 std. Measured 0.877 pooled; without the rate state 0.589 (the filter lags every
    # leak and keeps the lag at rest). The 200-episode figures are in docs/estimator_scores.md.
    shares = {}
    for q in (None, 0.0):
        inside = valid = 0
        for seed in range(1000, 1006):
            rec = record("pick_and_place", seed=seed, preset="hard")
            flags = gripper_events(rec)
            est = estimators.make("ekf", model=HARD, tuning=EKFTuning(mass_rate_random_walk=q))
            s = estimators.run(est, rec.t, rec.theta_m, rec.torque, flags)
            valid += int(s.valid.sum())
            inside += int((s.valid & (np.abs(s.mass - rec.payload) <= 2.0 * s.std)).sum())
        shares[q] = inside / valid
    assert shares[None] >= 0.85 and shares[0.0] < 0.7, shares
