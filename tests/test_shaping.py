"""The ZVD shaper against its theory, the online shaper, and the controllers that use it."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

import controllers
from controllers.shaping import ReferenceShaper, zvd
from controllers.two_loop import TwoLoopController, TwoLoopParams
from flexarm_env import presets


def _residual(amplitudes: np.ndarray, times: np.ndarray, omega: float, zeta: float) -> float:
    """Residual vibration of a mode (ω, ζ) after the impulses, relative to one unit impulse:
    |Σ A_i exp((ζω + jω_d) t_i)| (Singer and Seering's V(ω, ζ) times its decay)."""
    wd = omega * math.sqrt(1 - zeta * zeta)
    return abs(sum(a * cmath.exp((zeta * omega + 1j * wd) * t) for a, t in zip(amplitudes, times)))


@pytest.mark.parametrize(("omega", "zeta"), [(36.8, 0.002), (20.0, 0.1), (67.0, 0.0)])
def test_zvd_leaves_no_vibration_and_is_flat_in_the_frequency(omega: float, zeta: float) -> None:
    a, t = zvd(omega, zeta)
    assert a.sum() == pytest.approx(1.0)
    assert_allclose(
        t, [0.0, math.pi / (omega * math.sqrt(1 - zeta**2)), 2 * math.pi / (omega * math.sqrt(1 - zeta**2))]
    )
    assert _residual(a, t, omega, zeta) < 1e-12
    # zero derivative in ω: the residual grows with the square of a frequency error
    r1, r2 = _residual(a, t, 1.01 * omega, zeta), _residual(a, t, 1.02 * omega, zeta)
    assert r2 / r1 == pytest.approx(4.0, rel=0.05)
    assert r1 < 1e-3  # 1 % off in ω: 0.02 % of the unshaped residual vibration


def test_zvd_bad_input() -> None:
    for omega in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="omega"):
            zvd(omega)
    for zeta in (-0.1, 1.0, math.nan):
        with pytest.raises(ValueError, match="zeta"):
            zvd(10.0, zeta)


def test_the_online_shaper_delays_and_splits_a_step_and_a_ramp() -> None:
    dt = 1e-3
    a, t = np.array([0.25, 0.5, 0.25]), np.array([0.0, 0.0105, 0.021])  # fractional delays too
    shaper = ReferenceShaper(dt, 0.05)
    n = 60
    step = [shaper(0.0 if k < 5 else 1.0, 0.0, a, t)[0] for k in range(n)]
    expected = []
    for k in range(n):
        value = 0.0
        for amp, delay in zip(a, t):
            lag = delay / dt
            j = math.floor(lag)
            f = lag - j
            value += amp * ((1 - f) * float(k - j >= 5) + f * float(k - j - 1 >= 5))
        expected.append(value)
    assert_allclose(step, expected, atol=1e-15)
    shaper.reset()
    ramp = [shaper(0.1 + 2.0 * k * dt, 2.0, a, t) for k in range(n)]
    delay = float(a @ t)
    assert_allclose([r for r, _ in ramp[30:]], [0.1 + 2.0 * (k * dt - delay) for k in range(30, n)], atol=1e-12)
    assert_allclose([r for _, r in ramp], 2.0)
    with pytest.raises(ValueError, match="max_delay"):
        shaper(0.0, 0.0, a, np.array([0.0, 0.0, 0.2]))


def test_the_controller_shapes_at_its_scheduled_first_mode() -> None:
    """The shaper's mode is the design model's first mode on a tier, eq. (1)'s without a config."""
    cfg = presets.get("rig")
    ctrl = controllers.make("oracle_zvd", dt=cfg.dt, config=cfg)
    assert isinstance(ctrl, TwoLoopController) and ctrl.name == "oracle_zvd"
    from controllers.design_model import design_model

    assert ctrl.first_mode(1.69) == pytest.approx(design_model(cfg, 1.7).first_mode())
    paper = TwoLoopController("oracle", 1e-3, params=TwoLoopParams(shaping="zvd"))
    w, _ = paper.first_mode(1.15)
    assert w == pytest.approx(44.6, abs=0.1)  # DESIGN.md: 44.6 rad/s for 1.150 kg
    assert controllers.make("adaptive_zvd:algebraic", dt=cfg.dt, config=cfg).name == "adaptive_zvd:algebraic"
    with pytest.raises(ValueError, match="shaping"):
        TwoLoopParams(shaping="ei")


def _ramp_actions(params: TwoLoopParams, rate: float, steps: int) -> tuple[TwoLoopController, list[float]]:
    """Feed an oracle a reference ramp at ``rate`` (rad/s) from 30° with the tip on it, at m1."""
    ctrl = TwoLoopController("oracle", 1e-3, params=params)
    ctrl.observe_info({"payload": 1.15})
    link, actions = ctrl.link, []
    for k in range(steps):
        ref = math.radians(30.0) + rate * k * 1e-3
        torque = 1.15 * link.gravity * link.length * math.cos(ref)
        obs = np.array([ref + torque / link.stiffness, rate, torque, ref, rate, 0.0])
        actions.append(float(ctrl.predict(obs)[0][0]))
    return ctrl, actions


@pytest.mark.parametrize("rate", [0.05, -0.08])
def test_the_shaped_motion_reaches_the_drive_through_the_offset(rate: float) -> None:
    """The drive follows θref + δ: a ZVD-shaped ramp lags by r Σ A_i t_i, and δ carries that lag.

    Against an unshaped twin on the same observations, the offset differs by the lag through the
    motor path and the tip loop's error (1 + K0) plus the feed-forward's change at the shaped angle.
    """
    shaped, a_zvd = _ramp_actions(TwoLoopParams(shaping="zvd"), rate, 400)
    plain, a_none = _ramp_actions(TwoLoopParams(), rate, 400)
    amplitudes, times = zvd(*shaped.first_mode(1.15))
    lag = -rate * float(np.dot(amplitudes, times))  # exact for a ramp once t > T_d
    assert shaped.shaping_shift == pytest.approx(lag, rel=1e-9)
    assert abs(lag) < 0.5 * shaped.offset_limit  # within the budget: not clipped
    ref = math.radians(30.0) + rate * 399e-3
    k0 = shaped.schedule(1.15)[0]
    ff = shaped.feedforward(ref + lag, rate, 0.0, 1.15) - plain.feedforward(ref, rate, 0.0, 1.15)
    assert (a_zvd[-1] - a_none[-1]) * shaped.offset_limit == pytest.approx((1.0 + k0) * lag + ff, rel=1e-6)


def test_a_lag_beyond_the_budget_is_clipped_to_it() -> None:
    """A ramp too fast for the offset: the lag is held at the budget's share of the offset limit."""
    ctrl, _ = _ramp_actions(TwoLoopParams(shaping="zvd", shaping_budget=0.4), 0.5, 400)
    amplitudes, times = zvd(*ctrl.first_mode(1.15))
    assert 0.5 * float(np.dot(amplitudes, times)) > 0.4 * ctrl.offset_limit
    assert ctrl.shaping_shift == pytest.approx(-0.4 * ctrl.offset_limit, rel=1e-12)
    for bad in (0.0, 1.5, math.nan):
        with pytest.raises(ValueError, match="shaping_budget"):
            TwoLoopParams(shaping="zvd", shaping_budget=bad)
