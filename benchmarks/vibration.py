"""``flexarm vibration``: controllers scored on vibration suppression and tip accuracy.

Every controller (a spec of :func:`controllers.make`) runs the same episodes — same seed, hence
the same payloads and the same sensor noise — through FlexArm-v1 (servo drive,
``control_mode="motor_position"``) on each tier of ``--preset`` (paper, rig, hard):

- ``pick_and_place``: two pick-and-place cycles between 75° and 15° (the hard tier: 80° and 55°)
  with a payload swap in the middle of every dwell (grasp: total mass uniform in [1.15, 2.93] kg,
  the hard tier 0.5–5 kg, drawn from the seed; the hard tier also swaps during moves, blind and
  leaking);
- ``exp1`` with each Table 1 payload (m1, m2, m3), or those of ``--payloads`` (names or kg): the
  paper's 90° → 45° move in 2 s, then 1 s at rest;
- ``exp2`` at the same payloads: the paper's two periods of 90° ↔ 45° (4 s each, no rest between
  the moves, so they are scored as one motion), then :data:`EXP2_REST` (1 s) at rest.

Per move, with ``[t0, t1]`` the move and ``[t1, te]`` the window after it (until the next
payload event, the next move or the end of the episode), from the true tip angle ``θt`` (an
oracle used for scoring only) and the reference ``θref`` (the tip's target):

=====================  ==========================================================  ========
metric                 definition                                                  unit
=====================  ==========================================================  ========
``residual_peak``      max ``|θt − θ̄t|`` over ``[t1, te]``, ``θ̄t`` the mean of       mrad
                       ``θt`` over the window's second half (the final value)
``residual_rms``       RMS of ``θt − θ̄t`` over ``[t1, te]``                         mrad
``settling_time``      time after ``t1`` from which ``|θt − θref| <= band`` up to    s
                       ``te``; NaN when the tip is outside the band at ``te``
``steady_error``       ``|mean(θt − θref)|`` over the window's second half         mrad
``itae``               ``∫ (t − t0) |θt − θref| dt`` over the move                  mrad·s²
``peak_torque``        max ``|Γ|`` (true coupling torque) over ``[t0, te]``         N·m
``effort``             RMS of the command offset ``δ = a · offset_limit`` over      mrad
                       ``[t0, te]``
=====================  ==========================================================  ========

A move whose window the episode did not reach (it ended at the strain limit: the beam was lost)
scores ``+inf`` on the residuals, the steady error and the ITAE (the worst: a median over seeds
counts it last), NaN on the settling time, and what was reached on the peak torque and the effort
(NaN when the move never started); its row has ``lost = 1`` and the payload its window was
scheduled to carry. ``vibration_summary.csv`` counts per cell the moves (``n``), the finite values
(``finite``) and the lost moves (``lost``); ``vibration.md`` marks lost moves in every column.

Scores that rank: per tier, scenario, controller and tracking metric (``steady_error``, ``itae``:
:data:`SCORED`; the oracle is built to bound them, not the residual vibration, which is reported
raw), the normalized score ``(open_loop − c) / (open_loop − oracle)`` (as
Atari's human-normalized score: 1 is as good as the oracle, 0 no better than open loop) on the
medians over seeds of each episode's mean over its moves, with a 95 % paired bootstrap interval
over the seeds (:func:`benchmarks.stats.normalized_score`). The oracle is, per cell, the better
(lower median) of the oracles that ran, ``oracle`` (two-loop), ``oracle_lqg`` and ``oracle_zvd``
(:data:`ORACLES`): none bounds the others everywhere, and the reference must be the best the suite
can do knowing the payload. Per tier, those scores aggregated over its cells and seeds (rliable): interquartile
mean, probability of improvement, performance profiles. And, for every pair of controllers,
whether they differ significantly on the per-seed values of :data:`COMPARED` (Wilcoxon signed-rank,
Holm-corrected per pair over the tier's scenarios and metrics; with 10 seeds the smallest two-sided p is 0.002,
so only cells where every seed agrees can pass: more seeds give more power).

Outputs in ``--out``: ``vibration.md`` (median [interquartile range] over seeds and moves, the
scores and the significant differences), ``vibration.csv`` (tidy: one row per tier, controller,
scenario, seed, move and metric), ``vibration_scores.csv``, ``vibration_significance.csv``,
``config.json`` and ``vibration_<tier>_<scenario>.png`` (tip error and deflection against time
per controller, seed 0).
"""

from __future__ import annotations

import math
import time
import zipfile
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

import controllers
from benchmarks.argtypes import UsageError, checked, comma_list, number, out_dir, positive_int, seed_count, tiers
from benchmarks.command import run_command
from benchmarks.dataclass_args import option
from benchmarks.parallel import ExecutorOptions, check_pair, check_rows, executor_from_args
from benchmarks.rollout import Episode, run_episodes
from benchmarks.stats import aggregate, normalized_score, pairwise, run_scores
from benchmarks.vibration_metrics import COMPARED, METRICS, SCORED, move_metrics
from benchmarks.vibration_report import aggregate_table, pair_table, plot_profiles, write_outputs
from flexarm_env import presets
from flexarm_env.env import FlexArmEnv
from flexarm_env.vector_env import FlexArmVectorEnv

SCENARIOS = ("pick_and_place", "exp1", "exp2")
#: The rest after exp2's last period (s), as exp1 has one: the window that scores the stop.
EXP2_REST = 1.0
EXP1_PAYLOADS = ("m1", "m2", "m3")
DEFAULT_BAND = 1.0  # mrad


#: Seeds run together in one case, by default (``--seeds-per-case``).
CHUNK = 10


@dataclass(frozen=True)
class Case:
    """Episodes of one scenario, initial payload and tier for some seeds, run by every controller."""

    label: str
    scenario: str
    payload: float | str | None
    seeds: tuple[int, ...]
    controllers: tuple[str, ...]
    band: float = DEFAULT_BAND * 1e-3
    scenario_kwargs: tuple[tuple[str, Any], ...] = ()
    keep_traces: bool = False
    preset: str = "paper"


#: One rollout's rows (:class:`benchmarks.rollout.Episode`).
Trace = Episode


# ---------------------------------------------------------------------------- rollouts
def rollouts(spec: str, case: Case, config: Any = None) -> list[tuple[Trace, Any]]:
    """Run controller ``spec`` on the episodes of ``case``, one per seed; the traces and scenarios.

    One controller per seed is built with ``controllers.make(spec, dt=env.dt,
    offset_limit=env.offset_limit, config=env.config)``: the classical ones are designed on the
    plant's own model (the tier's design; a ValueError where none exists at the env's control
    period); one that declares ``needs_info`` gets every ``info`` through ``observe_info`` (the
    oracle). The seeds run side by side in one vector env
    (:func:`benchmarks.rollout.run_episodes`), which equals single envs. ``config`` (an
    :class:`~flexarm_env.config.EnvConfig`, default the case's tier) is the plant.
    """
    base = presets.get(case.preset) if config is None else config
    envs = FlexArmVectorEnv(
        len(case.seeds),
        config=base.replace(scenario=case.scenario, payload=case.payload, scenario_kwargs=dict(case.scenario_kwargs)),
    )
    predictors = [
        controllers.make(spec, dt=envs.dt, offset_limit=envs.offset_limit, config=envs.config) for _ in case.seeds
    ]
    episodes = run_episodes(predictors, envs, list(case.seeds))
    return [(e, scenario) for e, scenario in zip(episodes, envs.scenarios)]


def rollout(spec: str, case: Case, config: Any = None) -> tuple[Trace, Any]:
    """:func:`rollouts` of the case's first seed: its trace and scenario."""
    first = Case(
        case.label,
        case.scenario,
        case.payload,
        case.seeds[:1],
        case.controllers,
        case.band,
        case.scenario_kwargs,
        case.keep_traces,
        case.preset,
    )
    return rollouts(spec, first, config)[0]


def episode_rows(spec: str, case: Case, seed: int, trace: Trace, scenario: Any) -> list[dict[str, Any]]:
    """The tidy rows of one episode: one per move and metric (``lost`` = 1 for a move the episode never finished)."""
    rows = []
    for j, m in enumerate(move_metrics(trace, scenario, case.band)):
        for metric, unit in METRICS.items():
            rows.append(
                {
                    "preset": case.preset,
                    "controller": spec,
                    "scenario": case.label,
                    "seed": seed,
                    "move": j,
                    "payload_kg": round(m["payload_kg"], 6),
                    "metric": metric,
                    "value": m[metric],
                    "unit": unit,
                    "lost": int(m["lost"]),
                    "failure": trace.meta["failure"] or "",
                }
            )
    return rows


#: What every row of an episode holds (:func:`episode_rows`), and the numbers among them.
ROW_KEYS = ("preset", "controller", "scenario", "seed", "move", "payload_kg", "metric", "value", "unit", "lost")
ROW_NUMBERS = ("seed", "move", "payload_kg", "value", "lost")


def check_result(result: Any) -> None:
    """Raise ValueError unless ``result`` has the shape :func:`run_case` returns (a journaled result)."""
    check_pair(result, lambda rows: check_rows(rows, ROW_KEYS, ROW_NUMBERS), dict)


def run_case(case: Case) -> tuple[list[dict[str, Any]], dict[str, Trace] | None]:
    """Every controller on the case's episodes: tidy rows, and the first seed's traces when ``keep_traces``."""
    rows: list[dict[str, Any]] = []
    traces: dict[str, Trace] = {}
    for spec in case.controllers:
        for k, (trace, scenario) in enumerate(rollouts(spec, case)):
            rows += episode_rows(spec, case, case.seeds[k], trace, scenario)
            if case.keep_traces and k == 0:
                traces[spec] = trace
    return rows, (traces if case.keep_traces else None)


# ---------------------------------------------------------------------------- summary
def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Median, quartiles and counts per controller, scenario and metric, over seeds and moves."""
    groups: dict[tuple[str, str, str, str], list[tuple[float, int]]] = {}
    for r in rows:
        groups.setdefault((r.get("preset", "paper"), r["scenario"], r["controller"], r["metric"]), []).append(
            (r["value"], int(r.get("lost", 0)))
        )
    out = []
    for (preset, scen, ctrl, metric), sel in groups.items():
        values = np.array([v for v, _ in sel], dtype=float)
        ok = values[~np.isnan(values)]  # +inf (a move not reached) counts, as the worst
        method: Literal["linear", "lower"] = "linear" if np.all(np.isfinite(ok)) else "lower"  # no interpolation to inf
        q1, med, q3 = np.percentile(ok, [25, 50, 75], method=method) if ok.size else (math.nan,) * 3
        out.append(
            {
                "preset": preset,
                "scenario": scen,
                "controller": ctrl,
                "metric": metric,
                "unit": METRICS[metric],
                "n": int(values.size),
                "finite": int(np.isfinite(values).sum()),
                "lost": sum(lost for _, lost in sel),
                "median": float(med),
                "q1": float(q1),
                "q3": float(q3),
            }
        )
    return out


def per_seed(
    rows: Sequence[Mapping[str, Any]], metrics: Collection[str] = SCORED
) -> dict[tuple[str, str, str, str], dict[int, float]]:
    """Each episode's mean over its moves: ``(preset, scenario, controller, metric) -> {seed: value}``.

    Parameters
    ----------
    rows : sequence of mapping
        Tidy rows as :func:`episode_rows` makes them, or as read back from ``vibration.csv``
        (strings); a row without ``preset`` is the ``paper`` tier's.
    metrics : collection of str
        The metrics kept (default :data:`SCORED`).
    """
    sums: dict[tuple[str, str, str, str, int], list[float]] = {}
    for r in rows:
        if r["metric"] in metrics:
            key = (r.get("preset", "paper"), r["scenario"], r["controller"], r["metric"], int(r["seed"]))
            sums.setdefault(key, []).append(float(r["value"]))
    out: dict[tuple[str, str, str, str], dict[int, float]] = {}
    for (preset, scenario, controller, metric, seed), values in sums.items():
        out.setdefault((preset, scenario, controller, metric), {})[seed] = float(np.mean(values))
    return out


#: The controllers that know the true payload; per task the better of those in the run (the lower
#: median over seeds) is the scores' upper reference, so that no oracle scores above 1.
ORACLES = ("oracle", "oracle_lqg", "oracle_zvd")


def best_oracle(per: Mapping[str, Mapping[int, float]]) -> str | None:
    """Of the oracles in ``per`` (controller -> {seed: value} of one task), the one of lowest median (None: none).

    The one rule for the better oracle of a cell: the lower median over seeds of each episode's
    mean over its moves (:func:`per_seed`), as the scores here and ``train_rl.vibration_scores`` use it.
    """
    present = [o for o in ORACLES if per.get(o)]
    if not present:
        return None
    return min(present, key=lambda o: float(np.median(np.array(list(per[o].values()), dtype=float))))


def scores(rows: list[dict[str, Any]], names: Sequence[str]) -> list[dict[str, Any]]:
    """The normalized score of every controller but open loop, per tier, scenario and metric, with its interval.

    The reference is, per task, the better oracle (:func:`best_oracle`); its own score is 1.
    """
    if "open_loop" not in names or not any(o in names for o in ORACLES):
        return []
    values = per_seed(rows)
    out = []
    for preset, scen, ctrl, metric in values:
        if ctrl == "open_loop":
            continue
        per = {c: values.get((preset, scen, c, metric), {}) for c in names}
        ref = best_oracle(per)
        if ref is None:
            continue
        ol, orc, c = per["open_loop"], per[ref], per[ctrl]
        seeds = sorted(set(ol) & set(orc) & set(c))
        ci = normalized_score([ol[s] for s in seeds], [c[s] for s in seeds], [orc[s] for s in seeds])
        out.append(
            {
                "preset": preset,
                "scenario": scen,
                "controller": ctrl,
                "metric": metric,
                "reference": ref,
                "seeds": len(seeds),
                "score": ci.value,
                "ci_low": ci.low,
                "ci_high": ci.high,
            }
        )
    return out


def tier_scores(rows: list[dict[str, Any]], names: Sequence[str], preset: str) -> tuple[dict[str, Any], list[str]]:
    """Per controller but open loop, its normalized score on every seed (rows) and task (columns).

    A task is one scenario and one scored metric of the tier; each run's score is
    :func:`benchmarks.stats.run_scores` (normalized by that task's open-loop median and the better
    oracle's, :func:`best_oracle`; −inf for a lost beam), on the seeds every controller ran. Tasks
    where that oracle's median is no better than open loop's have no score and are left out.
    Returns the arrays and the task labels.

    Raises
    ------
    ValueError
        When a task has another number of seeds (that every controller ran) than the tier's first
        task: the rows of the arrays are the tier's seeds. The message names both tasks and counts.
    """
    values = {k[1:]: v for k, v in per_seed(rows).items() if k[0] == preset}
    methods = [n for n in names if n != "open_loop"]
    if len(methods) < 2 or "open_loop" not in names or not any(o in names for o in ORACLES):
        return {}, []
    columns: dict[str, list[np.ndarray]] = {m: [] for m in methods}
    tasks = []
    first: tuple[str, int] | None = None  # the first task with an oracle, and its number of seeds
    for scen in dict.fromkeys(k[0] for k in values):
        for metric in SCORED:
            per = {c: values.get((scen, c, metric), {}) for c in ("open_loop", *methods)}
            seeds = sorted(set.intersection(*(set(v) for v in per.values())))
            ref = best_oracle(per)
            if ref is None:
                continue
            first = first or (f"{scen}/{metric}", len(seeds))
            if len(seeds) != first[1]:
                raise ValueError(
                    f"tier {preset!r}: task {scen}/{metric} has {len(seeds)} seeds, task {first[0]} {first[1]}"
                )
            if len(seeds) < 2:
                continue
            ol, orc = ([per[x][s] for s in seeds] for x in ("open_loop", ref))
            runs = {m: run_scores(ol, [per[m][s] for s in seeds], orc) for m in methods}
            if any(np.isnan(r).any() for r in runs.values()):
                continue
            for m in methods:
                columns[m].append(runs[m])
            tasks.append(f"{scen}/{metric}")
    if not tasks:
        return {}, []
    return {m: np.column_stack(columns[m]) for m in methods}, tasks


def aggregate_report(
    rows: list[dict[str, Any]], names: Sequence[str], preset: str, out: Path
) -> tuple[list[dict[str, Any]], str, Path | None]:
    """The tier's scores aggregated as RL researchers read them (:func:`benchmarks.stats.aggregate`).

    Over the tier's tasks (scenario × scored metric) and seeds: the interquartile mean with its 95 %
    stratified-bootstrap interval, the probability that each controller scores above each other,
    and the performance profiles, drawn to ``out/vibration_<tier>_profiles.png``. Returns the tidy
    rows, a markdown section and the figure's path (no section without open_loop, oracle and a
    third controller).
    """
    data, tasks = tier_scores(rows, names, preset)
    if not data:
        return [], "", None
    agg = aggregate(data)
    runs, _ = next(iter(data.values())).shape
    tidy, text = aggregate_table(agg, list(data), preset, len(tasks), runs)
    figure = plot_profiles(agg, preset, len(tasks), runs, out)
    return tidy, text + f"\n\nPerformance profiles: `{figure.name}`. Tasks: {', '.join(tasks)}.", figure


def significance(rows: list[dict[str, Any]], names: Sequence[str], preset: str) -> tuple[list[dict[str, Any]], str]:
    """Pairwise differences between controllers on each episode's mean metric, paired over the seeds.

    Wilcoxon signed-rank, Holm-corrected per pair over its scenarios and metrics. Returns
    the tidy rows and a table: per pair, on how many (scenario, metric) cells each is significantly
    better (lower), and on how many they cannot be told apart.
    """
    # per_seed's keys are (preset, scenario, controller, metric); pairwise takes (controller, *cell)
    values = {(c, scen, m): v for (tier, scen, c, m), v in per_seed(rows, COMPARED).items() if tier == preset}
    cells = [(scen, metric) for scen in dict.fromkeys(k[1] for k in values) for metric in COMPARED]
    # Each pair is its own question: Holm over its (scenario, metric) cells. Over every pair of the
    # tier at once (21 pairs × 16 cells) nothing could pass with 10 seeds, whose smallest exact
    # two-sided Wilcoxon p is 2/2¹⁰ ≈ 0.002 against 0.05/336.
    tests = [{"preset": preset, **t.row(("scenario", "metric"))} for t in pairwise(values, names, cells, family="pair")]
    return tests, pair_table(tests, names)


@dataclass(frozen=True)
class Tables:
    """What the report of a run shows, computed from its results (:func:`tabulate`).

    Parameters
    ----------
    rows : list of dict
        The tidy rows of every episode (``vibration.csv``), in case order.
    summary : list of dict
        Per tier, scenario, controller and metric: median, quartiles and counts (:func:`summarise`).
    score_rows : list of dict
        The normalized scores (:func:`scores`).
    traces : list of tuple
        ``(label, tier, traces by controller)`` of every case that kept seed 0's traces.
    tests : dict of str to list of dict
        Per tier, the pairwise tests of the controllers (:func:`significance`).
    aggregates : dict of str to tuple
        Per tier, :func:`aggregate_report`'s tidy rows, section and profile figure.
    """

    rows: list[dict[str, Any]]
    summary: list[dict[str, Any]]
    score_rows: list[dict[str, Any]]
    traces: list[tuple[str, str, dict[str, Trace]]]
    tests: dict[str, list[dict[str, Any]]]
    aggregates: dict[str, tuple[list[dict[str, Any]], str, Path | None]]


def tabulate(
    config: Config,
    names: Sequence[str],
    scenarios: Sequence[str],
    results: Sequence[Any],
    tiers: Sequence[str],
    out: Path,
) -> Tables:
    """The rows, cells, scores, tests and aggregates of a run from its results in case order.

    The aggregates' profile figures are drawn into ``out`` (the staged folder).
    """
    payloads = _payloads(config.payloads)
    band = config.band * 1e-3
    cases = build_cases(names, scenarios, config.seeds, config.cycles, band, tiers, config.seeds_per_case, payloads)
    rows = [row for r, _ in results for row in r]
    traces = [(c.label, c.preset, tr) for c, (_, tr) in zip(cases, results) if tr is not None]
    tests, aggregates = {}, {}
    for tier in tiers:
        tier_rows = [r for r in rows if r["preset"] == tier]
        tests[tier] = significance(tier_rows, names, tier)[0]
        aggregates[tier] = aggregate_report(tier_rows, names, tier, out)
    return Tables(rows, summarise(rows), scores(rows, names), traces, tests, aggregates)


# ---------------------------------------------------------------------------- command
def _band(text: str) -> float:
    """``--band``: a tip band > 0 (mrad)."""
    return number(text, lambda v: math.isfinite(v) and v > 0, "--band takes a tip band > 0 in mrad")


def _mass(text: str) -> float:
    """A payload given as a mass: a finite number > 0 (kg)."""
    return number(text, lambda v: math.isfinite(v) and v > 0, "expected Table 1's m1, m2, m3 or a mass > 0 in kg")


def _payloads(text: str) -> tuple[str | float, ...]:
    """The payloads of a ``--payloads`` comma list: Table 1's names and masses (kg); UsageError naming a bad one."""
    return comma_list(text, "payloads", EXP1_PAYLOADS, item=_mass)


@dataclass(frozen=True)
class Config(ExecutorOptions):
    """``flexarm vibration``: which controllers run which episodes, on which tiers, for how many seeds.

    Parameters
    ----------
    preset : str
        Comma list of the tiers to run on: paper, rig, hard.
    controllers : str, optional
        Comma list of controller specs of controllers.make; by default every one of
        controllers.available().
    scenarios : str
        Comma list, a subset of pick_and_place,exp1,exp2.
    seeds : int
        Seeds per scenario (at most 10000).
    cycles : int
        Pick-and-place cycles per episode.
    seeds_per_case : int
        Seeds run together in one vector env; smaller cases spread over more workers.
    band : float
        Settling band on the tip error (mrad).
    payloads : str
        Comma list of the exp1 and exp2 payloads: Table 1's names (m1, m2, m3) or masses (kg).
    out : Path
        Output folder.
    """

    preset: str = "paper"
    controllers: str | None = None
    scenarios: str = ",".join(SCENARIOS)
    seeds: int = option(10, parse=seed_count)
    cycles: int = option(2, parse=positive_int)
    seeds_per_case: int = option(CHUNK, parse=positive_int)
    band: float = option(DEFAULT_BAND, parse=_band)
    payloads: str = option(",".join(EXP1_PAYLOADS), parse=checked(_payloads))
    out: Path = option(Path("runs/vibration"), parse=out_dir, recorded=False)


def build_cases(
    names: Sequence[str],
    scenarios: Sequence[str],
    seeds: int,
    cycles: int,
    band: float,
    presets: Sequence[str] = ("paper",),
    size: int = CHUNK,
    payloads: Sequence[str | float] = EXP1_PAYLOADS,
) -> Iterator[Case]:
    """The benchmark's episodes, streamed: per tier, pick_and_place, and exp1 and exp2 per payload (Table 1's
    by default, names or kg), in chunks of seeds."""
    for preset in presets:
        for scen in scenarios:
            for first in range(0, seeds, size):
                chunk = tuple(range(first, min(seeds, first + size)))
                keep = first == 0
                if scen == "pick_and_place":
                    kwargs = (("cycles", cycles),)
                    yield Case("pick_and_place", scen, None, chunk, tuple(names), band, kwargs, keep, preset)
                else:
                    extra = (("rest", EXP2_REST),) if scen == "exp2" else ()
                    for pay in payloads:
                        label = f"{scen} {pay}" if isinstance(pay, str) else f"{scen} {pay:g} kg"
                        yield Case(label, scen, pay, chunk, tuple(names), band, extra, keep, preset)


def count_cases(
    scenarios: Sequence[str],
    seeds: int,
    presets: Sequence[str] = ("paper",),
    size: int = CHUNK,
    payloads: Sequence[str | float] = EXP1_PAYLOADS,
) -> int:
    """How many cases :func:`build_cases` yields."""
    per_chunk = sum(1 if scen == "pick_and_place" else len(payloads) for scen in scenarios)
    return len(presets) * math.ceil(seeds / size) * per_chunk


def check_controllers(names: Sequence[str]) -> None:
    """Build every controller once here, so that a bad spec (an ``rl:`` path that does not exist)
    is a :class:`UsageError` before any output folder is made or any case is sent to a worker."""
    if not names:
        raise UsageError("--controllers is empty")
    env = FlexArmEnv()
    for spec in names:
        try:
            controllers.make(spec, dt=env.dt, config=env.config)  # as rollouts() builds them
        except (ValueError, OSError, KeyError, zipfile.BadZipFile) as err:
            raise UsageError(f"--controllers {spec!r}: {err}") from None


def run(config: Config) -> int:
    """Build the episodes of ``config``, run them, write the benchmark's files and print the report."""
    text = ",".join(controllers.available()) if config.controllers is None else config.controllers
    names = comma_list(text, "controllers")  # free-form specs (rl:PATH): check_controllers builds each
    scenarios = comma_list(config.scenarios, "scenarios", SCENARIOS)
    presets = tiers(config.preset)
    check_controllers(names)
    executor_from_args(config)  # a bad --scheduler is refused before anything runs
    started = time.perf_counter()
    payloads = _payloads(config.payloads)
    size = config.seeds_per_case
    total = count_cases(scenarios, config.seeds, presets, size, payloads)
    band = config.band * 1e-3
    cases = build_cases(names, scenarios, config.seeds, config.cycles, band, presets, size, payloads)

    def report(stage: Path, results: Sequence[Any]) -> str:
        tables = tabulate(config, names, scenarios, results, presets, stage)
        return write_outputs(stage, config, names, scenarios, tables, started, presets)

    return run_command(
        config, config.out, run_case, cases, total, report, desc="vibration", unit="episode", check=check_result
    )
