"""The rig's beam with mass and gear backlash (flexarm_env.beam) against theory."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from flexarm_env import beam, dynamics, record
from flexarm_env.config import EnvConfig
from flexarm_env.episode import stage_table
from flexarm_env.params import LinkParams, MotorParams
from flexarm_env.scenarios import HammerHit, Scenario, exp1
from flexarm_env.trajectories import Trajectory

MOTOR = MotorParams()


def test_mode_shapes_have_the_textbook_integrals():
    shapes = beam.mode_shapes(4)
    np.testing.assert_allclose(shapes.roots, [3.9266023, 7.0685828, 10.2101761], atol=1e-6)  # tan λ = tanh λ
    assert shapes.kinetic[1, 1] == pytest.approx(33 / 140, rel=1e-13)  # ∫ φ1², the static shape
    assert shapes.mean[0] == pytest.approx(3 / 8, rel=1e-13) and shapes.base_curvature[0] == 3.0
    np.testing.assert_allclose(np.diag(shapes.kinetic)[2:], 1.0, rtol=1e-12)  # normalised modes
    np.testing.assert_allclose(shapes.kinetic[2:, 2:], np.eye(3), atol=1e-12)  # mass-orthogonal
    # Stiffness-orthogonality of the static shape to the clamped-pinned modes: ∫ φ1'' φi'' dξ = 0.
    xi, w = np.polynomial.legendre.leggauss(200)
    xi, w = 0.5 * (xi + 1), 0.5 * w
    for lam in shapes.roots:
        curvature = beam.clamped_pinned_mode(float(lam), xi, 2)
        assert abs(np.sum(w * 3 * (1 - xi) * curvature)) < 1e-9 * np.sqrt(np.sum(w * curvature**2))


def _tip_path_error(beam_mass: float) -> float:
    """Largest |θt difference| (rad) between the beam of mass ``beam_mass`` and eq. (1) over exp1, motor on its path."""
    model = beam.BeamModel(LinkParams(beam_mass=beam_mass), MOTOR)
    scenario, dt = exp1("m2"), 1e-3
    n = 1500  # the first 1.5 s of the move
    substeps = 60 if beam_mass <= 1e-4 else 20  # the higher modes are fast: ω h < 1
    fine, coarse = stage_table(scenario.reference, n, dt, substeps), stage_table(scenario.reference, n, dt, 1)
    tip_mass = 1.69 - beam_mass / 2  # the same static-equivalent payload
    state, _ = beam.equilibrium(model, math.pi / 2, tip_mass)
    x = np.array(state)
    inverse = model.inverse_mass(tip_mass, base_prescribed=True)
    lumped = tuple(dynamics.equilibrium_state(math.pi / 2, 1.69, LinkParams()))
    worst = 0.0
    for k in range(n):
        j = k * (3 * substeps + 1)
        x = beam.rk4_step(
            model, x, tip_mass, inverse, dt, substeps, stages=tuple(r[j : j + 3 * substeps + 1] for r in fine)
        )
        lumped = dynamics.step_prescribed_stages(
            lumped, 1.69, coarse[0], coarse[1], 4 * k, 0.0, dt, LinkParams(), 1, math
        )
        worst = max(worst, abs(x[2] - lumped[2]))
    return worst


def test_massless_limit_is_eq1():
    small, smaller = _tip_path_error(1e-3), _tip_path_error(1e-4)
    assert smaller < 1e-6  # rad over exp1 (measured 1.3e-7)
    assert 7 < small / smaller < 13  # and the difference vanishes linearly with the beam's mass


def _frequency_roots(tip_mass: float, beam_mass: float, count: int = 2) -> np.ndarray:
    """Clamped beam with a tip mass: 1 + cos λ cosh λ + (M/Mb) λ (cos λ sinh λ − sin λ cosh λ) = 0."""
    r = tip_mass / beam_mass

    def f(lam: float) -> float:
        return (
            1
            + math.cos(lam) * math.cosh(lam)
            + r * lam * (math.cos(lam) * math.sinh(lam) - math.sin(lam) * math.cosh(lam))
        )

    grid = np.linspace(0.05, 10.0, 4000)
    values = [f(g) for g in grid]
    roots = [brentq(f, a, b) for a, b, fa, fb in zip(grid, grid[1:], values, values[1:]) if fa * fb < 0]
    return np.array(roots[:count])


def _peak(signal: np.ndarray, dt: float, low: float, high: float) -> float:
    """Peak of the Hann-windowed, 16x zero-padded spectrum in [low, high] rad/s, refined by a parabola."""
    y = (signal - signal.mean()) * np.hanning(signal.size)
    n = 16 * signal.size
    spectrum = np.abs(np.fft.rfft(y, n))
    omega = 2 * math.pi * np.arange(spectrum.size) / (n * dt)
    band = np.flatnonzero((omega > low) & (omega < high))
    k = band[np.argmax(spectrum[band])]
    a, b, c = np.log(spectrum[k - 1 : k + 2])
    return 2 * math.pi * (k + 0.5 * (a - c) / (a - 2 * b + c)) / (n * dt)


@pytest.mark.parametrize("beam_mass", [0.5, 1.2])
@pytest.mark.parametrize("tip_mass", [1.15, 2.93])
def test_first_two_frequencies_solve_the_frequency_equation(beam_mass: float, tip_mass: float):
    link = LinkParams(beam_mass=beam_mass, damping=0.0, mode_damping=0.0)
    payload = tip_mass + beam_mass / 2  # the env's payload is the static-equivalent tip mass
    held = Scenario("held", 6.0, Trajectory(0.0), payload, hits=(HammerHit(0.1, 0.2),))  # motor held at 0°
    rec = record(held, motor="ideal", noise=False, link=link, substeps=4)
    after = rec.t > 0.15
    theory = _frequency_roots(tip_mass, beam_mass) ** 2 * math.sqrt(
        link.flexural_rigidity / (beam_mass * link.length**3)
    )
    first = _peak(rec.torque[after], rec.dt, 0.5 * theory[0], 1.5 * theory[0])
    second = _peak(rec.torque[after], rec.dt, 0.7 * theory[1], 1.3 * theory[1])
    assert first == pytest.approx(theory[0], rel=0.005)  # measured 2e-5 to 8e-5
    assert second == pytest.approx(theory[1], rel=0.02)  # measured < 3e-5


@pytest.mark.parametrize("backlash", [0.0, 0.004])
def test_energy_conserved_without_damping_motor_held(backlash: float):
    link = LinkParams(beam_mass=0.8, damping=0.0, mode_damping=0.0)
    motor = MotorParams(backlash=backlash, gear_damping=0.0, hub_inertia=0.02)
    model = beam.BeamModel(link, motor)
    tip = 1.5
    state, _ = beam.equilibrium(model, 0.3, tip)
    x = beam.hammer_hit(model, np.array(state), tip, 0.3)
    inverse = model.inverse_mass(tip, base_prescribed=not model.backlash)
    e_rest, e0 = beam.total_energy(model, np.array(state), tip), beam.total_energy(model, x, tip)
    substeps, dt = 16, 1e-3
    path = tuple(np.full(3 * substeps + 1, v) for v in (0.3, 0.0, 0.0))
    drift = 0.0
    for _ in range(3000):
        x = beam.rk4_step(model, x, tip, inverse, dt, substeps, stages=path)
        drift = max(drift, abs(beam.total_energy(model, x, tip) - e0))
    assert drift / (e0 - e_rest) < 1e-4  # RK4's dissipation of the fastest mode (it falls as h⁶)


def test_dead_zone_crossing_conserves_energy_through_the_contact():
    # No gravity, no friction, no damping: the free motor spins into the gap, hits the hub's teeth and
    # bounces; energy moves between the motor, the contact, the hub and the beam, and is conserved.
    link = LinkParams(beam_mass=0.5, damping=0.0, mode_damping=0.0, gravity=0.0)
    motor = MotorParams(backlash=0.01, gear_damping=0.0, hub_inertia=0.02, viscous=0.0, coulomb=0.0)
    model = beam.BeamModel(link, motor)
    inverse = model.inverse_mass(1.0)
    drifts = []
    for substeps in (4, 16):
        x = np.zeros(model.n_state)
        x[1] = 0.5  # the motor moves at 0.5 rad/s, the teeth 5 mrad away on either side
        e0 = beam.total_energy(model, x, 1.0)
        sides, worst = set(), 0.0
        for _ in range(2000):
            x = beam.rk4_step(model, x, 1.0, inverse, 1e-4, substeps, torque=0.0)
            delta = x[0] - x[4]
            if abs(delta) > 0.005:
                sides.add(np.sign(delta))
            worst = max(worst, abs(beam.total_energy(model, x, 1.0) - e0))
        assert sides == {-1.0, 1.0}  # the gap was crossed both ways
        drifts.append(worst / e0)
    # The contact force is continuous but its slope is not, so RK4 converges more slowly than h⁴
    # through it (measured about h^2.5); the energy is the model's invariant all the same.
    assert drifts[1] < 1e-6 and drifts[0] / drifts[1] > 8


def test_without_beam_mass_and_backlash_the_beam_code_is_eq1():
    # The beam module with Mb = 0 and a rigid gear, driven by the same torques, follows dynamics.py.
    model = beam.BeamModel(LinkParams(), MOTOR)
    assert (model.n_modes, model.backlash, model.n_state) == (1, False, 4)
    state = dynamics.equilibrium_state(1.0, 2.0, LinkParams())
    x, lumped = np.array(state), tuple(state)
    inverse = model.inverse_mass(2.0)
    rng = np.random.default_rng(0)
    for _ in range(2000):
        u = float(rng.normal(20.0, 5.0))
        x = beam.rk4_step(model, x, 2.0, inverse, 1e-3, 1, torque=u)
        lumped = dynamics.step_torque_components(lumped, 2.0, u, 1e-3, LinkParams(), MOTOR, 1, math)
    np.testing.assert_allclose(x, lumped, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("theta", [0.0, 0.6, 1.2])
def test_gauge_reads_the_exact_static_moment(theta: float):
    # At rest the gauge reads the torque that holds the arm: the moment of M at the tip and of Mb at
    # mid-length, M g l cos θt + (Mb/2) g l cos θb, to first order in the deflection (a few mrad).
    for backlash in (0.0, 0.004):
        link, motor = LinkParams(beam_mass=0.8), MotorParams(backlash=backlash, hub_inertia=0.02)
        model = beam.BeamModel(link, motor)
        state, torque = beam.equilibrium(model, theta, 1.3)
        x = np.array(state)
        dx = beam.derivatives(model, x, 1.3, model.inverse_mass(1.3), torque=torque)
        np.testing.assert_allclose(dx[1::2], 0.0, atol=1e-9)  # at rest, held by that torque
        gauge = beam.gauge_torque(model, x, dx, 1.3)
        assert gauge == pytest.approx(torque, rel=1e-9)  # force summation = the equilibrium's holding torque
        moment = (1.3 * math.cos(x[2]) + 0.4 * math.cos(x[model.base_index])) * link.gravity * link.length
        assert gauge == pytest.approx(moment, rel=2e-3, abs=1e-9)


def test_curvature_moment_converges_to_the_force_summation():
    errors = []
    for n in (2, 4, 8):
        model = beam.BeamModel(LinkParams(beam_mass=0.8, n_modes=n), MOTOR)
        state, torque = beam.equilibrium(model, 0.0, 1.3)
        x = np.array(state)
        dx = beam.derivatives(model, x, 1.3, model.inverse_mass(1.3), torque=torque)
        errors.append(abs(beam.curvature_torque(model, x) / beam.gauge_torque(model, x, dx, 1.3) - 1))
    assert errors[0] > errors[1] > errors[2] and errors[2] < 1e-3


def test_grasp_conserves_generalized_momentum_and_hit_adds_the_impulse():
    model = beam.BeamModel(LinkParams(beam_mass=0.8), MotorParams(backlash=0.004, hub_inertia=0.02))
    x = np.random.default_rng(1).normal(0.0, 0.1, model.n_state)
    rates = np.array([x[5], x[3], x[7], x[9]])
    y = beam.swap_payload(model, x, 1.2, 2.6)  # grasp
    rates_y = np.array([y[5], y[3], y[7], y[9]])
    np.testing.assert_allclose(model.mass_matrix(2.6) @ rates_y, model.mass_matrix(1.2) @ rates, rtol=1e-12)
    np.testing.assert_array_equal(y[0::2], x[0::2])
    assert np.array_equal(beam.swap_payload(model, x, 2.6, 1.2), x)  # release: nothing jumps
    z = beam.hammer_hit(model, x, 1.2, 0.3)
    kick = model.mass_matrix(1.2) @ (np.array([z[5], z[3], z[7], z[9]]) - rates)
    np.testing.assert_allclose(kick, [0.0, 0.3 * model.link.length, 0.0, 0.0], atol=1e-12)


def test_substeps_follow_the_fastest_mode_and_bad_plants_are_refused():
    config = EnvConfig(link=LinkParams(beam_mass=0.8), motor_params=MotorParams(backlash=0.004, hub_inertia=0.02))
    assert config.min_substeps >= 2 and EnvConfig().min_substeps == 1
    with pytest.raises(ValueError, match="hub"):
        EnvConfig(motor_params=MotorParams(backlash=0.004))  # a gap and no inertia behind it
    with pytest.raises(ValueError, match="beam_mass"):
        LinkParams(beam_mass=-1.0)
    with pytest.raises(ValueError, match="n_modes"):
        LinkParams(n_modes=2.5)
