"""The RLS estimator given the tier's model (``estimators.make("rls", model=presets.get("rig"))``).

Against theory: without a model it is the paper's RLS, number for number; the paper tier's model
(no beam mass, an ideal gauge channel) gives it back too; on the exact beam with mass it reads the
static payload ``M + Mb/2`` where the massless fit reads between the first mode's mass and the
static one; and its standard error covers the error on noisy rig episodes.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
from _estimator_cases import NOISE_FREE

import estimators
from estimators.beam_model import BeamTerms, first_mode_alpha
from estimators.rls import RLSTuning
from flexarm_env import presets, record
from flexarm_env.params import SensorParams
from flexarm_env.recording import Recording

RIG = presets.get("rig")
MB = RIG.link.beam_mass  # 0.30 kg


@cache
def _noise_free_rig() -> Recording:
    return record("exp1", payload="m2", preset="rig", noise=False)


def _series(rec: Recording, **kwargs: object) -> estimators.EstimateSeries:
    return estimators.run(estimators.make("rls", **kwargs), rec.t, rec.theta_m, rec.torque)


def _assert_same(a: estimators.EstimateSeries, b: estimators.EstimateSeries) -> None:
    for field in ("mass", "std", "damping", "raw_mass", "raw_std"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    for field in ("valid", "rejected", "reset", "alarm"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)


@cache
def _paper() -> tuple[Recording, estimators.EstimateSeries]:
    """One noisy paper-tier recording and the default (massless) RLS's series on it."""
    rec = record("exp1", payload="m2", seed=0)
    return rec, _series(rec)


def test_without_a_model_it_is_the_paper_rls_with_the_paper_tiers_sensors():
    # Without a model or sensors the estimator assumes SensorParams(), the paper tier's: the same
    # series as with them given, bit for bit (one noisy paper recording).
    rec, default = _paper()
    sensors = SensorParams()
    explicit = {"sensors": SensorParams()}
    assert default.valid.mean() > 0.5
    _assert_same(_series(rec, model=None, **explicit), default)
    est = estimators.make("rls")
    assert not est.model_aware and est.sensors == sensors and est.beam_terms is None and est.alignment is None


def test_the_paper_tiers_model_gives_the_massless_rls_back():
    # beam_mass 0 (kθ = km = 0), infinite bandwidth and no delay (the alignment is the identity),
    # the paper tier's sensors and no bias jumps: the model-aware RLS is the massless one.
    paper = presets.get("paper")
    assert paper.link.beam_mass == 0.0 and paper.sensors == SensorParams()
    rec, default = _paper()
    aware = estimators.make("rls", model=paper)
    assert aware.model_aware and aware.alignment is not None and aware.alignment.identity
    _assert_same(estimators.run(aware, rec.t, rec.theta_m, rec.torque), default)


def test_on_the_exact_beam_the_model_aware_rls_reads_the_static_payload():
    # Noise-free rig exp1 (beam of 0.3 kg, three modes, backlash, the gauge's 200 Hz and 0.5 ms),
    # scored against info["payload"] = M + Mb/2. The massless regression has one mass for the
    # weight (M + Mb/2) and the inertia (M + α Mb for the first mode, M + Mb/3 for a rigid
    # rotation): its fit reads between the first mode's mass and the static one, low while the
    # beam moves (measured: up to 0.061 kg low, 77 % of the gap, median 0.009 kg). The model-aware
    # fit has the beam's known terms: measured within 0.0008 kg throughout.
    rec = _noise_free_rig()
    m = float(rec.payload[-1])
    assert np.all(rec.payload == m)
    dynamic = (m - MB / 2) + first_mode_alpha(m - MB / 2, MB) * MB  # M + α Mb
    aware = _series(rec, model=RIG, **NOISE_FREE)
    massless = _series(rec, **NOISE_FREE)
    assert aware.valid.mean() > 0.5 and massless.valid.mean() > 0.5
    assert aware.valid[-1] and abs(aware.mass[-1] / m - 1.0) < 0.01
    aware_err = np.abs(aware.mass - m)[aware.valid]
    assert np.max(aware_err) < 0.01 * m
    low = massless.mass[massless.valid]
    assert np.all(low >= dynamic) and np.all(low <= m)  # between the dynamic and the static mass
    assert m - np.min(low) > 10 * np.max(aware_err)  # the cost of the massless model, measured 80×


def test_beam_terms_start_at_the_prior_and_follow_the_last_valid_estimate():
    est = estimators.make("rls", model=RIG, tuning=RLSTuning(mass_prior=4.0), **NOISE_FREE)
    assert est.beam_terms == BeamTerms.of(RIG.link, 4.0)
    rec = record("exp2", payload="m1", preset="rig", noise=False)
    s = estimators.run(est, rec.t, rec.theta_m, rec.torque, events=(rec.t >= 1.0) & (rec.t < 1.001))
    # the event at 1 s resets the covariance warmup later, at the last valid estimate (1.15 kg)
    assert s.valid[np.searchsorted(rec.t, 0.99)]
    assert est.beam_terms.alpha == pytest.approx(first_mode_alpha(1.15 - MB / 2, MB), rel=1e-3)
    assert not math.isclose(est.beam_terms.alpha, first_mode_alpha(4.0 - MB / 2, MB), rel_tol=1e-3)


def test_the_model_aware_std_covers_the_error_on_rig_episodes():
    # Six noisy rig episodes, exp1 and exp3 (3 s each) with m1-m3, seeds 100-105: the share of
    # valid samples with |m̂ − m| <= 2 std (measured 0.941). The 27-episode figure over all nine
    # paper cases (seeds 0-26) is in docs/estimators.md.
    inside, count = 0, 0
    for i, (scenario, payload) in enumerate((s, p) for s in ("exp1", "exp3") for p in ("m1", "m2", "m3")):
        rec = record(scenario, payload=payload, seed=100 + i, preset="rig")
        s = _series(rec, model=RIG)
        v = s.valid
        assert v.mean() > 0.5, (scenario, payload, v.mean())
        inside += int((v & (np.abs(s.mass - rec.payload) <= 2.0 * s.std)).sum())
        count += int(v.sum())
    assert 0.85 <= inside / count <= 0.99, inside / count


def test_the_hard_tiers_bias_jumps_grow_the_offsets_variance():
    # b in Z is a random walk of the jumps' variance rate · s² per second; without jumps the same std
    hard = presets.get("hard")
    rec = record("exp3", payload="m2", preset="rig", noise=False)
    est = estimators.make("rls", model=hard, **NOISE_FREE)
    estimators.run(est, rec.t, rec.theta_m, rec.torque)
    rate = hard.faults.bias_jump_rate * hard.faults.bias_jump_std**2
    assert est.bias_jump_variance_rate == pytest.approx(rate)
    expected = RIG.sensors.torque_bias_std**2 + rate * (rec.t[-1] - rec.t[0])
    assert est.Z[11, 11] == pytest.approx(expected, rel=1e-9)
    rig_est = estimators.make("rls", model=RIG, **NOISE_FREE)
    estimators.run(rig_est, rec.t, rec.theta_m, rec.torque)
    assert rig_est.Z[11, 11] == pytest.approx(RIG.sensors.torque_bias_std**2, rel=1e-12)


def test_bad_models_are_refused_by_name():
    est = estimators.make("rls", model=RIG)
    assert est.model_aware and est.link == RIG.link and est.sensors == RIG.sensors
    assert est.torque_bias_std == RIG.sensors.torque_bias_std and est.torque_noise_std == RIG.sensors.torque_noise_std
    assert "rls+model" in estimators.specs()
    with pytest.raises(ValueError, match="link or model"):
        estimators.make("rls", model=RIG, link=RIG.link)
    with pytest.raises(ValueError, match="model must be an EnvConfig"):
        estimators.make("rls", model="rig")
    with pytest.raises(ValueError, match="model must be an EnvConfig"):
        estimators.make("rls", model=RIG.link)
