"""What adaptive schedules on: a late estimate through a first-order lag, the gauge's static load while unsure."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import controllers
from benchmarks.rollout import run_episodes
from controllers.two_loop import TwoLoopController, TwoLoopParams
from estimators.base import Estimate
from flexarm_env import presets
from flexarm_env.vector_env import FlexArmVectorEnv


class Jump:
    """An estimator valid at ``before`` (kg) for ``at`` calls, then valid at ``after``: a late estimate."""

    def __init__(self, before: float, after: float, at: int) -> None:
        self.before, self.after, self.at, self.k = before, after, at, 0

    def restart(self) -> None:
        self.k = 0

    def update(self, t: float, theta_m: float, torque: float, event: bool = False) -> Estimate:
        self.k += 1
        return Estimate(t, self.before if self.k <= self.at else self.after, 0.01, True)


@pytest.mark.parametrize("tau", [0.0, 0.05, 0.2])
def test_the_scheduled_payload_is_the_first_order_lag_of_the_estimate(tau):
    cfg = presets.get("rig")
    params = TwoLoopParams(schedule_tau=tau, robust_while_invalid=False, invalid_payload="hold")
    ctrl = TwoLoopController("adaptive", cfg.dt, estimator=Jump(0.5, 4.5, 30), params=params, config=cfg)
    got = []
    for k in range(120):
        obs = np.array([0.3, 0.0, 12.0, 0.3, 0.0, 0.0])
        ctrl.predict(obs, episode_start=k == 0)
        got.append(ctrl.scheduled_payload)
    k = np.arange(120)
    pole = tau / (tau + cfg.dt)  # the backward-Euler lag's pole per control period
    expected = np.where(k < 30, 0.5, 4.5 - 4.0 * pole ** np.maximum(k - 29, 0))
    np.testing.assert_allclose(got, expected, rtol=1e-12)


def test_the_lag_must_be_finite_and_not_negative():
    for bad in (-0.01, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="schedule_tau"):
            TwoLoopParams(schedule_tau=bad)


def test_a_late_estimate_after_a_blind_swap_no_longer_loses_the_beam_on_hard():
    # hard pick-and-place, seed 10: a blind swap 0.5 -> 4.8 kg in motion; RLS turns valid at 4.6 kg
    # 0.9 s later. Scheduled at once, the feed-forward's sag steps by 15 mrad and the beam passes
    # the strain limit; through the lag it holds. (Scheduling on the raw fit, the default, the
    # estimate arrives early and the jump is smaller: without it the lag alone is tested.)
    config = presets.get("hard").replace(scenario="pick_and_place")
    failures = {}
    for tau in (0.0, TwoLoopParams().schedule_tau):
        envs = FlexArmVectorEnv(1, config=config)
        params = TwoLoopParams(schedule_tau=tau, raw_fit_rel_std=None)  # the lag alone, as before the raw fit
        ctrl = controllers.make(
            "adaptive:rls", dt=envs.dt, offset_limit=envs.offset_limit, config=envs.config, params=params
        )
        (episode,) = run_episodes([ctrl], envs, [10])
        failures[tau] = episode.meta["failure"]
    assert failures == {0.0: "strain limit", TwoLoopParams().schedule_tau: None}


@pytest.mark.parametrize("preset", ["paper", "rig", "hard"])
@pytest.mark.parametrize("payload", [0.5, 2.0, 4.0])
def test_the_gauge_payload_inverts_the_simulated_arm_at_rest(preset, payload):
    # exp3 holds the arm horizontal at rest; noise off, the true gauge torque is the static load of
    # the tip mass and, on the beam tiers, of the beam's own weight and the gear
    env = gym.make("FlexArm-v1", preset=preset, scenario="exp3", payload=payload, noise=False)
    env.reset(seed=0)
    torques = []
    for _ in range(100):
        _, _, terminated, _, info = env.step(np.zeros(1, dtype=np.float32))
        assert not terminated
        torques.append(info["torque_true"])
    ctrl = controllers.make("adaptive:ekf", dt=env.unwrapped.dt, config=env.unwrapped.config)
    loaded = ctrl.gauge_payload(float(np.mean(torques[50:])), 0.0)
    assert loaded == pytest.approx(payload, rel=1e-3)  # the tip sags 2-18 mrad below horizontal: cos within 2e-4
    # the load scales with cos(theta), and says nothing near vertical
    assert ctrl.gauge_payload(float(np.mean(torques[50:])) * np.cos(1.0), 1.0) == pytest.approx(loaded, rel=1e-12)
    assert ctrl.gauge_payload(5.0, 1.3) is None


def test_while_unsure_adaptive_schedules_the_gauge_payload_through_the_lag():
    cfg = presets.get("rig")

    class Unsure(Jump):
        def update(self, t: float, theta_m: float, torque: float, event: bool = False) -> Estimate:
            return Estimate(t, float("nan"), float("nan"), False)

    ctrl = TwoLoopController("adaptive", cfg.dt, estimator=Unsure(0, 0, 0), config=cfg)
    torque = 3.0 * ctrl._gauge_slope + ctrl._gauge_rest  # the static load of 3 kg, horizontal
    got = []
    for k in range(60):
        ctrl.predict(np.array([0.0, 0.0, torque * np.cos(0.4), 0.4, 0.0, 0.0]), episode_start=k == 0)
        got.append(ctrl.scheduled_payload)
    np.testing.assert_allclose(got, 3.0, rtol=1e-12)  # the lag starts where the first reading puts it
    hold = TwoLoopController(
        "adaptive", cfg.dt, estimator=Unsure(0, 0, 0), config=cfg, params=TwoLoopParams(invalid_payload="hold")
    )
    hold.predict(np.array([0.0, 0.0, torque * np.cos(0.4), 0.4, 0.0, 0.0]), episode_start=True)
    assert hold.scheduled_payload == TwoLoopParams().nominal_payload


class Unsure:
    """An estimator never valid whose raw fit is ``raw`` ± ``std`` (kg)."""

    def __init__(self, raw: float, std: float) -> None:
        self.raw, self.std = raw, std

    def restart(self) -> None:
        pass

    def update(self, t: float, theta_m: float, torque: float, event: bool = False) -> Estimate:
        return Estimate(t, float("nan"), 0.01, False, raw_mass=self.raw, raw_std=self.std)


@pytest.mark.parametrize(
    ("raw", "std", "expected"),
    [
        (2.5, 0.4, 2.5),  # 16 %: within raw_fit_rel_std's 20 %, scheduled on
        (2.5, 0.6, 1.69),  # 24 %: too loose, the nominal ("nominal" rule)
        (-0.3, 0.01, 1.69),  # a negative fit is no payload
        (float("nan"), float("nan"), 1.69),  # no fit yet
    ],
)
def test_an_invalid_estimate_schedules_on_its_raw_fit_when_it_is_precise_enough(raw, std, expected):
    cfg = presets.get("rig")
    params = TwoLoopParams(schedule_tau=0.0, robust_while_invalid=False, invalid_payload="nominal")
    ctrl = TwoLoopController("adaptive", cfg.dt, estimator=Unsure(raw, std), params=params, config=cfg)
    for k in range(3):
        ctrl.predict(np.array([0.3, 0.0, 12.0, 0.3, 0.0, 0.0]), episode_start=k == 0)
    assert ctrl.scheduled_payload == pytest.approx(expected, rel=1e-12)
    for bad in (0.0, 1.0, float("nan")):
        with pytest.raises(ValueError, match="raw_fit_rel_std"):
            TwoLoopParams(raw_fit_rel_std=bad)


def test_the_raw_fit_cuts_the_tracking_error_before_the_estimate_is_valid_on_rig():
    # rig exp1 at 0.5 kg from vertical, seed 0: the EKF turns valid after about 1 s of the 2 s move;
    # the nominal 1.69 kg before it (the gauge reads no weight near vertical) makes the tip lag and
    # overshoot. On the raw fit the ITAE of the move falls at least threefold (0.50 -> 0.090 mrad·s²
    # when written; the oracle: 0.092).
    from benchmarks.vibration import Case, move_metrics

    case = Case("exp1 0.5 kg", "exp1", 0.5, (0,), ("adaptive:ekf",), preset="rig")
    itae = {}
    for rule in (None, TwoLoopParams().raw_fit_rel_std):
        cfg = presets.get("rig").replace(scenario="exp1", payload=0.5)
        envs = FlexArmVectorEnv(1, config=cfg)
        ctrl = controllers.make(
            "adaptive:ekf",
            dt=envs.dt,
            offset_limit=envs.offset_limit,
            config=envs.config,
            params=TwoLoopParams(raw_fit_rel_std=rule),
        )
        (episode,) = run_episodes([ctrl], envs, [0])
        (metrics,) = move_metrics(episode, envs.scenarios[0], case.band)
        itae[rule] = metrics["itae"]
    assert itae[TwoLoopParams().raw_fit_rel_std] < itae[None] / 3.0, itae
