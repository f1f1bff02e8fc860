"""Gain design for the tip loop on the linearized plant (python-control).

The tip loop sees the drive-held motor angle ``θm`` as its input. Its model is read off
:func:`flexarm_env.dynamics.linearize` (never re-derived): the tip rows of the Jacobian,

    d/dt [θt, θt'] = A_t [θt, θt'] + B_t θm,   A_t = A[2:, 2:],  B_t = A[2:, 0:1],

so ``B_t = [0, c/(m l²)]`` and ``A_t`` holds the gravity-softened stiffness and the beam
damping. The design places the tip poles (``control.place``) at ``ratio · ω0`` with damping
ratio ``zeta`` (``ω0`` the open-loop tip frequency at the design angle), or solves an LQR
(``control.lqr``) with the weights of :class:`DesignParams`.

:func:`closed_loop_matrix` assembles the loop as the env runs it — the drive's discrete PID
at the sensor period, the plant discretized with a zero-order hold, the controller's
derivative filter and the action held over ``frame_skip`` samples — for eigenvalue checks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np
from numpy.typing import NDArray

from flexarm_env import dynamics
from flexarm_env.params import LinkParams, MotorParams, check_mass

Array = NDArray[np.float64]
METHODS = ("place", "lqr")


@dataclass(frozen=True)
class DesignParams:
    """How the tip-loop gains are designed at one payload.

    Parameters
    ----------
    zeta : float
        Closed-loop damping ratio of the tip mode (``method="place"``), in (0, 1].
    ratio : float
        Closed-loop tip frequency over the open-loop one (``method="place"``), > 0.
    theta : float
        Arm angle (rad) at which the plant is linearized; 0 is horizontal, where the
        gravity torque is largest and its stiffness term ``m g l sin θ`` vanishes.
    method : str
        ``"place"`` (pole placement) or ``"lqr"``.
    q_angle : float
        LQR weight on the tip-angle error (1/rad²).
    q_rate : float
        LQR weight on the tip-rate error (s²/rad²).
    r_offset : float
        LQR weight on the command offset (1/rad²).
    """

    zeta: float = 0.7
    ratio: float = 1.0
    theta: float = 0.0
    method: str = "place"
    q_angle: float = 1.0
    q_rate: float = 1e-3
    r_offset: float = 1.0

    def __post_init__(self) -> None:
        for name in ("zeta", "ratio", "theta", "q_angle", "q_rate", "r_offset"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"DesignParams.{name} must be finite, got {value!r}")
        if not 0 < self.zeta <= 1:
            raise ValueError(f"DesignParams.zeta must be in (0, 1], got {self.zeta!r}")
        if self.ratio <= 0:
            raise ValueError(f"DesignParams.ratio must be > 0, got {self.ratio!r}")
        if self.method not in METHODS:
            raise ValueError(f"DesignParams.method must be one of {METHODS}, got {self.method!r}")
        if self.q_angle < 0 or self.q_rate < 0 or self.r_offset <= 0:
            raise ValueError(
                f"DesignParams needs q_angle, q_rate >= 0 and r_offset > 0, got "
                f"{self.q_angle!r}, {self.q_rate!r}, {self.r_offset!r}"
            )


def tip_model(
    mass: float, link: LinkParams | None = None, motor: MotorParams | None = None, theta: float = 0.0
) -> tuple[Array, Array]:
    """Tip subsystem ``(A_t, B_t)`` with the motor angle as input, from :func:`dynamics.linearize`.

    Parameters
    ----------
    mass : float
        Tip payload (kg).
    link, motor : LinkParams, MotorParams
        Plant parameters (defaults: Table 1 and the documented motor).
    theta : float
        Linearization angle (rad), arm at rest there.

    Returns
    -------
    A_t : ndarray, shape (2, 2)
        ``∂[θt', θt'']/∂[θt, θt']`` (1/s, 1/s²).
    B_t : ndarray, shape (2, 1)
        ``∂[θt', θt'']/∂θm`` (1/s²).
    """
    m = check_mass(mass)
    link = link or LinkParams()
    motor = motor or MotorParams()
    state = dynamics.equilibrium_state(theta, m, link)
    a, _ = dynamics.linearize(state, m, 0.0, link, motor)
    return a[2:, 2:].copy(), a[2:, 0:1].copy()


def design_gain(
    mass: float,
    params: DesignParams | None = None,
    link: LinkParams | None = None,
    motor: MotorParams | None = None,
) -> Array:
    """Tip-loop state-feedback gain ``K`` (shape (2,)) at payload ``mass`` (kg).

    The command offset is ``δ = −K · [θt − θt_ref, θt' − θt_ref']`` (rad), ``K`` in
    ``[rad/rad, rad·s/rad]``.
    """
    params = params or DesignParams()
    a, b = tip_model(mass, link, motor, params.theta)
    if params.method == "place":
        w0 = math.sqrt(-a[1, 0])
        wn = params.ratio * w0
        if params.zeta < 1:
            wd = wn * math.sqrt(1 - params.zeta**2)
            poles = [complex(-params.zeta * wn, wd), complex(-params.zeta * wn, -wd)]
        else:  # critically damped: two distinct real poles close to -wn keep place() well posed
            poles = [-wn * 0.999, -wn * 1.001]
        k = control.place(a, b, poles)
    else:
        q = np.diag([params.q_angle, params.q_rate])
        k, _, _ = control.lqr(a, b, q, np.array([[params.r_offset]]))
    return np.asarray(k, dtype=float).reshape(2)


# --------------------------------------------------------------------------- closed loop
def closed_loop_matrix(
    plant_mass: float,
    gain: Array,
    control_dt: float,
    rate_tau: float,
    link: LinkParams | None = None,
    motor: MotorParams | None = None,
    sample_dt: float = 1e-3,
    theta: float = 0.0,
    motor_rate: float = 0.0,
) -> Array:
    """Discrete closed-loop matrix over one control period, linearized, as the env runs it.

    State ``[θm, θm', θt, θt', z, y_prev, r]``: the plant, the drive's error integral ``z``
    (rad·s), and the controller's previous tip estimate ``y_prev`` and filtered tip rate
    ``r`` (see :class:`controllers.two_loop.TwoLoopController`). The drive's PID runs every
    ``sample_dt`` on the held command ``θref + δ``; the plant is ZOH-discretized over
    ``sample_dt``; the controller samples ``θt_e = θm − Γ/c`` every ``control_dt`` and holds
    ``δ = −K [θt_e, r]`` for ``control_dt / sample_dt`` samples.

    Parameters
    ----------
    plant_mass : float
        True payload of the plant (kg); ``gain`` may be designed for another.
    gain : array_like, shape (2,)
        Tip-loop gain ``K``.
    control_dt, sample_dt : float
        Control period and sensor/drive period (s); ``control_dt`` a whole multiple.
    rate_tau : float
        Time constant (s) of the controller's first-order filter on the tip rate.
    theta, motor_rate : float
        Operating point: arm angle (rad) and motor rate (rad/s), which sets the slope of the
        regularised Coulomb friction.

    Returns
    -------
    ndarray, shape (7, 7)
    """
    m = check_mass(plant_mass, "plant_mass")
    link = link or LinkParams()
    motor = motor or MotorParams()
    skip = round(control_dt / sample_dt)
    if skip < 1 or abs(skip * sample_dt - control_dt) > 1e-9 * control_dt:
        raise ValueError(f"control_dt must be a whole multiple of sample_dt={sample_dt!r}, got {control_dt!r}")
    k = np.asarray(gain, float).reshape(2)
    state = dynamics.equilibrium_state(theta, m, link)
    state[1] = motor_rate
    # One sample of drive + plant on s = [x(4), z] with the command offset δ as input: the drive's
    # loop with a zero command (dynamics.servo_loop_matrix), and the command's own path,
    # u = Kp δ + …, z ← z + δ dt, through the same zero-order hold.
    s_a = dynamics.servo_loop_matrix(state, m, link, motor, sample_dt)
    _, gam = dynamics.zoh(*dynamics.linearize(state, m, 0.0, link, motor), sample_dt)
    s_b = np.zeros((5, 1))
    s_b[:4, 0] = gam[:, 0] * motor.kp
    s_b[4, 0] = sample_dt
    # Held over `skip` samples.
    p = np.linalg.matrix_power(s_a, skip)
    q = sum((np.linalg.matrix_power(s_a, j) for j in range(skip)), np.zeros((5, 5))) @ s_b
    # Controller: y = θt (θm − Γ/c is exactly θt, linearized); r' filtered backward difference.
    alpha = control_dt / (rate_tau + control_dt)
    c_y = np.array([0.0, 0.0, 1.0, 0.0, 0.0])
    full = np.zeros((7, 7))
    # δ_k = −k0 y_k − k1 r_k with r_k = (1−α) r_{k−1} + α (y_k − y_{k−1})/dt, evaluated from the
    # state at k; we write everything in terms of [s_k, y_{k−1}, r_{k−1}].
    # r_k = (1−α) r_prev + (α/dt)(c_y s − y_prev)
    r_s = (alpha / control_dt) * c_y
    r_yp = -alpha / control_dt
    r_rp = 1.0 - alpha
    d_s = -k[0] * c_y - k[1] * r_s
    d_yp = -k[1] * r_yp
    d_rp = -k[1] * r_rp
    full[:5, :5] = p + q @ d_s[None, :]
    full[:5, 5] = q[:, 0] * d_yp
    full[:5, 6] = q[:, 0] * d_rp
    full[5, :5] = c_y  # y_prev ← y_k
    full[6, :5] = r_s  # r_prev ← r_k
    full[6, 5], full[6, 6] = r_yp, r_rp
    return full


def spectral_radius(matrix: Array) -> float:
    """Largest eigenvalue magnitude of ``matrix`` (< 1 means the discrete loop is stable)."""
    return float(np.max(np.abs(np.linalg.eigvals(matrix))))
