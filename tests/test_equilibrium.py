"""The beam's static equilibrium (flexarm_env.beam.equilibrium, Newton's method with the analytic
Jacobian) against a finite-difference Jacobian and scipy's hybr, and the gauge's reading at rest."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import root

from flexarm_env import beam, presets
from flexarm_env.params import LinkParams, MotorParams
from flexarm_env.plant import BeamPlant

THETAS = np.linspace(-1.5, 1.5, 13)
PAYLOADS = (0.3, 1.0, 3.0)  # kg, the static-equivalent tip mass (the lightest: just above the beam's half)


def _plant(name: str, backlash: bool = True) -> BeamPlant:
    """The tier's beam plant; without ``backlash`` the same with a rigid gear."""
    if name == "heavy":  # a heavier beam with a wider dead zone than the tiers'
        link, motor = LinkParams(beam_mass=0.8), MotorParams(backlash=0.004, hub_inertia=0.02)
    else:
        cfg = presets.get(name)
        link, motor = cfg.link, cfg.motor_params
    if not backlash:
        motor = dataclasses.replace(motor, backlash=0.0)
    return BeamPlant(link, motor)


def _reference_residual(model: beam.BeamModel, theta_m0: float, tip_mass: float, z: np.ndarray) -> np.ndarray:
    """``Q(z)`` as the old solver built it: a stacked state, :func:`beam._link_forces`, :func:`beam.gear_torque`."""
    x = np.zeros(model.n_state)
    x[0] = theta_m0
    if model.backlash:
        x[4], z = z[0], z[1:]
    x[2] = z[0]
    x[model.mode_index : model.mode_index + 2 * (model.n_modes - 1) : 2] = z[1:]
    forces = beam._link_forces(model, x, tip_mass)
    if model.backlash:
        forces[0] += beam.gear_torque(x[0] - x[4], 0.0, model.motor)
        return np.asarray(forces, dtype=float)
    return np.asarray(forces[1:], dtype=float)


def _free(model: beam.BeamModel, state: tuple[float, ...]) -> np.ndarray:
    """The free coordinates ``z`` of a state."""
    modes = [state[model.mode_index + 2 * k] for k in range(model.n_modes - 1)]
    return np.array(([state[4]] if model.backlash else []) + [state[2]] + modes)


def _guess(model: beam.BeamModel, theta_m0: float, tip_mass: float) -> np.ndarray:
    """The starting point :func:`beam.equilibrium` uses (the rigid gear's and link's static deflection)."""
    link, motor = model.link, model.motor
    load = (tip_mass + 0.5 * link.beam_mass) * link.gravity * link.length * math.cos(theta_m0)
    side = 1.0 if load >= 0 else -1.0
    theta_b0 = (
        theta_m0 - side * (0.5 * motor.backlash + abs(load) / motor.gear_stiffness) if model.backlash else theta_m0
    )
    return np.array(
        ([theta_b0] if model.backlash else []) + [theta_b0 - load / link.stiffness] + [0.0] * (model.n_modes - 1)
    )


@pytest.mark.parametrize("name", ["rig", "hard", "heavy"])
@pytest.mark.parametrize("backlash", [True, False])
def test_analytic_jacobian_equals_central_differences(name: str, backlash: bool):
    plant = _plant(name, backlash)
    model = plant.model
    rng = np.random.default_rng(3)
    checked = {"contact": 0, "dead zone": 0}
    for theta, payload in [(-1.2, 0.5), (0.0, 3.0), (0.4, 1.0), (1.4, 2.0)]:
        tip = plant.tip_mass(payload)
        state, _ = beam.equilibrium(model, theta, tip)
        rest = _free(model, state)
        # Away from the equilibrium too: angles off by mrad, the modes by 1e-4 (their rest values are ~1e-6).
        away = (
            rng.normal(0.0, 1e-3, rest.size)
            * np.r_[np.ones(rest.size - model.n_modes + 1), np.full(model.n_modes - 1, 0.1)]
        )
        if model.backlash:  # the hub further onto the teeth, away from the contact's kink
            away[0] = -math.copysign(abs(away[0]), theta - rest[0])
        offsets = [np.zeros_like(rest), away]
        if model.backlash:
            dead = rest.copy()
            dead[0] = theta + 0.1 * model.motor.backlash  # the teeth apart: no gear torque
            offsets.append(dead - rest)
        for offset in offsets:
            z = rest + offset
            forces, jac = beam._static_residual(model, theta, tip, z.tolist())
            assert jac is not None
            np.testing.assert_allclose(
                forces, _reference_residual(model, theta, tip, z), rtol=1e-12, atol=1e-12 * model.link.stiffness
            )
            h = 1e-5
            fd = np.empty((z.size, z.size))
            for j in range(z.size):
                step = np.zeros(z.size)
                step[j] = h
                fd[:, j] = (
                    _reference_residual(model, theta, tip, z + step) - _reference_residual(model, theta, tip, z - step)
                ) / (2 * h)
            # Roundoff of the central difference: ~1e-16 of the residual's largest term (kg θ ~ 3e4 N·m) over h.
            np.testing.assert_allclose(np.array(jac), fd, rtol=1e-6, atol=1e-6)
            if model.backlash:
                contact = abs(theta - z[0]) > 0.5 * model.motor.backlash
                checked["contact" if contact else "dead zone"] += 1
    if model.backlash:
        assert checked == {"contact": 8, "dead zone": 4}


@pytest.mark.parametrize("name", ["rig", "hard", "heavy"])
@pytest.mark.parametrize("backlash", [True, False])
def test_newton_equilibrium_equals_scipy_hybr(name: str, backlash: bool):
    plant = _plant(name, backlash)
    model = plant.model
    stiffness = model.link.stiffness
    for theta in THETAS:
        for payload in (max(PAYLOADS[0], 0.5 * model.link.beam_mass + 0.05), *PAYLOADS[1:]):
            tip = plant.tip_mass(payload)
            state, torque = beam.equilibrium(model, float(theta), tip)
            z = _free(model, state)
            sol = root(
                lambda v, theta=float(theta), tip=tip: _reference_residual(model, theta, tip, v) / stiffness,
                _guess(model, float(theta), tip),
                method="hybr",
                tol=1e-15,
            )
            # (hybr at tol 1e-15 often ends on 'xtol too small', at its rounding floor, as the solver accepted)
            assert np.max(np.abs(_reference_residual(model, float(theta), tip, sol.x))) <= 1e-12 * stiffness
            np.testing.assert_allclose(z, sol.x, rtol=1e-12, atol=1e-12)
            assert np.max(np.abs(_reference_residual(model, float(theta), tip, z))) <= 1e-12 * stiffness
            assert state[0] == theta and all(v == 0.0 for v in state[1::2])  # the motor where asked, at rest
            if model.backlash:  # on the teeth on the side the weight loads; the torque is kg's (an ulp of θb is kg ulp)
                delta = state[0] - state[4]
                assert np.sign(delta) == np.sign(math.cos(theta)) and abs(delta) > 0.5 * model.motor.backlash
                expected = float(beam.gear_torque(theta - sol.x[0], 0.0, model.motor))
                assert torque == pytest.approx(expected, rel=1e-12, abs=1e-14 * model.motor.gear_stiffness)
            else:  # the hub's row of Q is what the motor holds
                x = np.array(state)
                assert torque == pytest.approx(-beam._link_forces(model, x, tip)[0], rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("name", ["rig", "heavy"])
def test_near_a_vertical_arm_the_dead_zone_choice_is_hybrs(name: str):
    # Within b of vertical the hub can also rest in the dead zone; there the solve is hybr's as before
    # (on the teeth at θm slightly off vertical, upright in the dead zone at θm = π/2 exactly).
    plant = _plant(name)
    model = plant.model
    b = 0.5 * model.motor.backlash
    tip = plant.tip_mass(1.0)
    torques = {}
    for d in (-2.0, -0.5, -1e-3, 0.0, 1e-3, 0.5, 2.0):
        for vertical in (0.5 * math.pi, -0.5 * math.pi):
            theta = vertical + d * b
            state, torques[d, vertical] = beam.equilibrium(model, theta, tip)
            sol = root(
                lambda v, theta=theta: _reference_residual(model, theta, tip, v) / model.link.stiffness,
                _guess(model, theta, tip),
                method="hybr",
                tol=1e-15,
            )
            np.testing.assert_allclose(_free(model, state), sol.x, rtol=1e-12, atol=1e-12)
    assert torques[0.0, 0.5 * math.pi] == 0.0 and torques[2.0, 0.5 * math.pi] < 0 < torques[-2.0, 0.5 * math.pi]


@pytest.mark.parametrize("name", ["rig", "hard", "heavy"])
def test_rest_gauge_equals_the_gauge_from_the_derivatives(name: str):
    plant = _plant(name)
    model = plant.model
    for theta in THETAS:
        for payload in (max(PAYLOADS[0], 0.5 * model.link.beam_mass + 0.05), *PAYLOADS[1:]):
            state, _, torque = plant.equilibrium(float(theta), payload)
            data = plant.payload_data(np.array([payload]))
            x = tuple(np.array([v]) for v in state)
            full = float(np.ravel(plant.gauge(x, data, torque=np.array([torque])))[0])
            rest = float(np.ravel(plant.rest_gauge(state, data))[0])
            assert rest == pytest.approx(full, rel=1e-12, abs=1e-15)
            assert float(np.ravel(plant.rest_gauge(x, data))[0]) == rest  # the arrays' form, the same
            # The holding torque: the motor's torque passes through the hub to the beam at rest.
            assert rest == pytest.approx(torque, rel=1e-9)
            moment = plant.tip_mass(payload) * math.cos(state[2]) + 0.5 * model.link.beam_mass * math.cos(
                state[model.base_index]
            )
            assert rest == pytest.approx(moment * model.link.gravity * model.link.length, rel=2e-3)


def test_rest_gauge_of_a_batch():
    plant = _plant("rig")
    payloads = np.array([0.4, 1.7, 2.9])
    states = [plant.equilibrium(theta, m)[0] for theta, m in zip((-0.7, 0.2, 1.1), payloads)]
    x = tuple(np.array(column) for column in zip(*states))
    data = plant.payload_data(payloads)
    expected = [
        float(np.ravel(plant.rest_gauge(s, plant.payload_data(np.array([m]))))[0]) for s, m in zip(states, payloads)
    ]
    np.testing.assert_array_equal(plant.rest_gauge(x, data), expected)


@pytest.mark.parametrize("kwargs", [{}, {"motor": "ideal"}], ids=["servo", "ideal"])
def test_vector_env_start_reads_the_gauge_at_rest(kwargs: dict[str, str]):
    # The episode start's true gauge torque: at rest on the servo (the rest reading), on the path with
    # the ideal motor (the derivatives' reading), both what the gauge from the derivatives reads there.
    from flexarm_env.vector_env import FlexArmVectorEnv

    envs = FlexArmVectorEnv(3, preset="rig", **kwargs)
    envs.reset(seed=5)
    plant = envs.plant
    assert isinstance(plant, BeamPlant) and envs._starts
    for start in envs._starts.values():
        x = tuple(np.array([v]) for v in start.state)
        if start.stages is None:
            expected = plant.gauge(x, start.data, torque=np.array([start.torque]))
        else:
            expected = plant.gauge(x, start.data, path=tuple(start.stages[row, :1] for row in range(3)))
        assert start.gamma == pytest.approx(float(np.ravel(expected)[0]), rel=1e-12)
        assert start.gamma == pytest.approx(start.torque, rel=1e-9)
    envs.close()
