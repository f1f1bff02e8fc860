"""The report of ``flexarm vibration``: the Markdown tables, the figures and the files of a run.

:mod:`benchmarks.vibration` runs the episodes and computes the rows, summaries, scores, tests and
aggregates (:class:`benchmarks.vibration.Tables`); this module only shows them: the tables
(:func:`markdown_table`, :func:`score_table`, :func:`aggregate_table`, :func:`pair_table`,
:func:`failure_table`), the figures (:func:`plot_traces`, :func:`plot_profiles`) and the files
(:func:`write_outputs`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.command import write_report
from benchmarks.rollout import Episode
from benchmarks.runinfo import write_csv, write_figure
from benchmarks.stats import Interval
from benchmarks.vibration_metrics import COMPARED, METRICS, SCORED


# ---------------------------------------------------------------------------- tables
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


def aggregate_table(
    agg: Any, methods: Sequence[str], preset: str, tasks: int, runs: int
) -> tuple[list[dict[str, Any]], str]:
    """The tidy rows and the Markdown table of a tier's aggregate (:func:`benchmarks.stats.aggregate`'s result)."""
    tidy: list[dict[str, Any]] = []
    lines = [
        f"Aggregate over {tasks} tasks (scenario × metric) and {runs} seeds (rliable; 95 % stratified "
        "bootstrap): interquartile mean of the normalized scores, and the probability that the row's controller "
        "scores above the column's on a task:",
        "",
        "| controller | IQM | " + " | ".join(f"P(> {m})" for m in methods) + " |",
        "|---|---|" + "---|" * len(methods),
    ]
    for m in methods:
        iqm = agg.iqm[m]
        tidy.append({"preset": preset, "controller": m, "statistic": "iqm", "versus": "", **_interval(iqm)})
        cells = []
        for other in methods:
            if other == m:
                cells.append("–")
                continue
            p = agg.improvement[m, other]
            tidy.append(
                {"preset": preset, "controller": m, "statistic": "p_improvement", "versus": other, **_interval(p)}
            )
            cells.append(p.text(2))
        lines.append(f"| {m} | {iqm.text(2)} | " + " | ".join(cells) + " |")
    return tidy, "\n".join(lines)


def _interval(x: Any) -> dict[str, float]:
    return {"value": x.value, "ci_low": x.low, "ci_high": x.high}


def pair_table(tests: list[dict[str, Any]], names: Sequence[str]) -> str:
    """Per pair of controllers, on how many (scenario, metric) cells each is significantly better (lower),
    and on how many they cannot be told apart (:func:`benchmarks.vibration.significance`'s tests)."""
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1 :]]
    lines = ["| a | b | a better | b better | not told apart |", "|---|---|---|---|---|"]
    for a, b in pairs:
        sel = [t for t in tests if (t["a"], t["b"]) == (a, b)]
        if not sel:
            continue
        better = sum(t["significant"] and t["median_difference"] < 0 for t in sel)
        worse = sum(t["significant"] and t["median_difference"] > 0 for t in sel)
        lines.append(f"| {a} | {b} | {better} | {worse} | {len(sel) - better - worse} |")
    return "\n".join(lines)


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


# ---------------------------------------------------------------------------- figures
def plot_traces(label: str, traces: dict[str, Episode], out: Path, preset: str = "paper") -> Path:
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


def plot_profiles(agg: Any, preset: str, tasks: int, runs: int, out: Path) -> Path:
    """The performance profiles of a tier's aggregate, drawn to ``out/vibration_<tier>_profiles.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4))
    for m, (share, low, high) in agg.profile.items():
        line = ax.plot(agg.thresholds, share, label=m)[0]
        ax.fill_between(agg.thresholds, low, high, color=line.get_color(), alpha=0.2, lw=0)
    ax.set_xlabel("normalized score τ (1: the oracle, 0: open loop)")
    ax.set_ylabel("share of runs scoring > τ")
    ax.set_title(f"tier {preset}: performance profiles over {tasks} tasks × {runs} seeds")
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=8)
    return write_figure(fig, out / f"vibration_{preset}_profiles.png")


# ---------------------------------------------------------------------------- files
def write_outputs(
    out: Path,
    args: Any,
    names: Sequence[str],
    scenarios: Sequence[str],
    tables: Any,
    started: float,
    tiers: Sequence[str] = ("paper",),
) -> str:
    """The benchmark's files into ``out`` (the staged folder); returns the report.

    Parameters
    ----------
    out : Path
        The staged output folder.
    args : benchmarks.vibration.Config
        The command's config.
    names, scenarios, tiers : sequence of str
        What ran: the controllers, the scenarios and the tiers.
    tables : benchmarks.vibration.Tables
        The rows, summaries, scores, tests and aggregates computed from the results.
    started : float
        ``time.perf_counter()`` when the command started (s).
    """
    rows, summary, score_rows = tables.rows, tables.summary, tables.score_rows
    write_csv(out / "vibration.csv", rows)
    write_csv(out / "vibration_summary.csv", summary)
    figures = [plot_traces(label, traces, out, preset) for label, preset, traces in tables.traces]
    if score_rows:
        write_csv(out / "vibration_scores.csv", score_rows)
    sections, tests, aggregates = [], [], []
    for tier in tiers:
        tier_rows = [r for r in rows if r["preset"] == tier]
        tier_tests = tables.tests[tier]
        tests += tier_tests
        tier_aggregate, aggregate_text, profile = tables.aggregates[tier]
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
                + pair_table(tier_tests, names)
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
