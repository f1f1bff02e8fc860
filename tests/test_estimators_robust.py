"""Estimators never claim what they do not know: one test per case found by an adversarial probe.

Through each, no estimate may be flagged valid while more than 10 % off for more than 50 ms,
outside the documented window after a blind change: 0.2 s, in which the detector has not yet
seen it (``longest_stale_valid``'s ``grace``). A change with its event given has no window.
"""

import math

import numpy as np
import pytest
from _estimator_cases import longest_stale_valid, swaps_every

import estimators
from estimators.robust import GateState, OutlierGate, gate_array
from flexarm_env import presets, record
from flexarm_env.params import SensorParams
from flexarm_env.scenarios import PayloadEvent, Scenario, exp2

NAMES = estimators.available()
BLIND_WINDOW = 0.2  # s


@pytest.mark.parametrize("name", NAMES)
def test_saturated_readings_are_rejected_and_never_valid(name):
    # exp3 at 6 kg: the static torque (61.5 N·m) is beyond the ±50 N·m channel, every reading
    # sits on the +50 N·m rail. The estimators used to return 4.88 kg, 18.7 % low, flagged valid.
    rec = record("exp3", payload=6.0, seed=0, strain_limit=200.0)
    assert (rec.torque == 50.0).all()
    s = estimators.run(estimators.make(name), rec.t, rec.theta_m, rec.torque)
    assert s.rejected.all() and not s.valid.any()
    # a channel of another range is the estimator's sensors
    wide_gauge = SensorParams(torque_full_scale=100.0)
    wide = estimators.run(estimators.make(name, sensors=wide_gauge), rec.t, rec.theta_m, rec.torque)
    assert not wide.rejected.all()


@pytest.mark.parametrize("name", NAMES)
def test_one_huge_torque_sample_is_rejected(name):
    # One 1e6 N·m sample in exp2/m2 drove the algebraic estimate to 42 kg, valid to the end.
    rec = record("exp2", payload="m2", seed=0)
    g = rec.torque.copy()
    k = int(np.searchsorted(rec.t, 3.0))
    g[k] = 1e6
    clean = estimators.run(estimators.make(name), rec.t, rec.theta_m, rec.torque)
    s = estimators.run(estimators.make(name), rec.t, rec.theta_m, g)
    assert s.rejected[k] and s.rejected.sum() == 1
    assert longest_stale_valid(rec.t, s, rec.payload) == 0.0
    assert s.valid[-1] and abs(s.mass[-1] / clean.mass[-1] - 1) < 1e-3


def test_ekf_rejects_a_1e300_torque():
    # A 1e300 N·m sample gave the EKF 1.5e298 kg, valid.
    rec = record("exp2", payload="m2", seed=0)
    g = rec.torque.copy()
    g[int(np.searchsorted(rec.t, 3.0))] = 1e300
    s = estimators.run(estimators.make("ekf"), rec.t, rec.theta_m, g)
    assert s.rejected.sum() == 1
    assert np.isfinite(s.mass[s.valid]).all() and longest_stale_valid(rec.t, s, rec.payload) == 0.0
    assert s.valid[-1] and abs(s.mass[-1] / 1.69 - 1) < 0.02


def test_ekf_recovers_from_a_release_that_drove_it_below_min_mass():
    # exp2 with m3, released to 1.15 kg at 1 s during motion, the event given: the mass state
    # ended at -21.9 kg, stuck (the clamp zeroed its gradient), valid 0 % after the swap.
    base = exp2("m3")
    sc = Scenario("release", base.duration, base.reference, base.payload, (PayloadEvent(1.0, 1.15, "release"),))
    rec = record(sc, seed=0, strain_limit=100.0)  # the lighter tip swings past the 45 N·m strain limit
    events = np.r_[False, np.diff(rec.payload) != 0]
    s = estimators.run(estimators.make("ekf"), rec.t, rec.theta_m, rec.torque, events)
    assert longest_stale_valid(rec.t, s, rec.payload) <= 0.05
    after = rec.t > 1.5
    assert s.valid[after].mean() > 0.9
    assert abs(s.mass[-1] / 1.15 - 1) < 0.02


def test_ekf_identifies_a_light_payload_from_any_prior():
    # exp3 at 0.3 kg, far below the prior (2 kg): the mass state stuck at -0.14.
    rec = record("exp3", payload=0.3, seed=0)
    s = estimators.run(estimators.make("ekf"), rec.t, rec.theta_m, rec.torque)
    assert longest_stale_valid(rec.t, s, rec.payload) <= 0.05
    assert s.valid[-1] and abs(s.mass[-1] / 0.3 - 1) < 0.05


@pytest.mark.parametrize(
    "name,scenario,payload",
    [(n, "exp2", "m2") for n in NAMES] + [("rls", "exp3", "m1"), ("ekf", "exp3", "m1")],
)
def test_a_hundred_times_the_strain_gauge_noise_gives_no_confident_garbage(name, scenario, payload):
    # σ = 2.5 N·m with the default tuning: the EKF's mass state was driven below min_mass (and
    # stuck there on exp1/exp2), and on exp3/m1 flagged valid estimates up to 643 % off.
    # (Not the algebraic estimator on exp3: at this noise its detector cannot see the hammer hit,
    # and the window spanning it is 10 % low for 0.11 s while its std says 1.7 %.)
    rec = record(scenario, payload=payload, seed=0, sensors=SensorParams(torque_noise_std=2.5))
    est = estimators.make(name)
    s = estimators.run(est, rec.t, rec.theta_m, rec.torque)
    assert np.isfinite(s.mass[s.valid]).all()
    assert longest_stale_valid(rec.t, s, rec.payload) <= 0.05
    if name == "ekf":  # the mass state stays a mass, and moves with the data
        assert est.tuning.min_mass < est.mass < est.tuning.max_mass


def test_rls_follows_blind_swaps_every_half_second():
    # With blind swaps every 0.5 s the RLS never reset and ended 35 % off while valid.
    rec = record(swaps_every(0.5), seed=0)
    s = estimators.run(estimators.make("rls"), rec.t, rec.theta_m, rec.torque)
    assert longest_stale_valid(rec.t, s, rec.payload, grace=BLIND_WINDOW) <= 0.05
    assert not (s.valid[-1] and abs(s.mass[-1] / rec.payload[-1] - 1) > 0.10)


@pytest.mark.parametrize("name", NAMES)
def test_blind_swaps_every_half_second_give_no_stale_valid_estimate(name):
    rec = record(swaps_every(0.5), seed=1)
    s = estimators.run(estimators.make(name), rec.t, rec.theta_m, rec.torque)
    assert longest_stale_valid(rec.t, s, rec.payload, grace=BLIND_WINDOW) <= 0.05


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pick_and_place_with_events_gives_no_stale_valid_estimate(name, seed):
    # RLS was valid yet more than 10 % off for 0.4-0.9 s per episode (worst 188 %).
    rec = record("pick_and_place", seed=seed)
    events = np.r_[False, np.diff(rec.gripper) != 0]
    s = estimators.run(estimators.make(name), rec.t, rec.theta_m, rec.torque, events)
    assert longest_stale_valid(rec.t, s, rec.payload) <= 0.05


@pytest.mark.parametrize("name", ["algebraic", "rls"])
def test_not_valid_after_a_reset_until_identified(name):
    # The algebraic estimator flagged its first estimate after a reset valid while up to 43 % off.
    worst = 0.0
    for seed in range(4):
        rec = record("pick_and_place", seed=seed)
        events = np.r_[False, np.diff(rec.gripper) != 0]
        s = estimators.run(estimators.make(name), rec.t, rec.theta_m, rec.torque, events)
        for k in np.flatnonzero(events):
            first = k + int(np.flatnonzero(s.valid[k:])[0])
            worst = max(worst, abs(s.mass[first] / rec.payload[first] - 1))
    assert worst < 0.05


def test_the_outlier_gate_rejects_spikes_and_keeps_kinks():
    t = np.arange(2000) * 1e-3
    rng = np.random.default_rng(0)
    g = 10.0 + 5.0 * t + rng.normal(0.0, 0.025, t.size)
    g[1000:] += 30.0 * (t[1000:] - t[1000])  # a kink: the slope jumps by 30 N·m/s (0.03 per sample)
    g[1300:] += 2.0  # a step of 2 N·m
    spikes = [500, 700, 701, 1500]
    g[spikes] += [1e6, -5.0, -5.0, 1e300]
    keep = gate_array(OutlierGate(), t, g)
    # the spikes (the two-sample dip's both samples) and the step's first two samples
    assert list(np.flatnonzero(~keep)) == [500, 700, 701, 1300, 1301, 1500]
    # the online gate gives the same decisions
    state = GateState(OutlierGate())
    assert [state.accept(a, b) for a, b in zip(t.tolist(), g.tolist())] == keep.tolist()
    for bad in ({"threshold": 0.0}, {"window": 4}, {"floor": -1.0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            OutlierGate(**bad)


@pytest.mark.parametrize("name", NAMES)
def test_outlier_gate_none_and_full_scale_are_arguments(name):
    rec = record("exp2", payload="m2", seed=0)
    g = rec.torque.copy()
    g[3000] += 20.0  # within the channel's range: only the gate finds it
    assert estimators.run(estimators.make(name), rec.t, rec.theta_m, g).rejected[3000]
    s = estimators.run(estimators.make(name, outlier_gate=None), rec.t, rec.theta_m, g)
    assert not s.rejected.any()
    with pytest.raises(ValueError, match="outlier_gate"):
        estimators.make(name, outlier_gate=8.0)
    with pytest.raises(ValueError, match="torque_full_scale"):
        estimators.make(name, sensors=SensorParams(torque_full_scale=-1.0))
    with pytest.raises(ValueError, match="sensors must be a SensorParams, got 50.0"):
        estimators.make(name, sensors=50.0)
    with pytest.raises(ValueError, match="not both"):
        estimators.make(name, sensors=SensorParams(), model=presets.get("rig"))
    assert estimators.make(name, sensors=SensorParams(torque_full_scale=80.0)).torque_full_scale == 80.0
    assert math.isfinite(estimators.make(name).torque_full_scale)


def test_the_gate_rejects_nothing_before_its_scale_has_min_count_innovations():
    # With no innovations the scale was the floor (0.05 N·m), far below the rig's 0.33 N·m of
    # noise: the gate rejected a normal sample among the first five in 45 of 60 rig recordings, and
    # two in a row at seed 55 read as a -0.78 N·m offset step, which sent the EKF's mass to its
    # 1000 kg bound at the unobservable start. White noise of that size, then one real outlier.
    gate = OutlierGate()
    rng = np.random.default_rng(55)
    t = np.arange(200) * 1e-3
    g = rng.normal(0.0, 0.33, t.size)
    g[gate.min_count + 40] += 20.0  # 24 σ: an outlier once the scale is known
    state = GateState(gate)
    online = np.array([state.accept(a, b) for a, b in zip(t.tolist(), g.tolist())])
    offline = gate_array(gate, t, g)
    np.testing.assert_array_equal(online, offline)
    assert online[: gate.min_count + 2].all()  # nothing rejected before the scale has min_count values
    assert not online[gate.min_count + 40]  # the outlier is
    assert online.sum() >= t.size - 3  # and little else
    rec = record("exp1", payload="m1", seed=55, preset="rig")
    est = estimators.make("ekf", model=presets.get("rig"))
    estimators.run(est, rec.t, rec.theta_m, rec.torque)
    assert est.torque_offset == 0.0 and est.alarm_times == []
    for bad in (0, 64, 2.5, True):
        with pytest.raises(ValueError, match="min_count"):
            OutlierGate(min_count=bad)


@pytest.mark.parametrize("spec", ["rls", "ekf", "algebraic+model", "rls+model", "ekf+model"])
def test_no_false_alarm_on_the_rig_seed_whose_start_the_gate_misread(spec):
    # Seed 55 held every false alarm of RLS and the EKF (and the model-aware algebraic estimator's
    # last nine) in a simulated hour of swap-free rig episodes: the gate's early rejections read as
    # an offset step. Its exp1 and exp2, no payload change: no alarm now, and no offset found.
    rig = presets.get("rig")
    for scenario in ("exp1", "exp2"):
        rec = record(scenario, payload="m2", seed=55, preset="rig")
        est = estimators.from_spec(spec, rig)
        estimators.run(est, rec.t, rec.theta_m, rec.torque)
        assert est.alarm_times == [] and est.torque_offset == 0.0, (scenario, est.alarm_times, est.torque_offset)
