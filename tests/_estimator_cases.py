"""Recordings shared by the estimator tests, built once per test process."""

from __future__ import annotations

import math
from functools import cache

import numpy as np

from flexarm_env import record
from flexarm_env.params import SensorParams
from flexarm_env.recording import Recording
from flexarm_env.scenarios import PayloadEvent, Scenario
from flexarm_env.trajectories import Move, Trajectory, point_to_point

#: Estimator arguments for noise-free data: a noise-free gauge at rest repeats its reading bit for
#: bit, which the gauge screen would take for a stuck channel (exact exp3 before the hit).
NOISE_FREE = {"gauge_screen": None}

STEP_TIME = 1.5  # s
STEP_MASSES = (1.15, 2.93)  # kg


@cache
def exact(scenario: str, payload: str) -> Recording:
    """Exact-model, noise-free recording (ideal motor, ideal sensors)."""
    return record(scenario, payload=payload, motor="ideal", noise=False)


@cache
def noisy(scenario: str, payload: str, seed: int = 0) -> Recording:
    """The rig: servo drive, strain-gauge noise, tare bias, encoder and ADC quantization."""
    return record(scenario, payload=payload, seed=seed)


@cache
def exact_dt(scenario: str, dt: float, duration: float) -> Recording:
    """Exact-model recording of payload m2 at sample period ``dt`` (s)."""
    return record(scenario, payload="m2", motor="ideal", noise=False, duration=duration, sensors=SensorParams(dt=dt))


def step_scenario() -> Scenario:
    """A payload step 1.15 -> 2.93 kg in the middle of a 75° -> 60° move in 3 s.

    (A faster move, such as exp1's, breaks the beam: the heavier tip suddenly lags the moving
    motor and the coupling torque passes the 45 N·m strain limit.)
    """
    ref = Trajectory(math.radians(75.0), (Move(0.0, 3.0, math.radians(-15.0), "poly7"),))
    return Scenario(
        "payload_step", 4.0, ref, STEP_MASSES[0], events=(PayloadEvent(STEP_TIME, STEP_MASSES[1], "grasp"),)
    )


@cache
def step(noise: bool, seed: int = 0) -> Recording:
    """The payload step, exact model (ideal motor) when ``noise`` is False, else the rig."""
    if noise:
        return record(step_scenario(), seed=seed)
    return record(step_scenario(), motor="ideal", noise=False)


def recovery_time(t: np.ndarray, mass: np.ndarray, truth: np.ndarray, t_step: float, tol: float) -> float:
    """Time (s) after ``t_step`` from which ``|mass/truth − 1| <= tol`` for the rest of the record."""
    bad = np.flatnonzero(~(np.abs(mass / truth - 1.0) <= tol) & (t >= t_step))
    return 0.0 if bad.size == 0 else float(t[bad[-1]] - t_step + (t[1] - t[0]))


def swap_cycle_scenario(period: float = 5.0, cycles: int = 6, seed: int = 0) -> Scenario:
    """Moves between 75° and 45° (2 s each), a payload change in the middle of every dwell.

    One change every ``period`` s (grasp of a mass drawn in [1.15, 2.93] kg, then release to
    1.15 kg); starts and ends at rest at 75° carrying 1.15 kg, so that copies join seamlessly.
    """
    rng = np.random.default_rng(seed)
    a, b = math.radians(75.0), math.radians(45.0)
    move = 2.0
    reference = point_to_point((a,) + (b, a) * cycles, move, period - move)
    events = []
    for k in range(2 * cycles):
        t = k * period + move + 0.5 * (period - move)
        mass = float(rng.uniform(1.15, 2.93)) if k % 2 == 0 else 1.15
        events.append(PayloadEvent(t, mass, "grasp" if k % 2 == 0 else "release"))
    return Scenario("swap_cycle", 2 * cycles * period, reference, 1.15, tuple(events))


# ---------------------------------------------------------------------- calibration of std
PAPER_CASES = tuple((s, p) for s in ("exp1", "exp2", "exp3") for p in ("m1", "m2", "m3"))


def calibration(
    name: str, episodes: int, first_seed: int = 0, preset: str = "paper", **kwargs: object
) -> dict[str, object]:
    """Coverage of ``|m̂ − m| <= 2 std`` over the valid samples of seeded noisy episodes of a tier.

    Episode ``i`` runs the paper case ``PAPER_CASES[i % 9]`` with seed ``first_seed + i`` (its own
    noise and tare bias) on ``preset`` (the paper tier: the rig's sensors, servo, noise, bias,
    quantization; the rig tier adds the beam's mass, backlash and drift). Returns the overall
    coverage, the coverage per case, the number of valid samples and the valid share of the
    samples from 0.5 s on (``valid_share``).
    """
    import estimators

    inside = {c: 0 for c in PAPER_CASES}
    count = {c: 0 for c in PAPER_CASES}
    late, late_valid = 0, 0
    for i in range(episodes):
        case = PAPER_CASES[i % len(PAPER_CASES)]
        rec = record(case[0], payload=case[1], seed=first_seed + i, preset=preset)
        s = estimators.run(estimators.make(name, **kwargs), rec.t, rec.theta_m, rec.torque)
        v = s.valid
        inside[case] += int((v & (np.abs(s.mass - rec.payload) <= 2.0 * s.std)).sum())
        count[case] += int(v.sum())
        after = rec.t >= 0.5
        late += int(after.sum())
        late_valid += int((v & after).sum())
    total = sum(count.values())
    return {
        "coverage": sum(inside.values()) / max(total, 1),
        "per_case": {f"{c[0]}/{c[1]}": inside[c] / max(count[c], 1) for c in PAPER_CASES},
        "valid_samples": total,
        "valid_share": late_valid / max(late, 1),
    }


def estimator_spec(spec: str, preset: str) -> tuple[str, dict[str, object]]:
    """``"algebraic"`` (the paper's massless estimator) or ``"algebraic+model"`` (given the tier's model)."""
    from flexarm_env import presets

    name, _, option = spec.partition("+")
    if option not in ("", "model"):
        raise ValueError(f"estimator spec {spec!r}: the option after '+' must be 'model'")
    return name, ({"model": presets.get(preset)} if option else {})


def valid_gaps(valid: np.ndarray, t: np.ndarray) -> tuple[float, float, int, int]:
    """First valid time (s), valid fraction from it on, number and longest (samples) of the gaps after it."""
    first = int(np.flatnonzero(valid)[0]) if valid.any() else valid.size
    inv = ~valid[first:]
    edges = np.diff(np.r_[0, inv.astype(int), 0])
    lens = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
    t_first = float(t[first]) if first < t.size else math.nan
    return t_first, float(valid[first:].mean()), int(lens.size), int(lens.max()) if lens.size else 0


def print_gaps(**kwargs: object) -> None:
    """Valid stretches of the algebraic estimator (seed 0): exp1-exp3 and the payload step."""
    import estimators

    for scenario, payload in PAPER_CASES:
        rec = noisy(scenario, payload)
        s = estimators.run(estimators.make("algebraic", **kwargs), rec.t, rec.theta_m, rec.torque)
        first, frac, n, longest = valid_gaps(s.valid, rec.t)
        print(f"{scenario}/{payload}: first valid {first:.3f} s, valid after it {100 * frac:.1f} %,", end=" ")
        print(f"gaps {n}, longest {longest} ms")
    rec = step(True)
    s = estimators.run(estimators.make("algebraic", **kwargs), rec.t, rec.theta_m, rec.torque)
    first, frac, n, longest = valid_gaps(s.valid, rec.t)
    back = recovery_time(rec.t, np.where(s.valid, s.mass, np.nan), rec.payload, STEP_TIME, 0.05)
    print(f"payload step: valid after first {100 * frac:.1f} %, gaps {n}, longest {longest} ms,", end=" ")
    print(f"back valid within 5 % after {back:.3f} s")


# ---------------------------------------------------------------------- detection on the rig tiers
def _swap_windows(rec: Recording) -> list[tuple[float, float, bool, bool]]:
    """Each payload change of ``rec``: (time, next change or the end, blind, during motion)."""
    events = [e for e in rec.scenario.events if e.kind in ("grasp", "release")]
    times = [e.time for e in rec.scenario.events] + [float(rec.t[-1])]
    rate = np.gradient(rec.theta_ref, rec.t)
    out = []
    for e in events:
        k = int(np.searchsorted(rec.t, e.time))
        nxt = min(t for t in times if t > e.time)
        out.append((e.time, nxt, e.blind, bool(abs(rate[min(k, rate.size - 1)]) > 1e-6)))
    return out


def detection(name: str, episodes: int, first_seed: int = 0, **est_kwargs: object) -> dict[str, object]:
    """Change detection on the rig tiers, each estimator at its defaults.

    - ``rig_false_alarms``: detector alarms on the 20 swap-free noisy ``rig`` episodes of the
      detection tests (exp1 and exp2 for m1-m3, seeds 0-2, and two pick-and-place runs whose grasps
      and releases change nothing); with ``model=...`` in ``est_kwargs`` the estimator is given each
      tier's own model (``rig`` there, ``hard`` below);
    - on ``hard`` pick-and-place (seeds ``first_seed`` on), for every blind grasp or release during
      motion: the delay of the first alarm after it (s, inf when none before the next change) and
      the time until the valid estimate is within 5 % of the payload and stays there until the
      next change (inf when never); the gripper flag's changes are given as events;
    - ``hard_garbage_s``: time flagged valid while more than 10 % off, outside the first 0.6 s
      after each change (dropouts, stuck readings and bias jumps included).
    """
    import estimators
    from flexarm_env import presets

    false_alarms = []
    for sc, payload, seed in [(sc, p, s) for sc in ("exp1", "exp2") for p in ("m1", "m2", "m3") for s in (0, 1, 2)] + [
        ("pick_and_place", None, 0),
        ("pick_and_place", None, 1),
    ]:
        kwargs = {"scenario_kwargs": {"payload_range": (1.15, 1.15)}} if payload is None else {"payload": payload}
        rec = record(sc, seed=seed, preset="rig", **kwargs)  # type: ignore[arg-type]
        est = estimators.make(name, **({"model": presets.get("rig")} if "model" in est_kwargs else est_kwargs))
        estimators.run(est, rec.t, rec.theta_m, rec.torque)
        false_alarms += [(sc, payload, seed, round(t, 3)) for t in est.alarm_times]
    from flexarm_env.recording import record_batch

    recs = record_batch([("pick_and_place", None, first_seed + i) for i in range(episodes)], preset="hard")
    delays, back, garbage, blind_motion = [], [], 0.0, 0
    dt = 1e-3
    for rec in recs:
        events = np.r_[False, np.diff(rec.gripper) != 0]
        est = estimators.make(name, **({"model": presets.get("hard")} if "model" in est_kwargs else est_kwargs))
        s = estimators.run(est, rec.t, rec.theta_m, rec.torque, events)
        alarms = np.asarray(est.alarm_times)
        with np.errstate(invalid="ignore"):
            good = s.valid & (np.abs(s.mass / rec.payload - 1.0) <= 0.05)
            bad = s.valid & ~(np.abs(s.mass / rec.payload - 1.0) <= 0.10)
        grace = np.zeros(rec.t.size, dtype=bool)
        for t0, t1, blind, motion in _swap_windows(rec):
            grace |= (rec.t >= t0) & (rec.t < t0 + 0.6)
            if not (blind and motion):
                continue
            blind_motion += 1
            hit = alarms[(alarms > t0) & (alarms < t1)]
            delays.append(float(hit[0] - t0) if hit.size else math.inf)
            win = (rec.t > t0) & (rec.t < t1)
            idx = np.flatnonzero(win)
            miss = idx[~good[idx]]
            if miss.size == 0:
                back.append(0.0)
            elif miss[-1] == idx[-1]:
                back.append(math.inf)
            else:
                back.append(float(rec.t[miss[-1]] + dt - t0))
        garbage += float((bad & ~grace).sum()) * dt
    d, b = np.array(delays), np.array(back)
    return {
        "rig_false_alarms": false_alarms,
        "hard_episodes": episodes,
        "hard_blind_swaps_in_motion": blind_motion,
        "detected_within_0.3s": int(np.sum(d <= 0.3)),
        "detect_delay_median_s": float(np.median(d)) if d.size else math.nan,
        "back_within_5pct_within_0.6s": int(np.sum(b <= 0.6)),
        "back_median_s": float(np.median(b)) if b.size else math.nan,
        "hard_garbage_s": garbage,
    }


if __name__ == "__main__":
    # python tests/_estimator_cases.py calibrate [episodes] [estimator ...]  |  gaps [reset_period]
    # an estimator is a name (the paper's massless one) or NAME+model (given the tier's model)
    # FLEXARM_PRESET=rig selects the tier of the calibration episodes (default paper), FLEXARM_FIRST_SEED
    # the first episode's seed (default 0)
    import json
    import os
    import sys

    if sys.argv[1:2] == ["detect"]:
        # python tests/_estimator_cases.py detect [hard episodes] [estimator ...]
        n = int(sys.argv[2]) if len(sys.argv) > 2 else 20
        # an estimator "NAME+model" is given each tier's model (estimator_spec)
        for spec in sys.argv[3:] or ("algebraic", "rls", "ekf"):
            est_name, est_kwargs = estimator_spec(spec, "rig")
            print(json.dumps({"estimator": spec, **detection(est_name, n, **est_kwargs)}), flush=True)
    elif sys.argv[1:2] == ["gaps"]:
        print_gaps(**({"reset_period": float(sys.argv[2])} if len(sys.argv) > 2 else {}))
    else:
        args = sys.argv[2:] if sys.argv[1:2] == ["calibrate"] else sys.argv[1:]
        n = int(args[0]) if args else 200
        for spec in args[1:] or ("algebraic", "rls", "ekf"):
            preset = os.environ.get("FLEXARM_PRESET", "paper")
            est_name, est_kwargs = estimator_spec(spec, preset)
            first = int(os.environ.get("FLEXARM_FIRST_SEED", "0"))
            result = calibration(est_name, n, first_seed=first, preset=preset, **est_kwargs)
            head = {"estimator": spec, "preset": preset, "episodes": n, "first_seed": first}
            print(json.dumps({**head, **result}), flush=True)


def longest_stale_valid(
    t: np.ndarray, series: object, truth: np.ndarray, tol: float = 0.10, grace: float = 0.0
) -> float:
    """Longest stretch (s) flagged valid while more than ``tol`` off ``truth``.

    Samples less than ``grace`` s after a change of ``truth`` are left out (the documented window
    after a blind change, in which the detector has not yet seen it).
    """
    valid = np.asarray(series.valid)  # type: ignore[attr-defined]
    mass = np.asarray(series.mass)  # type: ignore[attr-defined]
    with np.errstate(invalid="ignore"):
        bad = valid & ~(np.abs(mass / truth - 1.0) <= tol)
    if grace > 0.0:
        changes = t[1:][np.diff(truth) != 0]
        for tc in changes:
            bad &= ~((t >= tc) & (t < tc + grace))
    if not bad.any():
        return 0.0
    edges = np.diff(np.r_[0, bad.astype(int), 0])
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return float(np.max(t[ends - 1] - t[starts]) + (t[1] - t[0]))


def swaps_every(every: float, duration: float = 8.0, masses: tuple[float, float] = STEP_MASSES) -> Scenario:
    """Slow moves between 75° and 45° (4 s each) with the payload alternating between ``masses``
    every ``every`` s, from ``every`` on (blind swaps during motion; exp2's faster motion breaks
    the 45 N·m strain limit when a heavy payload lands mid-move)."""
    a, b = math.radians(75.0), math.radians(45.0)
    reference = point_to_point((a, b, a), duration / 2, 0.0)
    events = []
    k, t = 0, every
    while t < duration - 1e-9:
        events.append(PayloadEvent(t, masses[(k + 1) % 2], "grasp" if k % 2 == 0 else "release"))
        k += 1
        t += every
    return Scenario("swaps", duration, reference, masses[0], tuple(events))
