"""``flexarm table2``: the paper's Table 2 and Figures 3-8, side by side with the paper.

Every estimator runs on the paper's three experiments for the three payloads of Table 1,
through the drive (``motor="servo"``), on each tier of ``--preset`` (default ``paper,rig``: the
paper's model and the rig calibrated against this very table), for N seeds. For each
run and threshold (10 %, 5 %, 2 %) the convergence time is the time from the estimator's
start until its estimate is within the threshold and stays there until the end of the
experiment's evaluation window (the end of the recording: 3 s for exp1 and exp3, 8 s for
exp2). The estimator starts at t = 0 in exp1 and exp2 and, by default, at the hammer hit in
exp3 (``--exp3-start rest`` starts it at t = 0, with the arm at rest before the hit).

Each cell gives the median over seeds with its 95 % bootstrap interval
(:func:`benchmarks.stats.median_ci`; a seed that never converges counts as the slowest), and the
report says which estimators differ significantly, cell by cell (paired over the seeds: Wilcoxon's
signed-rank test, Holm-corrected over the tier's cells and pairs). The seeds of one experiment,
payload and tier are recorded together through the vector env (:func:`flexarm_env.record_batch`),
in cases of up to ``--seeds-per-case`` seeds (default :data:`CHUNK`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import estimators
from benchmarks.argtypes import comma_list, number, out_dir, positive_int, seed_count, tiers
from benchmarks.command import run_command
from benchmarks.convergence import convergence_time, final_error, held
from benchmarks.dataclass_args import option
from benchmarks.grid import point_config
from benchmarks.paper import EXPERIMENTS, PAYLOADS, THRESHOLDS, estimator_start, paper_time
from benchmarks.parallel import ExecutorOptions, case_key, check_pair, check_rows, executor_from_args
from benchmarks.stats import median_ci, pairwise
from benchmarks.table2_report import write_outputs
from flexarm_env import presets, record_batch

SWEEP_SCALES = (0.0, 1.0, 4.0, 16.0, 64.0, 256.0)


#: Seeds recorded together in one case, by default (``--seeds-per-case``).
CHUNK = 10


@dataclass(frozen=True)
class Case:
    """Recordings of one experiment, payload and tier for some seeds, with the tier's noise scaled."""

    experiment: str
    payload: str
    seeds: tuple[int, ...]
    noise_scale: float
    estimators: tuple[str, ...]
    keep_series: bool = False
    exp3_start: str = "hit"
    preset: str = "paper"


def _noise(text: str) -> float:
    """``--noise``: a scale >= 0 of the tier's strain-gauge noise, or ``off`` (0)."""
    if text == "off":
        return 0.0
    return number(text, lambda v: math.isfinite(v) and v >= 0, "--noise takes a scale >= 0 or 'off'")


@dataclass(frozen=True)
class Config(ExecutorOptions):
    """``flexarm table2``: what runs, on which tiers, for how many seeds.

    Parameters
    ----------
    preset : str
        Comma list of the tiers of flexarm_env.presets to run on.
    estimators : str
        Comma list of the estimators to score.
    experiments : str
        Comma list, a subset of exp1,exp2,exp3.
    payloads : str
        Comma list, a subset of Table 1's m1,m2,m3.
    seeds : int
        Seeds per experiment, payload and tier (at most 10000).
    noise : float
        Scale of the tier's strain-gauge noise and bias (0 or 'off' for none; the quantization stays on).
    exp3_start : str
        Start the estimators of exp3 at the hammer hit (hit) or at t = 0 with the arm at rest (rest).
    seeds_per_case : int
        Seeds recorded together in one batch of the vector env; smaller cases spread over more
        workers and resume finer.
    sweep_noise : bool
        Also sweep the noise scale (5 % times against the noise).
    estimates : bool
        Also write table2_estimates.csv, every sample of seed 0's estimates (the data of Figs.
        4/6/8; about 19 MB for the default run).
    out : Path
        Output folder.
    """

    preset: str = "paper,rig"
    estimators: str = "algebraic,rls,ekf"
    experiments: str = ",".join(EXPERIMENTS)
    payloads: str = ",".join(PAYLOADS)
    seeds: int = option(20, parse=seed_count)
    noise: float = option(1.0, parse=_noise)
    exp3_start: str = option("hit", choices=("hit", "rest"))
    seeds_per_case: int = option(CHUNK, parse=positive_int)
    sweep_noise: bool = False
    estimates: bool = False
    out: Path = option(Path("runs/table2"), parse=out_dir, recorded=False)


# ---------------------------------------------------------------------------- one run
def noise_point(scale: float, preset: str = "paper") -> tuple[tuple[str, float], ...]:
    """The grid point of a strain-gauge noise scale: the tier's noise σ and tare-bias σ, both × ``scale``."""
    base = presets.get(preset).sensors
    return (
        ("sensors.torque_noise_std", base.torque_noise_std * scale),
        ("sensors.torque_bias_std", base.torque_bias_std * scale),
    )


def noise_free(config: Any) -> bool:
    """True when the config's strain gauge has no white noise (it then repeats its reading at rest)."""
    return not config.noise or config.sensors.torque_noise_std == 0


#: How a convergence time is measured (the ``measure`` column): ``raw``, the estimator's raw fit
#: (:attr:`estimators.Estimate.raw_mass`) enters the band and stays there, as the paper measured its
#: estimator, which has no ``valid`` (Table 2); ``valid``, the valid-gated estimate does (``valid``
#: holds and ``mass`` is within the band to the end), the time from which a consumer of ``valid`` has
#: the payload.
MEASURES = ("raw", "valid")


def score_estimators(
    rec: Any,
    names: Sequence[str],
    exp3_start: str = "hit",
    thresholds: Sequence[float] = THRESHOLDS,
    noise_free: bool = False,
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Run every estimator (built with its defaults: it assumes Table 1) on a recording and score it.

    ``noise_free``: the recording's gauge has no white noise, so it repeats its reading at rest,
    which the estimators' stuck-gauge screen cannot tell from a stuck gauge; the screen is off.

    Returns
    -------
    rows : list of dict
        One per estimator, measure (:data:`MEASURES`) and threshold: ``estimator``, ``measure``,
        ``threshold``, ``converged``, ``time_s`` (convergence time from the estimator's start, NaN
        when never), ``final_error`` (signed, relative, of the measure's estimate),
        ``estimator_start_s``, ``window_start``, ``window_end`` (s).
    outputs : dict
        ``name -> (t, mass, std, valid, raw_mass)`` with ``t`` the recording's time from the
        estimator's start on, ``mass`` and its standard error ``std`` in kg, and the raw fit
        ``raw_mass`` (kg, held over rejected samples) (:class:`estimators.EstimateSeries`).
    """
    start = estimator_start(rec.scenario, exp3_start)
    window = (max(rec.scenario.window[0], start), min(rec.scenario.window[1], float(rec.t[-1])))
    keep = rec.t >= start - 1e-9
    t, theta_m, torque, truth = rec.t[keep] - start, rec.theta_m[keep], rec.torque[keep], rec.payload[keep]
    rows: list[dict[str, Any]] = []
    outputs: dict[str, Any] = {}
    for name in names:
        est = estimators.make(name, gauge_screen=None) if noise_free else estimators.make(name)
        out = estimators.run(est, t, theta_m, torque)
        raw = held(out.raw_mass)
        for measure, estimate, valid in (("raw", raw, np.isfinite(raw)), ("valid", out.mass, out.valid)):
            err = final_error(estimate, truth)
            for threshold in thresholds:
                tc = convergence_time(t, estimate, valid, truth, threshold, (window[0] - start, window[1] - start))
                rows.append(
                    {
                        "estimator": name,
                        "measure": measure,
                        "threshold": threshold,
                        "converged": bool(np.isfinite(tc)),
                        "time_s": tc,
                        "final_error": err,
                        "estimator_start_s": start,
                        "window_start": window[0],
                        "window_end": window[1],
                    }
                )
        outputs[name] = (rec.t[keep], out.mass, out.std, out.valid, raw)
    return rows, outputs


#: What every row of a case's result holds (:func:`check_result`), and the numbers among them.
ROW_KEYS = (
    *("preset", "estimator", "measure", "experiment", "payload", "payload_kg", "seed", "noise_scale", "threshold"),
    *("time_s", "final_error"),
)
ROW_NUMBERS = ("payload_kg", "seed", "noise_scale", "threshold", "time_s", "final_error")


def check_result(result: Any) -> None:
    """Raise ValueError unless ``result`` has the shape :func:`run_case` returns (a journaled result)."""
    check_pair(result, lambda rows: check_rows(rows, ROW_KEYS, ROW_NUMBERS), dict)


def run_case(case: Case) -> tuple[list[dict[str, Any]], dict[str, Any] | None]:
    """Record one case's seeds, run every estimator on each recording and score it. Pure in its inputs."""
    config = point_config(case.preset, noise_point(case.noise_scale, case.preset))
    recordings = record_batch([(case.experiment, case.payload, seed) for seed in case.seeds], config=config)
    rows: list[dict[str, Any]] = []
    series: dict[str, Any] | None = None
    for seed, rec in zip(case.seeds, recordings):
        scored, outputs = score_estimators(rec, case.estimators, case.exp3_start, noise_free=noise_free(config))
        rows += [
            {
                "preset": case.preset,
                "estimator": r["estimator"],
                "experiment": case.experiment,
                "payload": case.payload,
                "payload_kg": float(rec.payload[0]),
                "seed": seed,
                "noise_scale": case.noise_scale,
                **{k: v for k, v in r.items() if k != "estimator"},
                "paper_time_s": (
                    paper_time(case.payload, case.experiment, r["threshold"])
                    if (r["estimator"], r["measure"]) == ("algebraic", "raw")
                    else None
                ),
            }
            for r in scored
        ]
        if case.keep_series and seed == case.seeds[0]:
            first = next(iter(outputs.values()), None)
            series = {
                "seed": seed,
                "t": rec.t,
                "theta_m": rec.theta_m,
                "torque": rec.torque,
                "payload": rec.payload,
                "t_est": first[0] if first is not None else rec.t,
                "est": {name: (mass, std, valid, raw) for name, (_, mass, std, valid, raw) in outputs.items()},
            }
    return rows, series


def _chunks(seeds: int, size: int) -> Iterator[tuple[int, ...]]:
    for start in range(0, seeds, size):
        yield tuple(range(start, min(seeds, start + size)))


def table_cases(
    presets: Sequence[str],
    experiments: Sequence[str],
    payloads: Sequence[str],
    seeds: int,
    noise: float,
    names: Sequence[str],
    exp3_start: str,
    size: int = CHUNK,
) -> Iterator[Case]:
    """Table 2's cases, streamed: tier × experiment × payload × chunk of seeds; seed 0 keeps its series."""
    for preset in presets:
        for exp in experiments:
            for pay in payloads:
                for chunk in _chunks(seeds, size):
                    yield Case(exp, pay, chunk, noise, tuple(names), chunk[0] == 0, exp3_start, preset)


def count_table_cases(
    presets: Sequence[str], experiments: Sequence[str], payloads: Sequence[str], seeds: int, size: int = CHUNK
) -> int:
    """How many cases :func:`table_cases` yields."""
    return len(presets) * len(experiments) * len(payloads) * math.ceil(seeds / size)


def sweep_cases(
    experiments: Sequence[str], seeds: int, names: Sequence[str], exp3_start: str, size: int = CHUNK
) -> Iterator[Case]:
    """The noise sweep's cases, streamed: noise scale × experiment × chunk of seeds, payload m2, paper tier."""
    for scale in SWEEP_SCALES:
        for exp in experiments:
            for chunk in _chunks(seeds, size):
                yield Case(exp, "m2", chunk, scale, tuple(names), exp3_start=exp3_start)


# ---------------------------------------------------------------------------- tables
def _key(row: dict[str, Any]) -> tuple[str, str, str, str, str, float]:
    return (
        row.get("preset", "paper"),
        row["estimator"],
        row["measure"],
        row["experiment"],
        row["payload"],
        row["threshold"],
    )


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Median, its 95 % bootstrap interval, quartiles and counts per tier, estimator, measure, experiment,
    payload and threshold."""
    groups: dict[tuple[str, str, str, str, str, float], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(_key(r), []).append(r)
    out = []
    for (preset, est, measure, exp, pay, thr), sel in sorted(groups.items()):
        times = np.array([r["time_s"] for r in sel], dtype=float)
        errors = np.array([r["final_error"] for r in sel])
        ok = times[np.isfinite(times)]
        ci = median_ci(times)
        out.append(
            {
                "preset": preset,
                "estimator": est,
                "measure": measure,
                "experiment": exp,
                "payload": pay,
                "threshold": thr,
                "seeds": len(sel),
                "converged": int(ok.size),
                "median_s": ci.value if math.isfinite(ci.value) else math.nan,
                "ci_low_s": ci.low if math.isfinite(ci.low) else math.nan,
                "ci_high_s": ci.high if math.isfinite(ci.high) else math.nan,
                "q1_s": float(np.percentile(ok, 25)) if ok.size else math.nan,
                "q3_s": float(np.percentile(ok, 75)) if ok.size else math.nan,
                "paper_s": paper_time(pay, exp, thr) if (est, measure) == ("algebraic", "raw") else None,
                "final_abs_error_median": float(np.median(np.abs(errors))),
                "bias": float(np.mean(errors)),
            }
        )
    return out


def significance(rows: list[dict[str, Any]], estimator_names: Sequence[str]) -> list[dict[str, Any]]:
    """Pairwise differences between estimators in each cell of one tier, paired over the seeds.

    Wilcoxon's signed-rank test on the per-seed times (a seed that never converges ranks last),
    Holm-corrected over every cell and pair of the tier, for each measure apart; one tidy row per
    measure, cell and pair.
    """
    out = []
    for measure in MEASURES:
        times: dict[tuple[str, str, str, float], dict[int, float]] = {}
        for r in rows:
            if r["measure"] == measure:
                key = (r["estimator"], r["experiment"], r["payload"], r["threshold"])
                times.setdefault(key, {})[r["seed"]] = r["time_s"]
        cells = sorted({k[1:] for k in times})
        tests = pairwise(times, estimator_names, cells, family="all")
        out += [{"measure": measure, **t.row(("experiment", "payload", "threshold"), unit="_s")} for t in tests]
    return out


@dataclass(frozen=True)
class Tables:
    """What the report of a run shows, computed from its results (:func:`tabulate`).

    Parameters
    ----------
    rows : list of dict
        Every run's convergence rows (``table2.csv``), in case order.
    series : dict
        Per tier, seed 0's recordings and estimates by (experiment, payload): the figures' data.
    summary : list of dict
        The cells: median over seeds and its interval (:func:`summarise`).
    tests : dict of str to list of dict
        Per tier, the pairwise tests of the estimators in each cell (:func:`significance`).
    sweep_rows, sweep_summary : list of dict
        ``--sweep-noise``: the 5 % rows and their cells per noise scale (empty without it).
    """

    rows: list[dict[str, Any]]
    series: dict[str, dict[tuple[str, str], dict[str, Any]]]
    summary: list[dict[str, Any]]
    tests: dict[str, list[dict[str, Any]]]
    sweep_rows: list[dict[str, Any]]
    sweep_summary: list[dict[str, Any]]


def tabulate(
    config: Config,
    names: Sequence[str],
    tiers: Sequence[str],
    experiments: Sequence[str],
    payloads: Sequence[str],
    results: Sequence[Any],
    sweep_results: Sequence[Any],
) -> Tables:
    """The rows, cells and tests of a run from its results in case order (table's, then the sweep's)."""
    rows = [row for r, _ in results for row in r]
    cases = table_cases(
        tiers, experiments, payloads, config.seeds, config.noise, names, config.exp3_start, config.seeds_per_case
    )
    series: dict[str, dict[tuple[str, str], dict[str, Any]]] = {}
    for c, (_, s) in zip(cases, results):
        if s is not None:
            series.setdefault(c.preset, {})[(c.experiment, c.payload)] = s
    tests = {tier: significance([r for r in rows if r["preset"] == tier], names) for tier in tiers}
    sweep_rows = [row for r, _ in sweep_results for row in r if row["threshold"] == 0.05 and row["measure"] == "raw"]
    sweep_summary = []
    if config.sweep_noise:
        for scale in SWEEP_SCALES:
            part = summarise([r for r in sweep_rows if r["noise_scale"] == scale])
            sweep_summary += [{**r, "noise_scale": scale} for r in part]
    return Tables(rows, series, summarise(rows), tests, sweep_rows, sweep_summary)


# ---------------------------------------------------------------------------- command
def run(config: Config) -> int:
    """Build the cases of ``config``, run them, write Table 2's files and print the report."""
    names = comma_list(config.estimators, "estimators", _available())
    experiments = comma_list(config.experiments, "experiments", EXPERIMENTS)
    payloads = comma_list(config.payloads, "payloads", PAYLOADS)
    presets = tiers(config.preset)
    executor_from_args(config)  # a bad --scheduler is refused before anything runs
    started = time.perf_counter()
    size = config.seeds_per_case
    total = count_table_cases(presets, experiments, payloads, config.seeds, size)
    cases = list(
        table_cases(presets, experiments, payloads, config.seeds, config.noise, names, config.exp3_start, size)
    )
    if config.sweep_noise:
        cases += sweep_cases(experiments, config.seeds, names, config.exp3_start, size)
    # The sweep's cases at the table's own noise repeat some of the table's (paper tier, m2): each
    # distinct case runs once and its result serves both.
    keys = [case_key(run_case, c) for c in cases]
    unique: dict[str, Case] = {}
    for k, c in zip(keys, cases):
        unique.setdefault(k, c)

    def report(stage: Path, distinct: Sequence[Any]) -> str:
        by_key = dict(zip(unique, distinct))
        everything = [by_key[k] for k in keys]
        tables = tabulate(config, names, presets, experiments, payloads, everything[:total], everything[total:])
        return write_outputs(stage, config, names, presets, experiments, payloads, tables, started)

    return run_command(
        config, config.out, run_case, list(unique.values()), len(unique), report, desc="table2", check=check_result
    )


def _available() -> tuple[str, ...]:
    return tuple(estimators.available())
