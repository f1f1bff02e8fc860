"""The LQG oracle against theory: python-control's gains, the separation principle, the runtime filter."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from numpy.testing import assert_allclose

import controllers
from controllers.lqg import LQGController
from controllers.lqg_design import BIASED, MEASURED, LQGParams, augmented, lqg_design, sensor_noise
from flexarm_env import presets
from flexarm_env.linearization import OUTPUTS


@pytest.fixture(scope="module", params=["paper", "rig"])
def design(request: pytest.FixtureRequest):  # type: ignore[no-untyped-def]
    return request.param, lqg_design(presets.get(request.param), 1.69)


def test_regulator_gain_is_dlqr_on_the_design_model(design):  # type: ignore[no-untyped-def]
    """k is control.dlqr's on the design model's own matrices, with the weights on the tip's states."""
    tier, d = design
    lin = d.model.linear
    n = len(lin.a)
    q = np.zeros((n, n))
    q[lin.states.index("theta_t"), lin.states.index("theta_t")] = LQGParams().q_tip
    q[lin.states.index("theta_t_dot"), lin.states.index("theta_t_dot")] = LQGParams().q_tip_rate
    sys = control.ss(lin.a, lin.b, np.eye(n), np.zeros((n, 1)), lin.dt)
    k, _, poles = control.dlqr(sys, q, np.array([[LQGParams().r_offset]]))
    assert_allclose(d.k[:n], np.ravel(k), rtol=1e-6, atol=1e-9)
    assert_allclose(d.k[n:], 0.0)
    assert_allclose(
        np.sort_complex(np.linalg.eigvals(lin.a - lin.b @ d.k[None, :n])), np.sort_complex(poles), atol=1e-9
    )


def test_filter_gain_gives_dlqe_predictor_gain(design):  # type: ignore[no-untyped-def]
    """A m = L of control.dlqe (x[k+1|k] = A x[k|k−1] + B u + L (y − C x[k|k−1])), and both filter forms
    have dlqe's estimator poles."""
    tier, d = design
    assert_allclose(d.a @ d.m, d.l, rtol=1e-8, atol=1e-12)
    assert_allclose(np.sort_complex(np.linalg.eigvals(d.a - d.l @ d.c)), np.sort_complex(d.estimator_poles), atol=1e-9)
    assert np.max(np.abs(d.estimator_poles)) < 1.0


def test_closed_loop_poles_are_the_regulators_and_the_estimators(design):  # type: ignore[no-untyped-def]
    """Separation principle: the design model closed by the compensator has the poles of A − B k (dlqr)
    and of A − L C (dlqe), nothing else; the model's own unobservable biases are the filter's."""
    tier, d = design
    poles = np.sort_complex(d.closed_loop_poles())
    expected = np.sort_complex(np.concatenate([d.regulator_poles, d.estimator_poles]))
    assert poles.shape == expected.shape
    # pair each expected pole with the nearest closed-loop pole, one to one
    left = list(poles)
    for p in expected:
        j = int(np.argmin([abs(p - q) for q in left]))
        assert abs(p - left.pop(j)) < 1e-6, (tier, p)
    assert np.max(np.abs(poles)) < 1.0


def test_sensor_noise_from_the_sensor_parameters():
    """RN: the encoder's quantization q²/12, its difference through the rate filter, the gauge's white noise."""
    cfg = presets.get("rig")
    s = cfg.sensors
    rn = sensor_noise(cfg)
    q = 2 * math.pi / s.encoder_counts
    assert rn[0, 0] == pytest.approx(q * q / 12)
    alpha = s.dt / (s.rate_filter_tau + s.dt)
    # white noise of variance 2σ²/dt² through y⁺ = (1−α) y + α x: variance α/(2−α) of the input's
    assert rn[1, 1] == pytest.approx(2 * q * q / 12 / s.dt**2 * alpha / (2 - alpha))
    adc = (2 * s.torque_full_scale / 2**s.adc_bits) ** 2 / 12
    assert rn[2, 2] == pytest.approx(s.torque_noise_std**2 + adc)
    assert np.count_nonzero(rn - np.diag(np.diag(rn))) == 0


def test_augmented_model_adds_the_biases_to_their_outputs():
    a, b, c = np.diag([0.5, 0.25]), np.array([[1.0], [2.0]]), np.arange(6.0).reshape(3, 2)
    af, bf, cf = augmented(a, b, c)
    assert af.shape == (4, 4) and bf.shape == (4, 1) and cf.shape == (3, 4)
    assert_allclose(af[2:, 2:], np.eye(2))
    for j, name in enumerate(BIASED):
        col = np.zeros(3)
        col[MEASURED.index(name)] = 1.0
        assert_allclose(cf[:, 2 + j], col)


@pytest.mark.parametrize("tier", ["paper", "rig", "hard"])
@pytest.mark.parametrize("payload", [0.5, 1.69, 5.0])
def test_margins_and_damping_on_the_tiers_model(tier: str, payload: float):
    """The loop broken at the offset meets the suite's requirements (GM ≥ 6 dB, PM ≥ 35°, first mode ζ ≥ 0.1)."""
    d = lqg_design(presets.get(tier), payload)
    check = d.check()
    assert check.meets(6.0, 35.0, 0.1), (tier, payload, check)
    # and python-control's own margins of the same loop, on its frequency response, agree
    w1 = d.model.first_mode()[0]
    omega = np.geomspace(w1 / 100, 0.999 * math.pi / d.model.dt, 4000)
    gm, pm, *_ = control.stability_margins(control.frd(d.loop_transfer(), omega))
    assert pm >= check.phase_margin - 1.0
    assert 20 * math.log10(gm) >= check.gain_margin_db - 0.5 or math.isinf(gm)


def test_runtime_filter_is_the_designed_compensator():
    """At a pose with the reference at rest, the controller's action on noise-like measurement deviations
    equals control.forced_response of :meth:`LQGDesign.controller` plus the feed-forward."""
    cfg = presets.get("rig")
    ctl = LQGController(cfg.dt, config=cfg)
    d = ctl.design(1.69, 0.0, moving=False)  # the reference at rest: the design of rest_encoder_bias_rate
    ref = 0.0
    ff = ctl._ff.feedforward(ref, 0.0, 0.0, 1.69)
    gauge_ref = d.gauge_rest * math.cos(ref)
    encoder_ref = ref + d.compliance * gauge_ref
    rng = np.random.default_rng(3)
    steps = 200
    dev = rng.normal(size=(3, steps)) * np.array([[2e-5], [2e-3], [0.05]])
    comp = d.controller()
    expected = control.forced_response(comp, T=np.arange(steps) * cfg.dt, U=dev).outputs.reshape(-1)
    ctl.observe_info({"payload": 1.69})
    got = []
    for k in range(steps):
        obs = np.array([encoder_ref + dev[0, k], dev[1, k], gauge_ref + dev[2, k], ref, 0.0, 0.0])
        action, _ = ctl.predict(obs, episode_start=k == 0)
        got.append(float(action[0]) * ctl.offset_limit - ff)
    assert np.max(np.abs(expected)) < 0.5 * ctl.offset_limit  # never clipped
    assert_allclose(got, expected, rtol=1e-4, atol=1e-7)


def test_the_design_at_rest_differs_only_in_the_encoders_bias_rate():
    cfg = presets.get("rig")
    ctl = LQGController(cfg.dt, config=cfg)
    moving, rest = ctl.design(1.69, 0.3), ctl.design(1.69, 0.3, moving=False)
    assert_allclose(moving.k, rest.k)  # one regulator
    assert not np.allclose(moving.m, rest.m)  # two filters
    assert rest.model.theta == pytest.approx(math.radians(15.0))  # the pose, rounded to 5°
    quick = lqg_design(
        cfg, 1.69, LQGParams(theta=math.radians(15.0), encoder_bias_rate=LQGParams().rest_encoder_bias_rate)
    )
    assert_allclose(rest.m, quick.m)


def test_spec_and_bad_input():
    cfg = presets.get("rig")
    ctl = controllers.make("oracle_lqg", dt=cfg.dt, config=cfg)
    assert isinstance(ctl, LQGController) and ctl.needs_info and ctl.name == "oracle_lqg"
    with pytest.raises(ValueError, match="config"):
        controllers.make("oracle_lqg", dt=cfg.dt)
    with pytest.raises(ValueError, match="0.002"):
        LQGController(0.002, config=cfg)
    with pytest.raises(ValueError, match="r_offset"):
        LQGParams(r_offset=0.0)
    with pytest.raises(ValueError, match="q_tip"):
        LQGParams(q_tip=math.nan)
    with pytest.raises(RuntimeError, match="observe_info"):
        ctl.predict(np.zeros(6), episode_start=True)
    with pytest.raises(ValueError, match="shape"):
        ctl.predict(np.zeros(5))
    assert OUTPUTS.index("gauge") == 0  # MEASURED reads the design model's rows by name
