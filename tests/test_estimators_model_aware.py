"""The algebraic estimator given the tier's model (``model=presets.get("rig")``).

Against theory: the first mode's ``α`` against the frequency equation's limits and the plant's
own assumed-modes eigenvalue; the static and dynamic masses on noise-free recordings of the beam
with mass (with and without gravity); the gauge channel's lag against the plant's channel; and
the paper tier's model giving the paper's estimator back, number for number.
"""

from __future__ import annotations

import math
from dataclasses import replace
from functools import cache

import numpy as np
import pytest
from _estimator_cases import NOISE_FREE
from scipy.linalg import eigh

import estimators
from estimators.algebraic import AlgebraicTuning
from estimators.beam_model import HEAVY_ALPHA, BeamTerms, ChannelAlignment, first_mode_alpha, frequency_equation
from flexarm_env import presets, record
from flexarm_env.beam import BeamModel
from flexarm_env.config import EnvConfig
from flexarm_env.params import FaultParams, LinkParams, MotorParams, SensorParams
from flexarm_env.recording import Recording
from flexarm_env.sensors import TorqueChannel

RIG = presets.get("rig")
MB = RIG.link.beam_mass  # 0.30 kg


# ---------------------------------------------------------------------- α of the first mode
def test_alpha_has_the_frequency_equations_limits():
    # no payload: the clamped-free beam, λ1 = 1.8751 (1 + cos λ cosh λ = 0), α = 3/λ1⁴
    assert first_mode_alpha(0.0, 1.0) == pytest.approx(3.0 / 1.8751040687119611**4, rel=1e-12)
    assert first_mode_alpha(0.0, 1.0) == pytest.approx(0.2427, abs=1e-4)
    # a heavy payload: the static tip-load shape's Rayleigh quotient, 33/140
    assert HEAVY_ALPHA == 33.0 / 140.0
    assert first_mode_alpha(1e4, 1.0) == pytest.approx(33.0 / 140.0, rel=1e-5)
    # in between it falls monotonically, and λ1 solves the equation
    ratios = np.array([0.0, 0.1, 1.0, 3.0, 10.0, 100.0])
    alphas = np.array([first_mode_alpha(r, 1.0) for r in ratios])
    assert np.all(np.diff(alphas) < 0) and np.all(alphas > HEAVY_ALPHA)
    for r, a in zip(ratios, alphas):
        lam = (3.0 / (a + r)) ** 0.25
        assert abs(frequency_equation(lam, r)) < 1e-9
    for bad in ({"tip_mass": -1.0, "beam_mass": 1.0}, {"tip_mass": 1.0, "beam_mass": 0.0}):
        with pytest.raises(ValueError, match=next(k for k, v in bad.items() if v <= 0)):
            first_mode_alpha(**bad)


@pytest.mark.parametrize("tip_mass", [0.35, 1.0, 2.78, 4.85])
def test_alpha_matches_the_plants_first_mode(tip_mass):
    # An independent reference: the plant's own assumed modes (flexarm_env.beam, three modes),
    # base clamped: K φ = ω² M φ on [θt, r2, r3]. The first-mode mass c / (ω² l²) is M + α Mb.
    link = RIG.link
    model = BeamModel(link, MotorParams())
    mass = model.mass_matrix(tip_mass)[1:, 1:]
    stiffness = model.stiffness_matrix[1:, 1:]
    omega2 = eigh(stiffness, mass, eigvals_only=True)[0]
    plant_alpha = (link.stiffness / (omega2 * link.length**2) - tip_mass) / link.beam_mass
    assert first_mode_alpha(tip_mass, link.beam_mass) == pytest.approx(plant_alpha, abs=2e-4)


def test_beam_terms_vanish_without_beam_mass_and_are_the_rigid_inertias_with_it():
    terms = BeamTerms.of(LinkParams(), 1.69)
    assert terms.k_theta == 0.0 and terms.k_motor == 0.0
    terms = BeamTerms.of(RIG.link, 1.69)
    l2 = RIG.link.length**2
    assert terms.alpha == pytest.approx(first_mode_alpha(1.69 - MB / 2, MB))
    # kθ: static (Mb/2) minus dynamic (α Mb) mass; kθ − km: the rigid beam's Mb/3 below the static Mb/2
    assert terms.k_theta / l2 == pytest.approx((0.5 - terms.alpha) * MB)
    assert (terms.k_theta - terms.k_motor) / l2 == pytest.approx(MB / 6)


# ---------------------------------------------------------------------- the gauge channel's lag
def test_channel_alignment_is_the_plants_gauge_filter_and_delay():
    # A signal through flexarm_env.sensors.TorqueChannel without noise, bias, mains, ADC or faults,
    # and through ChannelAlignment: the same numbers (the filter starts at 0, as the channel's does).
    sensors = replace(RIG.sensors, torque_noise_std=0.0, quantize=False, mains_amplitude=0.0, torque_delay=0.0017)
    channel = TorqueChannel(1, sensors, FaultParams())
    channel.start(0, np.random.default_rng(0), 1000, noise=False)
    align = ChannelAlignment(sensors)
    t = np.arange(400) * sensors.dt
    signal = np.sin(2 * np.pi * 7.0 * t) + 0.3 * np.sin(2 * np.pi * 60.0 * t)
    plant = [float(channel.read(np.array([x]), np.array([k]), np.zeros((0, 1)))[0]) for k, x in enumerate(signal)]
    mine = [align.update(float(x)) for x in signal]
    np.testing.assert_allclose(mine[3:], plant[3:], rtol=0, atol=1e-12)
    # the paper tier's channel (no bandwidth limit, no delay) is the identity
    ident = ChannelAlignment(SensorParams())
    assert ident.identity and ident.update(0.123) == 0.123
    with pytest.raises(ValueError, match="sensors"):
        ChannelAlignment("rig")  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ["algebraic", "rls", "ekf"])
def test_the_alignment_runs_on_through_rejected_samples(name):
    # The gauge's filter and delay run on whatever the gauge reads: 30 ms of NaN torque (a
    # dropout), then one saturated reading, in a noisy rig exp1 in motion. The estimator's aligned
    # angle is that of every encoder sample in a row, not one that skips the rejected ones.
    rec = record("exp1", payload="m2", seed=4, preset="rig")
    torque = rec.torque.copy()
    torque[900:930] = np.nan
    torque[1200] = 60.0  # beyond the 50 N·m full scale
    est = estimators.make(name, model=RIG)
    align = ChannelAlignment(RIG.sensors)
    for k, (t, th, g) in enumerate(zip(rec.t.tolist(), rec.theta_m.tolist(), torque.tolist())):
        e = est.update(t, th, g)
        align.update(th)
        if k in (929, 1200):  # the last sample of the dropout and the saturated one: rejected
            assert e.rejected
            assert est.alignment is not None and est.alignment.history[-1] == align.history[-1]
    assert est.alignment.y == align.y and est.alignment.history == align.history


# ---------------------------------------------------------------------- the estimator
def test_make_takes_a_model_and_refuses_bad_ones():
    est = estimators.make("algebraic", model=RIG)
    assert est.model_aware and est.link == RIG.link and est.sensors == RIG.sensors
    assert est.torque_bias_std == RIG.sensors.torque_bias_std  # the rig's tare bias, not the paper's
    massless = estimators.make("algebraic")
    assert not massless.model_aware and massless.sensors == SensorParams()
    with pytest.raises(ValueError, match="link or model"):
        estimators.make("algebraic", model=RIG, link=RIG.link)
    with pytest.raises(ValueError, match="model must be an EnvConfig"):
        estimators.make("algebraic", model="rig")
    with pytest.raises(ValueError, match="payload_hint"):
        AlgebraicTuning(payload_hint=0.0)


def test_the_paper_tiers_model_gives_the_paper_estimator_back():
    # Mb = 0 and a channel without lag: the model-aware estimator is the paper's, number for number
    rec = record("exp2", payload="m2", seed=0)
    paper = estimators.run(estimators.make("algebraic"), rec.t, rec.theta_m, rec.torque)
    aware = estimators.run(estimators.make("algebraic", model=presets.get("paper")), rec.t, rec.theta_m, rec.torque)
    np.testing.assert_allclose(aware.mass, paper.mass, rtol=1e-9, equal_nan=True)
    np.testing.assert_allclose(aware.std, paper.std, rtol=1e-9, equal_nan=True)
    np.testing.assert_array_equal(aware.valid, paper.valid)


def _rig(gravity: float = RIG.link.gravity) -> EnvConfig:
    return replace(RIG, link=replace(RIG.link, gravity=gravity))


@cache
def _exact(scenario: str, payload: str, gravity: float = RIG.link.gravity) -> Recording:
    return record(scenario, payload=payload, config=_rig(gravity), motor="ideal", noise=False)


def _errors(config: EnvConfig, rec: Recording, model: bool, **extra: object) -> tuple[np.ndarray, float]:
    kwargs = {"model": config, **extra} if model else dict(extra)
    s = estimators.run(estimators.make("algebraic", **NOISE_FREE, **kwargs), rec.t, rec.theta_m, rec.torque)
    return (s.mass - rec.payload)[s.valid], float(s.valid.mean())


@pytest.mark.parametrize("scenario", ["exp1", "exp2"])
@pytest.mark.parametrize("payload", ["m1", "m3"])
def test_on_the_exact_beam_the_model_aware_estimate_is_the_static_payload_in_motion(scenario, payload):
    # Noise-free rig recordings (beam of 0.3 kg, three modes, backlash, the gauge's 200 Hz and
    # 0.5 ms): scored against info["payload"] = M + Mb/2. Moving, the massless fit sees the beam's
    # dynamic mass, which lies below the static one (M + α Mb for the first mode, M + Mb/3 for a
    # rigid rotation): it reads low, by up to 0.2 Mb (measured: max 0.061-0.076 kg, median
    # 0.005-0.021 kg). The model-aware fit knows both masses: measured max 0.0004-0.0070 kg.
    rec = _exact(scenario, payload)
    aware, aware_valid = _errors(RIG, rec, True)
    massless, _ = _errors(RIG, rec, False)
    assert aware_valid > 0.6
    assert np.max(np.abs(aware)) < 0.01 and np.median(np.abs(aware)) < 0.001
    assert np.median(massless) < -0.004 and np.min(massless) < -0.15 * MB  # low: the dynamic mass
    assert np.max(np.abs(aware)) < 0.2 * np.max(np.abs(massless))


def test_at_rest_both_read_the_static_mass_half_the_beam_above_the_tip_mass():
    # exp3 at rest, horizontal: gravity alone loads the gauge, as the tip mass M + Mb/2 (the beam's
    # weight acts at its middle). Both kinds end on info["payload"], 0.15 kg above the tip mass M.
    rec = _exact("exp3", "m2")
    for model in (False, True):
        kwargs = {"model": RIG} if model else {}
        s = estimators.run(estimators.make("algebraic", **NOISE_FREE, **kwargs), rec.t, rec.theta_m, rec.torque)
        assert s.valid[-1] and s.mass[-1] == pytest.approx(rec.payload[-1], abs=1e-4)
        assert s.mass[-1] - (rec.payload[-1] - MB / 2) == pytest.approx(MB / 2, abs=1e-4)


def test_without_gravity_the_dynamics_alone_give_the_static_payload():
    # g = 0: no weight, so the mass is identified through the beam's dynamics alone, where the
    # static mass M + Mb/2 appears only through the known terms (1/2 − α) Mb and (1/3 − α) Mb.
    # One window over the whole record (no periodic restart, which would start windows in the
    # move): exact to 1e-4 kg (measured 3e-5); the massless fit is off by tenths of a kilogram.
    # This pins the rigid rotation's terms (without the θm'' term, km = 0: 0.029 kg off); α itself
    # moves the fit little here (α = 0.25 instead of 0.236: 6e-5 kg) and is tested against the plant above.
    config = _rig(0.0)
    rec = _exact("exp1", "m1", 0.0)
    aware, valid = _errors(config, rec, True, tuning=AlgebraicTuning(reset_period=None))
    massless, _ = _errors(config, rec, False, tuning=AlgebraicTuning(reset_period=None))
    assert valid > 0.2  # valid once the dynamics have identified the mass
    assert np.max(np.abs(aware)) < 1e-4
    assert np.median(np.abs(massless)) > 0.1


def test_a_change_of_payload_renews_alpha_from_the_last_valid_estimate():
    est = estimators.make("algebraic", model=RIG, tuning=AlgebraicTuning(payload_hint=4.0))
    assert est.beam_terms.alpha == pytest.approx(first_mode_alpha(4.0 - MB / 2, MB))
    rec = _exact("exp3", "m1")
    estimators.run(est, rec.t, rec.theta_m, rec.torque)
    # the windows' periodic restarts take α at the payload identified (1.15 kg), not the hint
    assert est.beam_terms.alpha == pytest.approx(first_mode_alpha(1.15 - MB / 2, MB), rel=1e-4)
    assert not math.isclose(est.beam_terms.alpha, first_mode_alpha(4.0 - MB / 2, MB), rel_tol=1e-4)


# ---------------------------------------------------------------------- honest std on the rig
@pytest.mark.parametrize("scenario", ["exp1", "exp2", "exp3"])
def test_on_a_rig_episode_the_massless_std_misses_and_the_model_aware_one_covers(scenario):
    # One noisy rig episode per experiment (m2, seed 0), both kinds side by side: the share of
    # valid samples within 2 std. Measured: massless 0.318 / 0.698 / 0.115 (exp1 / exp2 / exp3),
    # model-aware 1.000 / 0.997 / 1.000: the cost of the paper's assumption. (Valid from 0.5 s on:
    # massless 0.877 / 0.949 / 1.000, model-aware 0.798 / 0.926 / 1.000; the valid-share target is
    # over many episodes, in the slow test below.)
    rec = record(scenario, payload="m2", seed=0, preset="rig")
    share = {}
    for model in (False, True):
        kwargs = {"model": RIG} if model else {}
        s = estimators.run(estimators.make("algebraic", **kwargs), rec.t, rec.theta_m, rec.torque)
        v = s.valid
        assert v.sum() > 0.5 * v.size, (model, v.mean())
        share[model] = float(np.mean(np.abs(s.mass - rec.payload)[v] <= 2 * s.std[v]))
    assert share[True] >= 0.90 and share[False] < 0.80, share


@pytest.mark.slow
def test_the_model_aware_std_is_calibrated_on_rig_episodes():
    # 27 rig episodes (3 per paper case, seeds 5000-5026, none of those of the docs' figures):
    # coverage in 0.90-0.98 and valid for >= 90 % of the samples from 0.5 s on (the paper cases
    # have no payload change). Docs' figures: ``FLEXARM_PRESET=rig python tests/_estimator_cases.py
    # calibrate 27 algebraic algebraic+model``.
    from _estimator_cases import calibration

    result = calibration("algebraic", 27, first_seed=5000, preset="rig", model=RIG)
    assert 0.90 <= result["coverage"] <= 0.98, result
    assert result["valid_share"] >= 0.90, result


def test_the_hard_tiers_bias_jumps_widen_the_std_as_they_accumulate():
    # The hard tier's gauge takes permanent offset steps N(0, s²) at rate r: after t seconds the
    # offset's variance has grown by r s² t. At rest and horizontal a constant offset b moves the
    # fit of m by b / (g l) (q gains b τ⁴/12, the gravity regressor g l τ⁴/12), so the mass
    # variance grows by r s² t / (g l)² over the rig's (same recording, same link and sensors).
    hard = presets.get("hard")
    faults = hard.faults
    assert faults.bias_jump_rate > 0
    rec = _exact("exp3", "m2")
    runs = {}
    for name, config in (("rig", RIG), ("hard", hard)):
        est = estimators.make("algebraic", model=config, **NOISE_FREE)
        runs[name] = estimators.run(est, rec.t, rec.theta_m, rec.torque)
    k = int(np.searchsorted(rec.t, 0.15))  # at rest before the hit, horizontal, in the first window
    assert runs["rig"].valid[k] and runs["hard"].valid[k]
    gl = RIG.link.gravity * RIG.link.length
    theta = rec.theta_m[k] - rec.torque[k] / RIG.link.stiffness
    expected = faults.bias_jump_rate * faults.bias_jump_std**2 * (rec.t[k] - rec.t[0]) / (gl * math.cos(theta)) ** 2
    grown = runs["hard"].std[k] ** 2 - runs["rig"].std[k] ** 2
    assert grown == pytest.approx(expected, rel=0.01)
    # the rig has no bias jumps: its std is the one of the model without faults
    no_faults = replace(hard, faults=FaultParams())
    est = estimators.make("algebraic", model=no_faults, **NOISE_FREE)
    np.testing.assert_array_equal(estimators.run(est, rec.t, rec.theta_m, rec.torque).std, runs["rig"].std)


def test_the_detectors_floor_follows_the_models_tare_bias():
    # The algebraic detector's fixed floor is 1.25 times the tare bias the estimator assumes: the
    # paper tier's 0.0125 N·m, the rig's 0.0625 N·m given its model. On a noisy rig exp1 (no
    # payload change), the paper's floor sets off a false alarm mid-move (the rig's 0.05 N·m bias
    # left in the window's residual); the rig's own floor does not.
    from estimators.algebraic import FLOOR_PER_BIAS

    assert estimators.make("algebraic").residual_floor == pytest.approx(FLOOR_PER_BIAS * 0.01) == 0.0125
    aware = estimators.make("algebraic", model=RIG)
    assert aware.residual_floor == pytest.approx(FLOOR_PER_BIAS * RIG.sensors.torque_bias_std)
    assert estimators.make("algebraic", model=RIG, tuning=AlgebraicTuning(residual_floor=0.02)).residual_floor == 0.02
    quiet = SensorParams(torque_bias_std=0.0)
    assert estimators.make("algebraic", sensors=quiet).residual_floor == 0.0125  # never below the paper's
    rec = record("exp1", payload="m1", seed=0, preset="rig")
    estimators.run(aware, rec.t, rec.theta_m, rec.torque)
    paper_floor = estimators.make("algebraic", model=RIG, tuning=AlgebraicTuning(residual_floor=0.0125))
    estimators.run(paper_floor, rec.t, rec.theta_m, rec.torque)
    assert aware.alarm_times == [] and len(paper_floor.alarm_times) >= 1, (aware.alarm_times, paper_floor.alarm_times)
