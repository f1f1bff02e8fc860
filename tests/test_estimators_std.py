"""``Estimate.std``: the standard error of the mass, checked by Monte Carlo and on the rig's data."""

import math

import numpy as np
import pytest
from _estimator_cases import PAPER_CASES, calibration

import estimators
from estimators.algebraic import AlgebraicTuning
from estimators.algebraic_equations import Window
from estimators.algebraic_offline import advance
from flexarm_env import record
from flexarm_env.params import LinkParams, SensorParams

ENCODER_STD = 2 * math.pi / 20000 / math.sqrt(12.0)  # a 20000-count encoder's quantization
TIMES = (0.5, 1.0, 2.0, 4.0, 7.5)  # s


@pytest.fixture(scope="module")
def servo_exp2():
    """exp2/m2 through the servo drive, noise-free: Monte Carlo adds the noise under test."""
    return record("exp2", payload="m2", noise=False)


def _monte_carlo(rec, torque_std, angle_std, runs=120):
    """Empirical std of the algebraic estimate at :data:`TIMES`, and the reported std there."""
    # the estimator's angle noise is its encoder's quantization: a resolution of sqrt(12) angle_std
    # (none without quantization); no tare bias
    sensors = (
        SensorParams(torque_bias_std=0.0, encoder_counts=round(2 * math.pi / (math.sqrt(12.0) * angle_std)))
        if angle_std
        else SensorParams(torque_bias_std=0.0, quantize=False)
    )
    kwargs = {"detector": None, "sensors": sensors, "tuning": AlgebraicTuning(max_quantization_span=1.0)}
    idx = np.searchsorted(rec.t, TIMES)
    rng = np.random.default_rng(0)
    masses, stds = [], []
    for _ in range(runs):
        th = rec.theta_m + rng.normal(0.0, angle_std, rec.t.size) if angle_std else rec.theta_m
        g = rec.torque + rng.normal(0.0, torque_std, rec.t.size) if torque_std else rec.torque
        s = estimators.run(estimators.make("algebraic", **kwargs), rec.t, th, g)
        masses.append(s.mass[idx])
        stds.append(s.std[idx])
    return np.std(masses, axis=0, ddof=1), np.mean(stds, axis=0)


def test_algebraic_std_is_the_spread_of_the_estimate_under_white_torque_noise(servo_exp2):
    # The eq. (10) residual integrates the torque noise twice (q = ∫∫ τ² Γ): it is strongly
    # autocorrelated, and the std follows the noise through the filters instead of counting samples.
    empirical, reported = _monte_carlo(servo_exp2, 0.025, 0.0)
    np.testing.assert_allclose(reported / empirical, 1.0, atol=0.25)


def test_algebraic_std_is_the_spread_of_the_estimate_under_white_angle_noise(servo_exp2):
    empirical, reported = _monte_carlo(servo_exp2, 0.0, 1e-4)
    np.testing.assert_allclose(reported / empirical, 1.0, atol=0.25)


def test_a_naive_iid_residual_variance_would_be_badly_overconfident(servo_exp2):
    # The textbook LS standard error, s² (ΦᵀWΦ)⁻¹ with s² the residual variance per sample, treats
    # the 1000 samples per second as independent: it claims a spread far below the true one.
    rec = servo_exp2
    empirical, _ = _monte_carlo(rec, 0.025, 0.0, runs=60)
    link = LinkParams()
    rng = np.random.default_rng(1)
    g = rec.torque + rng.normal(0.0, 0.025, rec.t.size)
    theta = rec.theta_m - g / link.stiffness
    arr = advance(
        Window(0.0), rec.t, theta, g, np.cos(theta), np.sin(theta), 0.0, link.length**2, link.gravity * link.length
    )
    naive = []
    for k in np.searchsorted(rec.t, TIMES):
        phi = np.stack([arr["a"][: k + 1], arr["e"][: k + 1]], axis=1)
        fit, *_ = np.linalg.lstsq(phi, arr["q"][: k + 1], rcond=None)
        resid = arr["q"][: k + 1] - phi @ fit
        s2 = resid @ resid / (k + 1 - 2)
        naive.append(math.sqrt(s2 * np.linalg.inv(phi.T @ phi)[0, 0]))
    assert np.all(np.array(naive) < 0.2 * empirical)


@pytest.mark.parametrize("name", estimators.available())
def test_std_covers_the_error_where_the_noise_model_holds(name):
    # White torque and encoder noise of the estimators' default levels, no tare bias, no
    # quantization: the noise model exactly. Over the valid samples, |m̂ − m| <= 2 std for about
    # 95 % of them (the EKF's random walks and process noise make it conservative).
    inside = count = 0
    for payload in ("m1", "m2", "m3"):
        rec = record("exp2", payload=payload, noise=False)
        rng = np.random.default_rng(int(payload[1]))
        th = rec.theta_m + rng.normal(0.0, ENCODER_STD, rec.t.size)
        g = rec.torque + rng.normal(0.0, 0.025, rec.t.size)
        kwargs = {"sensors": SensorParams(torque_bias_std=0.0)}
        if name != "rls":
            kwargs["tuning"] = estimators.classes()[name].tuning_type(max_quantization_span=1.0)
        s = estimators.run(estimators.make(name, **kwargs), rec.t, th, g)
        inside += int((s.valid & (np.abs(s.mass - rec.payload) <= 2.0 * s.std)).sum())
        count += int(s.valid.sum())
    assert count > 0.9 * 3 * rec.t.size
    assert 0.90 <= inside / count <= 0.98, inside / count


def test_algebraic_std_is_calibrated_on_noisy_paper_tier_episodes():
    # The rig's sensors: noise, tare bias drawn per episode, encoder and ADC quantization, servo
    # drive. Late in a window the tare bias dominates the error, so each episode counts about
    # once: 72 episodes (8 per paper case) keep the coverage's own spread near 2.5 %. The full
    # 200-episode figures, for every estimator: ``python tests/_estimator_cases.py calibrate 200``.
    result = calibration("algebraic", 8 * len(PAPER_CASES), first_seed=5000)
    assert 0.90 <= result["coverage"] <= 0.98, result


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="200 episodes: RLS 0.894 (exp3 m2/m3 after the hit), EKF 0.988 (conservative on exp1, exp2): "
    "docs/estimators.md",
)
@pytest.mark.parametrize("name", ["rls", "ekf"])
def test_baselines_std_is_calibrated_on_noisy_paper_tier_episodes(name):
    result = calibration(name, 8 * len(PAPER_CASES), first_seed=5000)
    assert 0.90 <= result["coverage"] <= 0.98, result


def test_std_is_nan_before_the_first_estimate_and_held_with_the_mass():
    rec = record("exp1", payload="m2", seed=0)
    for name in estimators.available():
        s = estimators.run(estimators.make(name), rec.t, rec.theta_m, rec.torque)
        first = int(np.flatnonzero(s.valid)[0])
        assert np.isnan(s.std[:first]).all() and np.isnan(s.mass[:first]).all()
        assert (s.std[s.valid] > 0).all() and np.isfinite(s.std[s.valid]).all()
        held = ~s.valid & (np.arange(s.t.size) > first)
        prev = np.maximum.accumulate(np.where(s.valid, np.arange(s.t.size), 0))
        np.testing.assert_array_equal(s.std[held], s.std[prev[held]])
