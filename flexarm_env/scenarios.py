"""The paper's three experiments and pick-and-place episodes, as data.

A :class:`Scenario` holds the motor reference ``θref(t)`` and its derivatives, the payload
schedule (grasps and releases), the disturbances (hammer hits at the tip) and the duration.
The env, :func:`flexarm_env.record` and the benchmarks read nothing else.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexarm_env.params import TABLE1_PAYLOADS, check_mass
from flexarm_env.trajectories import Move, Trajectory, point_to_point

DEFAULT_PAYLOAD = TABLE1_PAYLOADS["m2"]
EVENT_KINDS = ("grasp", "release", "leak")


@dataclass(frozen=True)
class PayloadEvent:
    """A change of the tip payload (kg) at ``time`` (s).

    Parameters
    ----------
    time : float
        When it happens (s).
    mass : float
        The payload after it (kg).
    kind : str
        ``"grasp"`` or ``"release"``: the payload becomes ``mass`` at once (tip angular momentum
        conserved) and the gripper flag, the gripper's commanded state, becomes 1 or 0;
        ``"leak"``: the payload changes linearly to ``mass`` over ``duration`` (a leaking
        container: the lost mass takes its momentum along, the velocities do not jump), the
        gripper flag unchanged.
    blind : bool
        A grasp or release without the gripper, which the gripper flag does not show (only the
        data can tell).
    duration : float
        Length of a leak (s), > 0; 0 for grasps and releases.
    """

    time: float
    mass: float
    kind: str
    blind: bool = False
    duration: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.time) and self.time >= 0):
            raise ValueError(f"PayloadEvent.time must be finite and >= 0 s, got {self.time!r}")
        check_mass(self.mass, "PayloadEvent.mass")
        if self.kind not in EVENT_KINDS:
            raise ValueError(f"PayloadEvent.kind must be one of {EVENT_KINDS}, got {self.kind!r}")
        if not isinstance(self.blind, bool):
            raise ValueError(f"PayloadEvent.blind must be True or False, got {self.blind!r}")
        if not (math.isfinite(self.duration) and self.duration >= 0):
            raise ValueError(f"PayloadEvent.duration must be finite and >= 0 s, got {self.duration!r}")
        if (self.kind == "leak") != (self.duration > 0):
            raise ValueError(f"a leak needs a duration > 0 s and only a leak has one, got {self!r}")


@dataclass(frozen=True)
class HammerHit:
    """A tangential impulse ``impulse`` (N·s) at the tip at ``time`` (s)."""

    time: float
    impulse: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.time) and self.time >= 0):
            raise ValueError(f"HammerHit.time must be finite and >= 0 s, got {self.time!r}")
        if not math.isfinite(self.impulse):
            raise ValueError(f"HammerHit.impulse must be finite, got {self.impulse!r}")


@dataclass(frozen=True)
class Scenario:
    """One episode's inputs.

    Parameters
    ----------
    name : str
        Scenario name.
    duration : float
        Episode length (s).
    reference : Trajectory
        Motor-angle reference ``θref(t)`` (rad).
    payload : float
        Tip payload at ``t = 0`` (kg).
    events : tuple of PayloadEvent
        Grasps and releases, in time order.
    hits : tuple of HammerHit
        Hammer hits at the tip.
    window : tuple of float
        Evaluation window ``(start, end)`` (s) over which benchmarks score convergence.
    description : str
        What the scenario does and what the paper says of it.
    """

    name: str
    duration: float
    reference: Trajectory
    payload: float
    events: tuple[PayloadEvent, ...] = ()
    hits: tuple[HammerHit, ...] = ()
    window: tuple[float, float] = (0.0, math.inf)
    description: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"Scenario.duration must be finite and > 0 s, got {self.duration!r}")
        check_mass(self.payload, "Scenario.payload")
        times = [e.time for e in self.events]
        if times != sorted(times):
            raise ValueError(f"Scenario.events must be in time order, got times {times!r}")
        for e in self.events:
            if e.time + e.duration > self.duration:
                raise ValueError(f"Scenario event at {e.time!r} s ends after the episode ({self.duration!r} s)")
        for h in self.hits:
            if h.time > self.duration:
                raise ValueError(f"Scenario hammer hit at {h.time!r} s is after the episode ({self.duration!r} s)")
        for later, earlier in zip(self.events[1:], self.events[:-1]):
            if later.time < earlier.time + earlier.duration:
                raise ValueError(f"Scenario event at {later.time!r} s starts during the leak at {earlier.time!r} s")

    def payload_at(self, t: float) -> float:
        """True payload (kg) at time ``t`` (s), after any event at ``t`` (linear through a leak)."""
        mass = self.payload
        for event in self.events:
            if event.time <= t:
                if event.kind == "leak" and t < event.time + event.duration:
                    return mass + (event.mass - mass) * (t - event.time) / event.duration
                mass = event.mass
        return mass

    def with_payload(self, payload: float) -> Scenario:
        """The same scenario with another initial payload (kg)."""
        return Scenario(
            self.name,
            self.duration,
            self.reference,
            check_mass(payload),
            self.events,
            self.hits,
            self.window,
            self.description,
        )


def _payload(payload: float | str | None) -> float:
    if payload is None:
        return DEFAULT_PAYLOAD
    if isinstance(payload, str):
        if payload not in TABLE1_PAYLOADS:
            raise ValueError(f"payload name must be one of {sorted(TABLE1_PAYLOADS)}, got {payload!r}")
        return TABLE1_PAYLOADS[payload]
    return check_mass(payload)


def exp1(payload: float | str | None = None, rng: np.random.Generator | None = None) -> Scenario:
    """Paper experiment 1: motor 90° → 45° in 2 s on a 7th-order rest-to-rest path, then 1 s at rest."""
    move = Move(0.0, 2.0, math.radians(45.0) - math.radians(90.0), "poly7")
    return Scenario(
        "exp1",
        3.0,
        Trajectory(math.radians(90.0), (move,)),
        _payload(payload),
        window=(0.0, 3.0),
        description="Motor angle follows a smooth trajectory from 90 to 45 degrees in 2 s "
        "(paper: 'fourth-order trajectory'); starts at rest in static equilibrium, where the "
        "gravity torque is zero, so the data only identify the payload once the arm moves.",
    )


def exp2(
    payload: float | str | None = None, rng: np.random.Generator | None = None, periods: int = 2, rest: float = 0.0
) -> Scenario:
    """Paper experiment 2: periodic 90° ↔ 45°, period 4 s, trapezoidal velocity profile.

    ``periods`` periods, then ``rest`` seconds at rest at 90° (the paper's has none; the vibration
    benchmark adds 1 s, as exp1 has, to score the stop).
    """
    if isinstance(periods, bool) or not isinstance(periods, int) or periods < 1:
        raise ValueError(f"exp2 periods must be a whole number >= 1, got {periods!r}")
    if not (isinstance(rest, (int, float)) and math.isfinite(rest) and rest >= 0):
        raise ValueError(f"exp2 rest must be a finite time >= 0 s, got {rest!r}")
    up, low = math.radians(90.0), math.radians(45.0)
    moves = []
    for k in range(periods):
        moves.append(Move(4.0 * k, 2.0, low - up, "trapezoidal"))
        moves.append(Move(4.0 * k + 2.0, 2.0, up - low, "trapezoidal"))
    duration = 4.0 * periods + float(rest)
    return Scenario(
        "exp2",
        duration,
        Trajectory(up, tuple(moves)),
        _payload(payload),
        window=(0.0, duration),
        description="Motor angle moves periodically between 90 and 45 degrees, period 4 s, with a "
        "trapezoidal velocity profile (a quarter of each half-period accelerating, a quarter "
        "decelerating); a persistent input for the unstable Brunovsky filters.",
    )


def exp3(
    payload: float | str | None = None,
    rng: np.random.Generator | None = None,
    hit_time: float = 0.2,
    impulse: float = 0.2,
) -> Scenario:
    """Paper experiment 3: motor held at 0°, arm at rest, a hammer hit at the tip."""
    return Scenario(
        "exp3",
        3.0,
        Trajectory(0.0),
        _payload(payload),
        hits=(HammerHit(hit_time, impulse),),
        window=(0.0, 3.0),
        description=f"Motor held at 0 degrees (horizontal, largest gravity torque), arm at rest in "
        f"equilibrium, then a {impulse} N·s hammer hit at the tip at t = {hit_time} s: a "
        "quasi-static case where the paper finds convergence about 8 times faster.",
    )


def pick_and_place(
    payload: float | str | None = None,
    rng: np.random.Generator | None = None,
    cycles: int = 2,
    poses_deg: tuple[float, float] = (75.0, 15.0),
    move_time: float = 2.0,
    dwell: float = 1.5,
    payload_range: tuple[float, float] = (1.15, 2.93),
    motion_swaps: float = 0.0,
    motion_window: tuple[float, float] = (0.02, 0.12),
    blind_swaps: float = 0.0,
    leaks: float = 0.0,
    leak_fraction: tuple[float, float] = (0.1, 0.3),
) -> Scenario:
    """Repeated pick (at pose A) and place (at pose B) with payload swaps at the dwells.

    The arm starts at rest at pose A carrying ``payload`` (the gripper alone, default
    ``payload_range[0]``). In the middle of each dwell at A it grasps an object: the tip mass
    becomes a total drawn uniformly from ``payload_range`` with ``rng``; in the middle of each
    dwell at B it releases it and the tip mass returns to ``payload``.

    The ``hard`` tier's options, each a probability per swap, or per object for ``blind_swaps``
    (0 by default):
    ``motion_swaps`` moves the swap from the dwell into the move that follows it (an object taken
    or dropped on the fly as the arm leaves the pose), at a fraction of the move drawn uniformly in
    ``motion_window``: early, where the arm still moves slowly and is still near the pose (grasping
    a 5 kg object at the move's peak speed, or near the lower pose, where its weight acts with a
    larger lever, would load the beam far past its strain limit); ``blind_swaps`` hides an
    object from the gripper flag, its grasp and its release (one taken and put down without the
    gripper, say set on the tool and lifted off by hand: the flag, the gripper's commanded
    state, stays 0 throughout), so that each shown swap changes the flag and no blind one does;
    ``leaks`` makes a grasped object leak during the move that carries it: the payload falls by a
    fraction drawn in ``leak_fraction`` of the grasped object's mass, linearly over the move.

    Draw order, per swap: the grasped mass (grasps only), then, where the option is non-zero, the
    motion-swap coin (and its fraction), the blind coin, and for grasps the leak coin (and
    fraction). A grasp's blind coin decides for its object; a release draws one too and does
    not use it (it is blind when its grasp was), so that every swap makes the same draws. The
    default ``move_time`` of 2 s keeps every payload of ``payload_range`` below the 45 N·m strain
    limit open loop (tested over 1024 seeds); 1.5 s does not.
    """
    lo, hi = (check_mass(m, "payload_range") for m in payload_range)
    if hi < lo:
        raise ValueError(f"payload_range must be (low, high) with low <= high, got {payload_range!r}")
    if isinstance(cycles, bool) or int(cycles) != cycles or cycles < 1:
        raise ValueError(f"cycles must be a whole number >= 1, got {cycles!r}")
    for name, p in (("motion_swaps", motion_swaps), ("blind_swaps", blind_swaps), ("leaks", leaks)):
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"{name} must be a probability in [0, 1], got {p!r}")
    w_lo, w_hi = motion_window
    if not 0.0 < w_lo <= w_hi < 0.5:
        raise ValueError(f"motion_window must be (low, high) with 0 < low <= high < 0.5, got {motion_window!r}")
    f_lo, f_hi = leak_fraction
    if not 0.0 <= f_lo <= f_hi < 1.0:
        raise ValueError(f"leak_fraction must be (low, high) with 0 <= low <= high < 1, got {leak_fraction!r}")
    base = lo if payload is None else _payload(payload)
    rng = np.random.default_rng() if rng is None else rng
    a, b = (math.radians(p) for p in poses_deg)
    waypoints = (a,) + (b, a) * int(cycles)
    reference = point_to_point(waypoints, move_time, dwell, t_start=dwell)
    events = []
    blind = False
    for k in range(2 * int(cycles)):
        t = k * (move_time + dwell) + 0.5 * dwell
        grasp = k % 2 == 0
        mass = float(rng.uniform(lo, hi)) if grasp else base
        move_start = t + 0.5 * dwell  # the move after this dwell
        if motion_swaps and rng.uniform() < motion_swaps:
            t = move_start + float(rng.uniform(*motion_window)) * move_time
        coin = bool(blind_swaps and rng.uniform() < blind_swaps)
        if grasp:
            blind = coin  # the release that follows puts down the same object
        events.append(PayloadEvent(t, mass, "grasp" if grasp else "release", blind))
        if grasp and leaks and rng.uniform() < leaks:
            lost = float(rng.uniform(f_lo, f_hi)) * (mass - base)
            begin = max(t, move_start) + 0.01
            events.append(PayloadEvent(begin, mass - lost, "leak", duration=move_start + move_time - begin))
    duration = 2 * int(cycles) * (move_time + dwell) + dwell
    return Scenario(
        "pick_and_place",
        duration,
        reference,
        base,
        tuple(events),
        window=(0.0, duration),
        description=f"{cycles} pick-and-place cycles between {poses_deg[0]} and {poses_deg[1]} "
        f"degrees: {move_time} s moves, {dwell} s dwells; grasp at A (total mass drawn in "
        f"{payload_range} kg), release at B. Not in the paper: the routine operation its "
        "introduction motivates.",
    )


MIX_KINDS = ("pick_and_place", "exp1", "exp2")


def mix(
    payload: float | str | None = None,
    rng: np.random.Generator | None = None,
    kinds: tuple[str, ...] = MIX_KINDS,
    payload_range: tuple[float, float] = (1.15, 2.93),
    pick_and_place_kwargs: dict[str, Any] | None = None,
) -> Scenario:
    """A training mix: one of ``kinds`` drawn uniformly with ``rng``, with a random payload.

    ``exp1`` and ``exp2`` get a payload drawn uniformly from ``payload_range`` (kg) unless
    ``payload`` is given; ``pick_and_place`` draws its grasped masses from the same range. The
    returned scenario keeps the drawn kind's name; ``pick_and_place_kwargs`` are passed to
    :func:`pick_and_place`. Draw order: the kind, then the payload (or pick_and_place's draws).
    """
    bad = [k for k in kinds if k not in MIX_KINDS]
    if bad or not kinds:
        raise ValueError(f"mix kinds must be a non-empty subset of {MIX_KINDS}, got {kinds!r}")
    lo, hi = (check_mass(m, "payload_range") for m in payload_range)
    if hi < lo:
        raise ValueError(f"payload_range must be (low, high) with low <= high, got {payload_range!r}")
    rng = np.random.default_rng() if rng is None else rng
    kind = kinds[int(rng.integers(len(kinds)))]
    if kind == "pick_and_place":
        return pick_and_place(payload, rng, **{"payload_range": (lo, hi), **(pick_and_place_kwargs or {})})
    mass = _payload(payload) if payload is not None else float(rng.uniform(lo, hi))
    return SCENARIOS[kind](mass, rng)


SCENARIOS: dict[str, Callable[..., Scenario]] = {
    "exp1": exp1,
    "exp2": exp2,
    "exp3": exp3,
    "pick_and_place": pick_and_place,
    "mix": mix,
}


def make_scenario(
    name: str | Scenario, payload: float | str | None = None, rng: np.random.Generator | None = None, **kwargs: object
) -> Scenario:
    """Build a scenario by name (``exp1``, ``exp2``, ``exp3``, ``pick_and_place``).

    A :class:`Scenario` passes through, with its payload replaced if ``payload`` is given.
    """
    if isinstance(name, Scenario):
        return name if payload is None else name.with_payload(_payload(payload))
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; choose one of {sorted(SCENARIOS)}")
    return SCENARIOS[name](payload, rng, **kwargs)
