"""FlexArm-v1's task, apart from its physics: the observation's names and bounds, the action, the reward.

Pure functions of the parameter dataclasses, below both envs (as dm_control keeps its Task apart
from its Physics): :class:`~flexarm_env.vector_env.FlexArmVectorEnv` (the engine) and
:class:`~flexarm_env.env.FlexArmEnv` (its one-arm shell) import them from here, and the compiled
kernel of :mod:`flexarm_env.compiled` transcribes :func:`reward`.
"""

from __future__ import annotations

import math
from copy import deepcopy
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from flexarm_env.params import RewardParams, SensorParams

#: The entries of the observation, in order (units: rad, rad/s, N·m, rad, rad/s, –, –).
OBS_NAMES = ("theta_m", "theta_m_rate", "torque", "theta_ref", "theta_ref_rate", "gripper", "torque_fresh")
#: Rate bound of the observation's two rate entries (rad/s).
RATE_BOUND = 100.0


def observation_bounds(sensors: SensorParams) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of the observation.

    Parameters
    ----------
    sensors : SensorParams
        The tier's sensors; the torque's bounds are its ``torque_full_scale`` (N·m).

    Returns
    -------
    low, high : ndarray, shape (7,), float64
        In the units of :data:`OBS_NAMES`: angles ±2π rad, rates ±100 rad/s, torque ±full scale,
        the gripper and ``torque_fresh`` flags in [0, 1].
    """
    fs = sensors.torque_full_scale
    high = np.array([2 * math.pi, RATE_BOUND, fs, 2 * math.pi, RATE_BOUND, 1.0, 1.0])
    low = -high
    low[5] = low[6] = 0.0
    return low, high


def reward(tip_error: Any, deflection_rate: Any, action: Any, weights: RewardParams) -> Any:
    """Per-step reward ``−[w_t (e/e0)² + w_v (δ'/v0)² + w_u a²]`` (dimensionless).

    Parameters
    ----------
    tip_error : float or ndarray
        Tip tracking error ``θt − θref`` (rad).
    deflection_rate : float or ndarray
        Deflection rate ``θb' − θt'`` (rad/s), ``θb`` the link base.
    action : float or ndarray
        The action in [-1, 1].
    weights : RewardParams
        Weights ``w_t, w_v, w_u`` and scales ``e0`` (rad), ``v0`` (rad/s).

    Returns
    -------
    float or ndarray
        The reward, of the inputs' shape.
    """
    return -(
        weights.tracking * (tip_error / weights.tracking_scale) ** 2
        + weights.vibration * (deflection_rate / weights.vibration_scale) ** 2
        + weights.effort * action**2
    )


class ActionBox(spaces.Box):
    """The action space: a float :class:`gymnasium.spaces.Box` with finite bounds, equal everywhere.

    :meth:`sample` gives Gymnasium's ``Box.sample`` draw for draw (the same values from the same
    seed: ``low + (high − low) U`` from one ``uniform`` call) without its masks over the four kinds
    of interval: 33 → 2.7 µs for one action, 40 → 3.2 µs for 64, 60 → 16 µs for 1024 (``timeit``,
    best of 7, on the 2-core development machine). The random-action benchmarks time the env, not
    the sampler. Its batched space (``gymnasium.vector.utils.batch_space``) is an ``ActionBox`` too.

    Parameters
    ----------
    low, high : float
        The bounds of every entry (finite, ``low < high``).
    shape : tuple of int
        The space's shape.
    dtype : numpy dtype, optional
        A float dtype (default float32).
    seed : int or numpy.random.Generator, optional
        As for ``Box``.
    """

    def __init__(
        self, low: float, high: float, shape: tuple[int, ...], dtype: Any = np.float32, seed: Any = None
    ) -> None:
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ValueError(f"ActionBox needs finite bounds low < high, got low={low!r}, high={high!r}")
        if np.dtype(dtype).kind != "f":
            raise ValueError(f"ActionBox needs a float dtype, got {dtype!r}")
        super().__init__(low, high, shape=shape, dtype=dtype, seed=seed)
        # The bounds as the dtype holds them, in float64: what Box.sample hands to uniform.
        self._low, self._high = float(self.low.flat[0]), float(self.high.flat[0])

    def sample(self, mask: None = None, probability: None = None) -> np.ndarray:
        """A uniform sample in the box, the one ``Box.sample`` gives (masks are refused as by ``Box``)."""
        if mask is not None or probability is not None:
            return super().sample(mask, probability)  # Box's error
        return self.np_random.uniform(self._low, self._high, size=self.shape).astype(self.dtype)


@batch_space.register(ActionBox)
def _batch_action_box(space: ActionBox, n: int = 1) -> ActionBox:
    """``batch_space`` of an :class:`ActionBox`: an ActionBox of shape ``(n, *shape)``, as for a Box."""
    return ActionBox(space._low, space._high, (n, *space.shape), space.dtype, seed=deepcopy(space.np_random))


def action_value(action: Any) -> float:
    """The one action value as a float clipped to [-1, 1].

    Raises
    ------
    ValueError
        If ``action`` is not one finite number (naming it).
    """
    if isinstance(action, np.ndarray) and action.size == 1 and action.dtype.kind == "f":
        value = float(action.item())
    else:
        a = np.asarray(action)
        if a.dtype.kind not in "iuf" or a.size != 1:
            raise ValueError(f"action must hold one number, got {action!r}")
        value = float(a.reshape(-1)[0])
    if not math.isfinite(value):
        raise ValueError(f"action must be finite, got {action!r}")
    return min(max(value, -1.0), 1.0)


__all__ = ["ActionBox", "OBS_NAMES", "RATE_BOUND", "action_value", "observation_bounds", "reward"]
