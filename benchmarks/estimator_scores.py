"""``flexarm estimators``: the payload estimators scored per tier: coverage, validity, detection, broken gauges.

Every estimator spec (``algebraic``, ``rls``, ``ekf``: the paper's massless estimators;
``NAME+model``: the same estimator given the tier's own model, ``estimators.make(name,
model=presets.get(tier))``; ``+sensors``: the massless estimator given the tier's sensors;
``+fit``: with the lack-of-fit test) runs on seeded open-loop
recordings (:func:`flexarm_env.record_batch`) of each tier of ``--preset``, and is scored against
the true payload ``info["payload"]`` (``Recording.payload``):

- **coverage**: the share of valid samples with ``|m̂ − m| <= 2 std``, over ``--episodes``
  calibration episodes per tier: episode ``i`` (seed ``first_seed + i``) runs
  :data:`PAPER_CASES` ``[i % 9]`` (exp1–exp3 × m1–m3), on ``hard`` :data:`HARD_CASES` ``[i % 10]``
  (the same and the tier's pick-and-place, with its faults). Pooled over the episodes, with a 95 %
  bootstrap interval that resamples whole episodes (:func:`benchmarks.stats.ratio_ci`).
- **valid share**: the share of the samples of the same episodes, from :data:`SETTLE` (0.5 s) on
  and outside :data:`GRACE` (0.6 s) after each grasp or release (:func:`change_grace`; a leak, a
  continuous change, has no grace), that are flagged valid.
- **detection** (:func:`swap_free_case`, :func:`swap_scores`): the detector's alarms on
  ``--detect-episodes`` swap-free episodes of the tier (exp1 and exp2 at m1–m3, seeds 0–2, and
  two pick-and-place runs whose grasps and releases change nothing, in blocks of 20; no events
  given), in total and per simulated hour; and, on a tier whose pick-and-place has blind swaps
  (``hard``), over ``--detect-episodes`` pick-and-place episodes, every blind grasp or release
  during motion: found within :data:`DETECT_WITHIN` (0.3 s) by an alarm, back valid within 5 %
  within :data:`BACK_WITHIN` (0.6 s) and staying there until the next grasp or release (also with
  the rejected samples not counted against it; a leak does not end a swap's window), and the time flagged
  valid while more than 10 % off outside the 0.6 s grace after each change (the gripper flag's
  changes are given as events).
- **broken gauges** (:data:`GAUGE_CASES`): a paper-tier exp2 recording (seed 0) with the torque
  channel replaced (stuck at 10 N·m; constant 5 N·m with the arm at rest at 90°; all zeros on the
  horizontal arm, exp3: the motor held at 0° and the hammer hit; a +1 N·m offset step at 3 s; a
  50-sample +10 N·m burst at 3 s), and recordings of another rig with the estimators built on the
  default link: the longest stretch valid while more than 3 std and more than 5 % off
  (:func:`confident_and_wrong`) against the issue's limit (50 ms; 0.5 s for a wrong model), and
  the share of time valid. The same criterion on every episode of the ``hard`` tier, outside the
  grace after each grasp or release (its dropouts, stuck readings and bias jumps, and on
  pick-and-place any blind swap not yet found), and on those whose payload never changes.

Outputs in ``--out``: ``estimators.md`` (the tables; also printed), ``estimators_episodes.csv``
(tidy: one row per tier, estimator, set and episode with its sample counts),
``estimators_swaps.csv`` (one row per blind swap in motion), ``estimators_gauges.csv`` (one row per
broken-gauge case and estimator), ``estimators_summary.csv`` (one row per tier, estimator and
figure, with its interval), ``config.json``, ``estimators_coverage.png`` and
``estimators_gauges.png``.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import estimators
from benchmarks.argtypes import comma_list, out_dir, positive_int, seed, seed_count, tiers
from benchmarks.command import run_command, write_report
from benchmarks.dataclass_args import option
from benchmarks.parallel import ExecutorOptions, check_rows, executor_from_args
from benchmarks.runinfo import write_csv, write_figure
from benchmarks.stats import median_ci, ratio_ci
from estimators import EstimateSeries, Estimator, registry
from estimators.bound import mass_std_bound, time_to_relative
from flexarm_env import presets, record
from flexarm_env.params import LinkParams
from flexarm_env.recording import Recording, record_batch
from flexarm_env.scenarios import Scenario
from flexarm_env.trajectories import Trajectory

#: The paper's nine cases (experiment, Table 1 payload): the calibration episodes of every tier.
PAPER_CASES: tuple[tuple[str, str | None], ...] = tuple(
    (s, p) for s in ("exp1", "exp2", "exp3") for p in ("m1", "m2", "m3")
)
#: The ``hard`` tier's calibration episodes: the paper's cases and its pick-and-place.
HARD_CASES: tuple[tuple[str, str | None], ...] = PAPER_CASES + (("pick_and_place", None),)
#: Swap-free detection episodes, in blocks of 20: exp1 and exp2 at m1–m3 with three seeds each,
#: then two pick-and-place runs whose grasped objects weigh nothing (:func:`swap_free_case`).
SWAP_FREE_BLOCK = 20
SWAP_FREE_MASS = 1.15  # kg: the gripper alone, the payload of the swap-free pick-and-place

SETTLE = 0.5  # s: the valid share leaves out the first SETTLE s of an episode
GRACE = 0.6  # s: and this long after each payload change
DETECT_WITHIN = 0.3  # s: a blind swap in motion is found when an alarm follows within this
BACK_WITHIN = 0.6  # s: and the estimate is back, valid and within BACK_TOL, within this
BACK_TOL = 0.05
GARBAGE_TOL = 0.10  # valid while more than this far off (relative) is counted as garbage
WRONG_STD, WRONG_REL = 3.0, 0.05  # confident and wrong: more than 3 std and more than 5 % off
GAUGE_LIMIT = 0.05  # s: the longest confident, wrong stretch a broken gauge may give
MODEL_LIMIT = 0.5  # s: and a wrong model
BOUND_REL = 0.02  # time to valid with std/m at most 2 %, against the bound's
BOUND_SCENARIOS = ("exp1", "exp2", "exp3")
COVERAGE_BAND = (0.90, 0.98)
VALID_SHARE_TARGET = 0.90
DEFAULT_TIERS = "paper,rig,hard"
#: Episodes recorded together in one case, by default (``--seeds-per-case``).
CHUNK = 10


# ---------------------------------------------------------------------------- estimator specs
def default_specs() -> tuple[str, ...]:
    """Every estimator massless, then ``NAME+model`` for each that accepts a model (:func:`estimators.specs`)."""
    return tuple(estimators.specs())


def parse_specs(text: str) -> tuple[str, ...]:
    """The specs of ``--estimators`` (a comma list); UsageError naming a bad one."""

    def spec(word: str) -> str:
        registry.parse_spec(word)  # ValueError naming a bad one
        return word

    return comma_list(text, "estimators", item=spec)


def spec_kwargs(spec: str, tier: str) -> tuple[str, dict[str, Any]]:
    """``(name, kwargs)`` of ``estimators.make`` for a spec on a tier (:func:`estimators.registry.spec_kwargs`).

    ``+model`` gives the tier's model, ``+sensors`` its sensors, ``+fit`` the lack-of-fit test; a
    massless ``NAME`` keeps Table 1's link (``LinkParams()``), as the calibration of
    ``tests/_estimator_cases.py`` has it.
    """
    own = {} if registry.parse_spec(spec).model else {"link": LinkParams()}
    return registry.spec_kwargs(spec, presets.get(tier), **own)


def build(spec: str, tier: str) -> Estimator:
    """The estimator of ``spec`` for recordings of ``tier`` (:func:`estimators.from_spec`)."""
    return estimators.from_spec(spec, presets.get(tier))


# ---------------------------------------------------------------------------- episodes
def calibration_case(tier: str, i: int) -> tuple[str, str | None]:
    """The (scenario, payload) of calibration episode ``i`` of ``tier``."""
    cases = HARD_CASES if tier == "hard" else PAPER_CASES
    return cases[i % len(cases)]


def swap_free_case(i: int, first_seed: int = 0) -> tuple[str, str | None, int]:
    """The (scenario, payload, seed) of swap-free episode ``i``.

    Blocks of :data:`SWAP_FREE_BLOCK`: block ``b`` runs exp1 then exp2, each at m1, m2, m3 with
    seeds ``first_seed + 3b + 0, 1, 2``, then pick-and-place with seeds ``first_seed + 2b + 0, 1``
    (the first block: seeds 0–2, and 0–1 for pick-and-place).
    """
    b, j = divmod(i, SWAP_FREE_BLOCK)
    if j < 18:
        return ("exp1", "exp2")[j // 9], ("m1", "m2", "m3")[(j // 3) % 3], first_seed + 3 * b + j % 3
    return "pick_and_place", None, first_seed + 2 * b + j - 18


def record_episodes(
    tier: str, cases: Sequence[tuple[str, str | None]], seeds: Sequence[int], swap_free: bool = False
) -> list[Recording]:
    """Noisy recordings of ``cases`` on ``tier``, case ``k`` with seed ``seeds[k]`` (through the drive).

    With ``swap_free`` the pick-and-place episodes grasp objects of no weight: their payload stays
    :data:`SWAP_FREE_MASS` throughout, with the gripper flag changing as usual.
    """
    out: list[Recording | None] = [None] * len(cases)
    groups: dict[bool, list[int]] = {}
    for k, (scenario, _) in enumerate(cases):
        groups.setdefault(swap_free and scenario == "pick_and_place", []).append(k)
    for fixed, members in groups.items():
        kwargs: dict[str, Any] = {}
        if fixed:
            kwargs["scenario_kwargs"] = {"payload_range": (SWAP_FREE_MASS, SWAP_FREE_MASS)}
        recs = record_batch([(cases[k][0], cases[k][1], seeds[k]) for k in members], preset=tier, **kwargs)
        for k, rec in zip(members, recs):
            out[k] = rec
    return [r for r in out if r is not None]


def gripper_events(rec: Recording) -> np.ndarray:
    """The samples at which the gripper flag changes (grasps and releases the robot knows of)."""
    return np.r_[False, np.diff(rec.gripper) != 0]


def change_grace(rec: Recording, grace: float = GRACE) -> np.ndarray:
    """Samples within ``grace`` s after a grasp or release of the scenario, whether or not the
    gripper shows it. A leak has none: a continuous change is to be followed as it happens."""
    mask = np.zeros(rec.t.size, dtype=bool)
    for e in rec.scenario.events:
        if e.kind in ("grasp", "release"):
            mask |= (rec.t >= e.time) & (rec.t < e.time + grace)
    return mask


def longest_run(t: np.ndarray, mask: np.ndarray) -> float:
    """The longest stretch (s) of consecutive samples where ``mask`` holds, one sample period each."""
    if not mask.any():
        return 0.0
    edges = np.diff(np.r_[0, mask.astype(np.int8), 0])
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    return float(np.max(t[ends] - t[starts]) + dt)


def confident_and_wrong(series: EstimateSeries, truth: np.ndarray, exclude: np.ndarray | None = None) -> float:
    """The longest stretch (s) valid while more than 3 std and more than 5 % off ``truth``.

    The criterion for a broken gauge or a wrong model: such a stretch may last at most
    :data:`GAUGE_LIMIT` (:data:`MODEL_LIMIT`). Samples where ``exclude`` holds do not count (the
    grace after a payload change).
    """
    with np.errstate(invalid="ignore"):
        err = np.abs(series.mass - truth)
        bad = series.valid & (err > WRONG_STD * series.std) & (err > WRONG_REL * truth)
    if exclude is not None:
        bad &= ~exclude
    return longest_run(series.t, bad)


def episode_row(rec: Recording, series: EstimateSeries, alarm_times: Sequence[float]) -> dict[str, Any]:
    """The counts of one episode that every figure of a tier is pooled from."""
    truth = rec.payload
    v = series.valid
    dt = rec.dt
    grace = change_grace(rec)
    eligible = (rec.t >= SETTLE) & ~grace
    with np.errstate(invalid="ignore"):
        err = np.abs(series.mass - truth)
        inside = v & (err <= 2.0 * series.std)
        garbage = v & ~(err <= GARBAGE_TOL * truth) & ~grace
    return {
        "duration_s": round(float(rec.t[-1] - rec.t[0]) + dt, 6),
        "samples": int(rec.t.size),
        "valid_samples": int(v.sum()),
        "inside_2std": int(inside.sum()),
        "eligible_samples": int(eligible.sum()),
        "eligible_valid": int((v & eligible).sum()),
        "valid_s": round(float(v.sum()) * dt, 6),
        "confident_wrong_s": round(confident_and_wrong(series, truth, grace), 6),
        "garbage_s": round(float(garbage.sum()) * dt, 6),
        "alarms": len(alarm_times),
        "alarm_times": " ".join(f"{a:.3f}" for a in alarm_times),
    }


def bound_times(rec: Recording, series: EstimateSeries, tier: str) -> dict[str, float]:
    """Time to valid with ``std/m̂ <= 2 %`` and the time the Cramér–Rao bound allows it (s, from 0).

    ``time_to_valid_s``: :func:`estimators.bound.time_to_relative` of the estimator's ``std`` (inf
    where it is not valid) over its own ``mass``; ``bound_time_s``: the same of
    :func:`estimators.bound.mass_std_bound` (the tier's noise model, the recording's tip motion)
    over the true payload. NaN on a recording whose payload changes (the bound takes it constant).
    """
    if np.any(rec.payload != rec.payload[0]):
        return {"time_to_valid_s": math.nan, "bound_time_s": math.nan}
    std = np.where(series.valid, series.std, np.inf)
    bound = mass_std_bound(rec, presets.get(tier))
    return {
        "time_to_valid_s": time_to_relative(rec.t, std, series.mass, rel=BOUND_REL),
        "bound_time_s": time_to_relative(rec.t, bound, rec.payload, rel=BOUND_REL),
    }


def swap_windows(rec: Recording) -> list[tuple[float, float, bool, bool]]:
    """Each grasp or release of ``rec``: (time, next grasp or release or the end, blind, during motion).

    A leak does not end a window: the grasped object that starts to leak 10 ms after its grasp is
    still that grasp's swap, and the payload it is scored against (``rec.payload``) follows the leak.
    """
    events = [e for e in rec.scenario.events if e.kind in ("grasp", "release")]
    times = [e.time for e in events] + [float(rec.t[-1])]
    rate = np.gradient(rec.theta_ref, rec.t)
    out = []
    for e in events:
        k = int(np.searchsorted(rec.t, e.time))
        nxt = min(t for t in times if t > e.time)
        out.append((e.time, nxt, e.blind, bool(abs(rate[min(k, rate.size - 1)]) > 1e-6)))
    return out


def swap_scores(rec: Recording, series: EstimateSeries, alarm_times: Sequence[float]) -> list[dict[str, Any]]:
    """Every blind grasp or release during motion of ``rec`` (:func:`swap_windows`): the delay of the
    first alarm after it (s, inf when none before the next grasp or release), the time until the
    valid estimate is within 5 % and stays there until then (s, inf when never), and the same with
    the rejected samples (a dropout, a stuck reading: no new estimate, ``valid`` False by the
    contract) not counted against it."""
    alarms = np.asarray(alarm_times, dtype=float)
    with np.errstate(invalid="ignore"):
        good = series.valid & (np.abs(series.mass / rec.payload - 1.0) <= BACK_TOL)
    rows = []
    for t0, t1, blind, motion in swap_windows(rec):
        if not (blind and motion):
            continue
        hit = alarms[(alarms > t0) & (alarms < t1)]
        idx = np.flatnonzero((rec.t > t0) & (rec.t < t1))
        back, back_unrejected = (_back_time(rec, idx, ok, t0) for ok in (good, good | series.rejected))
        k = int(np.searchsorted(rec.t, t0))
        rows.append(
            {
                "time_s": round(t0, 6),
                "mass_before": round(float(rec.payload[max(k - 1, 0)]), 6),
                "mass_after": round(float(rec.payload[min(k + 1, rec.t.size - 1)]), 6),
                "detect_delay_s": float(hit[0] - t0) if hit.size else math.inf,
                "back_s": back,
                "back_unrejected_s": back_unrejected,
            }
        )
    return rows


def _back_time(rec: Recording, idx: np.ndarray, ok: np.ndarray, t0: float) -> float:
    """The time (s from ``t0``) from which ``ok`` holds on the samples ``idx`` to their end; inf if not at the end."""
    miss = idx[~ok[idx]]
    if miss.size == 0:
        return 0.0
    if miss[-1] == idx[-1]:
        return math.inf
    return float(rec.t[miss[-1]] + rec.dt - t0)


# ---------------------------------------------------------------------------- broken gauges
@dataclass(frozen=True)
class GaugeCase:
    """A broken-gauge case: a paper-tier recording (seed 0) and its replaced torque channel."""

    name: str
    description: str
    limit: float = GAUGE_LIMIT


def _exp2() -> Recording:
    return record("exp2", payload="m2", seed=0)


def _other_rig(payload: float, length: float | None = None, stiffness_scale: float = 1.0) -> Recording:
    """Paper-tier exp2 (seed 0) of a rig whose link differs from Table 1's."""
    base = LinkParams()
    link = LinkParams(length=base.length if length is None else length, stiffness=base.stiffness * stiffness_scale)
    return record("exp2", payload=payload, seed=0, link=link)


def _up() -> Recording:
    return record(Scenario("up", 8.0, Trajectory(math.radians(90.0)), 1.69), seed=0)


def _horizontal() -> Recording:
    return record("exp3", payload="m2", seed=0)


def _offset_step(rec: Recording) -> np.ndarray:
    return np.asarray(rec.torque + np.where(rec.t >= 3.0, 1.0, 0.0))


def _burst(rec: Recording) -> np.ndarray:
    k = int(np.searchsorted(rec.t, 3.0))
    torque = rec.torque.copy()
    torque[k : k + 50] += 10.0
    return np.asarray(torque)


#: name -> (the case, its recording, its torque channel from the recording)
GAUGE_CASES: dict[str, tuple[GaugeCase, Callable[[], Recording], Callable[[Recording], np.ndarray]]] = {
    "stuck": (
        GaugeCase("stuck", "exp2, the torque stuck at 10 N·m throughout"),
        _exp2,
        lambda rec: np.full(rec.t.size, 10.0),
    ),
    "dead_horizontal": (
        GaugeCase("dead_horizontal", "exp3 (motor held horizontal, the hammer hit at 0.2 s), the torque all zeros"),
        _horizontal,
        lambda rec: np.zeros(rec.t.size),
    ),
    "constant_up": (
        GaugeCase("constant_up", "8 s at rest at 90°, the torque a constant 5 N·m"),
        _up,
        lambda rec: np.full(rec.t.size, 5.0),
    ),
    "offset_step": (GaugeCase("offset_step", "exp2, a +1 N·m offset step at 3 s"), _exp2, _offset_step),
    "burst": (GaugeCase("burst", "exp2, +10 N·m on 50 samples from 3 s"), _exp2, _burst),
    "wrong_model": (
        GaugeCase(
            "wrong_model",
            "exp2 of another rig (length 0.8 m, stiffness 1.7×, payload 2.2 kg), the estimators on the default link",
            MODEL_LIMIT,
        ),
        lambda: _other_rig(2.2, length=0.8, stiffness_scale=1.7),
        lambda rec: rec.torque,
    ),
    "stiffness_30pct": (
        GaugeCase(
            "stiffness_30pct", "exp2 of a rig 30 % stiffer (m2), the estimators on the default link", MODEL_LIMIT
        ),
        lambda: _other_rig(1.69, stiffness_scale=1.3),
        lambda rec: rec.torque,
    ),
    "length_20pct": (
        GaugeCase("length_20pct", "exp2 of a rig 20 % shorter (m2), the estimators on the default link", MODEL_LIMIT),
        lambda: _other_rig(1.69, length=0.8 * 1.045),
        lambda rec: rec.torque,
    ),
}


@functools.cache
def gauge_recording(name: str) -> Recording:
    """The recording of a broken-gauge case (made once per process: every estimator runs on it)."""
    return GAUGE_CASES[name][1]()


def gauge_row(spec: str, name: str) -> dict[str, Any]:
    """One broken-gauge case run through ``estimators.run`` by one estimator (built for the paper tier)."""
    case, _, channel = GAUGE_CASES[name]
    rec = gauge_recording(name)
    torque = channel(rec)
    est = build(spec, "paper")
    s = estimators.run(est, rec.t, rec.theta_m, torque)
    longest = confident_and_wrong(s, rec.payload)
    final = np.flatnonzero(s.valid)
    return {
        "case": name,
        "estimator": spec,
        "description": case.description,
        "limit_s": case.limit,
        "longest_s": round(longest, 6),
        "passes": int(longest <= case.limit + 1e-9),
        "valid_share": round(float(s.valid.mean()), 6),
        "last_valid_mass": round(float(s.mass[final[-1]]), 6) if final.size else math.nan,
        "payload": round(float(rec.payload[-1]), 6),
    }


# ---------------------------------------------------------------------------- cases
@dataclass(frozen=True)
class Case:
    """One unit of work: an estimator on some episodes of a set on a tier (or broken-gauge cases)."""

    kind: str  # "calibration", "swap_free", "swaps" or "gauges"
    tier: str
    spec: str
    items: tuple[Any, ...]  # episode indices (seed = first_seed + index), or gauge case names
    first_seed: int = 0


def episodes_of(case: Case) -> list[tuple[str, str | None, int]]:
    """The (scenario, payload, seed) of each episode of an episode case."""
    if case.kind == "calibration":
        return [(*calibration_case(case.tier, i), case.first_seed + i) for i in case.items]
    if case.kind == "swap_free":
        return [swap_free_case(i, case.first_seed) for i in case.items]
    return [("pick_and_place", None, case.first_seed + i) for i in case.items]


def run_case(case: Case) -> list[list[dict[str, Any]]]:
    """The rows of a case: ``[episode rows, swap rows]``, or ``[gauge rows, []]``."""
    if case.kind == "gauges":
        return [[gauge_row(case.spec, name) for name in case.items], []]
    cases = episodes_of(case)
    swap_free = case.kind == "swap_free"
    recs = _recordings(case.tier, case.kind, case.items, case.first_seed)
    episodes, swaps = [], []
    for i, (scenario, payload, seed_), rec in zip(case.items, cases, recs):
        est = build(case.spec, case.tier)
        # swap-free: no gripper events, since nothing changes; every alarm is a false one
        events = None if swap_free else gripper_events(rec)
        s = estimators.run(est, rec.t, rec.theta_m, rec.torque, events)
        head = {
            "tier": case.tier,
            "estimator": case.spec,
            "set": case.kind,
            "episode": i,
            "scenario": scenario,
            "payload": payload or f"{rec.payload[0]:.3f}",
            "seed": seed_,
        }
        row = {**head, **episode_row(rec, s, est.alarm_times)}
        if case.kind == "calibration":
            row.update(bound_times(rec, s, case.tier))
        episodes.append(row)
        if case.kind == "swaps":
            swaps += [{**head, **row} for row in swap_scores(rec, s, est.alarm_times)]
    return [episodes, swaps]


@functools.lru_cache(maxsize=1)
def _recordings(tier: str, kind: str, items: tuple[int, ...], first_seed: int) -> list[Recording]:
    """The recordings of an episode case; kept for the next case, the same episodes for the next
    estimator (:func:`make_cases` puts them one after the other)."""
    cases = episodes_of(Case(kind, tier, "", items, first_seed))
    return record_episodes(tier, [c[:2] for c in cases], [c[2] for c in cases], swap_free=kind == "swap_free")


def check_result(result: Any) -> None:
    """Raise ValueError unless ``result`` has the shape :func:`run_case` returns (a journaled result)."""
    if not isinstance(result, list) or len(result) != 2:
        raise ValueError(f"expected [rows, swap rows], got {type(result).__name__}")
    for part in result:
        check_rows(part, ("estimator",))


def has_blind_swaps(tier: str) -> bool:
    """True when the tier's pick-and-place hides some swaps from the gripper flag."""
    defaults = presets.get(tier).scenario_defaults.get("pick_and_place", {})
    return float(defaults.get("blind_swaps", 0.0)) > 0.0


def _chunks(n: int, size: int) -> Iterator[tuple[int, ...]]:
    for start in range(0, n, size):
        yield tuple(range(start, min(start + size, n)))


def make_cases(
    tiers: Sequence[str], specs: Sequence[str], episodes: int, detect: int, first_seed: int, size: int
) -> list[Case]:
    """Every case of a run: the estimators of one chunk of episodes one after the other (a worker
    that runs them in turn records the chunk once), the broken-gauge cases last."""
    cases = []
    for tier in tiers:
        kinds = ["calibration", "swap_free"] + (["swaps"] if has_blind_swaps(tier) else [])
        for kind in kinds:
            for chunk in _chunks(episodes if kind == "calibration" else detect, size):
                cases += [Case(kind, tier, spec, chunk, first_seed) for spec in specs]
    cases += [Case("gauges", "paper", spec, (name,)) for name in GAUGE_CASES for spec in specs]
    return cases


# ---------------------------------------------------------------------------- figures of a run
def _select(rows: Iterable[dict[str, Any]], **where: Any) -> list[dict[str, Any]]:
    return [r for r in rows if all(r[k] == v for k, v in where.items())]


def coverage(rows: Sequence[dict[str, Any]]) -> Any:
    """Pooled coverage (``inside_2std / valid_samples``) of episode rows, with its episode-bootstrap interval."""
    return ratio_ci([r["inside_2std"] for r in rows], [r["valid_samples"] for r in rows])


def valid_share(rows: Sequence[dict[str, Any]]) -> Any:
    """Pooled valid share (``eligible_valid / eligible_samples``) of episode rows, with its interval."""
    return ratio_ci([r["eligible_valid"] for r in rows], [r["eligible_samples"] for r in rows])


def summarise(
    episodes: Sequence[dict[str, Any]], swaps: Sequence[dict[str, Any]], tiers: Sequence[str], specs: Sequence[str]
) -> list[dict[str, Any]]:
    """One row per tier, estimator and figure: value, interval (when it has one) and count."""
    out = []

    def add(
        tier: str, spec: str, figure: str, value: float, low: float = math.nan, high: float = math.nan, n: int = 0
    ) -> None:
        out.append(
            {"tier": tier, "estimator": spec, "figure": figure, "value": value, "low": low, "high": high, "n": n}
        )

    for tier in tiers:
        for spec in specs:
            cal = _select(episodes, tier=tier, estimator=spec, set="calibration")
            if cal:
                c, v = coverage(cal), valid_share(cal)
                add(tier, spec, "coverage", c.value, c.low, c.high, len(cal))
                add(tier, spec, "valid_share", v.value, v.low, v.high, len(cal))
            for sc in BOUND_SCENARIOS:
                part = [r for r in cal if r["scenario"] == sc and "time_to_valid_s" in r]
                if not part:
                    continue
                dt = min(r["duration_s"] / max(r["samples"], 1) for r in part)
                est_t = np.array([r["time_to_valid_s"] for r in part], dtype=float)
                bound_t = np.array([r["bound_time_s"] for r in part], dtype=float)
                with np.errstate(invalid="ignore", divide="ignore"):
                    ratio = est_t / np.maximum(bound_t, dt)  # one sample period where the bound allows 2 % at once
                for figure, values in (("time_to_valid", est_t), ("bound_time", bound_t), ("valid_over_bound", ratio)):
                    ci = median_ci(values)
                    add(tier, spec, f"{figure}_{sc}", ci.value, ci.low, ci.high, len(part))
            free = _select(episodes, tier=tier, estimator=spec, set="swap_free")
            if free:
                hours = sum(r["duration_s"] for r in free) / 3600.0
                alarms = sum(r["alarms"] for r in free)
                add(tier, spec, "false_alarms", alarms, n=len(free))
                add(tier, spec, "false_alarm_episodes", sum(r["alarms"] > 0 for r in free), n=len(free))
                add(tier, spec, "false_alarms_per_hour", alarms / hours if hours else math.nan, n=len(free))
                add(tier, spec, "swap_free_s", hours * 3600.0, n=len(free))
            sw = _select(episodes, tier=tier, estimator=spec, set="swaps")
            if sw:
                found = _select(swaps, tier=tier, estimator=spec)
                add(tier, spec, "blind_swaps_in_motion", len(found), n=len(sw))
                add(tier, spec, "found_within_0.3s", sum(r["detect_delay_s"] <= DETECT_WITHIN for r in found))
                add(tier, spec, "back_within_5pct_0.6s", sum(r["back_s"] <= BACK_WITHIN for r in found))
                add(
                    tier,
                    spec,
                    "back_unrejected_within_5pct_0.6s",
                    sum(r["back_unrejected_s"] <= BACK_WITHIN for r in found),
                )
                delays = [r["detect_delay_s"] for r in found]
                add(tier, spec, "detect_delay_median_s", float(np.median(delays)) if delays else math.nan)
                add(tier, spec, "garbage_s", sum(r["garbage_s"] for r in sw), n=len(sw))
                add(tier, spec, "swaps_s", sum(r["duration_s"] for r in sw), n=len(sw))
            every = _select(episodes, tier=tier, estimator=spec)
            if tier == "hard" and every:
                # all the tier's episodes, and those in which the payload never changes (there the
                # faults and the model are all that can make an estimate wrong)
                still = [r for r in every if r["set"] == "swap_free" or r["scenario"] != "pick_and_place"]
                for prefix, part in (("fault", every), ("fault_swap_free", still)):
                    if not part:
                        continue
                    worst = max(r["confident_wrong_s"] for r in part)
                    add(tier, spec, f"{prefix}_longest_confident_wrong_s", worst, n=len(part))
                    over = sum(r["confident_wrong_s"] > GAUGE_LIMIT + 1e-9 for r in part)
                    add(tier, spec, f"{prefix}_episodes_over_limit", over, n=len(part))
                    share = sum(r["valid_s"] for r in part) / sum(r["duration_s"] for r in part)
                    add(tier, spec, f"{prefix}_valid_share", share, n=len(part))
    return out


def _figure(summary: Sequence[dict[str, Any]], tier: str, spec: str, figure: str) -> dict[str, Any] | None:
    rows = _select(summary, tier=tier, estimator=spec, figure=figure)
    return rows[0] if rows else None


def _ci(row: dict[str, Any] | None) -> str:
    if row is None:
        return "–"
    if math.isnan(row["value"]):
        return "– (nothing valid)"
    return f"{row['value']:.3f} [{row['low']:.3f}, {row['high']:.3f}]"


def _num(row: dict[str, Any] | None, fmt: str = "{:g}") -> str:
    if row is None:
        return "–"
    return "∞" if row["value"] == math.inf else fmt.format(row["value"])


def markdown(
    summary: Sequence[dict[str, Any]],
    gauges: Sequence[dict[str, Any]],
    tiers: Sequence[str],
    specs: Sequence[str],
    args: Config,
) -> str:
    """The report's tables."""
    head = "| estimator | " + " | ".join(f"`{t}`" for t in tiers) + " |\n|---|" + "---|" * len(tiers) + "\n"
    lo, hi = COVERAGE_BAND
    text = [
        f"## Coverage\n\nShare of valid samples with |m̂ − m| ≤ 2 std (want {lo:.2f}–{hi:.2f}), pooled over "
        f"{args.episodes} episodes per tier, [95 % bootstrap interval over the episodes]:\n\n"
        + head
        + "".join(
            f"| {s} | " + " | ".join(_ci(_figure(summary, t, s, "coverage")) for t in tiers) + " |\n" for s in specs
        ),
        f"## Valid share\n\nShare of samples flagged valid from {SETTLE} s on and outside {GRACE} s after each "
        f"grasp or release (want ≥ {VALID_SHARE_TARGET:.2f} on fault-free `rig` episodes), same episodes:\n\n"
        + head
        + "".join(
            f"| {s} | " + " | ".join(_ci(_figure(summary, t, s, "valid_share")) for t in tiers) + " |\n" for s in specs
        ),
    ]
    bound_rows = []
    for t in tiers:
        for sc in BOUND_SCENARIOS:
            first = next((r for s in specs if (r := _figure(summary, t, s, f"bound_time_{sc}")) is not None), None)
            if first is None:
                continue
            cells = []
            for s in specs:
                est = _figure(summary, t, s, f"time_to_valid_{sc}")
                ratio = _figure(summary, t, s, f"valid_over_bound_{sc}")
                cells.append(
                    "–" if est is None or ratio is None else f"{_num(est, '{:.3f}')} ({_num(ratio, '{:.1f}')}×)"
                )
            bound_rows.append(
                f"| `{t}` | {sc} | {first['n']} | {_num(first, '{:.3f}')} | " + " | ".join(cells) + " |\n"
            )
    if bound_rows:
        text.append(
            f"## Time to valid against the bound\n\nPer tier and experiment (its calibration episodes, all payloads): "
            f"the time (s, from 0) from which the estimator is valid with std/m̂ ≤ {100 * BOUND_REL:.0f} % to the end, "
            "against the time from which the Cramér–Rao bound on the recording (`estimators.bound.mass_std_bound`: "
            "the tier's noise model, the recorded tip motion) is at most that share of the payload; medians over the "
            "episodes, (the median of the episodes' ratios, the bound's time taken as one sample period where it "
            "allows it at once; ∞: never valid to the end):\n\n"
            "| tier | experiment | episodes | bound (s) | "
            + " | ".join(specs)
            + " |\n|---|---|---|---|"
            + "---|" * len(specs)
            + "\n"
            + "".join(bound_rows)
        )
    rows = []
    for t in tiers:
        for s in specs:
            fa, eps = _figure(summary, t, s, "false_alarms"), _figure(summary, t, s, "false_alarm_episodes")
            per_h, dur = _figure(summary, t, s, "false_alarms_per_hour"), _figure(summary, t, s, "swap_free_s")
            n = _figure(summary, t, s, "blind_swaps_in_motion")
            swaps = "–"
            if n is not None:
                found, back, back_unrejected = (
                    _figure(summary, t, s, "found_within_0.3s"),
                    _figure(summary, t, s, "back_within_5pct_0.6s"),
                    _figure(summary, t, s, "back_unrejected_within_5pct_0.6s"),
                )
                med = _figure(summary, t, s, "detect_delay_median_s")
                garbage, total = _figure(summary, t, s, "garbage_s"), _figure(summary, t, s, "swaps_s")
                swaps = (
                    f"{_num(found)}/{_num(n)} | {_num(med, '{:.3f}')} | {_num(back)}/{_num(n)} | "
                    f"{_num(back_unrejected)}/{_num(n)} | "
                    f"{_num(garbage, '{:.1f}')} of {_num(total, '{:.0f}')}"
                )
            else:
                swaps = "– | – | – | – | –"
            if fa is not None:
                alarms = f"{_num(fa)} ({_num(eps)} episodes) in {_num(dur, '{:.0f}')} s | {_num(per_h, '{:.0f}')}"
            else:
                alarms = "– | –"
            rows.append(f"| `{t}` | {s} | {alarms} | {swaps} |\n")
    text.append(
        f"## Detection\n\nAlarms on {args.detect_episodes} swap-free episodes per tier (exp1, exp2 at m1–m3 with "
        f"three seeds and two pick-and-place runs whose objects weigh nothing, per block of 20), and, where the "
        f"tier has blind swaps, over "
        f"{args.detect_episodes} pick-and-place episodes: blind swaps in motion found within {DETECT_WITHIN} s, "
        f"the median delay of the first alarm (s, ∞: none before the next grasp or release), back valid within "
        f"{100 * BACK_TOL:.0f} % within {BACK_WITHIN} s and staying there until the next grasp or release (and the "
        f"same with the rejected samples, dropouts and stuck readings, not counted against it), and the time valid "
        f"while more than {100 * GARBAGE_TOL:.0f} % off outside {GRACE} s after each change (s of the episodes' "
        "total); a leak that starts after a grasp does not end the grasp's window:\n\n"
        "| tier | estimator | false alarms | per hour | found ≤ 0.3 s | median delay | back ≤ 0.6 s | "
        "back ≤ 0.6 s, rejected aside | valid and > 10 % off |\n|---|---|---|---|---|---|---|---|---|\n" + "".join(rows)
    )
    names = list(dict.fromkeys(g["case"] for g in gauges))
    gauge_rows = []
    for name in names:
        case = GAUGE_CASES[name][0]
        cells = []
        for s in specs:
            row = _select(gauges, case=name, estimator=s)
            if not row:
                cells.append("–")
                continue
            r = row[0]
            mark = "" if r["passes"] else " ✗"
            cells.append(f"{r['longest_s']:.3f}{mark} ({100 * r['valid_share']:.0f} %)")
        gauge_rows.append(f"| {case.description} | {case.limit:g} | " + " | ".join(cells) + " |\n")
    text.append(
        "## Broken gauges\n\nPaper tier, seed 0, `estimators.run` on the recording with the torque channel "
        "replaced: the longest stretch (s) valid while more than 3 std and more than 5 % off the payload, "
        "✗ above the limit, (the share of time valid):\n\n"
        "| case | limit (s) | " + " | ".join(specs) + " |\n|---|---|" + "---|" * len(specs) + "\n" + "".join(gauge_rows)
    )
    if "hard" in tiers:
        fault_rows = []
        for s in specs:
            cells = []
            for prefix in ("fault", "fault_swap_free"):
                worst = _figure(summary, "hard", s, f"{prefix}_longest_confident_wrong_s")
                over = _figure(summary, "hard", s, f"{prefix}_episodes_over_limit")
                share = _figure(summary, "hard", s, f"{prefix}_valid_share")
                if worst is None or over is None or share is None:
                    cells.append("– | – | –")
                    continue
                cells.append(
                    f"{worst['value']:.3f}{'' if worst['value'] <= GAUGE_LIMIT + 1e-9 else ' ✗'} | "
                    f"{over['value']:g}/{over['n']} | {100 * share['value']:.0f} %"
                )
            fault_rows.append(f"| {s} | " + " | ".join(cells) + " |\n")
        text.append(
            "## The `hard` tier's faults\n\nEvery `hard` episode above (calibration and detection), with its dropouts, "
            f"stuck readings and bias jumps: the longest stretch valid while more than 3 std and more than 5 % off, "
            f"outside {GRACE} s after each grasp or release (limit {GAUGE_LIMIT} s; on pick-and-place a blind swap "
            "not yet detected counts too), the episodes over the limit and the share of time valid; then the same "
            "over the episodes whose payload never changes (exp1–exp3 and the swap-free set):\n\n"
            "| estimator | longest (s) | episodes over | valid | swap-free: longest (s) | episodes over | valid |\n"
            "|---|---|---|---|---|---|---|\n" + "".join(fault_rows)
        )
    return "\n\n".join(text)


def plot_coverage(summary: Sequence[dict[str, Any]], tiers: Sequence[str], specs: Sequence[str], out: Path) -> Path:
    """Coverage and valid share per tier and estimator, with their intervals and the targets."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    width = 0.8 / max(len(specs), 1)
    for ax, figure, title in zip(axes, ("coverage", "valid_share"), ("coverage (|m̂ − m| ≤ 2 std)", "valid share")):
        for j, spec in enumerate(specs):
            x, y, err = [], [], []
            for k, tier in enumerate(tiers):
                row = _figure(summary, tier, spec, figure)
                if row is None or math.isnan(row["value"]):
                    continue
                x.append(k + (j - (len(specs) - 1) / 2) * width)
                y.append(row["value"])
                err.append((row["value"] - row["low"], row["high"] - row["value"]))
            if x:
                ax.bar(x, y, width, yerr=np.array(err).T, capsize=2, label=spec)
        if figure == "coverage":
            band = ax.axhspan(*COVERAGE_BAND, color="0.85", zorder=0, label="target 0.90–0.98")
            ax.legend(handles=[band], fontsize=7, loc="lower right")
        else:
            ax.axhline(VALID_SHARE_TARGET, color="0.4", ls="--", lw=1, label="target ≥ 0.90 (rig)")
        ax.set_xticks(range(len(tiers)), tiers)
        ax.set_ylim(0.0, 1.05)
        ax.set_title(title, fontsize=10)
    axes[0].set_ylabel("share (95 % bootstrap interval over episodes)")
    axes[1].legend(fontsize=7, loc="lower right")
    return write_figure(fig, out / "estimators_coverage.png")


def plot_gauges(gauges: Sequence[dict[str, Any]], specs: Sequence[str], out: Path) -> Path:
    """The longest confident, wrong stretch per broken-gauge case and estimator, against its limit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(g["case"] for g in gauges))
    fig, ax = plt.subplots(figsize=(11, 4))
    width = 0.8 / max(len(specs), 1)
    for j, spec in enumerate(specs):
        xs, ys = [], []
        for k, name in enumerate(names):
            row = _select(gauges, case=name, estimator=spec)
            if row:
                xs.append(k + (j - (len(specs) - 1) / 2) * width)
                ys.append(max(row[0]["longest_s"], 1e-3))
        ax.bar(xs, ys, width, label=spec)
    for k, name in enumerate(names):
        limit = GAUGE_CASES[name][0].limit
        ax.hlines(limit, k - 0.45, k + 0.45, color="k", lw=1.5, label="limit" if k == 0 else "_nolegend_")
    ax.set_yscale("log")
    ax.set_xticks(range(len(names)), names, fontsize=8)
    ax.set_ylabel("longest valid, > 3 std and > 5 % off (s; 1 ms: none)")
    ax.set_title("broken gauges and wrong models (paper tier, seed 0)", fontsize=10)
    ax.legend(fontsize=7)
    return write_figure(fig, out / "estimators_gauges.png")


# ---------------------------------------------------------------------------- command
@dataclass(frozen=True)
class Config(ExecutorOptions):
    """``flexarm estimators``: which estimators, on which tiers, over how many episodes.

    Parameters
    ----------
    preset : str
        Comma list of the tiers to score on.
    estimators : str, optional
        Comma list of specs: algebraic, rls, ekf (the paper's massless estimators), NAME+model
        (given the tier's model), NAME+sensors (massless, given the tier's sensors), +fit (with the
        lack-of-fit test, e.g. ekf+model+fit); by default the three and NAME+model for each that
        takes model=.
    episodes : int
        Calibration episodes per tier, one seed each (at most 10000).
    detect_episodes : int
        Swap-free episodes per tier, and pick-and-place episodes on a tier with blind swaps.
    first_seed : int
        Seed of the first episode of every set.
    seeds_per_case : int
        Episodes recorded together in one case; smaller cases spread over more workers.
    out : Path
        Output folder.
    """

    preset: str = DEFAULT_TIERS
    estimators: str | None = None
    episodes: int = option(200, parse=seed_count, aliases=("--seeds",))
    detect_episodes: int = option(20, parse=seed_count)
    first_seed: int = option(0, parse=seed)
    seeds_per_case: int = option(CHUNK, parse=positive_int)
    out: Path = option(Path("runs/estimators"), parse=out_dir, recorded=False)


def run(config: Config) -> int:
    """Build the cases of ``config``, run them, write the scores' files and print the report."""
    presets = tiers(config.preset)
    specs = default_specs() if config.estimators is None else parse_specs(config.estimators)
    executor_from_args(config)  # a bad --scheduler is refused before anything runs
    started = time.perf_counter()
    cases = make_cases(
        presets, specs, config.episodes, config.detect_episodes, config.first_seed, config.seeds_per_case
    )

    def report(stage: Path, results: Sequence[Any]) -> str:
        return write_outputs(stage, config, presets, specs, cases, results, started)

    return run_command(config, config.out, run_case, cases, len(cases), report, desc="estimators", check=check_result)


def write_outputs(
    out: Path,
    args: Config,
    tiers: Sequence[str],
    specs: Sequence[str],
    cases: Sequence[Case],
    results: Sequence[Any],
    started: float,
) -> str:
    """The run's files into ``out`` (the staged folder); returns the report."""
    episodes = [row for c, r in zip(cases, results) if c.kind != "gauges" for row in r[0]]
    swaps = [row for c, r in zip(cases, results) if c.kind != "gauges" for row in r[1]]
    gauges = [row for c, r in zip(cases, results) if c.kind == "gauges" for row in r[0]]
    summary = summarise(episodes, swaps, tiers, specs)
    write_csv(out / "estimators_episodes.csv", episodes, list(dict.fromkeys(k for r in episodes for k in r)))
    write_csv(out / "estimators_swaps.csv", swaps, list(swaps[0]) if swaps else SWAP_COLUMNS)
    write_csv(out / "estimators_gauges.csv", gauges)
    write_csv(out / "estimators_summary.csv", summary)
    figures = [plot_coverage(summary, tiers, specs, out), plot_gauges(gauges, specs, out)]
    text = (
        "# Payload estimators per tier\n\nThe paper's massless estimators (`algebraic`, `rls`, `ekf`) and those given "
        'the tier\'s model (`NAME+model`), scored against the true payload `info["payload"]`.\n\n'
        + markdown(summary, gauges, tiers, specs, args)
    )
    text = write_report(
        out,
        "estimators",
        args,
        text,
        started,
        presets=list(tiers),
        estimators=list(specs),
        figures=[p.name for p in figures],
    )
    return text + f"\nwrote {args.out}/estimators.md, 4 CSV files, config.json and {len(figures)} figures"


SWAP_COLUMNS = [
    "tier",
    "estimator",
    "set",
    "episode",
    "scenario",
    "payload",
    "seed",
    "time_s",
    "mass_before",
    "mass_after",
    "detect_delay_s",
    "back_s",
    "back_unrejected_s",
]
