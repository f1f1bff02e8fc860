"""The linearized plant of an :class:`~flexarm_env.config.EnvConfig`, as the env runs it: numpy matrices.

The design model every classical controller uses. It is the small-signal model, about a pose at
rest, of everything between the action's command offset and the observation:

1. the link: the paper's eq. (1) on the lumped plant (:func:`flexarm_env.dynamics.linearize`,
   analytic), or the assumed-modes beam with its mass and modes and the gear with backlash
   (:mod:`flexarm_env.beam`), by central differences of the simulation's own batched right-hand
   side :func:`flexarm_env.beam.derivatives` and gauge :func:`flexarm_env.beam.gauge_torque`.
   At rest under gravity the teeth are in contact, so the backlash enters through the gear's
   contact stiffness and damping, where the gear torque is linear; the differences are exact
   there up to rounding, and ``cos θ`` (gravity) contributes an error of order ``h²``. The model
   holds while gravity keeps the teeth pressed: at 0.5 kg on the rig a 1 mrad offset near the
   second mode (107 Hz) parts them, and the response is then 42 % and 28° off the linear one;
   the drive's friction is linearized in motion (see :func:`plant_jacobians`);
2. the drive's discrete PID position loop of :class:`~flexarm_env.params.MotorParams` at the sensor
   period (:func:`flexarm_env.dynamics.servo_torque` without saturation), the plant held over each
   sample by a zero-order hold (:func:`flexarm_env.dynamics.zoh`); the offset adds to the command;
3. the sensors of :class:`~flexarm_env.params.SensorParams`: the encoder on the link base, its rate
   filter (:func:`flexarm_env.sensors.filter_rate`) and the strain-gauge channel's first-order
   bandwidth and delay (:class:`flexarm_env.sensors.TorqueChannel`); noise, drift, mains pickup,
   quantization and faults are not in a linear model;
4. the action held over ``frame_skip`` samples: one step of the model is one env step.

The model's step ``k`` is the env's: ``z[k+1] = A z[k] + B δ[k]``, ``y[k] = C z[k]`` (``D = 0``), where
``δ[k]`` (rad) is the offset of the action passed to ``step`` and ``y[k+1]`` what that step
observes. All variables are deviations from the operating point. The offset's saturation and rate
limit (``offset_limit``, ``offset_rate``) are not linear: the model records them for the designs.

:mod:`controllers.design_model` wraps these matrices as a python-control system.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flexarm_env import beam, dynamics
from flexarm_env.config import EnvConfig, check_payload
from flexarm_env.plant import BeamPlant, LumpedPlant, make_plant

Array = NDArray[np.float64]

#: The outputs of the model, in order: the strain-gauge reading (N·m, through the channel's
#: bandwidth and delay), the true base torque Γ (N·m), the encoder's angle of the link base (rad,
#: the observation's θm), the encoder's filtered rate (rad/s), the motor angle behind the gear
#: (rad; the encoder's angle on a rigid gear) and the tip angle θt (rad, a performance output).
OUTPUTS = ("gauge", "gauge_true", "encoder", "encoder_rate", "motor", "tip")
#: Relative central-difference step of the beam's Jacobians, times the scale of each variable.
_STEP = 1e-6


@dataclass(frozen=True)
class LinearModel:
    """The linearized, discretized plant of one configuration at one payload and pose.

    Attributes
    ----------
    a : ndarray, shape (n, n)
        State matrix over one control period.
    b : ndarray, shape (n, 1)
        Input matrix of the command offset (per rad).
    c : ndarray, shape (6, n)
        Output matrix, rows in the order of :data:`OUTPUTS`.
    d : ndarray, shape (6, 1)
        Feed-through (zero: an action is first seen in the observation of its own step).
    dt : float
        Control period (s), ``sensors.dt × frame_skip``.
    states : tuple of str
        State names: the plant's components, the drive's error integral, the held motor torque,
        the encoder's filtered rate and the strain-gauge channel's filter outputs (newest first).
    payload : float
        The payload (kg), ``info["payload"]``'s convention (on a beam with mass ``M + Mb/2``).
    theta : float
        The pose (rad): the drive's command, held at rest.
    offset_limit : float
        Largest command offset (rad): the action ±1.
    offset_rate : float
        Largest rate of the command offset (rad/s); ``inf`` for none.
    operating_point : ndarray, shape (n_state,)
        The plant's state at rest in the pose (the plant's components).
    torque : float
        The drive's torque that holds the pose (N·m).
    gauge : float
        The base torque Γ at rest in the pose (N·m).
    """

    a: Array
    b: Array
    c: Array
    d: Array
    dt: float
    states: tuple[str, ...]
    payload: float
    theta: float
    offset_limit: float
    offset_rate: float
    operating_point: Array
    torque: float
    gauge: float

    @property
    def outputs(self) -> tuple[str, ...]:
        """The output names, :data:`OUTPUTS`."""
        return OUTPUTS


def _state_names(n_modes: int, backlash: bool) -> tuple[str, ...]:
    names = ["theta_m", "theta_m_dot", "theta_t", "theta_t_dot"]
    if backlash:
        names += ["theta_b", "theta_b_dot"]
    for k in range(2, n_modes + 1):
        names += [f"r{k}", f"r{k}_dot"]
    return tuple(names)


def plant_jacobians(
    config: EnvConfig, payload: float, theta: float, motor_rate: float | None = None
) -> tuple[Array, Array, Array, Array, Array, float]:
    """The continuous plant, motor torque in, linearized at rest in a pose.

    ``x' = A x + B u`` and the base torque ``Γ = C x + D u`` about the equilibrium with the motor
    held at ``theta``; ``u`` is the motor torque (N·m).

    Parameters
    ----------
    config : EnvConfig
        Its link and motor parameters.
    payload : float
        Payload (kg), ``info["payload"]``'s convention.
    theta : float
        Motor angle at rest (rad).
    motor_rate : float, optional
        Motor rate (rad/s) at which the drive's friction ``B θm' + τc tanh(θm'/ωc)`` is linearized
        (the hub turning with the motor). None (default): in motion, ``|θm'| = 50 ωc``, where the
        slope is ``B``. At rest (0) the slope is ``B + τc/ωc`` (30.5 N·m·s/rad by default): the
        regularization of the Coulomb term, which acts only within ``ωc`` of rest, and which a
        sine run of the env, whose motor rate crosses ``ωc`` quickly, does not show.

    Returns
    -------
    A, B, C, D, x0, u0
        ``(n, n)``, ``(n, 1)``, ``(1, n)``, ``(1, 1)``; the plant's state at rest (the plant's
        components) and the torque that holds it (N·m).
    """
    mass = _check(config, payload, theta)
    if motor_rate is None:
        motor_rate = 50.0 * config.motor_params.coulomb_velocity
    if isinstance(motor_rate, bool) or not isinstance(motor_rate, (int, float)) or not math.isfinite(motor_rate):
        raise ValueError(f"motor_rate must be None or a finite rate (rad/s), got {motor_rate!r}")
    plant = make_plant(config.link, config.motor_params)
    state, _, torque = plant.equilibrium(float(theta), mass)
    rest = np.array(state, dtype=float)
    x0 = rest.copy()
    x0[1] = motor_rate
    if plant.base_index:  # the hub behind the gear turns with the motor
        x0[plant.base_index + 1] = motor_rate
    if isinstance(plant, LumpedPlant):
        a, b = dynamics.linearize(x0, mass, torque, config.link, config.motor_params)
        unit = np.eye(4)
        c = np.asarray(dynamics.coupling_torque(unit[0], unit[2], config.link), dtype=float)[None, :]  # linear: exact
        return a, b, c, np.zeros((1, 1)), rest, float(torque)
    a, b, c, d = _beam_jacobians(plant, x0, mass, torque)
    return a, b, c, d, rest, float(torque)


def _beam_jacobians(
    plant: BeamPlant, x0: Array, payload: float, torque: float, step: float = _STEP
) -> tuple[Array, Array, Array, Array]:
    """Central differences of the beam's right-hand side and gauge, every column in one batched call.

    ``step`` is the relative step (rad for angles, 10 ``step`` rad/s for rates, N·m for the torque).
    """
    model = plant.model
    n = model.n_state
    tip = plant.tip_mass(payload)
    x0 = np.array(x0, dtype=float)
    if model.backlash:  # the teeth in contact on the loaded side, pressed by at least a few steps
        delta = x0[0] - x0[4]
        margin = 0.5 * model.motor.backlash + 10 * step
        if abs(delta) < margin:
            x0[4] = x0[0] - (1.0 if delta >= 0 else -1.0) * margin
    scale = np.where(np.arange(n) % 2 == 0, 1.0, 10.0)  # rad for angles, rad/s for rates
    steps = np.concatenate([step * scale, [step * max(1.0, abs(torque))]])
    columns = n + 1
    perturb = np.zeros((n + 1, 2 * columns))
    for j in range(columns):
        perturb[j, j], perturb[j, columns + j] = steps[j], -steps[j]
    xs = x0[:, None] + perturb[:n]
    us = torque + perturb[n]
    masses = np.full(2 * columns, tip)
    inverse = model.inverse_mass(masses)
    dx = beam.derivatives(model, xs, masses, inverse, us)
    gamma = beam.gauge_torque(model, xs, dx, masses)
    jac = (dx[:, :columns] - dx[:, columns:]) / (2.0 * steps)
    gjac = (gamma[:columns] - gamma[columns:]) / (2.0 * steps)
    return jac[:, :n], jac[:, n:], gjac[None, :n], gjac[None, n:]


def _check(config: EnvConfig, payload: float, theta: float) -> float:
    if not isinstance(config, EnvConfig):
        raise ValueError(f"config must be an EnvConfig, got {config!r}")
    if config.motor != "servo" or config.control_mode != "motor_position":
        raise ValueError(
            "the design model is of the servo drive in control_mode='motor_position'; got "
            f"motor={config.motor!r}, control_mode={config.control_mode!r}"
        )
    if isinstance(payload, str):
        raise ValueError(f"payload must be a mass in kg, got {payload!r}")
    mass = check_payload(payload, link=config.link)
    if isinstance(theta, bool) or not isinstance(theta, (int, float, np.floating)) or not math.isfinite(theta):
        raise ValueError(f"theta must be a finite angle (rad), got {theta!r}")
    return float(mass)  # type: ignore[arg-type]


def linear_model(config: EnvConfig, payload: float, theta: float = 0.0, motor_rate: float | None = None) -> LinearModel:
    """The design model of ``config`` at ``payload`` (kg) in the pose ``theta`` (rad), one env step per step.

    Parameters
    ----------
    config : EnvConfig
        Any configuration with ``motor="servo"`` and ``control_mode="motor_position"``.
    payload : float
        Payload (kg), ``info["payload"]``'s convention: on a beam with mass the static-equivalent
        tip mass ``M + Mb/2``.
    theta : float
        Pose (rad): the drive's command, held at rest; gravity's stiffness depends on it.
    motor_rate : float, optional
        Motor rate (rad/s) at which friction is linearized; None: in motion (see :func:`plant_jacobians`).

    Returns
    -------
    LinearModel
    """
    a_c, b_c, c_g, d_g, x0, torque = plant_jacobians(config, payload, theta, motor_rate)
    motor, sensors = config.motor_params, config.sensors
    dt = sensors.dt
    phi, gam = dynamics.zoh(a_c, b_c, dt)
    n = len(a_c)
    plant = make_plant(config.link, config.motor_params)
    base = plant.base_index
    # The strain-gauge channel: a first-order filter, then a delay of lag + frac samples.
    bandwidth = sensors.torque_bandwidth
    alpha = 1.0 if math.isinf(bandwidth) else -math.expm1(-2 * math.pi * bandwidth * dt)
    lag_samples = sensors.torque_delay / dt
    lag = int(math.floor(lag_samples))
    frac = lag_samples - lag
    history = lag + (2 if frac else 1) if (alpha < 1 or lag_samples > 0) else 0
    i_int, i_tau, i_rate = n, n + 1, n + 2
    i_hist = n + 3
    size = i_hist + history
    # One sensor sample: z⁺ = F z + G δ. The drive's torque τ = Kz z + Kp δ (deviations; the
    # offset is not in the command's rate or acceleration).
    kz = np.zeros(size)
    kz[0], kz[1], kz[i_int] = -motor.kp, -motor.kd, motor.ki
    tau_row, tau_in = kz, motor.kp
    f = np.zeros((size, size))
    g = np.zeros(size)
    f[:n, :n] = phi
    f[:n] += np.outer(gam[:, 0], tau_row)
    g[:n] = gam[:, 0] * tau_in
    f[i_int] = np.zeros(size)
    f[i_int, i_int], f[i_int, 0] = 1.0, -dt
    g[i_int] = dt
    f[i_tau], g[i_tau] = tau_row, tau_in
    # Encoder rate: r⁺ = (1 − αr) r + (αr / dt)(θb⁺ − θb).
    alpha_r = dt / (sensors.rate_filter_tau + dt)
    f[i_rate] = (alpha_r / dt) * f[base]
    f[i_rate, base] -= alpha_r / dt
    f[i_rate, i_rate] += 1.0 - alpha_r
    g[i_rate] = (alpha_r / dt) * g[base]
    # The true base torque of the sample just taken: Γ⁺ = Cg x⁺ + Dg τ.
    gamma_f = c_g[0] @ f[:n] + d_g[0, 0] * tau_row
    gamma_g = float(c_g[0] @ g[:n] + d_g[0, 0] * tau_in)
    if history:
        f[i_hist] = alpha * gamma_f
        f[i_hist, i_hist] += 1.0 - alpha
        g[i_hist] = alpha * gamma_g
        for k in range(1, history):  # the delay line shifts by one sample
            f[i_hist + k, i_hist + k - 1] = 1.0
    # Outputs of the state after a sample.
    c = np.zeros((len(OUTPUTS), size))
    c[1, :n], c[1, i_tau] = c_g[0], d_g[0, 0]
    if history:
        c[0, i_hist + lag] = 1.0 - frac
        if frac:
            c[0, i_hist + lag + 1] = frac
    else:
        c[0] = c[1]
    c[2, base] = 1.0
    c[3, i_rate] = 1.0
    c[4, 0] = 1.0
    c[5, 2] = 1.0
    # The action held over frame_skip samples.
    skip = config.frame_skip
    a_d = np.linalg.matrix_power(f, skip)
    b_d = sum((np.linalg.matrix_power(f, j) @ g for j in range(skip)), np.zeros(size))
    names = _state_names(plant.model.n_modes, plant.model.backlash) if isinstance(plant, BeamPlant) else None
    states = (names or _state_names(1, False)) + ("drive_integral", "drive_torque", "encoder_rate")
    states += tuple(f"gauge_filter_{k}" for k in range(history))
    mass = float(payload)
    return LinearModel(
        a=a_d,
        b=b_d.reshape(size, 1),
        c=c,
        d=np.zeros((len(OUTPUTS), 1)),
        dt=config.dt,
        states=states,
        payload=mass,
        theta=float(theta),
        offset_limit=config.offset_limit,
        offset_rate=config.offset_rate,
        operating_point=x0,
        torque=torque,
        gauge=float(
            np.ravel(plant.gauge(tuple(x0[:, None]), plant.payload_data(np.array([mass])), np.array([torque])))[0]
        ),
    )


__all__ = ["OUTPUTS", "LinearModel", "linear_model", "plant_jacobians"]
