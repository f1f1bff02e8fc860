"""Open-loop recordings of a scenario: the data the estimators and Table 2 consume."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from flexarm_env.scenarios import Scenario


@dataclass(frozen=True)
class Recording:
    """One scenario run through the drive, sampled every ``dt``.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample times (s), from 0.
    theta_m : ndarray
        Encoder reading of the motor angle (rad).
    torque : ndarray
        Strain-gauge reading Γ (N·m): noise, bias and quantization when ``noise=True``.
    torque_true : ndarray
        True coupling torque ``c (θm − θt)`` (N·m): oracle.
    theta_t : ndarray
        True tip angle (rad): oracle, not measured on the rig.
    payload : ndarray
        True tip payload (kg): oracle.
    theta_ref : ndarray
        Motor reference (rad).
    gripper : ndarray
        Gripper flag (1 after a grasp, 0 after a release): known to the robot.
    scenario : Scenario
        The scenario that was run (with its drawn masses).
    """

    t: np.ndarray
    theta_m: np.ndarray
    torque: np.ndarray
    torque_true: np.ndarray
    theta_t: np.ndarray
    payload: np.ndarray
    theta_ref: np.ndarray
    gripper: np.ndarray
    scenario: Scenario

    @property
    def dt(self) -> float:
        """Sample period (s)."""
        return float(self.t[1] - self.t[0])


def record(
    scenario: str | Scenario,
    *,
    payload: float | str | None = None,
    seed: int | None = None,
    motor: str = "servo",
    noise: bool = True,
    duration: float | None = None,
    **env_kwargs: Any,
) -> Recording:
    """Run a scenario's reference through the drive (no controller) and return its samples.

    Parameters
    ----------
    scenario : str or Scenario
        ``exp1``, ``exp2``, ``exp3``, ``pick_and_place`` or a :class:`Scenario`.
    payload : float or str, optional
        Initial payload (kg) or a Table 1 name (``m1``, ``m2``, ``m3``).
    seed : int, optional
        Seed of the sensor noise, bias and any random masses.
    motor : str
        ``"servo"`` (the drive's position loop) or ``"ideal"`` (θm equals the reference).
    noise : bool
        Sensor noise, bias and quantization on or off.
    duration : float, optional
        Stop after this many seconds (default: the scenario's duration).
    **env_kwargs
        Passed to :class:`flexarm_env.env.FlexArmEnv` (``link``, ``sensors`` …).

    Returns
    -------
    Recording
    """
    from flexarm_env.env import FlexArmEnv

    env = FlexArmEnv(scenario, payload, motor, "motor_position", noise, 1, **env_kwargs)
    _, info = env.reset(seed=seed)
    n = env._n_steps
    if duration is not None:
        if not duration > 0:
            raise ValueError(f"duration must be > 0 s, got {duration!r}")
        n = min(n, int(round(duration / env.sensors.dt)))
    rows = np.empty((n + 1, 8))
    zero = np.zeros(1, dtype=np.float32)
    for k in range(n + 1):
        m = env.measurements  # float64: the float32 observation would round the readings
        rows[k] = (info["time"], m[0], m[2], info["torque_true"], info["theta_t"], info["payload"], m[3], m[5])
        if k < n:
            _, _, terminated, _, info = env.step(zero)
            if terminated:
                raise RuntimeError(f"recording ended early at t = {info['time']:.3f} s: {info.get('failure')}")
    return Recording(*(rows[:, j].copy() for j in range(8)), scenario=env.scenario)  # type: ignore[arg-type]
