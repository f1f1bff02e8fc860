"""Recordings shared by the estimator tests, built once per test process."""

from __future__ import annotations

import math
from functools import cache

import numpy as np

from benchmarks import estimator_scores as scores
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
# The figures themselves (coverage, valid share, detection, broken gauges) are computed by the
# package, ``benchmarks.estimator_scores`` (``flexarm estimators``): the helpers below call it, so
# that each figure has one definition.
PAPER_CASES = scores.PAPER_CASES


def calibration(
    name: str, episodes: int, first_seed: int = 0, preset: str = "paper", **kwargs: object
) -> dict[str, object]:
    """Coverage of ``|m̂ − m| <= 2 std`` over the valid samples of seeded noisy episodes of a tier.

    Episode ``i`` runs :func:`benchmarks.estimator_scores.calibration_case` (on ``paper`` and
    ``rig`` the paper case ``PAPER_CASES[i % 9]``) with seed ``first_seed + i`` (its own noise and
    tare bias) on ``preset``, the estimator ``estimators.make(name, **kwargs)``. Returns the overall
    coverage, the coverage per case, the number of valid samples and the valid share
    (``flexarm estimators``' figure: from 0.5 s on, outside 0.6 s after each grasp or release).
    """
    import estimators

    cases = [scores.calibration_case(preset, i) for i in range(episodes)]
    recs = scores.record_episodes(preset, cases, [first_seed + i for i in range(episodes)])
    rows = []
    for (scenario, payload), rec in zip(cases, recs):
        est = estimators.make(name, **kwargs)
        s = estimators.run(est, rec.t, rec.theta_m, rec.torque, scores.gripper_events(rec))
        rows.append({"case": f"{scenario}/{payload}", **scores.episode_row(rec, s, est.alarm_times)})
    per_case = {}
    for case in dict.fromkeys(r["case"] for r in rows):
        part = [r for r in rows if r["case"] == case]
        per_case[case] = sum(r["inside_2std"] for r in part) / max(sum(r["valid_samples"] for r in part), 1)
    return {
        "coverage": scores.coverage(rows).value if any(r["valid_samples"] for r in rows) else 0.0,
        "per_case": per_case,
        "valid_samples": sum(r["valid_samples"] for r in rows),
        "valid_share": scores.valid_share(rows).value,
    }


def estimator_spec(spec: str, preset: str) -> tuple[str, dict[str, object]]:
    """``"algebraic"`` (the paper's massless estimator) or ``"algebraic+model"`` (given the tier's model)."""
    return scores.spec_kwargs(spec, preset)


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
def detection(spec: str, episodes: int, first_seed: int = 0) -> dict[str, object]:
    """Change detection on the rig tiers, :func:`benchmarks.estimator_scores.swap_scores` and its set.

    ``spec`` is a name (the paper's massless estimator) or ``NAME+model`` (each tier's own model):
    the alarms on the 20 swap-free ``rig`` episodes (``swap_free_case``: exp1 and exp2 for m1-m3,
    seeds 0-2, two pick-and-place runs whose grasps and releases change nothing), and on ``hard``
    pick-and-place (seeds ``first_seed`` on) every blind grasp or release during motion, as
    ``flexarm estimators --preset rig,hard`` counts them.
    """
    free = scores.run_case(scores.Case("swap_free", "rig", spec, tuple(range(scores.SWAP_FREE_BLOCK))))[0]
    hard, swaps = scores.run_case(scores.Case("swaps", "hard", spec, tuple(range(episodes)), first_seed))
    d = np.array([r["detect_delay_s"] for r in swaps])
    b = np.array([r["back_s"] for r in swaps])
    return {
        "rig_false_alarms": [
            (r["scenario"], r["payload"], r["seed"], float(a)) for r in free for a in r["alarm_times"].split()
        ],
        "hard_episodes": episodes,
        "hard_blind_swaps_in_motion": len(swaps),
        "detected_within_0.3s": int(np.sum(d <= scores.DETECT_WITHIN)),
        "detect_delay_median_s": float(np.median(d)) if d.size else math.nan,
        "back_within_5pct_within_0.6s": int(np.sum(b <= scores.BACK_WITHIN)),
        "back_median_s": float(np.median(b)) if b.size else math.nan,
        "hard_garbage_s": sum(r["garbage_s"] for r in hard),
    }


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
    return scores.longest_run(t, bad)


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


if __name__ == "__main__":
    # python tests/_estimator_cases.py calibrate [episodes] [estimator ...]  |  detect [hard episodes]
    # [estimator ...]  |  gaps [reset_period]. An estimator is a name (the paper's massless one) or
    # NAME+model (given the tier's model); FLEXARM_PRESET=rig selects the tier of the calibration
    # episodes (default paper), FLEXARM_FIRST_SEED the first episode's seed (default 0). The same
    # figures, with intervals, per tier and for every estimator: ``flexarm estimators``.
    import json
    import os
    import sys

    if sys.argv[1:2] == ["detect"]:
        n = int(sys.argv[2]) if len(sys.argv) > 2 else 20
        for spec in sys.argv[3:] or ("algebraic", "rls", "ekf"):
            print(json.dumps({"estimator": spec, **detection(spec, n)}), flush=True)
    elif sys.argv[1:2] == ["gaps"]:
        from estimators.algebraic import AlgebraicTuning

        print_gaps(**({"tuning": AlgebraicTuning(reset_period=float(sys.argv[2]))} if len(sys.argv) > 2 else {}))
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
