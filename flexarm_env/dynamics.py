"""The paper's lumped model: the gravity-loaded flexible link of eq. (1) and its actuator.

The beam with mass of the ``rig`` and ``hard`` tiers is :mod:`flexarm_env.beam`.

State ``x = [θm, θm', θt, θt']`` (rad, rad/s) with a leading batch axis, shape ``(N, 4)``.
Angles are measured from the horizontal, positive upward (``θ = π/2`` points straight up).

Equations
---------
Link, paper eq. (1)::

    c (θm − θt) = m l² θt'' + ν θt' + m g l cos θt

Coupling torque measured by the strain gauge, paper eq. (3)::

    Γ = c (θm − θt)

Actuator, reflected to the link side (the paper gives no motor model)::

    J θm'' + B θm' + τc tanh(θm'/ωc) = u − Γ,   |u| ≤ u_max

Every function here is pure. The kernels whose names start with ``_`` take the four state
components separately and a math namespace ``xp`` (``numpy`` for arrays, :mod:`math` for
Python floats), so that the envs' engine, the EKF's process model, the controllers and the
tests share one copy of the equations.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexarm_env import elementary
from flexarm_env.params import LinkParams, MotorParams

Components = tuple[Any, Any, Any, Any]
Array = NDArray[np.float64]


# --------------------------------------------------------------------------- kernels
def _cos(theta: Any, xp: ModuleType) -> Any:
    """``cos θ``: :func:`flexarm_env.elementary.cos` on arrays (the kernel's bits), ``math.cos`` on floats."""
    return elementary.cos(theta) if xp is np else xp.cos(theta)


def _tanh(z: Any, xp: ModuleType) -> Any:
    """``tanh z``: :func:`flexarm_env.elementary.tanh` on arrays (the kernel's bits), ``math.tanh`` on floats."""
    return elementary.tanh(z) if xp is np else xp.tanh(z)


def coupling_torque(theta_m: Any, theta_t: Any, link: LinkParams) -> Any:
    """Coupling torque ``Γ = c (θm − θt)`` (N·m), paper eq. (3)."""
    return link.stiffness * (theta_m - theta_t)


def tip_acceleration(
    theta_m: Any, theta_t: Any, theta_t_dot: Any, mass: Any, link: LinkParams, xp: ModuleType = np
) -> Any:
    """Tip angular acceleration ``θt''`` (rad/s²) from paper eq. (1)."""
    gamma = link.stiffness * (theta_m - theta_t)
    return (gamma - link.damping * theta_t_dot - mass * link.gravity * link.length * _cos(theta_t, xp)) / (
        mass * link.length**2
    )


def motor_acceleration(theta_m_dot: Any, gamma: Any, torque: Any, motor: MotorParams, xp: ModuleType = np) -> Any:
    """Motor angular acceleration ``θm''`` (rad/s²) from the actuator equation."""
    friction = motor.viscous * theta_m_dot + motor.coulomb * _tanh(theta_m_dot / motor.coulomb_velocity, xp)
    return (torque - gamma - friction) / motor.inertia


def _free_motor(
    theta_m: Any,
    theta_m_dot: Any,
    theta_t: Any,
    theta_t_dot: Any,
    torque: Any,
    mass: Any,
    link: LinkParams,
    motor: MotorParams,
    xp: ModuleType,
) -> Components:
    """Time derivative of the state with the motor driven by ``torque`` (N·m)."""
    gamma = link.stiffness * (theta_m - theta_t)
    return (
        theta_m_dot,
        motor_acceleration(theta_m_dot, gamma, torque, motor, xp),
        theta_t_dot,
        tip_acceleration(theta_m, theta_t, theta_t_dot, mass, link, xp),
    )


def _prescribed_motor(
    _theta_m: Any,
    _theta_m_dot: Any,
    theta_t: Any,
    theta_t_dot: Any,
    theta_m: Any,
    mass: Any,
    link: LinkParams,
    xp: ModuleType,
) -> Components:
    """Time derivative of the tip with ``θm`` (rad) prescribed; the motor components are not integrated (0)."""
    return 0.0, 0.0, theta_t_dot, tip_acceleration(theta_m, theta_t, theta_t_dot, mass, link, xp)


def rk4(
    f: Callable[..., Components], x: Components, h: float, u0: Any, u_half: Any, u1: Any, args: tuple[Any, ...]
) -> Components:
    """One classical Runge-Kutta step of ``x' = f(θm, θm', θt, θt', u, *args)`` over ``h`` (s).

    ``u0``, ``u_half`` and ``u1`` are the input at the start, the middle and the end of the step
    (the held torque three times, or the prescribed motor angle). Written out component by
    component: this is the single env's innermost loop. The equations are in ``f``'s kernels.
    """
    x0, x1, x2, x3 = x
    half = 0.5 * h
    a0, a1, a2, a3 = f(x0, x1, x2, x3, u0, *args)
    b0, b1, b2, b3 = f(x0 + half * a0, x1 + half * a1, x2 + half * a2, x3 + half * a3, u_half, *args)
    c0, c1, c2, c3 = f(x0 + half * b0, x1 + half * b1, x2 + half * b2, x3 + half * b3, u_half, *args)
    d0, d1, d2, d3 = f(x0 + h * c0, x1 + h * c1, x2 + h * c2, x3 + h * c3, u1, *args)
    sixth = h / 6.0
    return (
        x0 + sixth * (a0 + 2.0 * b0 + 2.0 * c0 + d0),
        x1 + sixth * (a1 + 2.0 * b1 + 2.0 * c1 + d1),
        x2 + sixth * (a2 + 2.0 * b2 + 2.0 * c2 + d2),
        x3 + sixth * (a3 + 2.0 * b3 + 2.0 * c3 + d3),
    )


def step_torque_components(
    x: Components,
    mass: Any,
    torque: Any,
    dt: float,
    link: LinkParams,
    motor: MotorParams,
    substeps: int = 1,
    xp: ModuleType = np,
) -> Components:
    """Advance the state by ``dt`` (s) with the motor torque held (zero-order hold), RK4."""
    h = dt / substeps
    args = (mass, link, motor, xp)
    for _ in range(substeps):
        x = rk4(_free_motor, x, h, torque, torque, torque, args)
    return x


def step_prescribed_components(
    x: Components,
    mass: Any,
    motor_path: Callable[[float], tuple[Any, Any, Any]],
    t: float,
    dt: float,
    link: LinkParams,
    substeps: int = 1,
    xp: ModuleType = np,
) -> Components:
    """Advance the state by ``dt`` (s) with ``θm`` prescribed (the ideal motor), RK4.

    ``motor_path(t) -> (θm, θm', θm'')`` gives the motor angle and its derivatives; the
    motor components of the returned state are set exactly to ``motor_path(t + dt)``.
    """
    h = dt / substeps
    args = (mass, link, xp)
    for k in range(substeps):
        s = t + k * h
        x = rk4(_prescribed_motor, x, h, motor_path(s)[0], motor_path(s + 0.5 * h)[0], motor_path(s + h)[0], args)
    theta_m, theta_m_dot, _ = motor_path(t + dt)
    return (theta_m, theta_m_dot, x[2], x[3])


def step_prescribed_stages(
    x: Components,
    mass: Any,
    angles: Any,
    rates: Any,
    start: Any,
    offset: Any,
    dt: float,
    link: LinkParams,
    substeps: int = 1,
    xp: ModuleType = np,
) -> Components:
    """:func:`step_prescribed_components` with the path tabulated at the stage times, ``θm = angles + offset``.

    Parameters
    ----------
    angles, rates : sequence or 1-D ndarray
        Motor angle (rad) and rate (rad/s) at the stage times; the sample's entries start at
        ``start`` and are, for substep ``k``, ``s, s + h/2, s + h`` with ``s = t + k h``, then
        ``t + dt`` (``3 substeps + 1`` entries, :func:`flexarm_env.episode.stage_table`).
    start : int or ndarray of int
        Index of the sample's first entry (one per arm for a batch).
    offset : float or ndarray
        Added to the tabulated angle (rad), e.g. the action's offset.
    """
    h = dt / substeps
    args = (mass, link, xp)
    for k in range(substeps):
        j = start + 3 * k
        x = rk4(_prescribed_motor, x, h, angles[j] + offset, angles[j + 1] + offset, angles[j + 2] + offset, args)
    end = start + 3 * substeps
    return (angles[end] + offset, rates[end], x[2], x[3])


def ideal_motor_torque(theta_m_dot: Any, theta_m_ddot: Any, gamma: Any, motor: MotorParams, xp: ModuleType = np) -> Any:
    """Drive torque (N·m) that the ideal motor's prescribed path implies, for the record only.

    The actuator equation solved for ``u``: ``u = Γ + J θm'' + B θm' + τc tanh(θm'/ωc)``, with
    ``θm'`` (rad/s), ``θm''`` (rad/s²) and ``Γ`` (N·m). Floats with ``xp=math``, arrays with numpy.
    """
    return (
        gamma
        + motor.inertia * theta_m_ddot
        + motor.viscous * theta_m_dot
        + motor.coulomb * _tanh(theta_m_dot / motor.coulomb_velocity, xp)
    )


# --------------------------------------------------------------------------- servo drive
def slew_offset(offset: Any, target: Any, max_step: float, xp: ModuleType = np) -> Any:
    """The drive's command offset moved towards ``target`` by at most ``max_step`` (rad) in one sample.

    The env's action asks for an offset ``target = a · offset_limit`` of the drive's command from
    the reference; a real drive's profile limits the rate of such a correction to
    ``offset_rate`` rad/s, i.e. ``max_step = offset_rate · dt`` per sample (``inf``: no limit).
    """
    if math.isinf(max_step):
        return target
    step = target - offset
    if xp is np:
        return offset + np.minimum(np.maximum(step, -max_step), max_step)
    return offset + min(max(step, -max_step), max_step)


def servo_torque(
    command: Any,
    command_rate: Any,
    command_accel: Any,
    theta_m: Any,
    theta_m_dot: Any,
    integral: Any,
    dt: float,
    motor: MotorParams,
    xp: ModuleType = np,
) -> tuple[Any, Any]:
    """One sample of the drive's discrete PID position loop with feed-forward.

    ``u = J θcmd'' + Kp e + Kd e' + Ki ∫e``, ``e = θcmd − θm``, saturated at ``±u_max``;
    the integrator is frozen while the output saturates in the direction of the error
    (anti-windup).

    Returns
    -------
    torque, integral
        The held motor torque (N·m) and the updated error integral (rad·s).
    """
    error = command - theta_m
    raw = (
        motor.inertia * command_accel + motor.kp * error + motor.kd * (command_rate - theta_m_dot) + motor.ki * integral
    )
    limit = motor.torque_limit
    torque = xp.minimum(xp.maximum(raw, -limit), limit) if xp is np else min(max(raw, -limit), limit)
    saturated = (raw - torque) * error > 0
    integral = integral + (error * dt) * (1.0 - saturated)
    return torque, integral


# --------------------------------------------------------------------------- batched API
def _split(state: ArrayLike) -> tuple[Array, Components]:
    x = np.asarray(state, dtype=float)
    if x.shape[-1] != 4:
        raise ValueError(f"state must have 4 components on its last axis, got shape {x.shape}")
    return x, (x[..., 0], x[..., 1], x[..., 2], x[..., 3])


def derivatives(state: ArrayLike, mass: ArrayLike, torque: ArrayLike, link: LinkParams, motor: MotorParams) -> Array:
    """Time derivative of the state, ``f(x, u)``.

    Parameters
    ----------
    state : array_like, shape (N, 4) or (4,)
        ``[θm, θm', θt, θt']`` (rad, rad/s).
    mass : array_like, shape (N,) or scalar
        Tip payload ``m`` (kg).
    torque : array_like, shape (N,) or scalar
        Motor torque ``u`` (N·m), link side, already saturated.
    link, motor : LinkParams, MotorParams

    Returns
    -------
    ndarray, shape like ``state``
        ``[θm', θm'', θt', θt'']``.
    """
    _, x = _split(state)
    return np.stack(_free_motor(*x, np.asarray(torque, float), np.asarray(mass, float), link, motor, np), axis=-1)


def rk4_step(
    state: ArrayLike,
    mass: ArrayLike,
    torque: ArrayLike,
    dt: float,
    link: LinkParams,
    motor: MotorParams,
    substeps: int = 1,
) -> Array:
    """Advance a batch of states by ``dt`` (s) with the torque held, ``substeps`` RK4 steps."""
    if not dt > 0 or substeps < 1:
        raise ValueError(f"need dt > 0 and substeps >= 1, got dt={dt!r}, substeps={substeps!r}")
    _, x = _split(state)
    out = step_torque_components(x, np.asarray(mass, float), np.asarray(torque, float), dt, link, motor, substeps)
    return np.stack(out, axis=-1)


def rk4_step_prescribed(
    state: ArrayLike,
    mass: ArrayLike,
    motor_path: Callable[[float], tuple[Any, Any, Any]],
    t: float,
    dt: float,
    link: LinkParams,
    substeps: int = 1,
) -> Array:
    """Advance a batch of states by ``dt`` (s) with ``θm`` prescribed by ``motor_path`` (ideal motor)."""
    _, x = _split(state)
    out = step_prescribed_components(x, np.asarray(mass, float), motor_path, t, dt, link, substeps)
    return np.stack(np.broadcast_arrays(*out), axis=-1)


def static_tip_angle(theta_m: ArrayLike, mass: ArrayLike, link: LinkParams, tol: float = 1e-14) -> Array:
    """Tip angle at rest for a held motor angle: solves ``c (θm − θt) = m g l cos θt``.

    Newton's method from ``θt = θm``; the root is unique while ``c > m g l``.

    Returns
    -------
    ndarray
        ``θt`` (rad), broadcast shape of the inputs.
    """
    theta_m = np.asarray(theta_m, float)
    m = np.asarray(mass, float)
    c, w = link.stiffness, m * link.gravity * link.length
    if np.any(w >= c):
        raise ValueError(f"payload too heavy for a unique equilibrium: m g l = {np.max(w)!r} >= c = {c!r}")
    theta_t = np.array(theta_m, dtype=float) + 0.0 * m
    for _ in range(50):
        residual = c * (theta_m - theta_t) - w * np.cos(theta_t)
        step = residual / (-c + w * np.sin(theta_t))
        theta_t = theta_t - step
        if np.all(np.abs(step) < tol):
            break
    return theta_t


def motor_angle_for_tip(theta_t: ArrayLike, mass: ArrayLike, link: LinkParams) -> Array:
    """Motor angle that holds the tip at rest at ``θt``: ``θm = θt + m g l cos θt / c`` (rad)."""
    theta_t = np.asarray(theta_t, float)
    return theta_t + np.asarray(mass, float) * link.gravity * link.length * np.cos(theta_t) / link.stiffness


def equilibrium_state(theta_m: ArrayLike, mass: ArrayLike, link: LinkParams) -> Array:
    """State at rest with the motor held at ``θm``: ``[θm, 0, θt*, 0]``, shape (..., 4)."""
    theta_t = static_tip_angle(theta_m, mass, link)
    theta_m = np.broadcast_to(np.asarray(theta_m, float), theta_t.shape)
    zeros = np.zeros_like(theta_t)
    return np.stack([theta_m, zeros, theta_t, zeros], axis=-1)


def small_oscillation_frequency(theta_t0: ArrayLike, mass: ArrayLike, link: LinkParams) -> Array:
    """Tip frequency with the motor held, ``sqrt((c − m g l sin θ0) / (m l²))`` (rad/s), undamped."""
    m = np.asarray(mass, float)
    k = link.stiffness - m * link.gravity * link.length * np.sin(np.asarray(theta_t0, float))
    return np.sqrt(k / (m * link.length**2))


def linearize(
    state: ArrayLike, mass: float, torque: float, link: LinkParams, motor: MotorParams
) -> tuple[Array, Array]:
    """Jacobians ``A = ∂f/∂x`` (4×4) and ``B = ∂f/∂u`` (4×1) of :func:`derivatives` at one point."""
    x = np.asarray(state, float).reshape(4)
    theta_m_dot, theta_t = x[1], x[2]
    c, nu, lg = link.stiffness, link.damping, link.length
    J = motor.inertia
    friction_slope = (
        motor.viscous + motor.coulomb / motor.coulomb_velocity / np.cosh(theta_m_dot / motor.coulomb_velocity) ** 2
    )
    ml2 = mass * lg**2
    a = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-c / J, -friction_slope / J, c / J, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [c / ml2, 0.0, (-c + mass * link.gravity * lg * np.sin(theta_t)) / ml2, -nu / ml2],
        ]
    )
    b = np.array([[0.0], [1.0 / J], [0.0], [0.0]])
    return a, b


def zoh(a: ArrayLike, b: ArrayLike, dt: float) -> tuple[Array, Array]:
    """Zero-order-hold discretization of ``x' = a x + b u`` over ``dt`` (s): ``(Φ, Γ)`` of ``x⁺ = Φ x + Γ u``.

    :func:`scipy.signal.cont2discrete` with ``method="zoh"``, the one discretization the servo loop,
    the controllers' closed-loop checks and the estimators' filters share.
    """
    from scipy.signal import cont2discrete

    a, b = np.atleast_2d(np.asarray(a, float)), np.asarray(b, float).reshape(len(a), -1)
    phi, gamma, *_ = cont2discrete((a, b, np.eye(len(a)), np.zeros_like(b)), dt, method="zoh")
    return np.asarray(phi, dtype=np.float64), np.asarray(gamma, dtype=np.float64)


def servo_loop_matrix(state: ArrayLike, mass: float, link: LinkParams, motor: MotorParams, dt: float) -> Array:
    """Discrete closed-loop matrix of the drive's PID and the linearized link, as the env runs them.

    The plant is linearized at ``state`` (:func:`linearize`) and discretized with a zero-order
    hold over ``dt`` (s); the drive samples ``θm, θm'`` and its error integral every ``dt``
    (:func:`servo_torque` without saturation or feed-forward). The state of the returned 5×5
    matrix is ``[δθm, δθm', δθt, δθt', ∫e]``; the loop is stable when every eigenvalue lies
    inside the unit circle.
    """
    a, b = linearize(state, mass, 0.0, link, motor)
    ad, bd = zoh(a, b, dt)
    closed = np.zeros((5, 5))
    closed[:4, :4] = ad
    closed[4, 4] = 1.0
    closed[4, 0] = -dt
    gain = np.array([[-motor.kp, -motor.kd, 0.0, 0.0, motor.ki]])
    closed[:4, :] += bd @ gain
    return closed


def total_energy(state: ArrayLike, mass: ArrayLike, link: LinkParams, motor: MotorParams) -> Array:
    """Mechanical energy (J): ``½Jθm'² + ½ml²θt'² + ½c(θm−θt)² + m g l sin θt``."""
    _, (theta_m, theta_m_dot, theta_t, theta_t_dot) = _split(state)
    m = np.asarray(mass, float)
    return (
        0.5 * motor.inertia * theta_m_dot**2
        + 0.5 * m * link.length**2 * theta_t_dot**2
        + 0.5 * link.stiffness * (theta_m - theta_t) ** 2
        + m * link.gravity * link.length * np.sin(theta_t)
    )


def swap_payload(state: ArrayLike, old_mass: ArrayLike, new_mass: ArrayLike) -> Array:
    """Grasp or release (kg to kg). Returns a new state.

    Mass gained (an object taken at rest): tip angular momentum conserved, ``m₁ θt'₁ = m₂ θt'₂``.
    Mass lost (an object let go): it takes its own momentum along and the tip rate does not jump.
    At rest both are the same; during motion the second keeps a release from speeding the tip up
    by ``m₁/m₂`` (7.6× for a 3.8 kg object let go by a 0.5 kg gripper).
    """
    x = np.array(state, dtype=float)
    old, new = np.asarray(old_mass, float), np.asarray(new_mass, float)
    x[..., 3] = x[..., 3] * np.where(new > old, old / new, 1.0)
    return x


def hammer_hit(state: ArrayLike, impulse: ArrayLike, mass: ArrayLike, link: LinkParams) -> Array:
    """A tangential impulse ``I`` (N·s) at the tip: ``Δθt' = I / (m l)``. Returns a new state."""
    x = np.array(state, dtype=float)
    x[..., 3] = x[..., 3] + np.asarray(impulse, float) / (np.asarray(mass, float) * link.length)
    return x


def assert_finite(state: ArrayLike, name: str = "state") -> None:
    """Raise ValueError naming ``name`` if any entry is NaN or infinite."""
    if not np.all(np.isfinite(state)):
        raise ValueError(f"{name} is not finite: {np.asarray(state)!r}")


__all__ = [
    "coupling_torque",
    "tip_acceleration",
    "motor_acceleration",
    "ideal_motor_torque",
    "step_torque_components",
    "step_prescribed_components",
    "step_prescribed_stages",
    "servo_torque",
    "slew_offset",
    "derivatives",
    "rk4",
    "rk4_step",
    "rk4_step_prescribed",
    "static_tip_angle",
    "motor_angle_for_tip",
    "equilibrium_state",
    "small_oscillation_frequency",
    "linearize",
    "zoh",
    "servo_loop_matrix",
    "total_energy",
    "swap_payload",
    "hammer_hit",
    "assert_finite",
]
