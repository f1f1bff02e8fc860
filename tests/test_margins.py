"""The tip loops designed on each tier's model: margins and damping over the payload range, and in the env.

- at 50 payloads over 0.4–5.5 kg on every tier, the loop the oracle runs there (the schedule's,
  interpolated between grid points and held beyond its ends) closed on that payload's design
  model: stable, gain margin >= 6 dB and phase margin >= 35° at every crossover (the loop broken
  at the offset), closed-loop damping of the first mode >= 0.1 (open loop: 0.002–0.017);
- those margins are python-control's ``stability_margins``;
- the linear tip loop the margins are computed on is what the controller does;
- on the rig, exp1, seed 0, the oracle designed on the rig's model holds 0.5 and 5 kg.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from controllers.design import LoopChecker, RateLoop, loop_transfer, tip_loop_system
from controllers.design_model import design_model
from controllers.two_loop import TwoLoopController, TwoLoopParams
from flexarm_env import presets
from flexarm_env.env import FlexArmEnv
from flexarm_env.plant import make_plant

PAYLOADS = np.linspace(0.4, 5.5, 50)


def _oracle(tier: str) -> TwoLoopController:
    config = presets.get(tier)
    return TwoLoopController("oracle", config.dt, config=config)


def _loop(ctrl: TwoLoopController, mass: float) -> RateLoop:
    lo, hi = ctrl.schedule.bounds
    k0, k1, tau, _ = ctrl.schedule(min(max(mass, lo), hi))  # the controller clips the payload to its grid
    return RateLoop(float(k0), float(k1), float(tau))


@pytest.mark.parametrize("tier", ["paper", "rig", "hard"])
def test_every_payload_meets_the_margins_and_the_damping(tier: str) -> None:
    config = presets.get(tier)
    ctrl = _oracle(tier)
    failures = []
    for m in PAYLOADS:
        model = design_model(config, float(m), ctrl.params.design.theta)
        check = LoopChecker(model, config.link.stiffness)(_loop(ctrl, float(m)))
        _, open_damping = model.first_mode()
        assert open_damping < 0.02
        if not check.meets(6.0, 35.0, 0.1):
            failures.append((round(float(m), 3), check))
    assert not failures, failures


@pytest.mark.filterwarnings("ignore:stability_margins:UserWarning")  # python-control's own choice of method
@pytest.mark.parametrize("tier", ["paper", "rig"])
@pytest.mark.parametrize("mass", [0.4, 1.69, 5.5])
def test_the_margins_are_python_controls(tier: str, mass: float) -> None:
    """Every crossover of ``control.stability_margins(returnall=True)``, taken either way, and its own pick."""
    config = presets.get(tier)
    ctrl = _oracle(tier)
    model = design_model(config, mass, ctrl.params.design.theta)
    loop = _loop(ctrl, mass)
    check = LoopChecker(model, config.link.stiffness, points=4000)(loop)
    gm, pm, _, _, _, _ = control.stability_margins(loop_transfer(model, loop, config.link.stiffness), returnall=True)
    gm_db = np.abs(20 * np.log10(np.asarray(gm, dtype=float)))
    pm_either = np.abs(np.asarray(pm, dtype=float))
    assert check.gain_margin_db == pytest.approx(np.min(gm_db), abs=0.05)
    assert check.phase_margin == pytest.approx(np.min(pm_either), abs=0.3)
    gm1, pm1, *_ = control.stability_margins(loop_transfer(model, loop, config.link.stiffness))
    assert 20 * math.log10(gm1) >= 6.0 and pm1 >= 35.0


def test_the_tip_loop_system_is_the_controller() -> None:
    """The linear system the margins use gives the controller's own offsets on any sensor sequence."""
    config = presets.get("rig")
    ctrl = _oracle("rig")
    ctrl.observe_info({"payload": 1.69})
    rng = np.random.default_rng(0)
    steps = 200
    encoder = 0.3 + np.cumsum(rng.normal(0.0, 2e-5, steps))
    gauge = 12.0 + np.cumsum(rng.normal(0.0, 0.05, steps))
    offsets = []
    for k in range(steps):
        obs = np.array([encoder[k], 0.0, gauge[k], 0.3, 0.0, 0.0, 1.0])
        action, _ = ctrl.predict(obs, episode_start=k == 0)
        offsets.append(float(action[0]) * ctrl.offset_limit)
    system = tip_loop_system(_loop(ctrl, 1.69), config.link.stiffness, ctrl.dt)
    a, b, c, d = (np.asarray(m, dtype=float) for m in (system.A, system.B, system.C, system.D))
    x = np.zeros(len(a))
    x[0] = encoder[0] - gauge[0] / config.link.stiffness  # the first tip estimate, the rates at rest
    u = []
    for k in range(steps):
        inputs = np.array([encoder[k], gauge[k]])
        u.append(float((c @ x + d @ inputs)[0]))
        x = a @ x + b @ inputs
    feed_forward = offsets[0] + u[0]
    assert np.max(np.abs(np.array(u))) > 1e-4  # the sequence moves the loop
    np.testing.assert_allclose(np.array(offsets), feed_forward - np.array(u), rtol=0, atol=1e-7)


@pytest.mark.slow
@pytest.mark.parametrize("payload", [0.5, 5.0])
def test_the_rig_oracle_holds_the_beam_where_open_loop_does(payload: float) -> None:
    """rig, exp1, seed 0: the paper-model oracle loses the beam at 0.47 s (0.5 kg) and 1.51 s (5 kg)."""
    env = FlexArmEnv(scenario="exp1", preset="rig", payload=payload)
    ctrl = TwoLoopController("oracle", env.dt, config=env.config, offset_limit=env.offset_limit)
    obs, info = env.reset(seed=0)
    start, ended, failure = True, False, None
    while not ended:
        ctrl.observe_info(info)
        action, _ = ctrl.predict(obs, episode_start=start)
        start = False
        obs, _, terminated, truncated, info = env.step(action)
        ended = terminated or truncated
        failure = info.get("failure")
    assert failure is None and truncated


def test_a_period_too_long_for_the_requirements_is_refused() -> None:
    """At 10 ms the sample delay at the light payloads' first mode leaves no candidate the margins and damping."""
    config = presets.get("paper").replace(frame_skip=10)
    with pytest.raises(ValueError, match="frame_skip 10"):
        TwoLoopController("oracle", config.dt, config=config)
    assert TwoLoopController("oracle", config.dt, config=config, params=TwoLoopParams(model_design=False))


@pytest.mark.parametrize(("theta", "payload"), [(0.3, 4.0), (1.2, 0.8), (-0.4, 1.69)])
def test_the_feed_forward_holds_the_tip_on_the_reference_at_rest(theta: float, payload: float) -> None:
    """rig: the command of the tier's design puts the tip of the simulation's equilibrium at the reference.

    The paper's eq. (1) misses the gear's compression and backlash and the beam's own weight:
    its command leaves the tip 0.2–2 mrad low.
    """
    config = presets.get("rig")
    plant = make_plant(config.link, config.motor_params)
    errors = {}
    for design in (True, False):
        ctrl = TwoLoopController(
            "oracle", config.dt, config=config, params=TwoLoopParams(model_design=design), offset_limit=1.0
        )
        ctrl.observe_info({"payload": payload})
        state, _, torque = plant.equilibrium(theta, payload)  # any rest: the loop acts on rates only
        obs = np.array([state[plant.base_index], 0.0, torque, theta, 0.0, 0.0])
        action, _ = ctrl.predict(obs, episode_start=True)
        rest, _, _ = plant.equilibrium(theta + float(action[0]) * ctrl.offset_limit, payload)
        errors[design] = abs(rest[2] - theta)
    assert errors[True] < 5e-6
    assert errors[False] > 20 * 5e-6  # the case is not trivial


@pytest.mark.parametrize("tier", ["paper", "rig", "hard"])
def test_the_robust_compensator_meets_the_margins_over_the_whole_range(tier: str) -> None:
    """Item 3: the one compensator adaptive runs while its estimate is not valid meets the margins
    and the damping floor on the design model of every payload over 0.5–5 kg (50 payloads)."""
    from controllers.lqg_design import robust_design

    config = presets.get(tier)
    design = robust_design(config)
    failures = []
    for m in np.linspace(0.5, 5.0, 50):
        check = design.check_on(design_model(config, float(m)), 1200)
        if not check.meets(6.0, 35.0, 0.1):
            failures.append((round(float(m), 3), check))
    assert not failures, failures
