"""The physics against theory and independent references (solve_ivp, finite differences)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from flexarm_env import dynamics as d
from flexarm_env import record
from flexarm_env.params import TABLE1_PAYLOADS, LinkParams, MotorParams
from flexarm_env.scenarios import HammerHit, Scenario, exp1
from flexarm_env.trajectories import Trajectory

LINK = LinkParams()
MOTOR = MotorParams()
MASSES = np.array(list(TABLE1_PAYLOADS.values()))


@pytest.mark.parametrize("theta_m", [0.0, math.pi / 4, math.pi / 2, -0.3, 1.2])
def test_static_equilibrium_torque_is_gravity_torque(theta_m):
    x = d.equilibrium_state(theta_m, MASSES, LINK)
    gamma = d.coupling_torque(x[:, 0], x[:, 2], LINK)
    np.testing.assert_allclose(gamma, MASSES * LINK.gravity * LINK.length * np.cos(x[:, 2]), rtol=1e-12, atol=1e-12)
    # At rest the link is in equilibrium and a motor torque equal to Γ holds the motor.
    f = d.derivatives(x, MASSES, gamma, LINK, MOTOR)
    np.testing.assert_allclose(f, 0.0, atol=1e-9)
    np.testing.assert_allclose(d.motor_angle_for_tip(x[:, 2], MASSES, LINK), theta_m, atol=1e-12)


def test_static_sag_matches_design_figures():
    # docs/model.md: the static sag m g l / c is 4.7-12 mrad at horizontal.
    x = d.equilibrium_state(0.0, MASSES, LINK)
    sag = x[:, 0] - x[:, 2]
    np.testing.assert_allclose(sag, MASSES * LINK.gravity * LINK.length / LINK.stiffness, rtol=0.02)
    assert 4.6e-3 < sag.min() and sag.max() < 12.1e-3


def _dominant_frequency(signal: np.ndarray, dt: float) -> float:
    """Peak of the Hann-windowed, 16x zero-padded spectrum, refined by a parabola (rad/s)."""
    y = (signal - signal.mean()) * np.hanning(signal.size)
    n = 16 * signal.size
    spectrum = np.abs(np.fft.rfft(y, n))
    k = int(np.argmax(spectrum[1:])) + 1
    a, b, c = np.log(spectrum[k - 1 : k + 2])
    shift = 0.5 * (a - c) / (a - 2 * b + c)
    return 2 * math.pi * (k + shift) / (n * dt)


@pytest.mark.parametrize("mass", list(TABLE1_PAYLOADS.values()))
def test_hammer_hit_frequency_matches_small_oscillation_theory(mass):
    scenario = Scenario("hit", 12.0, Trajectory(0.0), mass, hits=(HammerHit(0.2, 0.2),))
    rec = record(scenario, seed=3, motor="ideal", noise=True)
    after = rec.t > 0.25
    measured = _dominant_frequency(rec.torque[after], rec.dt)
    theta0 = d.static_tip_angle(0.0, mass, LINK)
    stiffness = LINK.stiffness - mass * LINK.gravity * LINK.length * math.sin(theta0)
    theory = math.sqrt(stiffness / (mass * LINK.length**2))
    assert measured == pytest.approx(theory, rel=0.01)
    assert measured == pytest.approx(float(d.small_oscillation_frequency(theta0, mass, LINK)), rel=0.01)


def test_servo_frequency_matches_closed_loop_eigenvalue():
    """With the drive in the loop the tip rings at the closed-loop eigenfrequency, a few % below clamped."""
    mass = TABLE1_PAYLOADS["m2"]
    scenario = Scenario("hit", 12.0, Trajectory(0.0), mass, hits=(HammerHit(0.2, 0.2),))
    rec = record(scenario, seed=3, motor="servo", noise=False)
    measured = _dominant_frequency(rec.torque[rec.t > 0.25], rec.dt)
    x0 = d.equilibrium_state(0.0, mass, LINK)
    eig = np.linalg.eigvals(d.servo_loop_matrix(x0, mass, LINK, MOTOR, 1e-3)).astype(complex)
    s = np.log(eig) / 1e-3
    flexible = s[np.argmin(np.abs(np.abs(s.imag) - 35.0))]
    assert measured == pytest.approx(abs(flexible.imag), rel=0.01)
    assert 0.9 < measured / LINK.natural_frequency(mass) < 1.0


def test_servo_loop_is_stable_over_payloads_and_poses():
    worst = max(
        np.max(np.abs(np.linalg.eigvals(d.servo_loop_matrix(d.equilibrium_state(th, m, LINK), m, LINK, MOTOR, 1e-3))))
        for m in np.linspace(0.8, 3.5, 7)
        for th in np.linspace(-0.3, math.pi / 2, 7)
    )
    assert worst < 1.0
    # The integrator time matters: Ti = 0.05 s destabilises the flexible mode (docs/model.md).
    fast = MotorParams(servo_integral_time=0.05)
    x0 = d.equilibrium_state(math.pi / 4, 1.69, LINK)
    assert np.max(np.abs(np.linalg.eigvals(d.servo_loop_matrix(x0, 1.69, LINK, fast, 1e-3)))) > 1.0


@pytest.mark.parametrize("substeps", [1, 2])
def test_energy_conserved_without_damping_motor_held(substeps):
    """RK4 loses the oscillation energy at its known rate, ``1 − |R(iωh)|^(2N)``, and nothing else.

    On an undamped oscillator RK4 multiplies the mode's amplitude by ``R(iωh)`` each step, with
    ``R(z) = 1 + z + z²/2 + z³/6 + z⁴/24`` and ``|R(iy)|² = 1 − y⁶/72 + y⁸/576``: the energy loses
    ``N y⁶/72`` in ``N`` steps. Measured over 10 s at 1 ms (m1 / m2 / m3): substeps=1 (the paper tier's
    default) 1.093e-6 / 3.445e-7 / 6.613e-8 of the oscillation energy, substeps=2 3.417e-8 / 1.077e-8 /
    2.067e-9, each within 0.1 % of the formula.
    """
    link = LinkParams(damping=0.0)
    x = d.equilibrium_state(0.0, MASSES, link)
    e_rest = d.total_energy(x, MASSES, link, MOTOR)
    y = d.small_oscillation_frequency(x[:, 2], MASSES, link) * 1e-3 / substeps
    x = d.hammer_hit(x, 0.2, MASSES, link)
    e0 = d.total_energy(x, MASSES, link, MOTOR)

    def held(_t):
        return 0.0, 0.0, 0.0

    drift = np.zeros(3)
    for k in range(10_000):  # 10 s at 1 ms
        x = d.rk4_step_prescribed(x, MASSES, held, k * 1e-3, 1e-3, link, substeps)
        if k % 500 == 499:
            drift = np.maximum(drift, np.abs(d.total_energy(x, MASSES, link, MOTOR) - e0))
    loss = (e0 - d.total_energy(x, MASSES, link, MOTOR)) / (e0 - e_rest)  # of the oscillation energy
    r2 = (1 - y**2 / 2 + y**4 / 24) ** 2 + (y - y**3 / 6) ** 2  # |R(iy)|²
    np.testing.assert_allclose(loss, 1 - r2 ** (10_000 * substeps), rtol=1e-2)
    assert np.all(drift / (e0 - e_rest) <= 1.01 * loss)  # a steady loss: no checkpoint is further off


@settings(max_examples=40, deadline=None)
@given(
    theta_m=st.floats(-1.0, 2.0),
    theta_m_dot=st.floats(-2.0, 2.0),
    deflection=st.floats(-0.02, 0.02),
    theta_t_dot=st.floats(-2.0, 2.0),
    mass=st.floats(0.5, 3.5),
)
def test_linearization_matches_finite_differences(theta_m, theta_m_dot, deflection, theta_t_dot, mass):
    x = np.array([theta_m, theta_m_dot, theta_m - deflection, theta_t_dot])
    u = 3.0
    a, b = d.linearize(x, mass, u, LINK, MOTOR)
    h = 1e-6
    a_fd = np.empty((4, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = h * max(1.0, abs(x[j]))
        a_fd[:, j] = (d.derivatives(x + e, mass, u, LINK, MOTOR) - d.derivatives(x - e, mass, u, LINK, MOTOR)) / (
            2 * e[j]
        )
    b_fd = (d.derivatives(x, mass, u + h, LINK, MOTOR) - d.derivatives(x, mass, u - h, LINK, MOTOR)) / (2 * h)
    scale = np.abs(a).max(axis=1, keepdims=True)
    np.testing.assert_allclose(a / scale, a_fd / scale, atol=1e-6)
    np.testing.assert_allclose(b[:, 0], b_fd, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("mass", list(TABLE1_PAYLOADS.values()))
def test_rk4_matches_solve_ivp_on_exp1_ideal_motor(mass):
    rec = record("exp1", payload=mass, motor="ideal", noise=False)
    reference = exp1(mass).reference
    c, nu, g, l = LINK.stiffness, LINK.damping, LINK.gravity, LINK.length

    def link_ode(t, y):  # paper eq. (1), written here independently of flexarm_env.dynamics
        theta_m = float(reference(t)[0])
        return [y[1], (c * (theta_m - y[0]) - nu * y[1] - mass * g * l * math.cos(y[0])) / (mass * l**2)]

    y0 = [rec.theta_t[0], 0.0]
    sol = solve_ivp(link_ode, (0.0, rec.t[-1]), y0, method="DOP853", t_eval=rec.t, rtol=1e-13, atol=1e-15)
    assert sol.success
    # Measured against this reference (m1 / m2 / m3): 5.1e-11 / 3.9e-11 / 3.5e-11 rad at 1 ms, and with
    # 2 substeps 3.3e-12 / 2.5e-12 / 2.2e-12 rad, 15.4-15.8x less: RK4's fourth order (16x), not the
    # reference's error (rtol 1e-12 instead of 1e-13 moves the 1 ms figures by under 3 %).
    error = np.max(np.abs(sol.y[0] - rec.theta_t))
    assert error < 1e-10
    finer = record("exp1", payload=mass, motor="ideal", noise=False, substeps=2)
    assert 12.0 < error / np.max(np.abs(sol.y[0] - finer.theta_t)) < 20.0
    np.testing.assert_allclose(rec.theta_m, reference(rec.t)[0], atol=1e-12)


def test_payload_swap_conserves_tip_angular_momentum_on_a_grasp_and_the_rate_on_a_release():
    x = np.array([[0.3, 0.1, 0.29, 0.7], [1.0, -0.2, 1.01, -1.3]])
    m_old, m_new = np.array([1.15, 2.93]), np.array([2.93, 1.15])
    y = d.swap_payload(x, m_old, m_new)
    np.testing.assert_allclose(m_new[0] * y[0, 3], m_old[0] * x[0, 3], rtol=1e-15)  # grasp: momentum
    assert y[1, 3] == x[1, 3]  # release: the object leaves with its momentum, the tip rate does not jump
    np.testing.assert_array_equal(y[:, :3], x[:, :3])
    assert x[0, 3] == 0.7  # pure: the input is untouched


def test_hammer_hit_changes_tip_rate_by_impulse_over_ml():
    x = d.equilibrium_state(0.0, MASSES, LINK)
    y = d.hammer_hit(x, 0.3, MASSES, LINK)
    np.testing.assert_allclose(y[:, 3] - x[:, 3], 0.3 / (MASSES * LINK.length))


def test_scalar_and_batched_kernels_agree():
    x = np.array([[0.5, 0.2, 0.49, -0.1], [1.2, -0.4, 1.21, 0.3]])
    m, u = np.array([1.2, 2.5]), np.array([10.0, -4.0])
    batched = d.rk4_step(x, m, u, 1e-3, LINK, MOTOR, substeps=2)
    for i in range(2):
        scalar = d.step_torque_components(tuple(x[i]), m[i], u[i], 1e-3, LINK, MOTOR, 2, math)
        np.testing.assert_allclose(batched[i], scalar, rtol=1e-15, atol=1e-15)


def test_servo_torque_saturates_and_freezes_integrator():
    torque, integral = d.servo_torque(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1e-3, MOTOR, math)
    assert torque == MOTOR.torque_limit and integral == 0.0
    torque, integral = d.servo_torque(1e-5, 0.0, 0.0, 0.0, 0.0, 0.0, 1e-3, MOTOR, math)
    assert torque == pytest.approx(MOTOR.kp * 1e-5) and integral == pytest.approx(1e-8)
    t_arr, i_arr = d.servo_torque(np.array([1.0, 1e-5]), 0.0, 0.0, 0.0, 0.0, np.zeros(2), 1e-3, MOTOR, np)
    np.testing.assert_allclose(t_arr, [MOTOR.torque_limit, MOTOR.kp * 1e-5])
    np.testing.assert_allclose(i_arr, [0.0, 1e-8])


def test_bad_inputs():
    with pytest.raises(ValueError, match="4 components"):
        d.derivatives(np.zeros(3), 1.0, 0.0, LINK, MOTOR)
    with pytest.raises(ValueError, match="too heavy"):
        d.static_tip_angle(0.0, 300.0, LINK)
    with pytest.raises(ValueError, match="dt"):
        d.rk4_step(np.zeros(4), 1.0, 0.0, 0.0, LINK, MOTOR)
    with pytest.raises(ValueError, match="not finite"):
        d.assert_finite(np.array([0.0, math.nan]))
