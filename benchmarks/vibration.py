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

import argparse
import math
import time
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from benchmarks.argtypes import UsageError, number, out_dir, positive_int, seed_count, tiers
from benchmarks.command import run_command, write_report
from benchmarks.dataclass_args import option
from benchmarks.parallel import ExecutorOptions, executor_from_args
from benchmarks.rollout import Episode, run_episodes
from benchmarks.runinfo import write_figure
from benchmarks.stats import Interval, aggregate, normalized_score, pairwise, run_scores

METRICS: dict[str, str] = {
    "residual_peak": "mrad",
    "residual_rms": "mrad",
    "settling_time": "s",
    "steady_error": "mrad",
    "itae": "mrad·s²",
    "peak_torque": "N·m",
    "effort": "mrad",
}
SCENARIOS = ("pick_and_place", "exp1", "exp2")
#: The rest after exp2's last period (s), as exp1 has one: the window that scores the stop.
EXP2_REST = 1.0
#: The metrics the normalized score is given for (lower is better, always finite).
#: The metrics normalized against the oracle: the tracking ones, which the oracle is designed for and
#: must bound. The residual vibration is reported beside them (and compared between controllers), not
#: normalized: no oracle here minimizes it (fixed's residual peak beats every oracle's on some cells).
SCORED = ("steady_error", "itae")
#: The metrics on which every pair of controllers is tested (:func:`significance`).
COMPARED = ("residual_rms", "residual_peak", "steady_error", "itae")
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
    import controllers
    from flexarm_env import presets
    from flexarm_env.vector_env import FlexArmVectorEnv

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


def move_windows(scenario: Any) -> list[tuple[float, float, float]]:
    """``(t0, t1, te)`` per motion of the scenario's reference: its start, end, end of the window after it (s).

    Moves that follow each other with no rest between them and no payload event (exp2's periods)
    are one motion.
    """
    events = sorted(e.time for e in scenario.events)
    motions: list[list[float]] = []
    for move in scenario.reference.moves:
        t0, t1 = move.t0, move.t0 + move.duration
        if motions and t0 <= motions[-1][1] + 1e-9 and not any(motions[-1][1] - 1e-9 <= e <= t0 + 1e-9 for e in events):
            motions[-1][1] = t1
        else:
            motions.append([t0, t1])
    out = []
    for k, (t0, t1) in enumerate(motions):
        ends = [scenario.duration] + [e for e in events if e > t1 + 1e-9]
        if k + 1 < len(motions):
            ends.append(motions[k + 1][0])
        out.append((t0, t1, min(ends)))
    return out


def move_metrics(trace: Trace, scenario: Any, band: float) -> list[dict[str, float]]:
    """The metrics of the module doc for every move, in display units; ``band`` in rad."""
    t, err = trace.t, trace.theta_t - trace.theta_ref
    out = []
    for t0, t1, te in move_windows(scenario):
        if t[-1] < te - 1e-6:  # the episode ended (strain limit) before this move's window did: the worst
            whole = t >= t0 - 1e-9
            reached = bool(whole.any())
            out.append(
                {
                    "t0": t0,
                    "t1": t1,
                    "te": te,
                    "lost": 1.0,
                    # the payload the window would have carried, as the scenario schedules it
                    "payload_kg": float(scenario.payload_at(0.5 * (t1 + te))),
                    **{m: math.inf for m in ("residual_peak", "residual_rms", "steady_error", "itae")},
                    "settling_time": math.nan,
                    "peak_torque": float(np.max(np.abs(trace.torque[whole]))) if reached else math.nan,
                    "effort": 1e3 * float(np.sqrt(np.mean(trace.offset[whole] ** 2))) if reached else math.nan,
                }
            )
            continue
        move = (t >= t0 - 1e-9) & (t <= t1 + 1e-9)
        after = (t >= t1 - 1e-9) & (t <= te + 1e-9)
        tail = after & (t >= 0.5 * (t1 + te))
        whole = (t >= t0 - 1e-9) & (t <= te + 1e-9)
        final = float(np.mean(trace.theta_t[tail]))
        dev = trace.theta_t[after] - final
        outside = np.nonzero(np.abs(err[after]) > band)[0]
        t_after = t[after]
        if outside.size == 0:
            settling = 0.0
        elif outside[-1] == t_after.size - 1:
            settling = math.nan
        else:
            settling = float(t_after[outside[-1] + 1] - t1)
        out.append(
            {
                "t0": t0,
                "t1": t1,
                "te": te,
                "lost": 0.0,
                "payload_kg": float(np.median(trace.payload[after])),
                "residual_peak": 1e3 * float(np.max(np.abs(dev))),
                "residual_rms": 1e3 * float(np.sqrt(np.mean(dev**2))),
                "settling_time": settling,
                "steady_error": 1e3 * abs(float(np.mean(err[tail]))),
                "itae": 1e3 * _trapezoid((t[move] - t0) * np.abs(err[move]), t[move]),
                "peak_torque": float(np.max(np.abs(trace.torque[whole]))),
                "effort": 1e3 * float(np.sqrt(np.mean(trace.offset[whole] ** 2))),
            }
        )
    return out


def _trapezoid(y: np.ndarray, x: np.ndarray) -> float:
    """Trapezoidal integral of samples ``y`` over ``x``."""
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(x))) if y.size > 1 else 0.0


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
    from benchmarks.parallel import check_pair, check_rows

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


def _cell(entry: dict[str, Any]) -> str:
    """``median [q1–q3]``; ``(settled/moves)`` for a settling time not every move reached; moves
    whose window the episode never reached (a lost beam) as ``lost/moves lost``, in every metric."""
    n, lost = entry["n"], entry.get("lost", 0)
    lost_note = f"{lost}/{n} lost" if lost else ""
    if lost == n:
        return f"lost ({n}/{n})"
    if math.isnan(entry["median"]):  # every move that was reached has no value: a settling time never settled
        return f"never (0/{n}" + (f"; {lost_note})" if lost else ")")
    digits = 1 if entry["metric"] == "peak_torque" else 3
    text = f"{entry['median']:.{digits}f} [{entry['q1']:.{digits}f}–{entry['q3']:.{digits}f}]"
    notes = [f"{entry['finite']}/{n}"] if entry["metric"] == "settling_time" and entry["finite"] < n else []
    notes += [lost_note] if lost else []
    return text + (f" ({'; '.join(notes)})" if notes else "")


def markdown_table(summary: list[dict[str, Any]], preset: str = "paper") -> str:
    """One tier's rows scenario × controller, columns the metrics: median [IQR]."""
    header = ["scenario", "controller"] + [f"{m} ({u})" for m, u in METRICS.items()]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    summary = [e for e in summary if e.get("preset", "paper") == preset]
    index = {(e["scenario"], e["controller"], e["metric"]): e for e in summary}
    pairs = list(dict.fromkeys((e["scenario"], e["controller"]) for e in summary))
    for scen, ctrl in pairs:
        cells = [_cell(index[(scen, ctrl, m)]) for m in METRICS]
        lines.append(f"| {scen} | {ctrl} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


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


def score_table(score_rows: list[dict[str, Any]], preset: str) -> str:
    """Rows scenario × controller, columns the scored metrics: score [95 % interval]."""
    index = {(r["scenario"], r["controller"], r["metric"]): r for r in score_rows if r["preset"] == preset}
    pairs = list(dict.fromkeys((scen, ctrl) for scen, ctrl, _ in index))
    lines = ["| scenario | controller | " + " | ".join(SCORED) + " |", "|---|---|" + "---|" * len(SCORED)]
    for scen, ctrl in pairs:
        cells = []
        for m in SCORED:
            r = index.get((scen, ctrl, m))
            cells.append("–" if r is None else Interval(r["score"], r["ci_low"], r["ci_high"]).text(2))
        lines.append(f"| {scen} | {ctrl} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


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
    from benchmarks.runinfo import write_figure

    data, tasks = tier_scores(rows, names, preset)
    if not data:
        return [], "", None
    agg = aggregate(data)
    runs, _ = next(iter(data.values())).shape
    tidy: list[dict[str, Any]] = []
    lines = [
        f"Aggregate over {len(tasks)} tasks (scenario × metric) and {runs} seeds (rliable; 95 % stratified "
        "bootstrap): interquartile mean of the normalized scores, and the probability that the row's controller "
        "scores above the column's on a task:",
        "",
        "| controller | IQM | " + " | ".join(f"P(> {m})" for m in data) + " |",
        "|---|---|" + "---|" * len(data),
    ]
    for m in data:
        iqm = agg.iqm[m]
        tidy.append({"preset": preset, "controller": m, "statistic": "iqm", "versus": "", **_interval(iqm)})
        cells = []
        for other in data:
            if other == m:
                cells.append("–")
                continue
            p = agg.improvement[m, other]
            tidy.append(
                {"preset": preset, "controller": m, "statistic": "p_improvement", "versus": other, **_interval(p)}
            )
            cells.append(p.text(2))
        lines.append(f"| {m} | {iqm.text(2)} | " + " | ".join(cells) + " |")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4))
    for m, (share, low, high) in agg.profile.items():
        line = ax.plot(agg.thresholds, share, label=m)[0]
        ax.fill_between(agg.thresholds, low, high, color=line.get_color(), alpha=0.2, lw=0)
    ax.set_xlabel("normalized score τ (1: the oracle, 0: open loop)")
    ax.set_ylabel("share of runs scoring > τ")
    ax.set_title(f"tier {preset}: performance profiles over {len(tasks)} tasks × {runs} seeds")
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=8)
    figure = write_figure(fig, out / f"vibration_{preset}_profiles.png")
    lines += ["", f"Performance profiles: `{figure.name}`. Tasks: {', '.join(tasks)}."]
    return tidy, "\n".join(lines), figure


def failure_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The episodes that ended early, as a Markdown table: per controller, scenario and failure, the
    seeds ("" when none ended early)."""
    ended: dict[tuple[str, str, str], set[int]] = {}
    seeds: dict[tuple[str, str], set[int]] = {}
    for r in rows:
        seeds.setdefault((r["controller"], r["scenario"]), set()).add(int(r["seed"]))
        if r["failure"]:
            ended.setdefault((r["controller"], r["scenario"], r["failure"]), set()).add(int(r["seed"]))
    if not ended:
        return ""
    lines = ["| controller | scenario | failure | episodes | seeds |", "|---|---|---|---|---|"]
    for (controller, scenario, failure), which in ended.items():
        total = len(seeds[(controller, scenario)])
        listed = ", ".join(str(s) for s in sorted(which))
        lines.append(f"| {controller} | {scenario} | {failure} | {len(which)}/{total} | {listed} |")
    return "\n".join(lines)


def _interval(x: Any) -> dict[str, float]:
    return {"value": x.value, "ci_low": x.low, "ci_high": x.high}


def significance(rows: list[dict[str, Any]], names: Sequence[str], preset: str) -> tuple[list[dict[str, Any]], str]:
    """Pairwise differences between controllers on each episode's mean metric, paired over the seeds.

    Wilcoxon signed-rank, Holm-corrected per pair over its scenarios and metrics. Returns
    the tidy rows and a table: per pair, on how many (scenario, metric) cells each is significantly
    better (lower), and on how many they cannot be told apart.
    """
    # per_seed's keys are (preset, scenario, controller, metric); pairwise takes (controller, *cell)
    values = {(c, scen, m): v for (tier, scen, c, m), v in per_seed(rows, COMPARED).items() if tier == preset}
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1 :]]
    cells = [(scen, metric) for scen in dict.fromkeys(k[1] for k in values) for metric in COMPARED]
    # Each pair is its own question: Holm over its (scenario, metric) cells. Over every pair of the
    # tier at once (21 pairs × 16 cells) nothing could pass with 10 seeds, whose smallest exact
    # two-sided Wilcoxon p is 2/2¹⁰ ≈ 0.002 against 0.05/336.
    tests = [
        {
            "preset": preset,
            "a": t.a,
            "b": t.b,
            "scenario": t.cell[0],
            "metric": t.cell[1],
            "median_difference": t.comparison.difference.value,
            "ci_low": t.comparison.difference.low,
            "ci_high": t.comparison.difference.high,
            "p_value": t.comparison.p_value,
            "p_holm": t.p_holm,
            "significant": t.significant,
        }
        for t in pairwise(values, names, cells, family="pair")
    ]
    lines = ["| a | b | a better | b better | not told apart |", "|---|---|---|---|---|"]
    for a, b in pairs:
        sel = [t for t in tests if (t["a"], t["b"]) == (a, b)]
        if not sel:
            continue
        better = sum(t["significant"] and t["median_difference"] < 0 for t in sel)
        worse = sum(t["significant"] and t["median_difference"] > 0 for t in sel)
        lines.append(f"| {a} | {b} | {better} | {worse} | {len(sel) - better - worse} |")
    return tests, "\n".join(lines)


# ---------------------------------------------------------------------------- figures
def plot_traces(label: str, traces: dict[str, Trace], out: Path, preset: str = "paper") -> Path:
    """Tip error ``θt − θref``, deflection ``θm − θt`` and scheduled payload against time, per controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(traces)
    fig, axes = plt.subplots(len(names), 3, figsize=(15, 2.2 * len(names)), sharex=True, squeeze=False)
    for row, name in enumerate(names):
        tr = traces[name]
        ax_e, ax_d, ax_m = axes[row]
        ax_e.plot(tr.t, 1e3 * (tr.theta_t - tr.theta_ref), lw=0.8)
        ax_e.set_ylabel(f"{name}\ntip error (mrad)", fontsize=8)
        ax_d.plot(tr.t, 1e3 * (tr.theta_m - tr.theta_t), lw=0.8, color="C1")
        ax_d.set_ylabel("deflection θm − θt (mrad)", fontsize=8)
        ax_m.plot(tr.t, tr.payload, lw=1.0, color="k", label="true")
        if np.any(np.isfinite(tr.scheduled)):
            ax_m.plot(tr.t, tr.scheduled, lw=0.8, color="C2", label="scheduled")
        ax_m.set_ylabel("payload (kg)", fontsize=8)
        ax_m.legend(fontsize=7, loc="upper right")
        for ax in axes[row]:
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(f"vibration benchmark, tier {preset}, {label}, seed 0")
    return write_figure(fig, out / f"vibration_{preset}_{label.replace(' ', '_')}.png", dpi=90)


# ---------------------------------------------------------------------------- command
def _band(text: str) -> float:
    """``--band``: a tip band > 0 (mrad)."""
    return number(text, lambda v: math.isfinite(v) and v > 0, "--band takes a tip band > 0 in mrad")


def _payloads(text: str) -> tuple[str | float, ...]:
    out: list[str | float] = []
    for item in (s.strip() for s in text.split(",")):
        if item in EXP1_PAYLOADS:
            out.append(item)
            continue
        try:
            value = float(item)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(
                f"--payloads takes Table 1's names (m1, m2, m3) or masses > 0 in kg, got {item!r} in {text!r}"
            )
        out.append(value)
    if len(set(out)) < len(out):
        raise argparse.ArgumentTypeError(f"--payloads names a payload twice: {text!r}")
    return tuple(out)


def _payload_list(text: str) -> str:
    """``--payloads``: a comma list that :func:`_payloads` takes, returned as given."""
    _payloads(text)
    return text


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
    payloads: str = option(",".join(EXP1_PAYLOADS), parse=_payload_list)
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
    import zipfile

    import controllers
    from flexarm_env.env import FlexArmEnv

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
    import controllers

    text = ",".join(controllers.available()) if config.controllers is None else config.controllers
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    scenarios = tuple(s.strip() for s in config.scenarios.split(",") if s.strip())
    bad = [s for s in scenarios if s not in SCENARIOS]
    if bad or not scenarios:
        raise UsageError(f"--scenarios: unknown {bad or config.scenarios!r}; choose from {', '.join(SCENARIOS)}")
    presets = tiers(config.preset)
    if len(set(names)) < len(names):
        raise UsageError(f"--controllers names a controller twice: {','.join(names)!r}")
    check_controllers(names)
    executor_from_args(config)  # a bad --scheduler is refused before anything runs
    started = time.perf_counter()
    payloads = _payload_tuple(config.payloads)
    size = config.seeds_per_case
    total = count_cases(scenarios, config.seeds, presets, size, payloads)
    band = config.band * 1e-3
    cases = build_cases(names, scenarios, config.seeds, config.cycles, band, presets, size, payloads)

    def report(stage: Path, results: Sequence[Any]) -> str:
        return write_outputs(stage, config, names, scenarios, results, started, presets)

    return run_command(
        config, config.out, run_case, cases, total, report, desc="vibration", unit="episode", check=check_result
    )


def _payload_tuple(text: str) -> tuple[str | float, ...]:
    """The payloads of a ``--payloads`` comma list (checked by the parser: a :class:`UsageError` otherwise)."""
    try:
        return _payloads(text)
    except argparse.ArgumentTypeError as err:
        raise UsageError(str(err)) from None


def write_outputs(
    out: Path,
    args: Config,
    names: Sequence[str],
    scenarios: Sequence[str],
    results: Sequence[Any],
    started: float,
    tiers: Sequence[str] = ("paper",),
) -> str:
    """The benchmark's files into ``out`` (the staged folder) from the results in case order; returns the report."""
    from benchmarks.runinfo import write_csv

    payloads = _payload_tuple(args.payloads)
    cases = build_cases(
        names, scenarios, args.seeds, args.cycles, args.band * 1e-3, tiers, args.seeds_per_case, payloads
    )
    rows = [row for r, _ in results for row in r]
    write_csv(out / "vibration.csv", rows)
    summary = summarise(rows)
    write_csv(out / "vibration_summary.csv", summary)
    figures = [plot_traces(c.label, tr, out, c.preset) for c, (_, tr) in zip(cases, results) if tr is not None]
    score_rows = scores(rows, names)
    if score_rows:
        write_csv(out / "vibration_scores.csv", score_rows)
    sections, tests, aggregates = [], [], []
    for tier in tiers:
        tier_rows = [r for r in rows if r["preset"] == tier]
        tier_tests, pair_table = significance(tier_rows, names, tier)
        tests += tier_tests
        tier_aggregate, aggregate_text, profile = aggregate_report(tier_rows, names, tier, out)
        aggregates += tier_aggregate
        if profile is not None:
            figures.append(profile)
        failures = failure_table(tier_rows)
        sections.append(
            f"## Tier `{tier}`\n\n"
            + markdown_table(summary, tier)
            + (
                "\n\nNormalized score (open_loop − c)/(open_loop − oracle) on the medians over seeds of each "
                "episode's mean over its moves, [95 % paired bootstrap interval] (1: the oracle's, 0: open loop's; "
                "the oracle is, per cell, the best of oracle, oracle_lqg and oracle_zvd that ran):"
                "\n\n" + score_table(score_rows, tier)
                if score_rows
                else ""
            )
            + (f"\n\n{aggregate_text}" if aggregate_text else "")
            + (
                "\n\nPairwise differences on each episode's mean over its moves (lower is better; Wilcoxon "
                "signed-rank over the seeds, Holm-corrected per pair over the tier's scenarios and metrics, 5 %): "
                f"the (scenario, metric) cells of {', '.join(COMPARED)} where one controller is better:\n\n"
                + pair_table
                if len(names) > 1
                else ""
            )
            + (f"\n\nEpisodes that ended early:\n\n{failures}" if failures else "")
        )
    if tests:
        write_csv(out / "vibration_significance.csv", tests)
    if aggregates:
        write_csv(out / "vibration_aggregate.csv", aggregates)
    text = (
        f"# Vibration benchmark\n\nPer move: median [interquartile range] over {args.seeds} seeds"
        + (f" and {2 * args.cycles} moves per pick-and-place episode" if "pick_and_place" in scenarios else "")
        + f"; settling band ±{args.band:g} mrad on the tip error, (settled/moves) when not all settle; "
        "(lost/moves lost): moves whose window the episode never reached, the beam lost at the strain limit.\n\n"
        + "\n\n".join(sections)
    )
    text = write_report(
        out,
        "vibration",
        args,
        text,
        started,
        controllers=list(names),
        presets=list(tiers),
        scenarios=list(scenarios),
        metrics=METRICS,
        figures=[p.name for p in figures],
    )
    return (
        text
        + f"\nwrote {args.out}/vibration.md, vibration.csv, vibration_summary.csv, config.json"
        + f" and {len(figures)} figures"
    )
