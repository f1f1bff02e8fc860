"""``flexarm vibration``: controllers scored on vibration suppression and tip accuracy.

Every controller (a spec of :func:`controllers.make`) runs the same episodes — same seed, hence
the same payloads and the same sensor noise — through FlexArm-v0 (servo drive, default sensors,
``control_mode="motor_position"``):

- ``pick_and_place``: two pick-and-place cycles between 75° and 15° with a payload swap in the
  middle of every dwell (grasp: total mass uniform in [1.15, 2.93] kg, drawn from the seed);
- ``exp1`` with each Table 1 payload (m1, m2, m3): the paper's 90° → 45° move in 2 s.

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

Outputs in ``--out``: ``vibration.md`` (median [interquartile range] over seeds and moves),
``vibration.csv`` (tidy: one row per controller, scenario, seed, move and metric),
``config.json`` and ``vibration_<scenario>.png`` (tip error and deflection against time per
controller, seed 0).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.argtypes import MAX_SEEDS, UsageError, out_dir, positive_int, seed_count
from benchmarks.parallel import add_executor_arguments, executor_from_args, open_workers, run_cases
from benchmarks.runinfo import write_figure

METRICS: dict[str, str] = {
    "residual_peak": "mrad",
    "residual_rms": "mrad",
    "settling_time": "s",
    "steady_error": "mrad",
    "itae": "mrad·s²",
    "peak_torque": "N·m",
    "effort": "mrad",
}
SCENARIOS = ("pick_and_place", "exp1")
EXP1_PAYLOADS = ("m1", "m2", "m3")
DEFAULT_BAND = 1.0  # mrad


@dataclass(frozen=True)
class Case:
    """One episode, run by every controller: scenario, initial payload, seed and scenario options."""

    label: str
    scenario: str
    payload: float | str | None
    seed: int
    controllers: tuple[str, ...]
    band: float = DEFAULT_BAND * 1e-3
    scenario_kwargs: tuple[tuple[str, Any], ...] = ()
    keep_traces: bool = False


@dataclass
class Trace:
    """One rollout, one row per sample (the reset sample first); SI units."""

    t: np.ndarray
    theta_t: np.ndarray
    theta_ref: np.ndarray
    theta_m: np.ndarray
    torque: np.ndarray
    offset: np.ndarray
    payload: np.ndarray
    scheduled: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)


# ---------------------------------------------------------------------------- rollouts
def rollout(spec: str, case: Case, config: Any = None) -> tuple[Trace, Any]:
    """Run controller ``spec`` on the episode of ``case``; returns the trace and the scenario.

    The controller is built with ``controllers.make(spec, dt=env.dt)`` (it assumes Table 1); one
    that declares ``needs_info`` gets every ``info`` through ``observe_info`` (the oracle).
    ``config`` (an :class:`~flexarm_env.config.EnvConfig`, default the paper tier) is the plant.
    """
    import controllers
    from flexarm_env.env import FlexArmEnv

    env = FlexArmEnv(
        scenario=case.scenario, payload=case.payload, scenario_kwargs=dict(case.scenario_kwargs), config=config
    )
    ctrl = controllers.make(spec, dt=env.dt)
    feed = getattr(ctrl, "observe_info", None) if getattr(ctrl, "needs_info", False) else None
    obs, info = env.reset(seed=case.seed)
    scenario = env.scenario
    rows = []

    def record(info: dict[str, Any], offset: float) -> None:
        rows.append(
            (
                info["time"],
                info["theta_t"],
                info["theta_m_true"],
                info["torque_true"],
                offset,
                info["payload"],
                getattr(ctrl, "scheduled_payload", None) or math.nan,
            )
        )

    record(info, 0.0)
    start, done = True, False
    while not done:
        if feed is not None:
            feed(info)
        action, _ = ctrl.predict(obs, state=None, episode_start=np.array([start]), deterministic=True)
        start = False
        a = float(np.clip(np.asarray(action, dtype=float).reshape(-1)[0], -1.0, 1.0))
        obs, _, terminated, truncated, info = env.step(np.array([a], dtype=np.float32))
        record(info, a * env.offset_limit)
        done = terminated or truncated
    data = np.array(rows, dtype=float)
    q, _, _ = scenario.reference(data[:, 0])
    trace = Trace(
        t=data[:, 0],
        theta_t=data[:, 1],
        theta_ref=np.asarray(q, float),
        theta_m=data[:, 2],
        torque=data[:, 3],
        offset=data[:, 4],
        payload=data[:, 5],
        scheduled=data[:, 6],
        meta={"failure": info.get("failure"), "dt": env.dt},
    )
    return trace, scenario


def move_windows(scenario: Any) -> list[tuple[float, float, float]]:
    """``(t0, t1, te)`` per move of the scenario's reference: move start, end, end of the window after it (s)."""
    moves = scenario.reference.moves
    events = sorted(e.time for e in scenario.events)
    out = []
    for k, move in enumerate(moves):
        t0, t1 = move.t0, move.t0 + move.duration
        ends = [scenario.duration] + [e for e in events if e > t1 + 1e-9]
        if k + 1 < len(moves):
            ends.append(moves[k + 1].t0)
        out.append((t0, t1, min(ends)))
    return out


def move_metrics(trace: Trace, scenario: Any, band: float) -> list[dict[str, float]]:
    """The metrics of the module doc for every move, in display units; ``band`` in rad."""
    t, err = trace.t, trace.theta_t - trace.theta_ref
    out = []
    for t0, t1, te in move_windows(scenario):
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


def run_case(case: Case) -> tuple[list[dict[str, Any]], dict[str, Trace] | None]:
    """Every controller on one episode: tidy rows, and the traces when ``keep_traces``."""
    rows: list[dict[str, Any]] = []
    traces: dict[str, Trace] = {}
    for spec in case.controllers:
        trace, scenario = rollout(spec, case)
        for k, m in enumerate(move_metrics(trace, scenario, case.band)):
            for metric, unit in METRICS.items():
                rows.append(
                    {
                        "controller": spec,
                        "scenario": case.label,
                        "seed": case.seed,
                        "move": k,
                        "payload_kg": round(m["payload_kg"], 6),
                        "metric": metric,
                        "value": m[metric],
                        "unit": unit,
                        "failure": trace.meta["failure"] or "",
                    }
                )
        if case.keep_traces:
            traces[spec] = trace
    return rows, (traces if case.keep_traces else None)


# ---------------------------------------------------------------------------- summary
def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Median, quartiles and counts per controller, scenario and metric, over seeds and moves."""
    keys = list(dict.fromkeys((r["scenario"], r["controller"], r["metric"]) for r in rows))
    out = []
    for scen, ctrl, metric in keys:
        sel = [r["value"] for r in rows if (r["scenario"], r["controller"], r["metric"]) == (scen, ctrl, metric)]
        values = np.array(sel, dtype=float)
        ok = values[np.isfinite(values)]
        q1, med, q3 = np.percentile(ok, [25, 50, 75]) if ok.size else (math.nan,) * 3
        out.append(
            {
                "scenario": scen,
                "controller": ctrl,
                "metric": metric,
                "unit": METRICS[metric],
                "n": int(values.size),
                "finite": int(ok.size),
                "median": float(med),
                "q1": float(q1),
                "q3": float(q3),
            }
        )
    return out


def _cell(entry: dict[str, Any]) -> str:
    if entry["finite"] == 0:
        return f"never (0/{entry['n']})"
    digits = 3 if entry["metric"] == "settling_time" else (1 if entry["metric"] == "peak_torque" else 3)
    text = f"{entry['median']:.{digits}f} [{entry['q1']:.{digits}f}–{entry['q3']:.{digits}f}]"
    if entry["finite"] < entry["n"]:
        text += f" ({entry['finite']}/{entry['n']})"
    return text


def markdown_table(summary: list[dict[str, Any]]) -> str:
    """Rows scenario × controller, columns the metrics: median [IQR]."""
    header = ["scenario", "controller"] + [f"{m} ({u})" for m, u in METRICS.items()]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    index = {(e["scenario"], e["controller"], e["metric"]): e for e in summary}
    pairs = list(dict.fromkeys((e["scenario"], e["controller"]) for e in summary))
    for scen, ctrl in pairs:
        cells = [_cell(index[(scen, ctrl, m)]) for m in METRICS]
        lines.append(f"| {scen} | {ctrl} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def improvement_table(summary: list[dict[str, Any]], names: Sequence[str]) -> str:
    """Share of the oracle's improvement over open_loop that each controller achieves, on the medians."""
    if "open_loop" not in names or "oracle" not in names:
        return ""
    metrics = ("residual_rms", "residual_peak", "steady_error", "itae")
    index = {(e["scenario"], e["controller"], e["metric"]): e["median"] for e in summary}
    scenarios = list(dict.fromkeys(e["scenario"] for e in summary))
    header = ["scenario", "controller"] + list(metrics)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for scen in scenarios:
        for ctrl in names:
            if ctrl in ("open_loop", "oracle"):
                continue
            cells = []
            for m in metrics:
                ol, orc, c = (index[(scen, x, m)] for x in ("open_loop", "oracle", ctrl))
                # Only meaningful where the oracle clearly improves on open_loop (at least 2×).
                cells.append(f"{(ol - c) / (ol - orc):.2f}" if ol >= 2.0 * orc else "n/a (oracle < 2× better)")
            lines.append(f"| {scen} | {ctrl} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- figures
def plot_traces(label: str, traces: dict[str, Trace], out: Path) -> Path:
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
    fig.suptitle(f"vibration benchmark, {label}, seed 0")
    return write_figure(fig, out / f"vibration_{label.replace(' ', '_')}.png", dpi=90)


# ---------------------------------------------------------------------------- command
def _band(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--band takes a tip band > 0 in mrad, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"--band takes a tip band > 0 in mrad, got {text!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--controllers",
        default=None,
        help="comma-separated controller specs of controllers.make (default: every one of controllers.available())",
    )
    parser.add_argument("--scenarios", default=",".join(SCENARIOS), help="subset of pick_and_place,exp1")
    parser.add_argument(
        "--seeds", type=seed_count, default=10, help=f"seeds per scenario (default 10, at most {MAX_SEEDS})"
    )
    parser.add_argument("--cycles", type=positive_int, default=2, help="pick-and-place cycles (default 2)")
    parser.add_argument("--band", type=_band, default=DEFAULT_BAND, help="settling band on the tip error (mrad)")
    parser.add_argument("--out", type=out_dir, default=Path("runs/vibration"), help="output folder")
    add_executor_arguments(parser)


def build_cases(names: Sequence[str], scenarios: Sequence[str], seeds: int, cycles: int, band: float) -> Iterator[Case]:
    """The benchmark's episodes, streamed: pick_and_place per seed, exp1 per Table 1 payload and seed."""
    for scen in scenarios:
        for seed in range(seeds):
            if scen == "pick_and_place":
                yield Case("pick_and_place", scen, None, seed, tuple(names), band, (("cycles", cycles),), seed == 0)
            else:
                for pay in EXP1_PAYLOADS:
                    yield Case(f"exp1 {pay}", scen, pay, seed, tuple(names), band, (), seed == 0)


def count_cases(scenarios: Sequence[str], seeds: int) -> int:
    """How many cases :func:`build_cases` yields."""
    return seeds * sum(1 if scen == "pick_and_place" else len(EXP1_PAYLOADS) for scen in scenarios)


def check_controllers(names: Sequence[str]) -> None:
    """Build every controller once here, so that a bad spec (an ``rl:`` path that does not exist)
    is a :class:`UsageError` before any output folder is made or any case is sent to a worker."""
    import zipfile

    import controllers
    from flexarm_env.env import FlexArmEnv

    if not names:
        raise UsageError("--controllers is empty")
    dt = FlexArmEnv().dt
    for spec in names:
        try:
            controllers.make(spec, dt=dt)
        except (ValueError, OSError, KeyError, zipfile.BadZipFile) as err:
            raise UsageError(f"--controllers {spec!r}: {err}") from None


def run(args: argparse.Namespace) -> int:
    import controllers
    from benchmarks.runinfo import staged_output

    text = ",".join(controllers.available()) if args.controllers is None else args.controllers
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    scenarios = tuple(s.strip() for s in args.scenarios.split(",") if s.strip())
    bad = [s for s in scenarios if s not in SCENARIOS]
    if bad or not scenarios:
        raise UsageError(f"--scenarios: unknown {bad or args.scenarios!r}; choose from {', '.join(SCENARIOS)}")
    if len(set(names)) < len(names):
        raise UsageError(f"--controllers names a controller twice: {','.join(names)!r}")
    check_controllers(names)
    spec = executor_from_args(args)
    started = time.perf_counter()
    total = count_cases(scenarios, args.seeds)
    with open_workers(spec, total) as workers, staged_output(args.out) as stage:
        results = run_cases(
            run_case,
            build_cases(names, scenarios, args.seeds, args.cycles, args.band * 1e-3),
            workers,
            total=total,
            out=args.out,
            resume=args.resume,
            progress=not args.no_progress,
            desc="vibration",
            unit="episode",
        )
        text = write_outputs(stage, args, names, scenarios, results, started)
    print(text)  # once the files are in place
    return 0


def write_outputs(
    out: Path,
    args: argparse.Namespace,
    names: Sequence[str],
    scenarios: Sequence[str],
    results: Sequence[Any],
    started: float,
) -> str:
    """The benchmark's files into ``out`` (the staged folder) from the results in case order; returns the report."""
    from benchmarks.runinfo import write_config, write_csv

    cases = build_cases(names, scenarios, args.seeds, args.cycles, args.band * 1e-3)
    rows = [row for r, _ in results for row in r]
    write_csv(out / "vibration.csv", rows)
    summary = summarise(rows)
    write_csv(out / "vibration_summary.csv", summary)
    figures = [plot_traces(c.label, tr, out) for c, (_, tr) in zip(cases, results) if tr is not None]
    failures = sorted({(r["controller"], r["scenario"], r["seed"], r["failure"]) for r in rows if r["failure"]})
    elapsed = time.perf_counter() - started
    text = (
        f"# Vibration benchmark\n\nPer move: median [interquartile range] over {args.seeds} seeds"
        + (f" and {2 * args.cycles} moves per pick-and-place episode" if "pick_and_place" in scenarios else "")
        + f"; settling band ±{args.band:g} mrad on the tip error, (settled/moves) when not all settle.\n\n"
        + markdown_table(summary)
        + "\n\nShare of the oracle's improvement over open_loop, (open_loop − c)/(open_loop − oracle) on the "
        "medians above, where the oracle is at least 2× better than open_loop:\n\n"
        + improvement_table(summary, names)
        + (f"\n\nEpisodes that ended early: {failures}" if failures else "")
        + f"\n\nMade by `flexarm {' '.join(_argv(args, names))}` in {elapsed:.0f} s.\n"
    )
    (out / "vibration.md").write_text(text)
    write_config(
        out,
        args,
        controllers=list(names),
        scenarios=list(scenarios),
        metrics=METRICS,
        elapsed_s=round(elapsed, 1),
        executor=executor_from_args(args).describe(),
        figures=[p.name for p in figures],
    )
    return (
        text
        + f"\nwrote {args.out}/vibration.md, vibration.csv, vibration_summary.csv, config.json"
        + f" and {len(figures)} figures"
    )


def _argv(args: argparse.Namespace, names: Sequence[str]) -> list[str]:
    parts = ["vibration", "--controllers", ",".join(names), "--seeds", str(args.seeds), "--jobs", str(args.jobs)]
    if args.scheduler:
        parts += ["--scheduler", args.scheduler]
    if args.scenarios != ",".join(SCENARIOS):
        parts += ["--scenarios", args.scenarios]
    if args.cycles != 2:
        parts += ["--cycles", str(args.cycles)]
    if args.band != DEFAULT_BAND:
        parts += ["--band", f"{args.band:g}"]
    return parts
