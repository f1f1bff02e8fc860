"""Open-loop recordings of a scenario: the data the estimators and Table 2 consume."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from flexarm_env.episode import episode_steps
from flexarm_env.presets import build_config
from flexarm_env.scenarios import Scenario
from flexarm_env.task import observation_bounds
from flexarm_env.vector_env import FlexArmVectorEnv

if TYPE_CHECKING:
    from flexarm_env.config import EnvConfig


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
        Strain-gauge reading Γ (N·m): noise, bias and quantization when ``noise=True``; the raw
        channel, NaN during a dropout (the observation holds the last reading there instead).
    torque_true : ndarray
        True coupling torque ``c (θm − θt)`` (N·m): oracle.
    theta_t : ndarray
        True tip angle (rad): oracle, not measured on the rig.
    payload : ndarray
        True tip payload (kg): oracle.
    theta_ref : ndarray
        Motor reference (rad).
    gripper : ndarray
        Gripper flag, the gripper's state as commanded (1 while it holds a payload it took, 0
        otherwise; blind swaps leave it): known to the robot.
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
    preset: str | None = None,
    config: EnvConfig | None = None,
    **env_kwargs: Any,
) -> Recording:
    """Run a scenario's reference through the drive (no controller) and return its samples.

    Parameters
    ----------
    scenario : str or Scenario
        ``exp1``, ``exp2``, ``exp3``, ``pick_and_place``, ``mix`` or a :class:`Scenario`.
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
    preset : str, optional
        Tier of :mod:`flexarm_env.presets` (default ``"paper"``).
    config : EnvConfig, optional
        A whole configuration instead of ``preset``.
    **env_kwargs
        Other :class:`~flexarm_env.config.EnvConfig` fields (``link``, ``sensors`` …).

    Returns
    -------
    Recording
    """
    return record_batch(
        [(scenario, payload, seed)],
        motor=motor,
        noise=noise,
        duration=duration,
        preset=preset,
        config=config,
        backend="single",
        **env_kwargs,
    )[0]


def record_batch(
    cases: Sequence[tuple[str | Scenario, float | str | None, int | None]],
    *,
    motor: str = "servo",
    noise: bool = True,
    duration: float | None = None,
    preset: str | None = None,
    config: EnvConfig | None = None,
    backend: str = "auto",
    **env_kwargs: Any,
) -> list[Recording]:
    """:func:`record` for many ``(scenario, payload, seed)`` cases at once, through one vector env.

    Arm ``k`` is reset with case ``k`` exactly as a single env would be, so each recording equals
    :func:`record` of the same case (tested); the arms run side by side until the longest episode
    ends. ``backend`` is the vector env's (``"auto"``, ``"numpy"``, ``"compiled"``), or
    ``"single"`` to run one single env per case.
    """
    cases = [tuple(case) for case in cases]  # type: ignore[misc]
    if not cases or any(len(case) != 3 for case in cases):
        raise ValueError(f"cases must be a non-empty list of (scenario, payload, seed), got {cases!r}")
    if duration is not None and not (isinstance(duration, (int, float)) and duration > 0):
        raise ValueError(f"duration must be > 0 s, got {duration!r}")
    cfg = build_config(config, preset, scenario=cases[0][0], motor=motor, noise=noise, **env_kwargs)
    if cfg.frame_skip != 1:
        raise ValueError(f"a recording holds every sensor sample: frame_skip must be 1, got {cfg.frame_skip!r}")
    cfg = cfg.replace(control_mode="motor_position")
    dt = cfg.sensors.dt
    if backend == "single":
        # Here only: importing the package (which imports this module) must not import the single
        # env, so that the engine, flexarm_env.vector_env, loads without it.
        from flexarm_env.env import FlexArmEnv

        return [
            _record_single(FlexArmEnv(config=cfg.replace(scenario=s, payload=p)), seed, duration)
            for s, p, seed in cases
        ]
    n_arms = len(cases)
    groups: dict[Any, list[int]] = {}
    for k, (scenario, payload, _) in enumerate(cases):
        key = (id(scenario), payload) if isinstance(scenario, Scenario) else (scenario, payload)
        groups.setdefault(key, []).append(k)
    envs = FlexArmVectorEnv(n_arms, config=cfg.replace(scenario=cases[0][0], payload=cases[0][1]), backend=backend)
    for g, members in enumerate(groups.values()):
        scenario, payload, _ = cases[members[0]]
        chosen = set(members)
        seeds = [cases[k][2] if k in chosen else None for k in range(n_arms)]
        options: dict[str, Any] = {"scenario": scenario, "payload": payload}
        if g:
            mask = np.zeros(n_arms, dtype=bool)
            mask[members] = True
            options["reset_mask"] = mask
        envs.reset(seed=seeds, options=options)
    # Taken now: an arm whose episode ends before the longest autoresets to the first case's scenario.
    scenarios = list(envs.scenarios)
    steps = np.array([episode_steps(s.duration, dt) for s in scenarios])  # type: ignore[union-attr]
    if duration is not None:
        steps = np.minimum(steps, int(round(duration / dt)))
    n = int(steps.max())
    # The engine's public read API: the readings, the reference and the info of the current sample.
    info = envs.current_info()
    rows = np.full((n + 1, n_arms, 8), np.nan)
    zero = np.zeros((n_arms, 1), dtype=np.float32)
    for k in range(n + 1):
        values = (
            info["time"],
            envs.encoder_reading,
            envs.gauge_reading,
            info["torque_true"],
            info["theta_t"],
            info["payload"],
            envs.reference[0],
            envs.measurements[:, 5],  # the gripper flag, 0 or 1 (its bounds)
        )
        rows[k] = np.stack(values, axis=1)
        if k < n:
            _, _, terminated, _, info = envs.step(zero)
            bad = terminated & (k < steps)
            if bad.any():
                j = int(np.flatnonzero(bad)[0])
                raise RuntimeError(
                    f"recording ended early at t = {info['time'][j]:.3f} s: {info['failure'][j]} (case {cases[j]!r})"
                )
    low, high = observation_bounds(envs.sensors)
    out = []
    for j in range(n_arms):
        r = rows[: steps[j] + 1, j]
        out.append(
            Recording(
                r[:, 0].copy(),
                np.minimum(np.maximum(r[:, 1], low[0]), high[0]),
                np.minimum(np.maximum(r[:, 2], low[2]), high[2]),
                r[:, 3].copy(),
                r[:, 4].copy(),
                r[:, 5].copy(),
                r[:, 6].copy(),
                r[:, 7].copy(),
                scenario=scenarios[j],  # type: ignore[arg-type]
            )
        )
    return out


def _record_single(env: Any, seed: int | None, duration: float | None) -> Recording:
    """One case through a single env (the reference the vector env's recordings are tested against)."""
    _, info = env.reset(seed=seed)
    dt = env.sensors.dt
    n = episode_steps(env.scenario.duration, dt)
    if duration is not None:
        n = min(n, int(round(duration / dt)))
    rows = np.empty((n + 1, 8))
    zero = np.zeros(1, dtype=np.float32)
    for k in range(n + 1):
        m = env.measurements  # float64: the float32 observation would round the readings
        torque = m[2] if m[6] else math.nan  # the raw channel: a dropout (a held reading) is NaN
        rows[k] = (info["time"], m[0], torque, info["torque_true"], info["theta_t"], info["payload"], m[3], m[5])
        if k < n:
            _, _, terminated, _, info = env.step(zero)
            if terminated:
                raise RuntimeError(f"recording ended early at t = {info['time']:.3f} s: {info.get('failure')}")
    t, theta_m, torque, torque_true, theta_t, payload, theta_ref, gripper = (rows[:, j].copy() for j in range(8))
    return Recording(t, theta_m, torque, torque_true, theta_t, payload, theta_ref, gripper, scenario=env.scenario)
