"""The design model of any :class:`~flexarm_env.config.EnvConfig`: a discrete python-control system.

One linearization for every classical design: :func:`flexarm_env.linearization.linear_model` (the
beam with its mass and modes, the gear in contact, the drive's PID loop, the encoder's rate filter,
the strain-gauge channel's bandwidth and delay, the action held over ``frame_skip`` samples), at a
payload and a pose, wrapped as a ``control.StateSpace`` with the env's control period as its time
step. Its input is the command offset ``δ`` (rad, the action times ``offset_limit``); its outputs are
:data:`flexarm_env.linearization.OUTPUTS`. The offset's saturation and rate limit, which no linear
model holds, are recorded beside it for the designs to respect.

>>> from flexarm_env import presets
>>> model = design_model(presets.get("rig"), payload=1.69)
>>> model.system.output_labels[0]
'gauge'
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from flexarm_env.config import EnvConfig
from flexarm_env.linearization import OUTPUTS, LinearModel, linear_model
from flexarm_env.params import LinkParams, MotorParams, SensorParams

#: What a design reads of an :class:`~flexarm_env.config.EnvConfig`, hashable (the configs are not,
#: their scenario arguments being a dict): link, motor, sensors, ``frame_skip``, ``offset_limit``
#: (rad) and ``offset_rate`` (rad/s). The key of the design caches.
DesignKey = tuple[LinkParams, MotorParams, SensorParams, int, float, float]


def design_key(config: EnvConfig, offset_limit: float | None = None) -> DesignKey:
    """The :data:`DesignKey` of ``config``; ``offset_limit`` (rad) replaces the config's if given."""
    limit = config.offset_limit if offset_limit is None else offset_limit
    return (
        config.link,
        config.motor_params,
        config.sensors,
        int(config.frame_skip),
        float(limit),
        float(config.offset_rate),
    )


def design_config(key: DesignKey) -> EnvConfig:
    """The config a design sees for ``key``: its fields, every other one at its default."""
    link, motor, sensors, frame_skip, offset_limit, offset_rate = key
    return EnvConfig(
        link=link,
        motor_params=motor,
        sensors=sensors,
        frame_skip=frame_skip,
        offset_limit=offset_limit,
        offset_rate=offset_rate,
    )


@dataclass(frozen=True)
class DesignModel:
    """A configuration's plant linearized at one payload and pose, as python-control sees it.

    Attributes
    ----------
    system : control.StateSpace
        Discrete (``dt`` = the env's control period, s); input ``"offset"`` (rad), outputs
        :data:`~flexarm_env.linearization.OUTPUTS` (N·m, N·m, rad, rad/s, rad, rad), states the
        ``states`` of :class:`~flexarm_env.linearization.LinearModel`.
    linear : LinearModel
        The numpy matrices and the operating point it was built from.
    """

    system: control.StateSpace
    linear: LinearModel

    @property
    def dt(self) -> float:
        """Control period (s)."""
        return self.linear.dt

    @property
    def payload(self) -> float:
        """Payload (kg), ``info["payload"]``'s convention."""
        return self.linear.payload

    @property
    def theta(self) -> float:
        """Pose (rad)."""
        return self.linear.theta

    @property
    def offset_limit(self) -> float:
        """Largest command offset (rad); designs keep ``|δ|`` below it."""
        return self.linear.offset_limit

    @property
    def offset_rate(self) -> float:
        """Largest rate of the command offset (rad/s; ``inf`` for none); designs keep ``|δ'|`` below it."""
        return self.linear.offset_rate

    def output(self, name: str) -> control.StateSpace:
        """The single-output system from the offset to output ``name`` (one of :data:`OUTPUTS`)."""
        if name not in OUTPUTS:
            raise ValueError(f"unknown output {name!r}; choose one of {list(OUTPUTS)}")
        return self.system[OUTPUTS.index(name), 0]

    def frequency_response(self, name: str, omega: np.ndarray) -> np.ndarray:
        """Complex response from the offset to output ``name`` at angular frequencies ``omega`` (rad/s)."""
        omega = np.asarray(omega, dtype=float)
        if omega.ndim != 1 or not np.all(np.isfinite(omega)) or np.any(omega < 0):
            raise ValueError(f"omega must be a 1-D array of frequencies >= 0 rad/s, got {omega!r}")
        nyquist = math.pi / self.dt
        if np.any(omega >= nyquist):
            raise ValueError(f"omega must stay below the Nyquist frequency {nyquist:.6g} rad/s, got {omega.max()!r}")
        z = np.exp(1j * omega * self.dt)
        lin = self.linear
        row = OUTPUTS.index(name)
        eye = np.eye(len(lin.a))
        return np.array([(lin.c[row] @ np.linalg.solve(zk * eye - lin.a, lin.b[:, 0])) for zk in z])

    def modes(self) -> tuple[np.ndarray, np.ndarray]:
        """The oscillatory modes, slowest first: natural frequencies (rad/s) and damping ratios.

        From the eigenvalues ``z`` of the discrete state matrix, ``s = log(z) / dt``; real poles
        (the drive's, the filters') are left out.
        """
        z = np.linalg.eigvals(self.linear.a)
        z = z[(np.abs(z) > 0) & (z.imag > 1e-12)]
        s = np.log(z) / self.dt
        wn = np.abs(s)
        order = np.argsort(wn)
        return wn[order], -s.real[order] / wn[order]

    def first_mode(self) -> tuple[float, float]:
        """The first mode's natural frequency (rad/s) and damping ratio."""
        wn, zeta = self.modes()
        return float(wn[0]), float(zeta[0])


def design_model(config: EnvConfig, payload: float, theta: float = 0.0, motor_rate: float | None = None) -> DesignModel:
    """The design model of ``config`` at ``payload`` (kg) in the pose ``theta`` (rad).

    Parameters
    ----------
    config : EnvConfig
        Any configuration with the servo drive in ``control_mode="motor_position"``; its link,
        motor and sensor parameters, ``frame_skip``, ``offset_limit`` and ``offset_rate``.
    payload : float
        Payload (kg), ``info["payload"]``'s convention (on a beam with mass, ``M + Mb/2``).
    theta : float
        Pose (rad), the drive's command at rest.
    motor_rate : float, optional
        Motor rate (rad/s) at which the drive's friction is linearized; None (default): in motion,
        where the regularized Coulomb term has no slope (:func:`flexarm_env.linearization.plant_jacobians`).

    Returns
    -------
    DesignModel
    """
    lin = linear_model(config, payload, theta, motor_rate)
    system = control.ss(
        lin.a,
        lin.b,
        lin.c,
        lin.d,
        lin.dt,
        inputs=["offset"],
        outputs=list(OUTPUTS),
        states=list(lin.states),
        name=f"{config.preset}_design_model",
    )
    return DesignModel(system, lin)


__all__ = ["DesignKey", "DesignModel", "design_config", "design_key", "design_model"]
