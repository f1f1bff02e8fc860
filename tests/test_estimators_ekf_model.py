"""The EKF given the tier's model (``estimators.make("ekf", model=presets.get("rig"))``).

Against theory: the paper tier's model (no beam mass, an ideal gauge channel) gives the massless
filter back; the analytic tangent of the ψ model equals its finite differences; on the exact
beam with mass it reads the static payload ``M + Mb/2`` where the massless filter reads low; its
standard error covers the error on noisy rig episodes; given the model the mass's variance only
falls between resets (the model's payload does not diffuse); the offset state follows the model's
drift and bias jumps.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
from _estimator_cases import NOISE_FREE

import estimators
from estimators.beam_model import BeamTerms, first_mode_alpha
from estimators.ekf import MASSLESS_MASS_RANDOM_WALK, EKFTuning
from flexarm_env import presets, record
from flexarm_env.params import SensorParams
from flexarm_env.recording import Recording

RIG = presets.get("rig")
MB = RIG.link.beam_mass  # 0.30 kg


@cache
def _noise_free_rig() -> Recording:
    return record("exp1", payload="m2", preset="rig", noise=False)


def _series(rec: Recording, **kwargs: object) -> estimators.EstimateSeries:
    return estimators.run(estimators.make("ekf", **kwargs), rec.t, rec.theta_m, rec.torque)


def test_the_paper_tiers_model_gives_the_massless_filter_back():
    # beam_mass 0: kθ = km = 0, so κ = 0, J = m l² and ψ = θt; the alignment is the identity and
    # the offset has no drift and no jumps. The ψ kernel computes the tip's acceleration from
    # Γ − b directly instead of c (θm − θt), so the numbers agree to rounding, not bit for bit:
    # the rounding of one step, carried through 3000 filter updates, measured 2.6e-9 relative on
    # the mass and 1.4e-7 on its std.
    paper = presets.get("paper")
    assert paper.link.beam_mass == 0.0 and paper.sensors == SensorParams()
    rec = record("exp1", payload="m2", seed=0)
    default = _series(rec)
    # given a model the mass follows no random walk; with the massless filter's it is that filter
    aware_est = estimators.make("ekf", model=paper, tuning=EKFTuning(mass_random_walk=MASSLESS_MASS_RANDOM_WALK))
    assert aware_est.model_aware and aware_est.alignment is not None and aware_est.alignment.identity
    assert aware_est.bias_variance_rate == 0.0 and aware_est.beam_terms == BeamTerms(0.0, paper.link.length, 0.0)
    aware = estimators.run(aware_est, rec.t, rec.theta_m, rec.torque)
    assert default.valid.mean() > 0.5
    np.testing.assert_array_equal(aware.valid, default.valid)
    np.testing.assert_allclose(aware.mass, default.mass, rtol=1e-7)
    np.testing.assert_allclose(aware.std, default.std, rtol=1e-6)


@pytest.mark.parametrize("estimate_damping", [False, True])
def test_the_analytic_tangent_of_the_beam_model_equals_its_finite_differences(estimate_damping):
    # A state in motion, off vertical, with a torque ramp (Γ' enters θ' through κ) and an offset.
    est = estimators.make("ekf", model=RIG, tuning=EKFTuning(estimate_damping=estimate_damping, mass_prior=0.8))
    kappa = est.beam_terms.k_motor / ((0.8 - MB / 6) * RIG.link.length**2)
    assert 0.02 < kappa < 0.5  # κ = km / J: 0.039 here, so the terms of κ are exercised
    x = est.x.copy()
    x[0], x[1], x[2], x[est.i_bias] = 0.7, 0.4, math.log(0.8), 0.2
    if estimate_damping:
        x[3] = 0.05
    args = (x, 0.0, 1e-3, 6.0, 6.3)
    analytic = est.jacobian_analytic(*args)
    fd = est.jacobian_fd(*args)
    np.testing.assert_allclose(analytic, fd, rtol=1e-5, atol=1e-8)


def test_on_the_exact_beam_the_model_aware_filter_reads_the_static_payload():
    # Noise-free rig exp1 (beam of 0.3 kg, three modes, backlash, the gauge's 200 Hz and 0.5 ms),
    # scored against info["payload"] = M + Mb/2. The massless filter has one mass for the weight
    # and the inertia and reads between the first mode's mass and the static one while the beam
    # moves (measured: up to 0.068 kg low, 86 % of the gap); the model-aware filter has the beam's
    # known terms and the gauge's lag (measured: within 0.0016 kg).
    rec = _noise_free_rig()
    m = float(rec.payload[-1])
    assert np.all(rec.payload == m)
    aware = _series(rec, model=RIG, **NOISE_FREE)
    massless = _series(rec, **NOISE_FREE)
    assert aware.valid.mean() > 0.5 and massless.valid.mean() > 0.5
    assert aware.valid[-1] and abs(aware.mass[-1] / m - 1.0) < 0.005
    aware_err = np.abs(aware.mass - m)[aware.valid]
    assert np.max(aware_err) < 0.005 * m
    dynamic = (m - MB / 2) + first_mode_alpha(m - MB / 2, MB) * MB  # M + α Mb
    low = massless.mass[massless.valid]
    assert np.all(low >= dynamic) and np.all(low <= m)  # between the dynamic and the static mass
    assert m - np.min(low) > 10 * np.max(aware_err)  # the cost of the massless model, measured 42×


def test_the_model_aware_std_covers_the_error_on_rig_episodes():
    # Six noisy rig episodes, exp1 and exp3 (3 s each) with m1-m3, seeds 100-105: the share of
    # valid samples with |m̂ − m| <= 2 std. The 200-episode figures are in docs/estimator_scores.md.
    inside, count = 0, 0
    for i, (scenario, payload) in enumerate((s, p) for s in ("exp1", "exp3") for p in ("m1", "m2", "m3")):
        rec = record(scenario, payload=payload, seed=100 + i, preset="rig")
        s = _series(rec, model=RIG)
        v = s.valid
        assert v.mean() > 0.5, (scenario, payload, v.mean())
        inside += int((v & (np.abs(s.mass - rec.payload) <= 2.0 * s.std)).sum())
        count += int(v.sum())
    assert 0.85 <= inside / count <= 0.99, inside / count


def test_given_a_model_the_mass_variance_only_falls_between_resets():
    # The model's payload does not diffuse: its mass state has no process noise, so with no rate
    # state (rig: no leaks) the prediction keeps P_μμ (Φ's μ row is e_μ) and each update lowers it.
    # The massless filter's random walk raises it where the data say little (at rest at 90°).
    rec = record("exp1", payload="m2", seed=3, preset="rig")
    for kwargs, grows in (({"model": RIG}, False), ({}, True)):
        est = estimators.make("ekf", **kwargs)
        assert est.i_rate is None
        p_mm, resets = [], []
        for k in range(rec.t.size):
            e = est.update(rec.t[k], rec.theta_m[k], rec.torque[k])
            p_mm.append(est.P[2, 2])
            resets.append(e.reset or e.rejected)
        rises = np.diff(p_mm) > 1e-15 * np.asarray(p_mm[:-1])
        rises &= ~np.asarray(resets[1:])
        assert bool(rises.any()) == grows, (kwargs, int(rises.sum()))


def test_the_offset_state_follows_the_models_drift_and_bias_jumps():
    # q_b = (drift² + rate · std²) h per sample: the rate of each tier. Over a noise-free rig exp3
    # (3 s at rest) the update can only shrink P_bb and the prediction adds q_b h: on rig it ends
    # below its initial σb², on hard above it and below σb² + rate · T (measured 0.0018 and 0.0053).
    hard = presets.get("hard")
    est = estimators.make("ekf", model=hard)
    rate = hard.sensors.torque_drift**2 + hard.faults.bias_jump_rate * hard.faults.bias_jump_std**2
    assert est.bias_variance_rate == pytest.approx(rate, rel=1e-12)
    assert estimators.make("ekf", model=RIG).bias_variance_rate == pytest.approx(RIG.sensors.torque_drift**2)
    assert estimators.make("ekf").bias_variance_rate == 0.0
    rec = record("exp3", payload="m2", preset="rig", noise=False)
    rig_est = estimators.make("ekf", model=RIG, **NOISE_FREE)
    hard_est = estimators.make("ekf", model=hard, **NOISE_FREE)
    estimators.run(rig_est, rec.t, rec.theta_m, rec.torque)
    estimators.run(hard_est, rec.t, rec.theta_m, rec.torque)
    p0 = RIG.sensors.torque_bias_std**2
    assert hard.sensors.torque_bias_std**2 == p0
    assert rig_est.P[-1, -1] < p0 < hard_est.P[-1, -1] <= p0 + rate * (rec.t[-1] - rec.t[0])


def test_bad_models_are_refused_by_name():
    est = estimators.make("ekf", model=RIG)
    assert est.model_aware and est.link == RIG.link and est.sensors == RIG.sensors
    assert est.torque_noise_std == RIG.sensors.torque_noise_std
    assert est.torque_full_scale == RIG.sensors.torque_full_scale
    assert "ekf+model" in estimators.specs()
    with pytest.raises(ValueError, match="link or model"):
        estimators.make("ekf", model=RIG, link=RIG.link)
    with pytest.raises(ValueError, match="model must be an EnvConfig"):
        estimators.make("ekf", model="rig")
    with pytest.raises(ValueError, match="beam_mass/2"):
        estimators.make("ekf", model=RIG, tuning=EKFTuning(mass_prior=0.1))
