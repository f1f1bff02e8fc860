r"""``flexarm estimate LOG.csv``: run the payload estimators offline on a recorded log.

The log is a CSV file with a header row. Three columns are needed, named by options: the time
(s), the motor/link-base angle from the encoder (rad, or degrees with ``--degrees``) and the
strain-gauge torque at the link base (N·m). ``--estimators algebraic,algebraic+model --model rig``
runs the paper's estimator beside the one given the ``rig`` tier's model (its beam with mass and its
gauge channel; see ``docs/estimators.md``). An optional grasp/release column (0/1 or a gripper
state whose changes are events) resets the estimators when told. Writes ``estimates.csv`` (one
row per sample and estimator: t, estimator, mass (kg), std (kg, the standard error of mass),
damping (N·m·s/rad), valid, rejected, reset, alarm: a change found by the estimator's own detector, told
apart from ``reset``, which also marks scheduled restarts, raw_mass and raw_std: the fit before the
validity rule), ``estimates.png`` (the valid estimates, m̂ with its
shaded ±2·std band) and ``config.json`` into ``--out``. ``--bench`` also times one
``update`` of each estimator (µs per sample) and the algebraic estimator's offline path.

The reader (encodings, separators, what it refuses, naming the file and line, exit 2) and the
plausibility checks of the units (skipped with ``--no-unit-check``) are :mod:`benchmarks.log_files`'s.
Warnings are printed and kept in ``config.json`` (``warnings``).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import estimators
from benchmarks.argtypes import UsageError, comma_list, out_dir, positive_float
from benchmarks.dataclass_args import option
from benchmarks.log_files import DELIMITERS, ENCODINGS, LogError, check_units, read_log
from benchmarks.runinfo import staged_output, write_config, write_csv, write_figure
from estimators import registry
from estimators.algebraic import AlgebraicTuning
from flexarm_env import presets
from flexarm_env.params import LinkParams


@dataclass(frozen=True)
class Config:
    """``flexarm estimate LOG``: the log, its columns and units, and the estimators to run.

    Parameters
    ----------
    log : Path
        CSV log with a header row.
    time_column : str
        Sample time column (s).
    angle_column : str
        Motor angle column (rad, or degrees with --degrees).
    torque_column : str
        Strain-gauge torque column (N·m).
    event_column : str, optional
        Gripper column: a change of value is a grasp or a release.
    degrees : bool
        The angle column is in degrees.
    encoding : str
        Text encoding of the log.
    delimiter : str
        Column separator; auto: from the header.
    no_unit_check : bool
        Skip the plausibility checks of the units (see the module doc).
    estimators : str
        Comma list of estimator names; NAME+model is NAME given the --model tier's model.
    model : str, optional
        The tier (paper, rig, hard) whose model the NAME+model estimators are given (its link and sensors).
    length : float, optional
        Link length l (m); by default Table 1's, 1.045.
    stiffness : float, optional
        Link stiffness c (N·m/rad); by default 2498.2.
    gravity : float, optional
        Gravity g (m/s²); by default 9.81.
    reset_period : float, optional
        The algebraic estimator's periodic reset of each window (s); by default the estimator's,
        2 s, as online.
    bench : bool
        Also time µs per update and the offline speed-up.
    out : Path
        Output folder.
    """

    log: Path = option(Path(), positional=True)
    time_column: str = "t"
    angle_column: str = "theta_m"
    torque_column: str = "torque"
    event_column: str | None = None
    degrees: bool = False
    encoding: str = option("utf-8", choices=tuple(ENCODINGS))
    delimiter: str = option("auto", choices=("auto", *DELIMITERS))
    no_unit_check: bool = False
    estimators: str = "algebraic,rls,ekf"
    model: str | None = option(None, metavar="TIER")
    length: float | None = option(None, parse=positive_float)
    stiffness: float | None = option(None, parse=positive_float)
    gravity: float | None = option(None, parse=positive_float)
    reset_period: float | None = option(None, parse=positive_float)
    bench: bool = False
    out: Path = option(Path("runs/estimate"), parse=out_dir, recorded=False)


def run(args: Config) -> int:
    """Read the log, run the estimators, write estimates.csv, estimates.png and config.json."""
    names = comma_list(args.estimators, "estimators")  # _make builds each: a bad name is its ValueError
    try:
        defaults = LinkParams()
        link = LinkParams(
            length=defaults.length if args.length is None else args.length,
            stiffness=defaults.stiffness if args.stiffness is None else args.stiffness,
            gravity=defaults.gravity if args.gravity is None else args.gravity,
        )
        # only what the command line sets: the rest are the estimators' defaults, as online
        kwargs = (
            {"algebraic": {"tuning": AlgebraicTuning(reset_period=args.reset_period)}}
            if args.reset_period is not None
            else {}
        )
        ests = {n: _make(n, link, args.model, kwargs) for n in names}
    except ValueError as err:
        raise UsageError(str(err)) from None
    try:
        log = read_log(
            args.log,
            args.time_column,
            args.angle_column,
            args.torque_column,
            args.event_column,
            encoding=args.encoding,
            delimiter=args.delimiter,
        )
        warnings = [] if args.no_unit_check else check_units(args.log, log, args.degrees)
    except LogError as err:
        raise UsageError(str(err)) from None
    for warning in warnings:
        print(f"flexarm estimate: warning: {warning}", file=sys.stderr)
    if log.delimiter != ",":
        print(f"flexarm estimate: {args.log} read as {'tab' if log.delimiter == chr(9) else log.delimiter!r}-separated")
    t, th, g, ev = log.t, log.theta, log.torque, log.events
    t_arr = np.asarray(t)
    th_arr = np.radians(th) if args.degrees else np.asarray(th)
    g_arr = np.asarray(g)
    ev_arr = np.asarray(ev)
    with staged_output(args.out) as stage:
        results = {}
        timing: dict[str, float] = {}
        for n, est in ests.items():
            start = time.perf_counter()
            results[n] = estimators.run(est, t_arr, th_arr, g_arr, ev_arr)
            timing[n] = time.perf_counter() - start
        rows = (
            {
                "t": float(s.t[k]),
                "estimator": n,
                "mass": float(s.mass[k]),
                "std": float(s.std[k]),
                "damping": float(s.damping[k]),
                "valid": int(s.valid[k]),
                "rejected": int(s.rejected[k]),
                "reset": int(s.reset[k]),
                "alarm": int(s.alarm[k]),
                "raw_mass": float(s.raw_mass[k]),
                "raw_std": float(s.raw_std[k]),
            }
            for n, s in results.items()
            for k in range(len(s))
        )
        columns = [
            "t",
            "estimator",
            "mass",
            "std",
            "damping",
            "valid",
            "rejected",
            "reset",
            "alarm",
            "raw_mass",
            "raw_std",
        ]
        write_csv(stage / "estimates.csv", rows, columns)
        bench = _bench(ests, t_arr, th_arr, g_arr) if args.bench else {}
        summary: dict[str, dict[str, Any]] = {}
        for n, s in results.items():
            last_valid = np.flatnonzero(s.valid)
            summary[n] = {
                "final_mass_kg": float(s.mass[-1]) if len(s) else None,
                "valid_fraction": float(s.valid.mean()) if len(s) else 0.0,
                "first_valid_s": float(s.t[last_valid[0]]) if last_valid.size else None,
                "rejected": int(s.rejected.sum()),
                "resets": int(s.reset.sum()),
                "alarms": int(s.alarm.sum()),
            }
        _plot(stage / "estimates.png", results, args.log.name)
        write_config(
            stage,
            args,
            link=repr(link),
            samples=len(t),
            delimiter=log.delimiter,
            warnings=warnings,
            summary=summary,
            bench=bench,
        )
    for n, info in summary.items():
        print(
            f"{n:10s} final m = {info['final_mass_kg']:.4f} kg, valid {100 * info['valid_fraction']:.1f} %, "
            f"{info['rejected']} rejected, {info['resets']} resets"
        )
    for key, value in bench.items():
        print(f"{key}: {value:.3g}")
    print(f"wrote {args.out}")
    return 0


def _make(spec: str, link: Any, tier: str | None, kwargs: dict[str, dict[str, Any]]) -> Any:
    """The estimator of ``NAME`` (the paper's, on ``link``) or ``NAME+model`` (given ``tier``'s model).

    ``+sensors`` gives the paper's estimator ``tier``'s sensors; ``+fit`` adds the lack-of-fit test
    (``fit_check=FitCheck()``).
    """
    parsed = registry.parse_spec(spec)  # ValueError naming a bad name or option
    if (parsed.model or parsed.sensors) and tier is None:
        raise ValueError(f"estimator {spec!r} needs --model TIER (paper, rig or hard)")
    config = presets.get(tier) if tier is not None else None
    own = {} if parsed.model else {"link": link}  # the paper's estimator runs on the log's link
    return estimators.from_spec(spec, config, **own, **kwargs.get(parsed.name, {}))


def _bench(ests: dict[str, Any], t, th, g) -> dict[str, float]:
    """µs per ``update`` of each estimator (best of 3 over up to 5000 samples) and the offline speed-up."""
    n = min(len(t), 5000)
    out: dict[str, float] = {}
    for name, est in ests.items():
        best = math.inf
        for _ in range(3):
            est.restart()
            start = time.perf_counter()
            for k in range(n):
                est.update(t[k], th[k], g[k])
            best = min(best, time.perf_counter() - start)
        out[f"{name}_us_per_update"] = 1e6 * best / n
    if "algebraic" in ests:  # the paper's, which has the vectorized path
        est = ests["algebraic"]
        online = offline = math.inf
        for _ in range(3):
            start = time.perf_counter()
            estimators.run(est, t, th, g, vectorized=False)
            online = min(online, time.perf_counter() - start)
        for _ in range(10):
            start = time.perf_counter()
            estimators.run(est, t, th, g)
            offline = min(offline, time.perf_counter() - start)
        out["algebraic_offline_us_per_sample"] = 1e6 * offline / len(t)
        out["algebraic_offline_speedup"] = online / offline
    return out


def _plot(path: Path, results: dict[str, Any], title: str) -> None:
    """The valid estimates against time: m̂ with its shaded m̂ ± 2·std band (where finite), and ν."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for n, s in results.items():
        (line,) = axes[0].plot(s.t, np.where(s.valid, s.mass, np.nan), label=n)
        band = s.valid & np.isfinite(s.mass) & np.isfinite(s.std)
        axes[0].fill_between(
            s.t, s.mass - 2 * s.std, s.mass + 2 * s.std, where=band, color=line.get_color(), alpha=0.25, lw=0, gid=n
        )
        axes[1].plot(s.t, np.where(s.valid, s.damping, np.nan), label=n)
    axes[0].set_ylabel("payload m (kg), ±2σ shaded")
    axes[1].set_ylabel("damping ν (N·m·s/rad)")
    axes[1].set_xlabel("time (s)")
    axes[0].legend()
    fig.suptitle(f"{title}: valid estimates")
    write_figure(fig, path)
