"""The report of ``flexarm table2``: Table 2 as Markdown beside the paper's, Figures 3-8, the files.

:mod:`benchmarks.table2` runs the cases and computes the rows, summaries and tests
(:class:`benchmarks.table2.Tables`); this module only shows them: the Markdown tables
(:func:`markdown_table`, :func:`paper_match`, :func:`pair_table`, :func:`error_table`,
:func:`sweep_table`), the figures (:func:`plot_figures`, :func:`plot_sweep`) and the files of a run
(:func:`write_outputs`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.command import write_report
from benchmarks.paper import EXPERIMENTS, PAYLOADS, THRESHOLDS, WINDOWS, cell_time, paper_time
from benchmarks.runinfo import write_csv, write_figure
from benchmarks.stats import median_ci
from flexarm_env import SensorParams

SENSOR_FIGURES = {"exp1": 3, "exp2": 5, "exp3": 7}  # paper figure numbers; estimates are +1


# ---------------------------------------------------------------------------- tables
def _cell(times: np.ndarray) -> str:
    """Median [95 % bootstrap interval] over seeds, (converged/seeds) when not all converged."""
    ok = times[np.isfinite(times)]
    if ok.size == 0:
        return f"never (0/{times.size})"
    text = median_ci(times).text()
    if ok.size < times.size:
        text += f" ({ok.size}/{times.size})"
    return text


def markdown_table(rows: list[dict[str, Any]], estimator_names: Sequence[str], measure: str = "raw") -> str:
    """Table 2 shaped like the paper's (one tier's rows): payload × estimator, columns experiment × threshold.

    ``measure`` (:data:`benchmarks.table2.MEASURES`): ``raw``, the times of the raw fit, beside the
    paper's row; ``valid``, the times of the valid-gated estimate (no paper row: the paper's
    estimator has no ``valid``).
    """
    rows = [r for r in rows if r["measure"] == measure]
    experiments = [e for e in EXPERIMENTS if any(r["experiment"] == e for r in rows)]
    payloads = [p for p in PAYLOADS if any(r["payload"] == p for r in rows)]
    kg = {r["payload"]: r["payload_kg"] for r in rows}
    header = ["payload", "estimator"] + [f"{e} {int(t * 100)}%" for e in experiments for t in THRESHOLDS]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    groups: dict[tuple[str, str, str, float], list[float]] = {}
    for r in rows:
        groups.setdefault((r["estimator"], r["experiment"], r["payload"], r["threshold"]), []).append(r["time_s"])
    for pay in payloads:
        if "algebraic" in estimator_names and measure == "raw":
            cells = [f"{paper_time(pay, e, t):.3f}" for e in experiments for t in THRESHOLDS]
            lines.append(f"| {pay} ({kg[pay]:.3f} kg) | **paper** (algebraic, rig) | " + " | ".join(cells) + " |")
        for est in estimator_names:
            cells = [
                _cell(np.array(groups.get((est, e, pay, t), []), dtype=float)) for e in experiments for t in THRESHOLDS
            ]
            lines.append(f"| {pay} ({kg[pay]:.3f} kg) | {est} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def paper_match(rows: list[dict[str, Any]]) -> str:
    """How close the algebraic estimator's raw-fit medians come to the paper's cells (the calibration's figures)."""
    rows = [r for r in rows if r["measure"] == "raw"]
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


def pair_table(tests: list[dict[str, Any]], estimator_names: Sequence[str], measure: str = "raw") -> str:
    """How many cells of :func:`benchmarks.table2.significance`'s tests of ``measure`` each estimator of a pair
    is faster in."""
    tests = [t for t in tests if t["measure"] == measure]
    pairs = [(a, b) for i, a in enumerate(estimator_names) for b in estimator_names[i + 1 :]]
    lines = ["| pair | a faster | b faster | no significant difference |", "|---|---|---|---|"]
    for a, b in pairs:
        sel = [t for t in tests if (t["a"], t["b"]) == (a, b)]
        faster = sum(t["significant"] and t["median_difference_s"] < 0 for t in sel)
        slower = sum(t["significant"] and t["median_difference_s"] > 0 for t in sel)
        lines.append(f"| {a} (a) vs {b} (b) | {faster} | {slower} | {len(sel) - faster - slower} |")
    return "\n".join(lines)


def error_table(rows: list[dict[str, Any]], estimator_names: Sequence[str]) -> str:
    """Final relative error (median of |error|) and bias (mean signed error) of the raw fit per cell, in %."""
    rows = [r for r in rows if r["measure"] == "raw"]
    experiments = [e for e in EXPERIMENTS if any(r["experiment"] == e for r in rows)]
    payloads = [p for p in PAYLOADS if any(r["payload"] == p for r in rows)]
    header = ["payload", "estimator"] + [f"{e} final |err| / bias" for e in experiments]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for pay in payloads:
        for est in estimator_names:
            cells = []
            for e in experiments:
                cell = (est, e, pay, THRESHOLDS[0])
                errors = np.array(
                    [
                        r["final_error"]
                        for r in rows
                        if (r["estimator"], r["experiment"], r["payload"], r["threshold"]) == cell
                    ],
                    dtype=float,
                )
                cells.append(f"{100 * np.median(np.abs(errors)):.2f} % / {100 * np.mean(errors):+.2f} %")
            lines.append(f"| {pay} | {est} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def sweep_table(summary: list[dict[str, Any]], estimator_names: Sequence[str]) -> str:
    """Median 5 % convergence time (s) against the strain-gauge noise σ, payload m2."""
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
ESTIMATE_COLUMNS = [
    *("preset", "experiment", "payload", "payload_kg", "seed", "estimator"),
    *("t", "mass", "std", "valid", "raw_mass"),
]


def estimate_rows(series: dict[str, dict[tuple[str, str], dict[str, Any]]]) -> Iterator[dict[str, Any]]:
    """The data of Figs. 4/6/8, tidy: one row per tier, experiment, payload, estimator and sample.

    ``t`` is the recording's time (s), for its samples from the estimator's start on (in exp3, by
    default, from the hammer hit); ``mass`` and ``std`` (its standard error) in kg, as
    :func:`estimators.run` returns them (NaN before the first valid estimate); ``valid`` 0/1;
    ``raw_mass`` the raw fit (kg, held over rejected samples; NaN before the fit has one).
    """
    for preset, by_case in series.items():
        for (exp, pay), s in by_case.items():
            payload_kg = float(s["payload"][0])
            for name, (mass, std, valid, raw) in s["est"].items():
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
                        "raw_mass": float(raw[k]),
                    }


def plot_figures(
    series: dict[tuple[str, str], dict[str, Any]],
    estimator_names: Sequence[str],
    out: Path,
    suffix: str = "",
    tier: str = "paper",
) -> list[Path]:
    """Paper Figs. 3/5/7 (θm and Γ for m2) and 4/6/8 (estimates of the three payloads with bands), one tier.

    Each valid estimate m̂ is drawn with its shaded m̂ ± 2·std band (where finite), and the raw fit
    (what Table 2 times) as a thin dotted line, over the fixed ±2/5/10 % bands around the true payload.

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
                mass, std, valid, raw = sp["est"][name]
                ax.plot(sp["t_est"], raw, color=colors[p], lw=0.6, ls=":", gid=f"{name}:{p}:raw")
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
        fig.suptitle(
            f"Fig. {fig_no + 1} ({exp}, tier {tier}): payload estimation, valid m̂ ± 2σ shaded, raw fit dotted, "
            "bands ±2/5/10 %",
            fontsize=9,
        )
        paths.append(write_figure(fig, out / f"fig{fig_no + 1}_{exp}_estimates{suffix}.png"))
    return paths


def plot_sweep(summary: list[dict[str, Any]], estimator_names: Sequence[str], out: Path) -> Path:
    """Median 5 % convergence time against strain-gauge noise, per estimator and experiment."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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


# ---------------------------------------------------------------------------- files
def write_outputs(
    out: Path,
    args: Any,
    names: Sequence[str],
    tiers: Sequence[str],
    experiments: Sequence[str],
    payloads: Sequence[str],
    tables: Any,
    started: float,
) -> str:
    """Table 2's files into ``out`` (the staged folder); returns the report.

    Parameters
    ----------
    out : Path
        The staged output folder.
    args : benchmarks.table2.Config
        The command's config.
    names, tiers, experiments, payloads : sequence of str
        What ran: the estimators, the tiers, the experiments and the payloads.
    tables : benchmarks.table2.Tables
        The rows, summaries and tests computed from the results.
    started : float
        ``time.perf_counter()`` when the command started (s).
    """
    rows, series = tables.rows, tables.series
    write_csv(out / "table2.csv", rows)
    if args.estimates:
        write_csv(out / "table2_estimates.csv", estimate_rows(series), ESTIMATE_COLUMNS)
    write_csv(out / "table2_summary.csv", tables.summary)
    figures: list[Path] = []
    sections, tests = [], []
    for tier in tiers:
        tier_rows = [r for r in rows if r["preset"] == tier]
        figures += plot_figures(series.get(tier, {}), names, out, "" if tier == "paper" else f"_{tier}", tier)
        cell_tests = tables.tests[tier]
        tests += [{"preset": tier, **t} for t in cell_tests]
        match = paper_match(tier_rows) if "algebraic" in names else ""
        pairs = {
            measure: (
                "\n\nPairwise differences, cells where one estimator is significantly faster (paired over the seeds: "
                "Wilcoxon signed-rank, Holm-corrected over the tier's cells and pairs, 5 %):\n\n"
                + pair_table(cell_tests, names, measure)
                if len(names) > 1
                else ""
            )
            for measure in ("raw", "valid")
        }
        sections.append(
            f"## Tier `{tier}`\n\n### Table 2: the raw fit, as the paper measured\n\n"
            + markdown_table(tier_rows, names)
            + (f"\n\n{match}" if match else "")
            + pairs["raw"]
            + "\n\n### Time to a valid estimate within the band\n\nThe same, for the estimate a consumer of "
            "`valid` has: `valid` holds and the mass is within the band to the end of the window.\n\n"
            + markdown_table(tier_rows, names, "valid")
            + pairs["valid"]
            + "\n\n### Final error\n\nFinal relative error of the raw fit (median of |error|) and bias (mean "
            "signed error) at the end of the window:\n\n" + error_table(tier_rows, names)
        )
    if tests:
        write_csv(out / "table2_significance.csv", tests)
    sweep_path, sweep_text = None, ""
    if args.sweep_noise:
        sweep_summary = tables.sweep_summary
        write_csv(out / "sweep_noise.csv", tables.sweep_rows)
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
        f"tier's own. Table 2 times the estimator's raw fit (`Estimate.raw_mass`, held over rejected samples), "
        f"which the paper's estimator outputs (it has no `valid`); the second table times the valid-gated "
        f"estimate.\n\n" + "\n\n".join(sections) + sweep_text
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
