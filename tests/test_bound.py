"""The Cramér–Rao bound on the payload's standard error (:mod:`estimators.bound`), against theory."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from estimators.bound import (
    bound_from_motion,
    bound_from_regressors,
    mass_std_bound,
    regressors,
    time_to_relative,
    tip_derivatives,
)
from flexarm_env import presets, record
from flexarm_env.params import LinkParams, SensorParams

LINK = LinkParams()
GL = LINK.gravity * LINK.length  # N·m/kg at the horizontal
SIGMA = 0.025  # N·m, the paper tier's white noise
DT = 1e-3


@pytest.fixture(scope="module")
def exp3():
    """exp3/m2 on the paper tier, noise-free: at rest horizontal, a hammer hit at 0.2 s."""
    return record("exp3", payload="m2", preset="paper", noise=False)


def _rest(n, angle=0.0):
    return np.arange(n) * DT, np.full(n, angle)


# ---------------------------------------------------------------------- at rest: analytic
@pytest.mark.parametrize("angle", [0.0, math.radians(30.0)])
def test_rest_with_known_bias_bounds_m_to_sigma_over_gl_root_n(angle):
    t, theta = _rest(400, angle)
    bound = bound_from_motion(t, theta, link=LINK, sensors=SensorParams(torque_noise_std=SIGMA, torque_bias_std=0.0))
    n = np.arange(1, t.size + 1)
    expected = SIGMA / (GL * math.cos(angle) * np.sqrt(n))
    assert bound[0] == pytest.approx(SIGMA / (GL * math.cos(angle)), rel=1e-12)
    np.testing.assert_allclose(bound, expected, rtol=1e-9)


def test_rest_with_the_bias_prior_never_goes_below_the_prior():
    sigma_b = 0.01
    t, theta = _rest(2000)
    bound = bound_from_motion(
        t, theta, link=LINK, sensors=SensorParams(torque_noise_std=SIGMA, torque_bias_std=sigma_b)
    )
    n = np.arange(1, t.size + 1)
    np.testing.assert_allclose(bound, np.sqrt(SIGMA**2 / n + sigma_b**2) / GL, rtol=1e-9)
    assert bound[-1] > sigma_b / GL


def test_rest_with_a_free_bias_does_not_identify_m():
    t, theta = _rest(500)
    bound = bound_from_motion(t, theta, link=LINK, sensors=SensorParams(torque_noise_std=SIGMA), bias_std=math.inf)
    assert np.all(np.isinf(bound))


def test_vertical_rest_does_not_identify_m_even_with_a_known_bias():
    t, theta = _rest(100, math.pi / 2)
    bound = bound_from_motion(t, theta, link=LINK, sensors=SensorParams(torque_bias_std=0.0))
    # cos(π/2) is 6e-17 in floating point: the bound is far beyond any payload, or inf
    assert np.all(bound > 1e12)


def test_two_poses_with_a_free_bias_give_the_two_point_least_squares_variance():
    n1, n2 = 300, 200
    a1, a2 = GL * math.cos(math.radians(10.0)), GL * math.cos(math.radians(60.0))
    t = np.arange(n1 + n2) * DT
    phi = np.r_[np.full(n1, a1), np.full(n2, a2)]
    bound = bound_from_regressors(t, phi, np.zeros_like(t), noise_std=SIGMA, bias_std=math.inf)
    assert np.all(np.isinf(bound[:n1]))
    k = np.arange(1, n2 + 1)  # samples at the second pose so far
    expected = SIGMA * np.sqrt(1.0 / n1 + 1.0 / k) / abs(a1 - a2)
    np.testing.assert_allclose(bound[n1:], expected, rtol=1e-9)


# ---------------------------------------------------------------------- Monte Carlo: least squares attains it
@pytest.mark.parametrize("sigma_b", [math.inf, 0.01])
def test_least_squares_attains_the_bound(exp3, sigma_b):
    """On Γ = m φ + ν θ' + b + e with the recording's φ, least squares' empirical std is the bound."""
    sensors = SensorParams(torque_noise_std=SIGMA)
    phi, psi = regressors(exp3.t, exp3.theta_t, LINK, sensors)
    bound = bound_from_regressors(exp3.t, phi, psi, noise_std=SIGMA, bias_std=sigma_b)
    m, nu, draws = 1.69, 0.2, 500
    rng = np.random.default_rng(2)
    bias = rng.normal(0.0, sigma_b, draws) if math.isfinite(sigma_b) else rng.normal(0.0, 1.0, draws)
    gamma = (m * phi + nu * psi)[:, None] + bias[None, :] + rng.normal(0.0, SIGMA, (phi.size, draws))
    for time in (0.21, 0.3, 1.0, 3.0):
        k = int(np.searchsorted(exp3.t, time)) + 1
        x = np.column_stack([phi[:k], psi[:k], np.ones(k)])
        y = gamma[:k]
        if math.isfinite(sigma_b):  # the prior as a pseudo-observation 0 = b + noise of std σb
            x = np.vstack([x, [0.0, 0.0, SIGMA / sigma_b]])
            y = np.vstack([y, np.zeros((1, draws))])
        fit = np.linalg.lstsq(x, y, rcond=None)[0]
        empirical = np.sqrt(np.mean((fit[0] - m) ** 2))  # the estimator is unbiased: its RMS error is its std
        assert empirical == pytest.approx(bound[k - 1], rel=0.10), time


# ---------------------------------------------------------------------- on a recording
def test_bound_along_a_recording_never_increases_and_is_finite_from_the_start(exp3):
    config = presets.get("paper")
    bound = mass_std_bound(exp3, config)
    assert np.all(np.isfinite(bound))
    assert np.all(np.diff(bound) <= 1e-12 * bound[1:])
    assert bound[-1] < 0.2 * bound[0]
    s = config.sensors
    cos0 = math.cos(exp3.theta_t[0])
    assert bound[0] == pytest.approx(math.hypot(s.torque_noise_std, s.torque_bias_std) / (GL * cos0), rel=1e-9)


def test_the_tier_gives_the_noise_bias_prior_and_channel():
    """On the rig tier (σ = 0.33, σb = 0.05 N·m, 200 Hz, 0.5 ms), at rest: the analytic rest bound."""
    config = presets.get("rig")
    t, theta = _rest(300, math.radians(20.0))
    bound = mass_std_bound(SimpleNamespace(t=t, theta_t=theta), config)
    n = np.arange(1, t.size + 1)
    s, gl = config.sensors, config.link.gravity * config.link.length
    expected = np.sqrt(s.torque_noise_std**2 / n + s.torque_bias_std**2) / (gl * math.cos(math.radians(20.0)))
    np.testing.assert_allclose(bound, expected, rtol=1e-9)


def test_with_a_free_bias_the_recording_identifies_m_once_the_hit_moves_the_arm(exp3):
    sensors = presets.get("paper").sensors
    bound = bound_from_motion(exp3.t, exp3.theta_t, link=LINK, sensors=sensors, bias_std=math.inf)
    moving = np.flatnonzero(np.abs(np.diff(exp3.theta_t)) > 0)[0] + 1
    assert 0.19 < exp3.t[moving] < 0.21  # the hit at 0.2 s
    assert np.all(np.isinf(bound[: moving - 1]))
    assert np.all(np.isfinite(bound[moving + 2 :]))
    finite = bound[moving + 2 :]
    assert np.all(np.diff(finite) <= 1e-12 * finite[1:])


def test_bound_from_t0_is_the_bound_of_the_samples_from_t0(exp3):
    config = presets.get("paper")
    t0 = 0.5
    bound = mass_std_bound(exp3, config, t0=t0)
    k = int(np.searchsorted(exp3.t, t0))
    assert np.all(np.isinf(bound[:k]))
    phi, psi = regressors(exp3.t, exp3.theta_t, config.link, config.sensors)
    alone = bound_from_regressors(
        exp3.t[k:], phi[k:], psi[k:], noise_std=config.sensors.torque_noise_std, bias_std=config.sensors.torque_bias_std
    )
    np.testing.assert_allclose(bound[k:], alone, rtol=1e-9)
    assert bound[-1] > mass_std_bound(exp3, config)[-1]


# ---------------------------------------------------------------------- the regressors
def test_tip_derivatives_of_a_quadratic_are_exact():
    t = np.linspace(0.0, 1.0, 101)
    rate, acc = tip_derivatives(t, 0.3 + 0.5 * t + 1.5 * t**2)
    np.testing.assert_allclose(rate, 0.5 + 3.0 * t, atol=1e-9)
    np.testing.assert_allclose(acc, 3.0, atol=1e-6)


def test_the_channel_delay_delays_the_regressors():
    t = np.arange(200) * DT
    theta = 0.2 * np.sin(2 * math.pi * 3.0 * t)
    phi, psi = regressors(t, theta, LINK, SensorParams())
    phi_d, psi_d = regressors(t, theta, LINK, SensorParams(torque_delay=3 * DT))
    np.testing.assert_allclose(phi_d[3:], phi[:-3], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(psi_d[3:], psi[:-3], rtol=1e-12, atol=1e-12)


def test_the_channel_low_pass_keeps_a_constant():
    t, theta = _rest(50, 0.4)
    phi, psi = regressors(t, theta, LINK, SensorParams(torque_bandwidth=200.0, torque_delay=0.0005))
    np.testing.assert_allclose(phi, GL * math.cos(0.4), rtol=1e-12)
    assert np.all(psi == 0.0)


# ---------------------------------------------------------------------- time_to_relative
def test_time_to_relative_is_the_last_entry_into_the_band():
    t = np.arange(1000) * DT
    std = np.full(t.size, 1.0)
    std[t >= 0.3] = 0.01
    std[(t >= 0.5) & (t < 0.6)] = 0.1  # leaves the band
    std[(t >= 0.7) & (t < 0.701)] = np.nan  # no estimate for a sample
    std[t >= 0.8] = 0.03
    mass = 2.0
    assert time_to_relative(t, std, mass) == pytest.approx(0.701)
    assert time_to_relative(t, std, mass, t0=0.2) == pytest.approx(0.501)
    assert time_to_relative(t, std, mass, rel=0.005) == math.inf
    assert time_to_relative(t, np.full(t.size, 0.01), mass, t0=0.25) == pytest.approx(0.0)
    assert time_to_relative(t, std, np.full(t.size, mass)) == pytest.approx(0.701)
    assert time_to_relative(t, np.where(t < 0.9, std, np.inf), mass) == math.inf


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"rel": 0.0}, "rel"),
        ({"rel": 1.0}, "rel"),
        ({"t0": math.nan}, "t0"),
        ({"std": np.ones(3)}, "std"),
        ({"mass": np.ones(3)}, "mass"),
        ({"t": np.array([0.0, math.inf, 2.0, 3.0])}, "t"),
    ],
)
def test_time_to_relative_names_a_bad_input(kwargs, match):
    args = {"t": np.arange(4.0), "std": np.ones(4), "mass": 1.0, **kwargs}
    with pytest.raises(ValueError, match=match):
        time_to_relative(**args)


def test_the_bound_names_a_bad_input(exp3):
    config = presets.get("paper")
    with pytest.raises(ValueError, match="t0"):
        mass_std_bound(exp3, config, t0=math.inf)
    t, theta = _rest(10)
    with pytest.raises(ValueError, match="theta"):
        bound_from_motion(t, theta[:-1], link=LINK, sensors=config.sensors)
    with pytest.raises(ValueError, match="theta"):
        bound_from_motion(t, np.where(t > 0.004, np.nan, theta), link=LINK, sensors=config.sensors)
    with pytest.raises(ValueError, match="noise_std"):
        bound_from_regressors(t, theta, theta, noise_std=0.0, bias_std=0.0)
    with pytest.raises(ValueError, match="bias_std"):
        bound_from_regressors(t, theta, theta, noise_std=SIGMA, bias_std=-1.0)
