"""``flexarm sweep``: estimators and controllers across a grid of plant parameters and model errors.

::

    flexarm sweep --preset rig --grid sensors.torque_noise_std=0.1,0.4,1.6 \\
        --grid link.stiffness_error=-0.05,0,0.05 --estimators algebraic,rls,ekf --seeds 100

Each ``--grid PATH=v1,v2,...`` is an axis (:mod:`benchmarks.grid`): a dotted parameter path of the
preset's :class:`~flexarm_env.config.EnvConfig`, or ``PATH_error``, the fraction by which the
plant's ``PATH`` differs from the preset's while the estimators and controllers assume Table 1
(their model error). Every point of the grid (the axes' Cartesian product) runs the same seeds;
``--preset rig,hard`` runs the grid on each tier, and the rows then have a ``preset`` column.
An axis must be able to change every score that runs at its points (:data:`benchmarks.grid.ESTIMATORS`,
:data:`benchmarks.grid.CONTROLLERS`): the plant's ``link.*``, ``motor.*``, ``sensors.*``,
``faults.*`` and ``substeps`` for both, and for the controllers alone the closed loop's
``strain_limit``, ``offset_limit``, ``offset_rate`` and ``frame_skip``. Any other axis (the reward's
weights, the payload that ``--payloads`` and the scenarios set) is refused before anything runs.

- ``--estimators``: Table 2's metrics (:func:`benchmarks.table2.score_estimators`) on each
  ``--experiments`` × ``--payloads`` recording through the drive, open loop.
- ``--controllers``: the vibration benchmark's metrics (:mod:`benchmarks.vibration`) on each
  ``--scenarios`` episode in closed loop, averaged over the episode's moves.

Metrics per point, method, scenario and seed (``sweep.csv``, tidy: one row per metric):

==========================  ===================================================================  ======
metric                      definition                                                           unit
==========================  ===================================================================  ======
``convergence_time``        time from the estimator's start until its raw fit is within          s
                            ``--threshold`` of the payload, staying within to the end of the
                            window (Table 2's measure); a seed that never converges counts as
                            the whole window (censored; ``censored`` = 1)
``converged``               1 if it converged, else 0                                            1
``convergence_time_valid``  the same for the valid-gated estimate (``valid`` holds and the       s
                            mass is within the band to the end)
``converged_valid``         1 if that converged, else 0                                          1
``final_abs_error``         \\|m̂ − m\\| / m of the raw fit at the end of the window                %
vibration's metrics         ``residual_rms``, ``residual_peak``, ``settling_time`` (censored at    see
                            the window after the move), ``steady_error``, ``itae``,              vibration
                            ``peak_torque``, ``effort``: the mean over the episode's moves
==========================  ===================================================================  ======

``sweep_summary.csv`` and ``sweep.md`` give, per point, method, scenario and metric, the median
over seeds (the mean for ``converged``) with a 95 % confidence interval from a percentile
bootstrap over seeds (``scipy.stats.bootstrap``, 2000 resamples, seeded), and the number of
censored seeds. ``sweep_<metric>.png`` plots the statistic against the first axis, one line per
method with its interval shaded, one panel per scenario and per value of the other axes.

``table2 --sweep-noise`` is the one-axis grid of the strain-gauge noise scale (noise and tare bias
scaled together: :func:`benchmarks.table2.noise_point`) on the paper tier.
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

import estimators
from benchmarks.argtypes import UsageError, comma_list, fraction, out_dir, positive_int, seed_count, tiers
from benchmarks.command import run_command, write_report
from benchmarks.dataclass_args import command_line, option
from benchmarks.grid import CONTROLLERS, ESTIMATORS, Point, check_axes, check_scored, parse_axis, point_config, points
from benchmarks.parallel import CaseError, ExecutorOptions, check_rows, executor_from_args
from benchmarks.runinfo import write_csv, write_figure
from benchmarks.stats import CONFIDENCE, mean_ci, median_ci
from benchmarks.table2 import EXPERIMENTS, PAYLOADS, noise_free, score_estimators
from benchmarks.vibration import (
    DEFAULT_BAND,
    EXP1_PAYLOADS,
    METRICS,
    SCENARIOS,
    Case,
    _band,
    check_controllers,
    move_metrics,
    rollout,
)
from flexarm_env import record

ESTIMATOR_METRICS = {
    "convergence_time": "s",
    "converged": "1",
    "convergence_time_valid": "s",
    "converged_valid": "1",
    "final_abs_error": "%",
}
CENSORED = ("convergence_time", "convergence_time_valid", "settling_time")
MEAN_METRICS = ("converged", "converged_valid")
PLOTTED = ("convergence_time", "final_abs_error", "residual_rms", "settling_time", "steady_error")


@dataclass(frozen=True)
class SweepCase:
    """One recording or episode at one grid point, run by every method of its kind."""

    point: Point
    preset: str
    kind: str  # "estimator" or "controller"
    scenario: str  # an experiment (estimators) or a vibration label such as "exp1 m2"
    payload: str | float | None
    seed: int
    methods: tuple[str, ...]
    threshold: float = 0.05
    exp3_start: str = "hit"
    band: float = 1e-3
    scenario_kwargs: tuple[tuple[str, Any], ...] = ()
    tier_column: bool = False  # the rows name the preset: the sweep runs on several tiers


# ---------------------------------------------------------------------------- one case
def run_point(case: SweepCase) -> list[dict[str, Any]]:
    """Score every method of ``case`` on its grid point's plant: tidy rows (see the module doc)."""
    config = point_config(case.preset, case.point)
    axes: dict[str, Any] = {path: value for path, value in case.point}
    if case.tier_column:
        axes["preset"] = case.preset
    base = {**axes, "kind": case.kind, "scenario": case.scenario, "payload": case.payload, "seed": case.seed}
    rows: list[dict[str, Any]] = []

    def add(method: str, metric: str, value: float, unit: str, censored: bool = False) -> None:
        rows.append(
            {**base, "method": method, "metric": metric, "value": value, "unit": unit, "censored": int(censored)}
        )

    if case.kind == "estimator":
        try:
            rec = record(case.scenario, payload=case.payload, seed=case.seed, config=config)
        except RuntimeError as err:  # the plant of this point ends the recording (strain limit)
            raise CaseError(
                f"--grid {_point_text(case.point)}: {case.scenario} {case.payload} seed {case.seed}: {err}"
            ) from None
        scored, _ = score_estimators(
            rec, case.methods, case.exp3_start, thresholds=(case.threshold,), noise_free=noise_free(config)
        )
        for r in scored:  # Table 2's measure, the raw fit, and the time to a valid estimate within the band
            cap = r["window_end"] - r["estimator_start_s"]
            suffix = "" if r["measure"] == "raw" else "_valid"
            time = r["time_s"] if r["converged"] else cap
            add(r["estimator"], f"convergence_time{suffix}", time, "s", not r["converged"])
            add(r["estimator"], f"converged{suffix}", float(r["converged"]), "1")
            if r["measure"] == "raw":
                add(r["estimator"], "final_abs_error", 100.0 * abs(r["final_error"]), "%")
        return rows

    scenario_name = case.scenario.split()[0]  # "exp1 m2" -> exp1
    episode = Case(
        case.scenario, scenario_name, case.payload, (case.seed,), case.methods, case.band, case.scenario_kwargs
    )
    for spec in case.methods:
        try:
            trace, scenario = rollout(spec, episode, config=config)
        except ValueError as err:  # no design of the tier's model meets its margins at this point
            raise CaseError(f"--grid {_point_text(case.point)}: {spec}: {err}") from None
        moves = move_metrics(trace, scenario, case.band)
        for metric, unit in METRICS.items():
            values = [m[metric] for m in moves]
            censored = [not math.isfinite(v) for v in values]
            if metric in CENSORED:
                values = [m["te"] - m["t1"] if c else v for m, v, c in zip(moves, values, censored)]
            add(spec, metric, float(np.mean(values)), unit, any(censored))
    return rows


def _point_text(point: Point) -> str:
    return ", ".join(f"{path}={value:g}" for path, value in point)


#: What every row of a case's result holds (:func:`run_point`), besides the grid's axes.
ROW_KEYS = ("kind", "method", "scenario", "payload", "seed", "metric", "value", "unit", "censored")


def check_result(result: Any) -> None:
    """Raise ValueError unless ``result`` has the shape :func:`run_point` returns (a journaled result)."""
    check_rows(result, ROW_KEYS, ("seed", "value", "censored"))


# ---------------------------------------------------------------------------- statistics
def statistic(metric: str) -> str:
    """``"mean"`` for fractions (``converged``), else ``"median"``."""
    return "mean" if metric in MEAN_METRICS else "median"


def bootstrap_ci(values: np.ndarray, metric: str, seed: int = 0) -> tuple[float, float, float]:
    """The statistic of ``values`` over seeds (:func:`statistic`) and its 95 % bootstrap interval.

    :func:`benchmarks.stats.mean_ci` or :func:`benchmarks.stats.median_ci`; NaN for no values.
    """
    ci = (mean_ci if statistic(metric) == "mean" else median_ci)(values, seed)
    return ci.value, ci.low, ci.high


def summarise(rows: list[dict[str, Any]], axes: Sequence[str]) -> list[dict[str, Any]]:
    """Statistic, 95 % CI and counts per point, method, scenario and metric, over seeds."""
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for r in rows:
        key = (*(r[a] for a in axes), r["kind"], r["method"], r["scenario"], r["metric"])
        groups.setdefault(key, []).append(r)
    out = []
    for key, sel in groups.items():
        metric = key[-1]
        values = np.array([r["value"] for r in sel], dtype=float)
        finite = values[np.isfinite(values)]
        value, low, high = bootstrap_ci(finite, metric)
        out.append(
            {
                **dict(zip(axes, key)),
                "kind": key[len(axes)],
                "method": key[len(axes) + 1],
                "scenario": key[len(axes) + 2],
                "metric": metric,
                "unit": sel[0]["unit"],
                "statistic": statistic(metric),
                "value": value,
                "ci_low": low,
                "ci_high": high,
                "seeds": len(sel),
                "finite": int(finite.size),
                "censored": int(sum(r["censored"] for r in sel)),
            }
        )
    return out


def markdown(summary: list[dict[str, Any]], axes: Sequence[str]) -> str:
    """One table per metric: rows point × method, columns the scenarios; ``value [ci_low–ci_high]``."""
    parts = []
    for metric in dict.fromkeys(r["metric"] for r in summary):
        sel = [r for r in summary if r["metric"] == metric]
        scenarios = list(dict.fromkeys(r["scenario"] for r in sel))
        index = {(*(r[a] for a in axes), r["method"], r["scenario"]): r for r in sel}
        header = [*axes, "method", *scenarios]
        lines = [
            f"### {metric} ({sel[0]['unit']}): {sel[0]['statistic']} over seeds [95 % CI]",
            "",
            "| " + " | ".join(header) + " |",
            "|" + "---|" * len(header),
        ]
        for row_key in dict.fromkeys((*(r[a] for a in axes), r["method"]) for r in sel):
            cells = []
            for scen in scenarios:
                r = index.get((*row_key, scen))
                if r is None:
                    cells.append("")
                    continue
                text = f"{r['value']:.4g} [{r['ci_low']:.4g}–{r['ci_high']:.4g}]"
                if r["censored"]:
                    text += f" ({r['censored']}/{r['seeds']} censored)"
                cells.append(text)
            lines.append("| " + " | ".join(_value(v) for v in row_key) + " | ")
            lines[-1] += " | ".join(cells) + " |"
        parts.append("\n".join(lines))
    return "\n\n".join(parts)


def _value(v: Any) -> str:
    """An axis value for a table or a title: ``0.05`` for a number, the name of a tier."""
    return f"{v:g}" if isinstance(v, float) else str(v)


# ---------------------------------------------------------------------------- figures
def plot_metric(summary: list[dict[str, Any]], axes: Sequence[str], metric: str, out: Path) -> Path | None:
    """The statistic of ``metric`` against the first axis with its CI band, per method; None if absent."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sel = [r for r in summary if r["metric"] == metric]
    if not sel:
        return None
    x_axis, others = axes[0], list(axes[1:])
    scenarios = list(dict.fromkeys(r["scenario"] for r in sel))
    rests = list(dict.fromkeys(tuple(r[a] for a in others) for r in sel))
    methods = list(dict.fromkeys(r["method"] for r in sel))
    fig, grid = plt.subplots(
        len(rests), len(scenarios), figsize=(4.2 * len(scenarios), 3.2 * len(rests)), squeeze=False, sharex=True
    )
    for i, rest in enumerate(rests):
        for j, scen in enumerate(scenarios):
            ax = grid[i, j]
            for k, method in enumerate(methods):
                line = sorted(
                    (
                        r
                        for r in sel
                        if r["scenario"] == scen and r["method"] == method and tuple(r[a] for a in others) == rest
                    ),
                    key=lambda r: r[x_axis],
                )
                if not line:
                    continue
                x = [r[x_axis] for r in line]
                ax.plot(x, [r["value"] for r in line], "o-", color=f"C{k}", label=method, ms=4)
                ax.fill_between(x, [r["ci_low"] for r in line], [r["ci_high"] for r in line], color=f"C{k}", alpha=0.2)
            title = scen + "".join(f", {a}={_value(v)}" for a, v in zip(others, rest))
            ax.set_title(title, fontsize=8)
            ax.set_xlabel(x_axis, fontsize=8)
            ax.set_ylabel(f"{metric} ({sel[0]['unit']})", fontsize=8)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    fig.suptitle(f"{metric}: {sel[0]['statistic']} over seeds, {int(CONFIDENCE * 100)} % bootstrap CI", fontsize=10)
    return write_figure(fig, out / f"sweep_{metric}.png", dpi=90)


# ---------------------------------------------------------------------------- command
@dataclass(frozen=True)
class Config(ExecutorOptions):
    """``flexarm sweep``: the grid, what is scored at every point, and the seeds.

    Parameters
    ----------
    preset : str
        Comma list of the tiers the grid starts from; the grid runs on each (a preset column then
        tells them apart).
    grid : tuple of str
        An axis PATH=V1,V2,... (repeat the option for more): a parameter path
        (sensors.torque_noise_std, link.damping, motor.servo_bandwidth, ...) or PATH_error (the
        plant differs from the preset by that fraction, e.g. link.stiffness_error=-0.05,0,0.05).
    estimators : str, optional
        Comma list of the estimators to score; by default algebraic,rls,ekf when no controller is given.
    controllers : str, optional
        Comma list of the controller specs to score with vibration's metrics.
    experiments : str
        Estimators: a subset of exp1,exp2,exp3.
    payloads : str
        Estimators: Table 1 payloads.
    threshold : float
        Estimators: the convergence band, a fraction of the payload in (0, 1).
    scenarios : str
        Controllers: a subset of pick_and_place,exp1.
    cycles : int
        Controllers: pick-and-place cycles.
    band : float
        Controllers: the settling band on the tip error (mrad).
    seeds : int
        Seeds per point and scenario (at most 10000).
    out : Path
        Output folder.
    """

    preset: str = "paper"
    grid: tuple[str, ...] = option((), append=True, metavar="PATH=V1,V2")
    estimators: str | None = None
    controllers: str | None = None
    experiments: str = "exp1,exp2,exp3"
    payloads: str = "m2"
    threshold: float = option(0.05, parse=fraction)
    scenarios: str = "exp1"
    cycles: int = option(2, parse=positive_int)
    band: float = option(DEFAULT_BAND, parse=_band)
    seeds: int = option(10, parse=seed_count)
    out: Path = option(Path("runs/sweep"), parse=out_dir, recorded=False)


@dataclass(frozen=True)
class Plan:
    """A validated sweep: its axes and what runs at every point."""

    presets: tuple[str, ...]
    axes: tuple[tuple[str, tuple[Any, ...]], ...]
    estimators: tuple[str, ...]
    controllers: tuple[str, ...]
    experiments: tuple[str, ...]
    payloads: tuple[str, ...]
    scenarios: tuple[str, ...]
    seeds: int
    threshold: float
    cycles: int
    band: float

    def episodes(self) -> list[tuple[str, str | float | None, tuple[tuple[str, Any], ...]]]:
        """The controllers' episodes per seed: ``(label, payload, scenario_kwargs)``."""
        out: list[tuple[str, str | float | None, tuple[tuple[str, Any], ...]]] = []
        for scen in self.scenarios:
            if scen == "pick_and_place":
                out.append(("pick_and_place", None, (("cycles", self.cycles),)))
            else:
                out += [(f"exp1 {p}", p, ()) for p in EXP1_PAYLOADS]
        return out

    def columns(self) -> list[str]:
        """The columns that tell the grid's points apart: the axes, then ``preset`` for several tiers."""
        return [name for name, _ in self.axes] + (["preset"] if len(self.presets) > 1 else [])

    def cases(self) -> Iterator[SweepCase]:
        """Every case, streamed: tier × point × (experiment × payload | episode) × seed."""
        for preset in self.presets:
            yield from self._cases(preset)

    def _cases(self, preset: str) -> Iterator[SweepCase]:
        for point in points(self.axes):
            if self.estimators:
                for exp in self.experiments:
                    for pay in self.payloads:
                        for seed in range(self.seeds):
                            yield SweepCase(
                                point, preset, "estimator", exp, pay, seed, self.estimators, self.threshold,
                                tier_column=len(self.presets) > 1,
                            )  # fmt: skip
            if self.controllers:
                for label, payload, kwargs in self.episodes():
                    for seed in range(self.seeds):
                        yield SweepCase(
                            point, preset, "controller", label, payload, seed, self.controllers,
                            band=self.band, scenario_kwargs=kwargs, tier_column=len(self.presets) > 1,
                        )  # fmt: skip

    def total(self) -> int:
        n_points = math.prod(len(v) for _, v in self.axes)
        per_point = len(self.experiments) * len(self.payloads) * bool(self.estimators) + len(self.episodes()) * bool(
            self.controllers
        )
        return len(self.presets) * n_points * per_point * self.seeds


def plan_from_args(args: Config | argparse.Namespace) -> Plan:
    """Check every argument (before any output or worker); UsageError names the bad one."""
    presets = tiers(args.preset)
    if not args.grid:
        raise UsageError("give at least one --grid PATH=v1,v2,...")
    axes = tuple(parse_axis(text) for text in args.grid)
    for preset in presets:
        check_axes(preset, axes)
    # the specs are free-form (rl:PATH): check_controllers builds each
    controllers = () if args.controllers is None else comma_list(args.controllers, "controllers")
    default = "algebraic,rls,ekf" if args.estimators is None and not controllers else args.estimators
    names = () if default is None else comma_list(default, "estimators", tuple(estimators.available()))
    if controllers:
        check_controllers(controllers)
    check_scored(axes, [kind for kind, asked in ((ESTIMATORS, names), (CONTROLLERS, controllers)) if asked])
    plan = Plan(
        presets=presets,
        axes=axes,
        estimators=names,
        controllers=controllers,
        experiments=comma_list(args.experiments, "experiments", EXPERIMENTS) if names else (),
        payloads=comma_list(args.payloads, "payloads", PAYLOADS) if names else (),
        scenarios=comma_list(args.scenarios, "scenarios", SCENARIOS) if controllers else (),
        seeds=args.seeds,
        threshold=args.threshold,
        cycles=args.cycles,
        band=args.band * 1e-3,
    )
    n_points = math.prod(len(v) for _, v in axes)
    if n_points * len(presets) <= 10_000:  # every point's plant is valid, not just each axis value alone
        for preset in presets:
            for point in points(axes):
                try:
                    point_config(preset, point)
                except ValueError as err:
                    where = f" on the {preset} tier" if len(presets) > 1 else ""
                    raise UsageError(f"--grid point {dict(point)}{where}: {err}") from None
    return plan


def run(config: Config) -> int:
    """Check the grid, run every point's cases, write the sweep's files and print the report."""
    plan = plan_from_args(config)
    executor_from_args(config)  # a bad --scheduler is refused before anything runs
    started = time.perf_counter()

    def report(stage: Path, results: Sequence[list[dict[str, Any]]]) -> str:
        axes = plan.columns()
        rows = [row for case_rows in results for row in case_rows]
        columns = [*axes, "kind", "method", "scenario", "payload", "seed", "metric", "value", "unit", "censored"]
        write_csv(stage / "sweep.csv", rows, columns)
        summary = summarise(rows, axes)
        write_csv(stage / "sweep_summary.csv", summary)
        figures = [p for m in PLOTTED if (p := plot_metric(summary, axes, m, stage)) is not None]
        text = (
            f"# Sweep on the {' and '.join(plan.presets)} tier{'s' if len(plan.presets) > 1 else ''}\n\nAxes: "
            + "; ".join(f"`{name}` = {', '.join(f'{v:g}' for v in values)}" for name, values in plan.axes)
            + f". {plan.seeds} seeds per point and scenario (the same at every point). Statistic over seeds "
            "with a 95 % percentile-bootstrap confidence interval; censored: seeds that never converged or "
            "settled, counted as the whole window."
            + (
                f" Estimators: converged within ±{100 * plan.threshold:g} % of the payload "
                f"(`--threshold {plan.threshold:g}`)."
                if plan.estimators
                else ""
            )
            + (f" Controllers: settling band ±{1e3 * plan.band:g} mrad on the tip error." if plan.controllers else "")
            + "\n\n"
            + markdown(summary, axes)
        )
        text = write_report(
            stage,
            "sweep",
            config,
            text,
            started,
            argv=_argv(config, plan),
            presets=list(plan.presets),
            axes={name: list(values) for name, values in plan.axes},
            estimators=list(plan.estimators),
            controllers=list(plan.controllers),
            cases=plan.total(),
            figures=[p.name for p in figures],
        )
        return text + (
            f"\nwrote {config.out}/sweep.md, sweep.csv, sweep_summary.csv, config.json and {len(figures)} figures"
        )

    return run_command(
        config, config.out, run_point, plan.cases(), plan.total(), report, desc="sweep", check=check_result
    )


def _argv(config: Config, plan: Plan) -> list[str]:
    """The command line of the run, with the options of what it scored (the threshold, the band) always shown."""
    parts = command_line("sweep", config)
    shown: list[tuple[str, str]] = [("threshold", f"{plan.threshold:g}")] if plan.estimators else []
    shown += [("band", f"{1e3 * plan.band:g}")] if plan.controllers else []
    for name, value in shown:
        if f"--{name}" not in parts:
            parts += [f"--{name}", value]
    return parts
