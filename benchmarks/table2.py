"""``flexarm table2``: the paper's Table 2 and Figures 3-8, side by side with the paper.

Every estimator runs on the paper's three experiments for the three payloads of Table 1,
through the drive (``motor="servo"``) with the default sensor model, for N seeds. For each
run and threshold (10 %, 5 %, 2 %) the convergence time is the time from the estimator's
start until its estimate is within the threshold and stays there until the end of the
experiment's evaluation window (the end of the recording: 3 s for exp1 and exp3, 8 s for
exp2). The estimator starts at t = 0 in exp1 and exp2 and, by default, at the hammer hit in
exp3 (``--exp3-start rest`` starts it at t = 0, with the arm at rest before the hit).
"""

from __future__ import annotations

import argparse
import itertools
import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.argtypes import MAX_SEEDS, UsageError, out_dir, seed_count
from benchmarks.convergence import convergence_time, final_error
from benchmarks.paper import THRESHOLDS, paper_time
from benchmarks.parallel import add_executor_arguments, executor_from_args, open_workers, run_cases
from benchmarks.runinfo import write_figure

EXPERIMENTS = ("exp1", "exp2", "exp3")
PAYLOADS = ("m1", "m2", "m3")
SENSOR_FIGURES = {"exp1": 3, "exp2": 5, "exp3": 7}  # paper figure numbers; estimates are +1
SWEEP_SCALES = (0.0, 1.0, 4.0, 16.0, 64.0, 256.0)


@dataclass(frozen=True)
class Case:
    """One recording: experiment, payload name, seed and strain-gauge noise scale."""

    experiment: str
    payload: str
    seed: int
    noise_scale: float
    estimators: tuple[str, ...]
    keep_series: bool = False
    exp3_start: str = "hit"


def _csv_list(text: str, allowed: Sequence[str], what: str) -> tuple[str, ...]:
    items = tuple(s.strip() for s in text.split(",") if s.strip())
    bad = [s for s in items if s not in allowed]
    if bad or not items:
        raise argparse.ArgumentTypeError(f"unknown {what} {bad or text!r}; choose from {', '.join(allowed)}")
    return items


def _noise(text: str) -> float:
    if text == "off":
        return 0.0
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--noise takes a scale >= 0 or 'off', got {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"--noise takes a scale >= 0 or 'off', got {text!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--estimators", default="algebraic,rls,ekf", help="comma-separated (default: all three)")
    parser.add_argument("--experiments", default=",".join(EXPERIMENTS), help="subset of exp1,exp2,exp3")
    parser.add_argument("--payloads", default=",".join(PAYLOADS), help="subset of m1,m2,m3 (Table 1)")
    parser.add_argument(
        "--seeds", type=seed_count, default=20, help=f"seeds per case (default 20, at most {MAX_SEEDS})"
    )
    parser.add_argument(
        "--noise",
        type=_noise,
        default=1.0,
        help="scale of the default strain-gauge noise and bias (default 1; 0 or 'off' for none; quantization stays on)",
    )
    parser.add_argument(
        "--exp3-start",
        choices=("hit", "rest"),
        default="hit",
        help="start the estimators of exp3 at the hammer hit (default) or at t = 0 with the arm at rest",
    )
    parser.add_argument("--sweep-noise", action="store_true", help="also sweep the noise scale (5%% times vs noise)")
    parser.add_argument("--out", type=out_dir, default=Path("runs/table2"), help="output folder")
    add_executor_arguments(parser)


# ---------------------------------------------------------------------------- one run
def estimator_start(scenario: Any, exp3_start: str = "hit") -> float:
    """When the estimators start (s): t = 0, or the first hammer hit of exp3 with ``exp3_start="hit"``."""
    if scenario.name == "exp3" and exp3_start == "hit" and scenario.hits:
        return float(scenario.hits[0].time)
    return 0.0


def noise_point(scale: float) -> tuple[tuple[str, float], ...]:
    """The grid point of a strain-gauge noise scale: the default noise σ and tare-bias σ, both × ``scale``."""
    from flexarm_env import SensorParams

    base = SensorParams()
    return (
        ("sensors.torque_noise_std", base.torque_noise_std * scale),
        ("sensors.torque_bias_std", base.torque_bias_std * scale),
    )


def score_estimators(
    rec: Any, names: Sequence[str], exp3_start: str = "hit", thresholds: Sequence[float] = THRESHOLDS
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Run every estimator (built with its defaults: it assumes Table 1) on a recording and score it.

    Returns
    -------
    rows : list of dict
        One per estimator and threshold: ``estimator``, ``threshold``, ``converged``, ``time_s``
        (convergence time from the estimator's start, NaN when never), ``final_error`` (signed,
        relative), ``estimator_start_s``, ``window_start``, ``window_end`` (s).
    outputs : dict
        ``name -> (t, mass, valid)`` with ``t`` the recording's time from the estimator's start on.
    """
    import estimators

    start = estimator_start(rec.scenario, exp3_start)
    window = (max(rec.scenario.window[0], start), min(rec.scenario.window[1], float(rec.t[-1])))
    keep = rec.t >= start - 1e-9
    t, theta_m, torque, truth = rec.t[keep] - start, rec.theta_m[keep], rec.torque[keep], rec.payload[keep]
    rows: list[dict[str, Any]] = []
    outputs: dict[str, Any] = {}
    for name in names:
        est = estimators.make(name)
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
        outputs[name] = (t + start, out.mass, out.valid)
    return rows, outputs


def run_case(case: Case) -> tuple[list[dict[str, Any]], dict[str, Any] | None]:
    """Record one case, run every estimator on it and score it. Pure in its inputs."""
    from benchmarks.grid import point_config
    from flexarm_env import record

    config = point_config("paper", noise_point(case.noise_scale))
    rec = record(case.experiment, payload=case.payload, seed=case.seed, config=config)
    scored, outputs = score_estimators(rec, case.estimators, case.exp3_start)
    rows = [
        {
            "estimator": r["estimator"],
            "experiment": case.experiment,
            "payload": case.payload,
            "payload_kg": float(rec.payload[0]),
            "seed": case.seed,
            "noise_scale": case.noise_scale,
            **{k: v for k, v in r.items() if k != "estimator"},
            "paper_time_s": (
                paper_time(case.payload, case.experiment, r["threshold"]) if r["estimator"] == "algebraic" else None
            ),
        }
        for r in scored
    ]
    series: dict[str, Any] | None = None
    if case.keep_series:
        first = next(iter(outputs.values()), None)
        series = {
            "t": rec.t,
            "theta_m": rec.theta_m,
            "torque": rec.torque,
            "payload": rec.payload,
            "t_est": first[0] if first is not None else rec.t,
            "est": {name: (mass, valid) for name, (_, mass, valid) in outputs.items()},
        }
    return rows, series


def table_cases(
    experiments: Sequence[str], payloads: Sequence[str], seeds: int, noise: float, names: Sequence[str], exp3_start: str
) -> Iterator[Case]:
    """Table 2's cases, streamed: experiment × payload × seed; seed 0 keeps its series for the figures."""
    for exp in experiments:
        for pay in payloads:
            for seed in range(seeds):
                yield Case(exp, pay, seed, noise, tuple(names), keep_series=(seed == 0), exp3_start=exp3_start)


def sweep_cases(experiments: Sequence[str], seeds: int, names: Sequence[str], exp3_start: str) -> Iterator[Case]:
    """The noise sweep's cases, streamed: noise scale × experiment × seed, payload m2."""
    for scale in SWEEP_SCALES:
        for exp in experiments:
            for seed in range(seeds):
                yield Case(exp, "m2", seed, scale, tuple(names), exp3_start=exp3_start)


# ---------------------------------------------------------------------------- tables
def _cell(times: np.ndarray) -> str:
    ok = times[np.isfinite(times)]
    if ok.size == 0:
        return f"never (0/{times.size})"
    q1, med, q3 = np.percentile(ok, [25, 50, 75])
    text = f"{med:.3f} [{q1:.3f}–{q3:.3f}]"
    if ok.size < times.size:
        text += f" ({ok.size}/{times.size})"
    return text


def _key(row: dict[str, Any]) -> tuple[str, str, str, float]:
    return row["estimator"], row["experiment"], row["payload"], row["threshold"]


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Median, quartiles and counts per estimator, experiment, payload and threshold."""
    keys = sorted({(r["estimator"], r["experiment"], r["payload"], r["threshold"]) for r in rows})
    out = []
    for est, exp, pay, thr in keys:
        sel = [r for r in rows if _key(r) == (est, exp, pay, thr)]
        times = np.array([r["time_s"] for r in sel])
        errors = np.array([r["final_error"] for r in sel])
        ok = times[np.isfinite(times)]
        out.append(
            {
                "estimator": est,
                "experiment": exp,
                "payload": pay,
                "threshold": thr,
                "seeds": len(sel),
                "converged": int(ok.size),
                "median_s": float(np.median(ok)) if ok.size else math.nan,
                "q1_s": float(np.percentile(ok, 25)) if ok.size else math.nan,
                "q3_s": float(np.percentile(ok, 75)) if ok.size else math.nan,
                "paper_s": paper_time(pay, exp, thr) if est == "algebraic" else None,
                "final_abs_error_median": float(np.median(np.abs(errors))),
                "bias": float(np.mean(errors)),
            }
        )
    return out


def markdown_table(rows: list[dict[str, Any]], estimator_names: Sequence[str]) -> str:
    """Table 2 shaped like the paper's: rows payload × estimator, columns experiment × threshold."""
    experiments = [e for e in EXPERIMENTS if any(r["experiment"] == e for r in rows)]
    payloads = [p for p in PAYLOADS if any(r["payload"] == p for r in rows)]
    kg = {r["payload"]: r["payload_kg"] for r in rows}
    header = ["payload", "estimator"] + [f"{e} {int(t * 100)}%" for e in experiments for t in THRESHOLDS]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for pay in payloads:
        if "algebraic" in estimator_names:
            cells = [f"{paper_time(pay, e, t):.3f}" for e in experiments for t in THRESHOLDS]
            lines.append(f"| {pay} ({kg[pay]:.3f} kg) | **paper** (algebraic, rig) | " + " | ".join(cells) + " |")
        for est in estimator_names:
            cells = []
            for e in experiments:
                for t in THRESHOLDS:
                    times = np.array([r["time_s"] for r in rows if _key(r) == (est, e, pay, t)])
                    cells.append(_cell(times))
            lines.append(f"| {pay} ({kg[pay]:.3f} kg) | {est} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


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
                errors = np.array([r["final_error"] for r in rows if _key(r) == (est, e, pay, THRESHOLDS[0])])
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
                text = "never" if not r["converged"] else f"{r['median_s']:.3f}"
                if 0 < r["converged"] < r["seeds"]:
                    text += f" ({r['converged']}/{r['seeds']})"
                cells.append(text)
        lines.append(f"| {sigma0 * scale:.3g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- figures
def plot_figures(
    series: dict[tuple[str, str], dict[str, Any]], estimator_names: Sequence[str], out: Path
) -> list[Path]:
    """Paper Figs. 3/5/7 (θm and Γ for m2) and 4/6/8 (estimates of the three payloads with bands)."""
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
        fig.suptitle(f"Fig. {fig_no} ({exp}): motor position and torque measurement, payload {pay}")
        paths.append(write_figure(fig, out / f"fig{fig_no}_{exp}_sensors.png"))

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
                mass, valid = sp["est"][name]
                ax.plot(sp["t_est"], np.where(valid, mass, np.nan), color=colors[p], lw=1, label=f"{p} = {m:.3f} kg")
            ax.set_ylim(0, 4)
            ax.set_ylabel(f"{name}\nm̂ (kg)")
            ax.legend(loc="upper right", fontsize=7)
        axes[-1, 0].set_xlabel("time (s)")
        fig.suptitle(f"Fig. {fig_no + 1} ({exp}): payload estimation, bands ±2/5/10 %")
        paths.append(write_figure(fig, out / f"fig{fig_no + 1}_{exp}_estimates.png"))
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
def run(args: argparse.Namespace) -> int:
    from benchmarks.runinfo import staged_output

    try:
        names = _csv_list(args.estimators, _available(), "estimator")
        experiments = _csv_list(args.experiments, EXPERIMENTS, "experiment")
        payloads = _csv_list(args.payloads, PAYLOADS, "payload")
    except argparse.ArgumentTypeError as err:
        raise UsageError(str(err)) from None
    spec = executor_from_args(args)
    out: Path = args.out
    started = time.perf_counter()
    total = len(experiments) * len(payloads) * args.seeds
    sweep_total = len(SWEEP_SCALES) * len(experiments) * args.seeds if args.sweep_noise else 0
    cases = table_cases(experiments, payloads, args.seeds, args.noise, names, args.exp3_start)
    if args.sweep_noise:
        cases = itertools.chain(cases, sweep_cases(experiments, args.seeds, names, args.exp3_start))
    with open_workers(spec, total + sweep_total) as workers, staged_output(out) as stage:
        everything = run_cases(
            run_case,
            cases,
            workers,
            total=total + sweep_total,
            out=out,
            resume=args.resume,
            progress=not args.no_progress,
            desc="table2",
            unit="run",
        )
        text = write_outputs(stage, args, names, experiments, payloads, everything[:total], everything[total:], started)
    print(text)  # once the files are in place
    return 0


def write_outputs(
    out: Path,
    args: argparse.Namespace,
    names: Sequence[str],
    experiments: Sequence[str],
    payloads: Sequence[str],
    results: Sequence[Any],
    sweep_results: Sequence[Any],
    started: float,
) -> str:
    """Table 2's files into ``out`` (the staged folder) from the results in case order; returns the report."""
    from benchmarks.runinfo import write_config, write_csv

    rows = [row for r, _ in results for row in r]
    cases = table_cases(experiments, payloads, args.seeds, args.noise, names, args.exp3_start)
    series = {(c.experiment, c.payload): s for c, (_, s) in zip(cases, results) if s is not None}
    write_csv(out / "table2.csv", rows)
    summary = summarise(rows)
    write_csv(out / "table2_summary.csv", summary)
    figures = plot_figures(series, names, out)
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
            "\n\nNoise sweep: median 5 % convergence time (s) against the strain-gauge noise σ (the bias "
            "scales with it), payload m2, (converged/seeds) when not all converged:\n\n"
            + sweep_table(sweep_summary, names)
        )
    elapsed = time.perf_counter() - started
    text = (
        f"# Table 2 reproduction\n\nConvergence time (s) to within 10/5/2 % of the payload, staying within to the "
        f"end of the window (exp1, exp3: 3 s; exp2: 8 s), from the estimator's start (t = 0; in exp3 "
        f"{'the hammer hit at 0.2 s' if args.exp3_start == 'hit' else 't = 0, at rest before the hit'}): median "
        f"[interquartile range] over {args.seeds} seeds, (converged/seeds) when not all converged. "
        f"Drive: servo; strain-gauge noise scale {args.noise:g}.\n\n"
        + markdown_table(rows, names)
        + "\n\nFinal relative error (median of |error|) and bias (mean signed error) at the end of the window:\n\n"
        + error_table(rows, names)
        + sweep_text
        + f"\n\nMade by `flexarm {' '.join(_argv(args))}` in {elapsed:.0f} s.\n"
    )
    (out / "table2.md").write_text(text)
    write_config(
        out,
        args,
        estimators=list(names),
        experiments=list(experiments),
        payloads=list(payloads),
        elapsed_s=round(time.perf_counter() - started, 1),
        executor=executor_from_args(args).describe(),
        figures=[p.name for p in figures] + ([sweep_path.name] if sweep_path else []),
    )
    return (
        text
        + f"\nwrote {args.out}/table2.md, table2.csv, table2_summary.csv, config.json and {len(figures)} figures"
        + (", sweep_noise.png" if sweep_path else "")
    )


def _available() -> tuple[str, ...]:
    import estimators

    return tuple(estimators.available())


def _argv(args: argparse.Namespace) -> list[str]:
    parts = ["table2", "--estimators", args.estimators, "--seeds", str(args.seeds), "--jobs", str(args.jobs)]
    if args.scheduler:
        parts += ["--scheduler", args.scheduler]
    if args.experiments != ",".join(EXPERIMENTS):
        parts += ["--experiments", args.experiments]
    if args.payloads != ",".join(PAYLOADS):
        parts += ["--payloads", args.payloads]
    if args.noise != 1.0:
        parts += ["--noise", f"{args.noise:g}"]
    if args.exp3_start != "hit":
        parts += ["--exp3-start", args.exp3_start]
    if args.sweep_noise:
        parts.append("--sweep-noise")
    return parts
