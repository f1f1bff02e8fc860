"""``flexarm calibrate``: fit the rig tier's free values to the paper's Table 2.

The paper gives no figure for the beam's own mass, the gear's backlash or the strain-gauge
channel's noise and drift; Table 2 gives 27 convergence times of the algebraic estimator on the
real rig. This command fits at most four plant values so that the simulated rig's 27 times match
the paper's, by least squares on the log times (``scipy.optimize.least_squares``, trust region
with bounds, finite differences of ``--diff-step`` in the log parameters), over a seeded Monte
Carlo (the same seeds at every evaluation: common random numbers). The estimators keep their
defaults: what is fitted is the plant, never the estimator.

A cell's simulated time is the median over ``--seeds`` seeds of the convergence time of
:mod:`benchmarks.table2`'s Table 2: the algebraic estimator's raw fit, as the paper measured its
estimator (it starts at t = 0, at the hammer hit in exp3; within the band to the end of the
recording); a cell where fewer than half the seeds converge counts as
converging at the end of the recording (its residual is ``ln(T_end / t_paper)``).

Outputs in ``--out``: ``calibration.md`` (the fitted values, the per-cell table and the bar to
beat: today's strain-gauge noise alone, scaled), ``calibration.csv`` (per cell), ``fit.csv``
(every evaluation), ``sensitivity.csv`` (each fitted value moved by ×0.5 and ×2 from the fit),
``config.json`` and ``calibration.png``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

import estimators
from benchmarks.argtypes import UsageError, comma_list, out_dir, positive_int, seed_count
from benchmarks.convergence import convergence_time, held
from benchmarks.dataclass_args import option
from benchmarks.paper import TABLE2, THRESHOLDS, WINDOWS, cell_time, estimator_start
from benchmarks.runinfo import staged_output, write_config, write_csv, write_figure
from flexarm_env import presets, record_batch

EXPERIMENTS = ("exp1", "exp2", "exp3")
PAYLOADS = ("m1", "m2", "m3")
#: The values fitted by default, with their bounds (SI units): strain-gauge noise (N·m), tare drift
#: (N·m/√s), beam mass (kg), gear backlash (rad).
DEFAULT_PARAMETERS = ("sensors.torque_noise_std", "sensors.torque_drift", "link.beam_mass", "motor.backlash")
BOUNDS = {
    "sensors.torque_noise_std": (0.005, 2.0),
    "sensors.torque_drift": (1e-4, 1.0),
    "sensors.torque_bias_std": (1e-4, 1.0),
    "sensors.mains_amplitude": (1e-4, 1.0),
    "link.beam_mass": (0.02, 1.6),
    "motor.backlash": (1e-4, 0.05),
    "motor.gear_stiffness": (1e3, 1e6),
}
#: The bar to beat: today's strain-gauge noise and bias scaled, nothing else changed.
NOISE_SCALES = (16.0, 32.0, 48.0)


@dataclass(frozen=True)
class Metrics:
    """How close 27 simulated cells are to the paper's."""

    within_2x: int
    within_1_5x: int
    geometric_mean_ratio: float
    large_over_quasistatic: float
    #: The cells of that ratio (5 % band) that never converge, ``"exp3 m1"`` …: the ratio is then NaN.
    never_5pct: tuple[str, ...] = ()

    def row(self) -> dict[str, Any]:
        """As CSV columns."""
        return {
            "within_2x": self.within_2x,
            "within_1_5x": self.within_1_5x,
            "geometric_mean_ratio": round(self.geometric_mean_ratio, 4),
            "exp12_over_exp3_5pct": round(self.large_over_quasistatic, 3),
            "never_5pct": ";".join(self.never_5pct),
        }


def ratio_text(ratio: float, never: Sequence[str], bold: bool = False) -> str:
    """The exp1/2 ÷ exp3 ratio as a table cell: ``"2.3"``, or which cells never converge when it has no value."""
    if math.isfinite(ratio):
        text = f"{ratio:.1f}"
        return f"**{text}**" if bold else text
    if never:
        return f"– ({', '.join(never)} never)"
    return "–"


def cells() -> list[tuple[str, str, float]]:
    """Table 2's 27 cells: (experiment, payload, threshold)."""
    return [(e, p, t) for e in EXPERIMENTS for p in PAYLOADS for t in THRESHOLDS]


def paper(cell: tuple[str, str, float]) -> float:
    """The paper's time (s) of a cell."""
    exp, pay, thr = cell
    return TABLE2[pay][exp][THRESHOLDS.index(thr)]


def convergence_times(
    config: Any, seeds: int, estimator: str = "algebraic"
) -> dict[tuple[str, str, float], np.ndarray]:
    """Per-seed convergence times (s; NaN: never) of every cell's raw fit, on the plant of ``config``.

    All 9 experiment × payload cases and their seeds run as one batch of the vector env.
    """
    cases = [(exp, pay, seed) for exp in EXPERIMENTS for pay in PAYLOADS for seed in range(seeds)]
    recordings = record_batch(cases, config=config)
    out: dict[tuple[str, str, float], list[float]] = {}
    for (exp, pay, _), rec in zip(cases, recordings):
        start = estimator_start(rec.scenario)
        keep = rec.t >= start - 1e-9
        t = rec.t[keep] - start
        est = estimators.run(estimators.make(estimator), t, rec.theta_m[keep], rec.torque[keep])
        raw = held(est.raw_mass)  # Table 2's measure: the raw fit (benchmarks.table2.MEASURES)
        for thr in THRESHOLDS:
            tc = convergence_time(t, raw, np.isfinite(raw), rec.payload[keep], thr, (0.0, float(t[-1])))
            out.setdefault((exp, pay, thr), []).append(tc)
    return {cell: np.array(v) for cell, v in out.items()}


def residuals(medians: dict[tuple[str, str, float], float], window: dict[str, float]) -> np.ndarray:
    """``ln(sim / paper)`` per cell; a cell that does not converge counts at the end of its window."""
    out = []
    for cell in cells():
        value = medians[cell]
        if not math.isfinite(value):
            value = window[cell[0]]
        out.append(math.log(value / paper(cell)))
    return np.array(out)


def metrics(medians: dict[tuple[str, str, float], float], window: dict[str, float]) -> Metrics:
    """The issue's four figures of merit for 27 simulated cells."""
    r = residuals(medians, window)
    large = [medians[(e, p, 0.05)] for e in ("exp1", "exp2") for p in PAYLOADS]
    quasi = [medians[("exp3", p, 0.05)] for p in PAYLOADS]
    ratio = float(np.mean(large) / np.mean(quasi)) if np.all(np.isfinite(large + quasi)) else math.nan
    never = tuple(f"{e} {p}" for e in EXPERIMENTS for p in PAYLOADS if not math.isfinite(medians[(e, p, 0.05)]))
    return Metrics(
        int(np.sum(np.abs(r) <= math.log(2.0))),
        int(np.sum(np.abs(r) <= math.log(1.5))),
        float(np.exp(np.mean(np.abs(r)))),
        ratio,
        never,
    )


def evaluate(config: Any, seeds: int) -> tuple[dict[tuple[str, str, float], float], Metrics]:
    """Cell medians and metrics of one plant."""
    times = convergence_times(config, seeds)
    medians = {cell: cell_time(v) for cell, v in times.items()}
    return medians, metrics(medians, WINDOWS)


# ---------------------------------------------------------------------------- the fit
def fit(
    base: Any,
    names: Sequence[str],
    seeds: int,
    max_evaluations: int,
    diff_step: float,
    log: list[dict[str, Any]],
    progress: bool = True,
) -> tuple[Any, Any]:
    """Least squares on the log times over the log parameters; returns the fitted config and scipy's result."""
    lo = np.log([BOUNDS[n][0] for n in names])
    hi = np.log([BOUNDS[n][1] for n in names])
    x0 = np.clip(np.log([max(float(base.value(n)), BOUNDS[n][0]) for n in names]), lo, hi)
    cache: dict[tuple[float, ...], np.ndarray] = {}

    def config_at(x: np.ndarray) -> Any:
        return base.with_values(dict(zip(names, np.exp(x).tolist())))

    def fun(x: np.ndarray) -> np.ndarray:
        key = tuple(np.round(x, 12))
        if key not in cache:
            started = time.perf_counter()
            medians, m = evaluate(config_at(x), seeds)
            cache[key] = residuals(medians, WINDOWS)
            row = {
                "evaluation": len(log),
                **dict(zip(names, np.exp(x).tolist())),
                **m.row(),
                "cost": 0.5 * float(np.sum(cache[key] ** 2)),
                "seconds": round(time.perf_counter() - started, 1),
            }
            log.append(row)
            if progress:
                print(
                    " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()), flush=True
                )
        return cache[key]

    result = least_squares(fun, x0, bounds=(lo, hi), diff_step=diff_step, max_nfev=max_evaluations, x_scale=1.0)
    best = min(log, key=lambda r: r["cost"])
    return base.with_values({n: best[n] for n in names}), result


# ---------------------------------------------------------------------------- command
@dataclass(frozen=True)
class Config:
    """``flexarm calibrate``: which free plant values to fit, from which tier, with how many evaluations.

    Parameters
    ----------
    seeds : int
        Seeds per cell of Table 2 (at most 10000).
    params : str
        Comma list of the dotted parameters to fit, at most 4.
    start : str
        The tier to start from.
    max_evaluations : int
        Plant evaluations of the least-squares fit.
    diff_step : float
        Finite-difference step of the fit, in log parameters, in (0, 1).
    no_fit : bool
        Evaluate the start tier only (and the noise-only bar).
    out : Path
        Output folder.
    """

    seeds: int = option(5, parse=seed_count)
    params: str = ",".join(DEFAULT_PARAMETERS)
    start: str = "rig"
    max_evaluations: int = option(40, parse=positive_int)
    diff_step: float = 0.15
    no_fit: bool = False
    out: Path = option(Path("runs/calibrate"), parse=out_dir, recorded=False)


def run(args: Config) -> int:
    """Fit (or evaluate) the start tier against Table 2, write the files, print the report."""
    try:
        base = presets.get(args.start)
    except ValueError as err:
        raise UsageError(f"--start: {err}") from None
    names = comma_list(args.params, "params", sorted(BOUNDS))  # each fitted once: least squares fits one value
    if len(names) > 4:
        raise UsageError(f"--params takes 1 to 4 parameters, got {args.params!r}")
    if not (math.isfinite(args.diff_step) and 0 < args.diff_step < 1):
        raise UsageError(f"--diff-step must be in (0, 1), got {args.diff_step!r}")
    with staged_output(args.out) as stage:
        text = _calibrate(args, names, base, stage)
    print(text)
    return 0


def _calibrate(args: Config, names: tuple[str, ...], base: Any, out: Path) -> str:
    """The whole calibration, its files written into ``out`` (the staged folder); returns the report."""
    started = time.perf_counter()
    # The bar to beat: the paper plant with today's strain-gauge noise and bias scaled.
    paper_cfg = presets.get("paper")
    bar = []
    for scale in NOISE_SCALES:
        s = paper_cfg.sensors
        cfg = paper_cfg.with_values(
            {
                "sensors.torque_noise_std": s.torque_noise_std * scale,
                "sensors.torque_bias_std": s.torque_bias_std * scale,
            }
        )
        _, m = evaluate(cfg, args.seeds)
        bar.append({"noise_scale": scale, "torque_noise_std": s.torque_noise_std * scale, **m.row()})
    log: list[dict[str, Any]] = []
    if args.no_fit:
        fitted = base
    else:
        fitted, _ = fit(base, names, args.seeds, args.max_evaluations, args.diff_step, log)
    medians, fitted_metrics = evaluate(fitted, args.seeds)
    rows = []
    for cell in cells():
        exp, pay, thr = cell
        rows.append(
            {
                "experiment": exp,
                "payload": pay,
                "threshold": thr,
                "paper_s": paper(cell),
                "sim_s": medians[cell],
                "ratio": medians[cell] / paper(cell) if math.isfinite(medians[cell]) else math.nan,
            }
        )
    write_csv(out / "calibration.csv", rows)
    if log:
        write_csv(out / "fit.csv", log)
    sensitivity = []
    for name in names:
        for factor in (0.5, 2.0):
            value = float(np.clip(fitted.value(name) * factor, *BOUNDS[name]))
            _, m = evaluate(fitted.with_values({name: value}), args.seeds)
            sensitivity.append({"parameter": name, "factor": factor, "value": value, **m.row()})
    write_csv(out / "sensitivity.csv", sensitivity)
    write_csv(out / "noise_bar.csv", bar)
    figure = _plot(rows, out)
    elapsed = time.perf_counter() - started
    text = _markdown(names, fitted, fitted_metrics, rows, bar, sensitivity, args, elapsed)
    (out / "calibration.md").write_text(text)
    write_config(
        out,
        args,
        fitted={n: fitted.value(n) for n in names},
        metrics=fitted_metrics.row(),
        elapsed_s=round(elapsed, 1),
        figures=[figure.name],
    )
    return text


def _markdown(names, fitted, m, rows, bar, sensitivity, args, elapsed) -> str:
    lines = ["# Calibration of the rig tier against Table 2", ""]
    what = "Values evaluated (`--no-fit`: the start preset's, not refitted)" if args.no_fit else "Fitted values"
    label = "preset" if args.no_fit else "fitted"
    lines += [f"{what}:", "", "| parameter | value |", "|---|---|"]
    lines += [f"| `{n}` | {fitted.value(n):.4g} |" for n in names]
    lines += [
        "",
        "| | cells within 2× | within 1.5× | geometric-mean ratio | exp1/2 ÷ exp3 at 5 % |",
        "|---|---|---|---|---|",
    ]
    for b in bar:
        lines.append(
            f"| paper plant, noise ×{b['noise_scale']:g} (σ = {b['torque_noise_std']:.2g} N·m) | {b['within_2x']}/27 | "
            f"{b['within_1_5x']}/27 | {b['geometric_mean_ratio']:.2f} | {_bar_ratio(b)} |"
        )
    lines.append(
        f"| **rig, {label}** | **{m.within_2x}/27** | **{m.within_1_5x}/27** | **{m.geometric_mean_ratio:.2f}** | "
        f"{ratio_text(m.large_over_quasistatic, m.never_5pct, bold=True)} |"
    )
    lines += ["", "Per cell (s), median over seeds; ratio = sim / paper:", ""]
    lines += ["| experiment | payload | threshold | paper | sim | ratio |", "|---|---|---|---|---|---|"]
    for r in rows:
        sim = f"{r['sim_s']:.3f}" if math.isfinite(r["sim_s"]) else "never"
        ratio = f"{r['ratio']:.2f}" if math.isfinite(r["ratio"]) else "–"
        cell = f"| {r['experiment']} | {r['payload']} | {int(100 * r['threshold'])} % | {r['paper_s']:.3f}"
        lines.append(f"{cell} | {sim} | {ratio} |")
    lines += ["", "Sensitivity (each fitted value ×0.5 and ×2, the others at the fit):", ""]
    lines += [
        "| parameter | factor | value | within 2× | within 1.5× | geometric-mean ratio | exp1/2 ÷ exp3 |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in sensitivity:
        lines.append(
            f"| `{s['parameter']}` | ×{s['factor']:g} | {s['value']:.4g} | {s['within_2x']}/27 | "
            f"{s['within_1_5x']}/27 | {s['geometric_mean_ratio']:.2f} | {_bar_ratio(s)} |"
        )
    lines += [
        "",
        f"Made by `flexarm calibrate --seeds {args.seeds} --params {','.join(names)} --start {args.start}"
        f"{' --no-fit' if args.no_fit else f' --max-evaluations {args.max_evaluations}'}` "
        f"in {elapsed:.0f} s.",
    ]
    return "\n".join(lines) + "\n"


def _bar_ratio(row: dict[str, Any]) -> str:
    """:func:`ratio_text` of a row of :meth:`Metrics.row`."""
    return ratio_text(row["exp12_over_exp3_5pct"], [c for c in row["never_5pct"].split(";") if c])


def _plot(rows: list[dict[str, Any]], out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 3.8))
    labels = [f"{r['experiment']} {r['payload']} {int(100 * r['threshold'])}%" for r in rows]
    ratios = [r["ratio"] if math.isfinite(r["ratio"]) else np.nan for r in rows]
    ax.bar(
        range(len(rows)),
        ratios,
        color=["C0" if r["experiment"] == "exp1" else "C1" if r["experiment"] == "exp2" else "C2" for r in rows],
    )
    for y in (0.5, 1 / 1.5, 1.0, 1.5, 2.0):
        ax.axhline(y, color="k", lw=0.6 if y != 1.0 else 1.2, ls="--" if y != 1.0 else "-")
    ax.set_yscale("log")
    ax.set_xticks(range(len(rows)), labels, rotation=90, fontsize=7)
    ax.set_ylabel("simulated / paper time")
    ax.set_title("Table 2 cells on the calibrated rig tier (dashed: ×1.5 and ×2)")
    return write_figure(fig, out / "calibration.png")
