"""Episode bookkeeping shared by FlexArm-v1 and its vector env: pure functions, no physics.

A scenario gives times in seconds; the envs run on the sensor sample grid ``k dt``. These
functions turn a scenario into what both envs index per sample (the reference table and the
samples at which payload events and hammer hits take effect), apply those events to one
arm's state through :mod:`flexarm_env.dynamics`, and give the starting state. The reward is
:func:`flexarm_env.task.reward`; the equations are in :mod:`flexarm_env.dynamics`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Any

import numpy as np

from flexarm_env import dynamics
from flexarm_env.params import LinkParams, MotorParams
from flexarm_env.scenarios import HammerHit, PayloadEvent, Scenario, make_scenario
from flexarm_env.trajectories import Trajectory


def event_step(time: float, dt: float) -> int:
    """Index of the first sample at or after ``time`` (s) on the grid ``k dt`` (s).

    The event acts before that sample's drive update and integration step.
    """
    if not (math.isfinite(time) and time >= 0):
        raise ValueError(f"event time must be finite and >= 0 s, got {time!r}")
    if not dt > 0:
        raise ValueError(f"dt must be > 0 s, got {dt!r}")
    return int(math.ceil(time / dt - 1e-9))


def episode_steps(duration: float, dt: float) -> int:
    """Number of samples of an episode of ``duration`` (s) at period ``dt`` (s), at least 1."""
    return max(1, int(round(duration / dt)))


@lru_cache(maxsize=64)
def reference_table(reference: Trajectory, n_steps: int, dt: float) -> np.ndarray:
    """The reference sampled at ``k dt`` for ``k = 0 … n_steps``, shape ``(3, n_steps + 1)``.

    Rows: angle (rad), rate (rad/s), acceleration (rad/s²). Cached per trajectory (they are
    frozen and hashable), so the envs do not re-evaluate it at every reset; read-only.
    """
    q, dq, ddq = reference(np.arange(n_steps + 1) * dt)
    table = np.stack([q, dq, ddq])
    table.flags.writeable = False
    return table


@lru_cache(maxsize=64)
def stage_table(reference: Trajectory, n_steps: int, dt: float, substeps: int) -> np.ndarray:
    """The reference at the RK4 stage times of every sample, shape ``(3, n_steps (3 substeps + 1))``.

    Sample ``i`` starts at ``t = i dt``; with ``h = dt / substeps`` its entries are, for substep
    ``k``, the stage times ``s = t + k h``, ``s + h/2`` and ``s + h``, then ``t + dt`` (computed with
    the integrator's own float arithmetic, so the lookup equals evaluating the trajectory there).
    Its first entry is ``i (3 substeps + 1)``. Rows: angle (rad), rate (rad/s), acceleration
    (rad/s²). Read by :func:`flexarm_env.dynamics.step_prescribed_stages` (the ideal motor) instead
    of evaluating the trajectory at every stage. Cached per trajectory; read-only.
    """
    h = dt / substeps
    t = np.arange(n_steps)[:, None] * dt
    columns = []
    for k in range(substeps):
        s = t + k * h
        columns += [s, s + 0.5 * h, s + h]
    columns.append(t + dt)
    q, dq, ddq = reference(np.concatenate(columns, axis=1).reshape(-1))
    table = np.stack([q, dq, ddq])
    table.flags.writeable = False
    return table


@dataclass(frozen=True)
class EpisodePlan:
    """A scenario on the sample grid.

    Attributes
    ----------
    n_steps : int
        Samples in the episode; the episode is truncated after sample ``n_steps``.
    table : ndarray, shape (3, n_steps + 1)
        Reference angle (rad), rate (rad/s) and acceleration (rad/s²) at ``k dt``.
    events : dict of int to tuple of PayloadEvent
        Payload swaps by the sample index at which they act.
    hits : dict of int to tuple of HammerHit
        Hammer hits by the sample index at which they act.
    """

    n_steps: int
    table: np.ndarray
    events: dict[int, tuple[PayloadEvent, ...]]
    hits: dict[int, tuple[HammerHit, ...]]

    @cached_property
    def event_steps(self) -> tuple[int, ...]:
        """Sorted sample indices at which anything happens (a swap or a hit)."""
        return tuple(sorted(set(self.events) | set(self.hits)))

    @cached_property
    def event_array(self) -> np.ndarray:
        """:attr:`event_steps` as a read-only int64 array."""
        steps = np.array(self.event_steps, dtype=np.int64)
        steps.flags.writeable = False
        return steps


def _by_step(items: Iterable[PayloadEvent | HammerHit], dt: float) -> dict[int, tuple]:
    out: dict[int, list] = {}
    for item in items:
        out.setdefault(event_step(item.time, dt), []).append(item)
    return {k: tuple(v) for k, v in out.items()}


@lru_cache(maxsize=256)
def plan_episode(scenario: Scenario, dt: float) -> EpisodePlan:
    """Lay ``scenario`` on the sample grid of period ``dt`` (s). Cached: plans are read-only."""
    n_steps = episode_steps(scenario.duration, dt)
    return EpisodePlan(
        n_steps,
        reference_table(scenario.reference, n_steps, dt),
        _by_step(scenario.events, dt),
        _by_step(scenario.hits, dt),
    )


def check_frame_skip(plan: EpisodePlan, frame_skip: int, scenario: Scenario, dt: float) -> None:
    """ValueError if one env step of ``frame_skip`` samples of period ``dt`` (s) is longer than the episode.

    Checked at every reset that builds a scenario, since ``reset(options={"scenario": ...})`` can
    change it under a fixed ``frame_skip``.
    """
    if frame_skip > plan.n_steps:
        raise ValueError(
            f"frame_skip {frame_skip} makes one env step ({frame_skip * dt:.6g} s) longer than the episode of "
            f"scenario {scenario.name!r} ({scenario.duration:.6g} s, {plan.n_steps} samples)"
        )


@lru_cache(maxsize=1024)
def initial_conditions(
    theta_m0: float, mass: float, link: LinkParams, motor: MotorParams
) -> tuple[tuple[float, float, float, float], float, float]:
    """Rest in static equilibrium with the motor at ``theta_m0`` (rad) and payload ``mass`` (kg).

    Cached: an env resetting to the same start (most scenarios) does not solve for it again.

    Returns
    -------
    state, integral, gamma
        ``(θm, θm', θt, θt')`` (rad, rad/s) as floats; the drive's error integral (rad·s)
        that already holds the gravity torque (0 without integrator); the coupling torque
        ``Γ`` (N·m) at rest, which is also the held motor torque.
    """
    x = dynamics.equilibrium_state(theta_m0, mass, link)
    state = (float(x[0]), float(x[1]), float(x[2]), float(x[3]))
    gamma = dynamics.coupling_torque(state[0], state[2], link)
    integral = gamma / motor.ki if motor.ki > 0 else 0.0
    return state, integral, gamma


def apply_events(
    theta_t_dot: float,
    mass: float,
    gripper: float,
    hits: Iterable[HammerHit],
    events: Iterable[PayloadEvent],
    link: LinkParams,
) -> tuple[float, float, float, str | None]:
    """Apply one sample's hammer hits, then its payload swaps, to one arm.

    Hits change the tip rate by ``I / (m l)`` (:func:`dynamics.hammer_hit`); swaps conserve
    tip angular momentum (:func:`dynamics.swap_payload`) and set the gripper flag, the gripper's
    commanded state, unless blind (a blind swap happens without the gripper).
    A leak only starts here (its payload ramp is the env's): nothing jumps.

    Returns
    -------
    theta_t_dot, mass, gripper, kind
        New tip rate (rad/s), payload (kg), gripper flag (1 after a shown grasp, 0 after a shown
        release, unchanged by a blind swap or a leak) and the kind of the last swap (None without one).
    """
    x = np.array([0.0, 0.0, 0.0, theta_t_dot])
    kind = None
    for hit in hits:
        x = dynamics.hammer_hit(x, hit.impulse, mass, link)
    for event in events:
        if event.kind != "leak":
            x = dynamics.swap_payload(x, mass, event.mass)
            mass = event.mass
            if not event.blind:
                gripper = 1.0 if event.kind == "grasp" else 0.0
        kind = event.kind
    return float(x[3]), mass, gripper, kind


class ScenarioCache:
    """:func:`~flexarm_env.scenarios.make_scenario`, remembered for the arguments whose scenario draws nothing.

    A scenario that leaves the generator untouched depends on its arguments alone, so it is built
    once; one that draws (``pick_and_place``'s masses) is built at every reset. Holds at most
    ``size`` scenarios.
    """

    def __init__(self, size: int = 256) -> None:
        self.size = size
        self._cache: dict[Any, Scenario] = {}

    @staticmethod
    def _key(spec: Any, payload: Any, kwargs: dict[str, Any]) -> Any:
        try:
            key: Any = (spec, payload, tuple(sorted(kwargs.items())))
            hash(key)
        except TypeError:
            return None
        return key

    def cached(self, spec: Any, payload: Any, kwargs: dict[str, Any]) -> Scenario | None:
        """The scenario of these arguments if it is known to draw nothing (then every reset gets it), else None."""
        key = self._key(spec, payload, kwargs)
        return None if key is None else self._cache.get(key)

    def get(self, spec: Any, payload: Any, rng: np.random.Generator, kwargs: dict[str, Any]) -> Scenario:
        """The scenario of these arguments, drawing from ``rng`` as :func:`make_scenario` does."""
        key = self._key(spec, payload, kwargs)
        if key is not None and key in self._cache:
            return self._cache[key]
        before = rng.bit_generator.state
        scenario = make_scenario(spec, payload, rng, **kwargs)
        if key is not None and len(self._cache) < self.size and rng.bit_generator.state == before:
            self._cache[key] = scenario
        return scenario


__all__ = [
    "ScenarioCache",
    "event_step",
    "episode_steps",
    "reference_table",
    "stage_table",
    "EpisodePlan",
    "plan_episode",
    "check_frame_skip",
    "initial_conditions",
    "apply_events",
]
