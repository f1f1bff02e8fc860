"""adaptive on the tier's design: the robust compensator acts while the estimate is invalid and just after a change."""

from __future__ import annotations

import math

import numpy as np
import pytest

import controllers
from controllers.lqg_design import LQGFilter, rest_relation, robust_design
from controllers.two_loop import TwoLoopController, TwoLoopParams
from estimators.base import Estimate
from flexarm_env import presets


class Scripted:
    """An estimator that reports ``mass`` and whether it is valid from a script of (valid, alarm) per call."""

    def __init__(self, script: list[tuple[bool, bool]], mass: float = 0.8) -> None:
        self.script, self.mass, self.k = script, mass, 0

    def restart(self) -> None:
        self.k = 0

    def update(self, t: float, theta_m: float, torque: float, event: bool = False) -> Estimate:
        valid, alarm = self.script[min(self.k, len(self.script) - 1)]
        self.k += 1
        return Estimate(t, self.mass, 0.0, valid, alarm=alarm)


def _run(ctrl: TwoLoopController, steps: int, rng: np.random.Generator) -> list[tuple[float, bool, np.ndarray]]:
    out = []
    for k in range(steps):
        obs = np.array([0.3 + rng.normal(0, 1e-4), rng.normal(0, 1e-2), 12.0 + rng.normal(0, 0.3), 0.3, 0.0, 0.0])
        action, _ = ctrl.predict(obs, episode_start=k == 0)
        out.append((float(action[0]) * ctrl.offset_limit, ctrl.robust_active, obs))
    return out


def test_the_robust_compensator_acts_while_invalid_and_for_the_hold_after_an_alarm():
    cfg = presets.get("rig")
    hold = 0.05
    steps = 200
    # invalid for 60 steps, valid after, an alarm at step 120
    script = [(k >= 60, k == 120) for k in range(steps)]
    params = TwoLoopParams(robust_while_invalid=True, robust_hold=hold, invalid_payload="hold")
    ctrl = TwoLoopController("adaptive", cfg.dt, estimator=Scripted(script), params=params, config=cfg)  # type: ignore[arg-type]
    off = TwoLoopParams(robust_while_invalid=False, invalid_payload="hold")
    plain = TwoLoopController("adaptive", cfg.dt, estimator=Scripted(script), params=off, config=cfg)  # type: ignore[arg-type]
    got = _run(ctrl, steps, np.random.default_rng(1))
    ref = _run(plain, steps, np.random.default_rng(1))
    active = np.array([a for _, a, _ in got])
    hold_steps = round(hold / cfg.dt)
    expected = np.array([k < 60 or 120 <= k < 120 + hold_steps for k in range(steps)])
    np.testing.assert_array_equal(active, expected)
    offsets, plain_offsets = np.array([o for o, _, _ in got]), np.array([o for o, _, _ in ref])
    # where it is inactive the action is the schedule's (same estimates, same observations) ...
    np.testing.assert_allclose(offsets[~expected], plain_offsets[~expected], rtol=0, atol=1e-12)
    # ... and where active it is the feed-forward plus the robust compensator's own feedback, whose
    # filter runs at every step on the offset applied beyond the feed-forward
    design = robust_design(ctrl._config)
    filt = LQGFilter(cfg.link, cfg.dt)
    for k, (offset, _, obs) in enumerate(got):
        theta_m, rate, torque, ref_angle, ref_rate, _ = obs
        accel = filt.reference_acceleration(ref_rate, k == 0)
        # held: the nominal payload until valid, then the estimate through schedule_tau's lag
        nominal, pole = ctrl.params.nominal_payload, params.schedule_tau / (params.schedule_tau + cfg.dt)
        mass = 0.8 + (nominal - 0.8) * pole ** (k - 59) if k >= 60 else nominal
        ff = ctrl.feedforward(ref_angle, ref_rate, accel, mass)
        fb = filt.feedback(
            design, rest_relation(ctrl._config, mass), theta_m, rate, torque, ref_angle, ref_rate, accel, mass
        )
        if expected[k]:
            assert offset == pytest.approx(ff + fb, abs=1e-8)  # the action is float32
        filt.applied(design, offset - ff)
    assert np.max(np.abs(offsets[expected] - plain_offsets[expected])) > 1e-6  # the two differ where it acts


def test_spec_and_bad_input():
    cfg = presets.get("rig")
    # on the tier's design adaptive is robust while unsure by default; without a tier, or when told, it is not
    assert controllers.make("adaptive:algebraic", dt=cfg.dt, config=cfg)._robust is not None  # type: ignore[attr-defined]
    assert controllers.make("adaptive:algebraic", dt=cfg.dt)._robust is None  # type: ignore[attr-defined]
    off = TwoLoopParams(robust_while_invalid=False, invalid_payload="hold")
    assert controllers.make("adaptive:algebraic", dt=cfg.dt, config=cfg, params=off)._robust is None  # type: ignore[attr-defined]
    assert controllers.make("oracle", dt=cfg.dt, config=cfg)._robust is None  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="robust_while_invalid"):
        TwoLoopController("oracle", cfg.dt, config=cfg, params=TwoLoopParams(robust_while_invalid=True))
    with pytest.raises(ValueError, match="robust_while_invalid"):
        controllers.make("adaptive:algebraic", dt=cfg.dt, params=TwoLoopParams(robust_while_invalid=True))  # no tier
    with pytest.raises(ValueError, match="adaptive_robust"):
        controllers.make("adaptive_robust:algebraic", dt=cfg.dt, config=cfg)  # one name: adaptive is the robust one
    with pytest.raises(ValueError, match="robust_hold"):
        TwoLoopParams(robust_hold=-1.0)
    with pytest.raises(ValueError, match="robust_hold"):
        TwoLoopParams(robust_hold=math.inf)
