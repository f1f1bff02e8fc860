"""The rig's sensors: the outer encoder (θm) and the strain gauge at the link base (Γ).

Pure functions that accept Python floats (with ``xp=math``) or arrays (``xp=numpy``).
The tip angle is not measured on the rig and has no sensor here.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

import numpy as np

from flexarm_env.params import SensorParams


def clip(value: Any, low: float, high: float, xp: ModuleType = np) -> Any:
    """``value`` limited to ``[low, high]`` for floats or arrays."""
    if xp is np:
        return np.minimum(np.maximum(value, low), high)  # np.clip, with less call overhead
    return min(max(value, low), high)


def read_encoder(theta_m: Any, sensors: SensorParams, xp: ModuleType = np) -> Any:
    """Encoder reading of the motor angle (rad): rounded to whole counts when quantizing."""
    if not sensors.quantize:
        return theta_m
    step = sensors.encoder_resolution
    return step * xp.floor(theta_m / step + 0.5)


def read_torque(gamma: Any, bias: Any, noise: Any, sensors: SensorParams, xp: ModuleType = np) -> Any:
    """Strain-gauge reading (N·m): ``Γ + bias + noise``, quantized to the ADC and saturated.

    Parameters
    ----------
    gamma : float or ndarray
        True coupling torque ``c (θm − θt)`` (N·m).
    bias : float or ndarray
        Offset of this episode (N·m).
    noise : float or ndarray
        White-noise sample already scaled to N·m.
    """
    value = gamma + bias + noise
    if sensors.quantize:
        step = sensors.torque_lsb
        value = step * xp.floor(value / step + 0.5)
    return clip(value, -sensors.torque_full_scale, sensors.torque_full_scale, xp)


def filter_rate(rate: Any, theta_read: Any, theta_read_prev: Any, dt: float, sensors: SensorParams) -> Any:
    """Motor rate (rad/s) from the encoder: backward difference through a first-order low-pass.

    ``r ← r + α ((θk − θk−1)/dt − r)`` with ``α = dt / (τ + dt)``; ``τ = 0`` gives the raw difference.
    """
    alpha = dt / (sensors.rate_filter_tau + dt)
    return rate + alpha * ((theta_read - theta_read_prev) / dt - rate)
