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

import argparse
import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.argtypes import UsageError, number, out_dir, positive_int, seed_count, tiers
from benchmarks.command import run_command, write_report
from benchmarks.convergence import convergence_time, final_error
from benchmarks.dataclass_args import option
from benchmarks.paper import THRESHOLDS, WINDOWS, cell_time, estimator_start, paper_time
from benchmarks.parallel import ExecutorOptions, case_key, executor_from_args
from benchmarks.runinfo import write_figure

EXPERIMENTS = ("exp1", "exp2", "exp3")
PAYLOADS = ("m1", "m2", "m3")
SENSOR_FIGURES = {"exp1": 3, "exp2": 5, "exp3": 7}  # paper figure numbers; estimates are +1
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


def _csv_list(text: str, allowed: Sequence[str], what: str) -> tuple[str, ...]:
    items = tuple(s.strip() for s in text.split(",") if s.strip())
    bad = [s for s in items if s not in allowed]
    if bad or not items:
        raise argparse.ArgumentTypeError(f"unknown {what} {bad or text!r}; choose from {', '.join(allowed)}")
    return items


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
    from flexarm_env import presets

    base = presets.get(preset).sensors
    return (
        ("sensors.torque_noise_std", base.torque_noise_std * scale),
        ("sensors.torque_bias_std", base.torque_bias_std * scale),
    )


def noise_free(config: Any) -> bool:
    """True when the config's strain gauge has no white noise (it then repeats its reading at rest)."""
    return not config.noise or config.sensors.torque_noise_std == 0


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
        One per estimator and threshold: ``estimator``, ``threshold``, ``converged``, ``time_s``
        (convergence time from the estimator's start, NaN when never), ``final_error`` (signed,
        relative), ``estimator_start_s``, ``window_start``, ``window_end`` (s).
    outputs : dict
        ``name -> (t, mass, std, valid)`` with ``t`` the recording's time from the estimator's start on,
        ``mass`` and its standard error ``std`` in kg (:class:`estimators.EstimateSeries`).
    """
    import estimators

    start = estimator_start(rec.scenario, exp3_start)
    window = (max(rec.scenario.window[0], start), min(rec.scenario.window[1], float(rec.t[-1])))
    keep = rec.t >= start - 1e-9
    t, theta_m, torque, truth = rec.t[keep] - start, rec.theta_m[keep], rec.torque[keep], rec.payload[keep]
    rows: list[dict[str, Any]] = []
    outputs: dict[str, Any] = {}
    for name in names:
        est = estimators.make(name, gauge_screen=None) if noise_free else estimators.make(name)
        out = estimators.run(est, t, theta_m, torque)
        err = final_error(out.mass, truth)
        for threshold in thresholds:
            tc = convergence_time(t, out.mass, out.valid, truth, threshold, (window[0] - start, window[1] - start))
            rows.append(
                {
                    "estimator": name,
                    "threshold": threshold,
                    "converged": bool(np.isfinite(tc)),
                    "time_s": tc,
                    "final_error": err,
                    "estimator_start_s": start,
                    "window_start": window[0],
                    "window_end": window[1],
                }
            )
        outputs[name] = (rec.t[keep], out.mass, out.std, out.valid)
    return rows, outputs


#: What every row of a case's result holds (:func:`check_result`), and the numbers among them.
ROW_KEYS = (
    *("preset", "estimator", "experiment", "payload", "payload_kg", "seed", "noise_scale", "threshold"),
    *("time_s", "final_error"),
)
ROW_NUMBERS = ("payload_kg", "seed", "noise_scale", "threshold", "time_s", "final_error")


def check_result(result: Any) -> None:
    """Raise ValueError unless ``result`` has the shape :func:`run_case` returns (a journaled result)."""
    from benchmarks.parallel import check_pair, check_rows

    check_pair(result, lambda rows: check_rows(rows, ROW_KEYS, ROW_NUMBERS), dict)


def run_case(case: Case) -> tuple[list[dict[str, Any]], dict[str, Any] | None]:
    """Record one case's seeds, run every estimator on each recording and score it. Pure in its inputs."""
    from benchmarks.grid import point_config
    from flexarm_env import record_batch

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
                    paper_time(case.payload, case.experiment, r["threshold"]) if r["estimator"] == "algebraic" else None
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
                "est": {name: (mass, std, valid) for name, (_, mass, std, valid) in outputs.items()},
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
def _cell(times: np.ndarray) -> str:
    """Median [95 % bootstrap interval] over seeds, (converged/seeds) when not all converged."""
    from benchmarks.stats import median_ci

    ok = times[np.isfinite(times)]
    if ok.size == 0:
        return f"never (0/{times.size})"
    text = median_ci(times).text()
    if ok.size < times.size:
        text += f" ({ok.size}/{times.size})"
    return text


def _key(row: dict[str, Any]) -> tuple[str, str, str, str, float]:
    return row.get("preset", "paper"), row["estimator"], row["experiment"], row["payload"], row["threshold"]


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Median, its 95 % bootstrap interval, quartiles and counts per tier, estimator, experiment, payload, threshold."""
    from benchmarks.stats import median_ci

    groups: dict[tuple[str, str, str, str, float], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(_key(r), []).append(r)
    out = []
    for (preset, est, exp, pay, thr), sel in sorted(groups.items()):
        times = np.array([r["time_s"] for r in sel], dtype=float)
        errors = np.array([r["final_error"] for r in sel])
        ok = times[np.isfinite(times)]
        ci = median_ci(times)
        out.append(
            {
                "preset": preset,
                "estimator": est,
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
                "paper_s": paper_time(pay, exp, thr) if est == "algebraic" else None,
                "final_abs_error_median": float(np.median(np.abs(errors))),
                "bias": float(np.mean(errors)),
            }
        )
    return out


def markdown_table(rows: list[dict[str, Any]], estimator_names: Sequence[str]) -> str:
    """Table 2 shaped like the paper's (one tier's rows): payload × estimator, columns experiment × threshold."""
    experiments = [e for e in EXPERIMENTS if any(r["experiment"] == e for r in rows)]
    payloads = [p for p in PAYLOADS if any(r["payload"] == p for r in rows)]
    kg = {r["payload"]: r["payload_kg"] for r in rows}
    header = ["payload", "estimator"] + [f"{e} {int(t * 100)}%" for e in experiments for t in THRESHOLDS]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    groups: dict[tuple[str, str, str, float], list[float]] = {}
    for r in rows:
        groups.setdefault((r["estimator"], r["experiment"], r["payload"], r["threshold"]), []).append(r["time_s"])
    for pay in payloads:
        if "algebraic" in estimator_names:
            cells = [f"{paper_time(pay, e, t):.3f}" for e in experiments for t in THRESHOLDS]
            lines.append(f"| {pay} ({kg[pay]:.3f} kg) | **paper** (algebraic, rig) | " + " | ".join(cells) + " |")
        for est in estimator_names:
            cells = [
                _cell(np.array(groups.get((est, e, pay, t), []), dtype=float)) for e in experiments for t in THRESHOLDS
            ]
            lines.append(f"| {pay} ({kg[pay]:.3f} kg) | {est} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def significance(rows: list[dict[str, Any]], estimator_names: Sequence[str]) -> tuple[list[dict[str, Any]], str]:
    """Pairwise differences between estimators in each cell of one tier, paired over the seeds.

    Wilcoxon's signed-rank test on the per-seed times (a seed that never converges ranks last),
    Holm-corrected over every cell and pair of the tier; returns the tidy rows and a summary table.
    """
    from benchmarks.stats import ALPHA, holm, paired_difference

    times: dict[tuple[str, str, str, float], dict[int, float]] = {}
    for r in rows:
        times.setdefault((r["estimator"], r["experiment"], r["payload"], r["threshold"]), {})[r["seed"]] = r["time_s"]
    pairs = [(a, b) for i, a in enumerate(estimator_names) for b in estimator_names[i + 1 :]]
    tests: list[dict[str, Any]] = []
    for a, b in pairs:
        for cell in sorted({k[1:] for k in times}):
            ta, tb = times.get((a, *cell), {}), times.get((b, *cell), {})
            seeds = sorted(set(ta) & set(tb))
            if len(seeds) < 2:
                continue
            cmp = paired_difference([ta[s] for s in seeds], [tb[s] for s in seeds])
            tests.append(
                {
                    "a": a,
                    "b": b,
                    "experiment": cell[0],
                    "payload": cell[1],
                    "threshold": cell[2],
                    "median_difference_s": cmp.difference.value,
                    "ci_low_s": cmp.difference.low,
                    "ci_high_s": cmp.difference.high,
                    "p_value": cmp.p_value,
                }
            )
    for t, p in zip(tests, holm([t["p_value"] for t in tests])):
        t["p_holm"] = p
        t["significant"] = bool(p < ALPHA)
    lines = ["| pair | a faster | b faster | no significant difference |", "|---|---|---|---|"]
    for a, b in pairs:
        sel = [t for t in tests if (t["a"], t["b"]) == (a, b)]
        faster = sum(t["significant"] and t["median_difference_s"] < 0 for t in sel)
        slower = sum(t["significant"] and t["median_difference_s"] > 0 for t in sel)
        lines.append(f"| {a} (a) vs {b} (b) | {faster} | {slower} | {len(sel) - faster - slower} |")
    return tests, "\n".join(lines)


def paper_match(rows: list[dict[str, Any]]) -> str:
    """How close the algebraic estimator's medians come to the paper's cells (the calibration's figures)."""
    ratios, five = [], {}
    for exp in EXPERIMENTS:
        for pay in PAYLOADS:
            for thr in THRESHOLDS:
                sel = [
                    r["time_s"]
                    for r in rows
                    if (r["estimator"], r["experiment"], r["payload"], r["threshold"]) == ("algebraic", exp, pay, thr)
                ]
                if not sel:
                    continue
                value = cell_time(np.array(sel, dtype=float))
                if thr == 0.05:
                    five[(exp, pay)] = value
                paper = paper_time(pay, exp, thr)
                assert paper is not None  # Table 2 has every cell of EXPERIMENTS × PAYLOADS × THRESHOLDS
                ratios.append((value if math.isfinite(value) else WINDOWS[exp]) / paper)
    if not ratios:
        return ""
    r = np.abs(np.log(ratios))
    n = len(ratios)
    text = (
        f"Algebraic estimator against the paper's cells: {int(np.sum(r <= math.log(2)))}/{n} within a factor 2, "
        f"{int(np.sum(r <= math.log(1.5)))}/{n} within 1.5, geometric-mean ratio {float(np.exp(np.mean(r))):.2f} "
        "(exp(mean |ln(sim/paper)|))"
    )
    large = [five.get((e, p), math.nan) for e in ("exp1", "exp2") for p in PAYLOADS]
    quasi = [five.get(("exp3", p), math.nan) for p in PAYLOADS]
    if np.all(np.isfinite(large + quasi)):
        text += f"; the large moves' mean 5 % time is {np.mean(large) / np.mean(quasi):.1f}× exp3's (paper: about 8×)"
    return text + "."


def error_table(rows: list[dict[str, Any]], estimator_names: Sequence[str]) -> str:
    """Final relative error (median of |error|) and bias (mean signed error) per cell, in %."""
    experiments = [e for e in EXPERIMENTS if any(r["experiment"] == e for r in rows)]
    payloads = [p for p in PAYLOADS if any(r["payload"] == p for r in rows)]
    header = ["payload", "estimator"] + [f"{e} final |err| / bias" for e in experiments]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for pay in payloads:
        for est in estimator_names:
            cells = []
            for e in experiments:
                errors = np.array(
                    [r["final_error"] for r in rows if _key(r)[1:] == (est, e, pay, THRESHOLDS[0])], dtype=float
                )
                cells.append(f"{100 * np.median(np.abs(errors)):.2f} % / {100 * np.mean(errors):+.2f} %")
            lines.append(f"| {pay} | {est} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def sweep_table(summary: list[dict[str, Any]], estimator_names: Sequence[str]) -> str:
    """Median 5 % convergence time (s) against the strain-gauge noise σ, payload m2."""
    from flexarm_env import SensorParams

    sigma0 = SensorParams().torque_noise_std
    experiments = [e for e in EXPERIMENTS if any(r["experiment"] == e for r in summary)]
    scales = sorted({r["noise_scale"] for r in summary})
    header = ["σ (N·m)"] + [f"{e} {name}" for e in experiments for name in estimator_names]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for scale in scales:
        cells = []
        for e in experiments:
            for name in estimator_names:
                r = next(r for r in summary if (r["noise_scale"], r["experiment"], r["estimator"]) == (scale, e, name))
                # the median counts a seed that never converges as the slowest: ∞ once half never do
                median = r["median_s"] if math.isfinite(r["median_s"]) else math.inf
                text = "never" if not r["converged"] else ("∞" if math.isinf(median) else f"{median:.3f}")
                if 0 < r["converged"] < r["seeds"]:
                    text += f" ({r['converged']}/{r['seeds']})"
                cells.append(text)
        lines.append(f"| {sigma0 * scale:.3g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- figures
#: The columns of ``table2_estimates.csv``.
ESTIMATE_COLUMNS = ["preset", "experiment", "payload", "payload_kg", "seed", "estimator", "t", "mass", "std", "valid"]


def estimate_rows(series: dict[str, dict[tuple[str, str], dict[str, Any]]]) -> Iterator[dict[str, Any]]:
    """The data of Figs. 4/6/8, tidy: one row per tier, experiment, payload, estimator and sample.

    ``t`` is the recording's time (s), for its samples from the estimator's start on (in exp3, by
    default, from the hammer hit); ``mass`` and ``std`` (its standard error) in kg, as
    :func:`estimators.run` returns them (NaN before the first valid estimate); ``valid`` 0/1.
    """
    for preset, by_case in series.items():
        for (exp, pay), s in by_case.items():
            payload_kg = float(s["payload"][0])
            for name, (mass, std, valid) in s["est"].items():
                for k in range(len(s["t_est"])):
                    yield {
                        "preset": preset,
                        "experiment": exp,
                        "payload": pay,
                        "payload_kg": payload_kg,
                        "seed": s["seed"],
                        "estimator": name,
                        "t": float(s["t_est"][k]),
                        "mass": float(mass[k]),
                        "std": float(std[k]),
                        "valid": int(valid[k]),
                    }


def plot_figures(
    series: dict[tuple[str, str], dict[str, Any]],
    estimator_names: Sequence[str],
    out: Path,
    suffix: str = "",
    tier: str = "paper",
) -> list[Path]:
    """Paper Figs. 3/5/7 (θm and Γ for m2) and 4/6/8 (estimates of the three payloads with bands), one tier.

    Each valid estimate m̂ is drawn with its shaded m̂ ± 2·std band (where finite), over the fixed
    ±2/5/10 % bands around the true payload.

    The files are ``fig3_exp1_sensors{suffix}.png`` …; the paper tier's have no suffix.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for exp, fig_no in SENSOR_FIGURES.items():
        pay = "m2" if (exp, "m2") in series else next((p for (e, p) in series if e == exp), None)
        if pay is None:
            continue
        s = series[(exp, pay)]
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
        ax1.plot(s["t"], np.degrees(s["theta_m"]))
        ax1.set_ylabel("θm (deg)")
        ax2.plot(s["t"], s["torque"], lw=0.7)
        ax2.set_ylabel("Γ (N·m)")
        ax2.set_xlabel("time (s)")
        fig.suptitle(f"Fig. {fig_no} ({exp}, tier {tier}): motor position and torque measurement, payload {pay}")
        paths.append(write_figure(fig, out / f"fig{fig_no}_{exp}_sensors{suffix}.png"))

        fig, axes = plt.subplots(
            len(estimator_names), 1, figsize=(7, 2.6 * len(estimator_names)), sharex=True, squeeze=False
        )
        colors = {"m1": "tab:blue", "m2": "tab:orange", "m3": "tab:green"}
        for ax, name in zip(axes[:, 0], estimator_names):
            for p in PAYLOADS:
                if (exp, p) not in series:
                    continue
                sp = series[(exp, p)]
                m = float(sp["payload"][0])
                for band, alpha in ((0.10, 0.08), (0.05, 0.12), (0.02, 0.2)):
                    ax.axhspan(m * (1 - band), m * (1 + band), color=colors[p], alpha=alpha, lw=0)
                mass, std, valid = sp["est"][name]
                ax.plot(sp["t_est"], np.where(valid, mass, np.nan), color=colors[p], lw=1, label=f"{p} = {m:.3f} kg")
                band = valid & np.isfinite(mass) & np.isfinite(std)
                ax.fill_between(
                    sp["t_est"],
                    mass - 2 * std,
                    mass + 2 * std,
                    where=band,
                    color=colors[p],
                    alpha=0.35,
                    lw=0,
                    gid=f"{name}:{p}",
                )
            ax.set_ylim(0, 4)
            ax.set_ylabel(f"{name}\nm̂ (kg)")
            ax.legend(loc="upper right", fontsize=7)
        axes[-1, 0].set_xlabel("time (s)")
        fig.suptitle(f"Fig. {fig_no + 1} ({exp}, tier {tier}): payload estimation, m̂ ± 2σ shaded, bands ±2/5/10 %")
        paths.append(write_figure(fig, out / f"fig{fig_no + 1}_{exp}_estimates{suffix}.png"))
    return paths


def plot_sweep(summary: list[dict[str, Any]], estimator_names: Sequence[str], out: Path) -> Path:
    """Median 5 % convergence time against strain-gauge noise, per estimator and experiment."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from flexarm_env import SensorParams

    sigma0 = SensorParams().torque_noise_std
    experiments = sorted({r["experiment"] for r in summary})
    fig, axes = plt.subplots(1, len(experiments), figsize=(4.2 * len(experiments), 3.6), squeeze=False)
    for ax, exp in zip(axes[0], experiments):
        for name in estimator_names:
            sel = sorted(
                (r for r in summary if r["estimator"] == name and r["experiment"] == exp),
                key=lambda r: r["noise_scale"],
            )
            x = [sigma0 * r["noise_scale"] for r in sel]
            y = [r["median_s"] if r["converged"] * 2 > r["seeds"] else np.nan for r in sel]
            ax.plot(x, y, "o-", label=name)
        ax.set_xscale("symlog", linthresh=sigma0 / 2)
        ax.set_xlabel("strain-gauge noise σ (N·m)")
        ax.set_ylabel("median 5 % time (s)")
        ax.set_title(f"{exp}, payload m2 (missing: < half converged)", fontsize=9)
        ax.legend(fontsize=8)
    return write_figure(fig, out / "sweep_noise.png")


# ---------------------------------------------------------------------------- command
def run(config: Config) -> int:
    """Build the cases of ``config``, run them, write Table 2's files and print the report."""
    try:
        names = _csv_list(config.estimators, _available(), "estimator")
        experiments = _csv_list(config.experiments, EXPERIMENTS, "experiment")
        payloads = _csv_list(config.payloads, PAYLOADS, "payload")
    except argparse.ArgumentTypeError as err:
        raise UsageError(str(err)) from None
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
        return write_outputs(
            stage, config, names, presets, experiments, payloads, everything[:total], everything[total:], started
        )

    return run_command(
        config, config.out, run_case, list(unique.values()), len(unique), report, desc="table2", check=check_result
    )


def write_outputs(
    out: Path,
    args: Config,
    names: Sequence[str],
    tiers: Sequence[str],
    experiments: Sequence[str],
    payloads: Sequence[str],
    results: Sequence[Any],
    sweep_results: Sequence[Any],
    started: float,
) -> str:
    """Table 2's files into ``out`` (the staged folder) from the results in case order; returns the report."""
    from benchmarks.runinfo import write_csv

    rows = [row for r, _ in results for row in r]
    cases = table_cases(
        tiers, experiments, payloads, args.seeds, args.noise, names, args.exp3_start, args.seeds_per_case
    )
    series: dict[str, dict[tuple[str, str], dict[str, Any]]] = {}
    for c, (_, s) in zip(cases, results):
        if s is not None:
            series.setdefault(c.preset, {})[(c.experiment, c.payload)] = s
    write_csv(out / "table2.csv", rows)
    if args.estimates:
        write_csv(out / "table2_estimates.csv", estimate_rows(series), ESTIMATE_COLUMNS)
    summary = summarise(rows)
    write_csv(out / "table2_summary.csv", summary)
    figures: list[Path] = []
    sections, tests = [], []
    for tier in tiers:
        tier_rows = [r for r in rows if r["preset"] == tier]
        figures += plot_figures(series.get(tier, {}), names, out, "" if tier == "paper" else f"_{tier}", tier)
        cell_tests, pair_table = significance(tier_rows, names)
        tests += [{"preset": tier, **t} for t in cell_tests]
        match = paper_match(tier_rows) if "algebraic" in names else ""
        sections.append(
            f"## Tier `{tier}`\n\n"
            + markdown_table(tier_rows, names)
            + (f"\n\n{match}" if match else "")
            + (
                "\n\nPairwise differences, cells where one estimator is significantly faster (paired over the seeds: "
                "Wilcoxon signed-rank, Holm-corrected over the tier's cells and pairs, 5 %):\n\n" + pair_table
                if len(names) > 1
                else ""
            )
            + "\n\nFinal relative error (median of |error|) and bias (mean signed error) at the end of the window:\n\n"
            + error_table(tier_rows, names)
        )
    if tests:
        write_csv(out / "table2_significance.csv", tests)
    sweep_path, sweep_text = None, ""
    if args.sweep_noise:
        sweep_rows = [row for r, _ in sweep_results for row in r if row["threshold"] == 0.05]
        write_csv(out / "sweep_noise.csv", sweep_rows)
        sweep_summary = []
        for scale in SWEEP_SCALES:
            part = summarise([r for r in sweep_rows if r["noise_scale"] == scale])
            sweep_summary += [{**r, "noise_scale": scale} for r in part]
        write_csv(out / "sweep_noise_summary.csv", sweep_summary)
        sweep_path = plot_sweep(sweep_summary, names, out)
        sweep_text = (
            "\n\n## Noise sweep (tier `paper`)\n\nMedian 5 % convergence time (s) against the strain-gauge noise σ "
            "(the bias scales with it), payload m2, (converged/seeds) when not all converged:\n\n"
            + sweep_table(sweep_summary, names)
        )
    start_text = "the hammer hit at 0.2 s" if args.exp3_start == "hit" else "t = 0, at rest before the hit"
    text = (
        f"# Table 2 reproduction\n\nConvergence time (s) to within 10/5/2 % of the payload, staying within to the "
        f"end of the window (exp1, exp3: 3 s; exp2: 8 s), from the estimator's start (t = 0; in exp3 {start_text}): "
        f"median [95 % bootstrap interval] over {args.seeds} seeds, (converged/seeds) when not all converged; a seed "
        f"that never converges counts as the slowest. Drive: servo; strain-gauge noise scale {args.noise:g} of each "
        f"tier's own.\n\n" + "\n\n".join(sections) + sweep_text
    )
    text = write_report(
        out,
        "table2",
        args,
        text,
        started,
        estimators=list(names),
        presets=list(tiers),
        experiments=list(experiments),
        payloads=list(payloads),
        figures=[p.name for p in figures] + ([sweep_path.name] if sweep_path else []),
    )
    return (
        text
        + f"\nwrote {args.out}/table2.md, table2.csv, table2_summary.csv, "
        + ("table2_estimates.csv, " if args.estimates else "")
        + "config.json"
        + f" and {len(figures)} figures"
        + (", sweep_noise.png" if sweep_path else "")
    )


def _available() -> tuple[str, ...]:
    import estimators

    return tuple(estimators.available())
