"""``flexarm estimate LOG.csv``: run the payload estimators offline on a recorded log.

The log is a CSV file with a header row. Three columns are needed, named by options: the time
(s), the motor/link-base angle from the encoder (rad, or degrees with ``--degrees``) and the
strain-gauge torque at the link base (N·m). An optional grasp/release column (0/1 or a gripper
state whose changes are events) resets the estimators when told. Writes ``estimates.csv`` (one
row per sample and estimator: t, estimator, mass (kg), damping (N·m·s/rad), valid, rejected,
reset), ``estimates.png`` and ``config.json`` into ``--out``. ``--bench`` also times one
``update`` of each estimator (µs per sample) and the algebraic estimator's offline path.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from benchmarks.argtypes import UsageError, out_dir, positive_float
from benchmarks.runinfo import write_figure


class LogError(ValueError):
    """A malformed log: the message names the line."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="CSV log with a header row")
    parser.add_argument("--time-column", default="t", help="sample time column, seconds (default t)")
    parser.add_argument("--angle-column", default="theta_m", help="motor angle column, rad (default theta_m)")
    parser.add_argument("--torque-column", default="torque", help="strain-gauge torque column, N·m (default torque)")
    parser.add_argument(
        "--event-column", default=None, help="optional gripper column: a change of value is a grasp/release"
    )
    parser.add_argument("--degrees", action="store_true", help="the angle column is in degrees")
    parser.add_argument("--estimators", default="algebraic,rls,ekf", help="comma-separated names (default all)")
    parser.add_argument("--length", type=positive_float, default=None, help="link length l, m (default Table 1: 1.045)")
    parser.add_argument(
        "--stiffness", type=positive_float, default=None, help="link stiffness c, N·m/rad (default 2498.2)"
    )
    parser.add_argument("--gravity", type=positive_float, default=None, help="gravity g, m/s² (default 9.81)")
    parser.add_argument(
        "--reset-period", type=positive_float, default=None, help="algebraic: periodic reset, s (default none)"
    )
    parser.add_argument("--bench", action="store_true", help="also time µs per update and the offline speed-up")
    parser.add_argument(
        "--out", type=out_dir, default=Path("runs/estimate"), help="output folder (default runs/estimate)"
    )


def read_log(
    path: Path, time_col: str, angle_col: str, torque_col: str, event_col: str | None = None
) -> tuple[list[float], list[float], list[float], list[bool]]:
    """Read the columns of a CSV log; raise :class:`LogError` naming the file and line of any defect.

    Empty cells and ``nan`` are kept as NaN (the estimators reject those samples); text that is
    not a number, a missing column or a short row is an error.
    """
    import csv

    try:
        f = path.open(newline="")
    except OSError as err:
        raise LogError(f"{path}: cannot open: {err.strerror}") from None
    with f:
        reader = csv.reader(f)
        try:
            header = next(reader)
        except StopIteration:
            raise LogError(f"{path}: line 1: empty file, expected a header row") from None
        header = [h.strip() for h in header]
        wanted = [time_col, angle_col, torque_col] + ([event_col] if event_col else [])
        for name in wanted:
            if name not in header:
                raise LogError(f"{path}: line 1: no column {name!r} in the header {header}")
        cols = [header.index(name) for name in wanted]
        t: list[float] = []
        th: list[float] = []
        g: list[float] = []
        ev: list[bool] = []
        previous_gripper: float | None = None
        last_t = -math.inf
        for row in reader:
            line = reader.line_num
            if not row or all(not c.strip() for c in row):
                continue
            values = []
            for name, c in zip(wanted, cols):
                if c >= len(row):
                    raise LogError(f"{path}: line {line}: {len(row)} fields, no value for column {name!r}")
                cell = row[c].strip()
                try:
                    values.append(float(cell) if cell else math.nan)
                except ValueError:
                    raise LogError(f"{path}: line {line}: column {name!r} is not a number: {cell!r}") from None
            t.append(values[0])
            th.append(values[1])
            g.append(values[2])
            if event_col:
                gripper = values[3]
                ev.append(previous_gripper is not None and math.isfinite(gripper) and gripper != previous_gripper)
                if math.isfinite(gripper):
                    previous_gripper = gripper
            else:
                ev.append(False)
            if math.isfinite(values[0]):
                if values[0] <= last_t:
                    raise LogError(f"{path}: line {line}: time {values[0]!r} does not increase (previous {last_t!r})")
                last_t = values[0]
    if not t:
        raise LogError(f"{path}: line 2: no data rows after the header")
    return t, th, g, ev


def run(args: argparse.Namespace) -> int:
    import time

    import numpy as np

    import estimators
    from benchmarks.runinfo import staged_output, write_config, write_csv
    from flexarm_env.params import LinkParams

    names = [n.strip() for n in args.estimators.split(",") if n.strip()]
    unknown = [n for n in names if n not in estimators.available()]
    if not names:
        raise UsageError("--estimators is empty")
    if unknown:
        raise UsageError(f"--estimators: unknown {unknown}; choose from {list(estimators.available())}")
    try:
        defaults = LinkParams()
        link = LinkParams(
            length=defaults.length if args.length is None else args.length,
            stiffness=defaults.stiffness if args.stiffness is None else args.stiffness,
            gravity=defaults.gravity if args.gravity is None else args.gravity,
        )
        kwargs = {"algebraic": {"reset_period": args.reset_period}}
        ests = {n: estimators.make(n, link=link, **kwargs.get(n, {})) for n in names}
    except ValueError as err:
        raise UsageError(str(err)) from None
    try:
        t, th, g, ev = read_log(args.log, args.time_column, args.angle_column, args.torque_column, args.event_column)
    except LogError as err:
        raise UsageError(str(err)) from None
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
                "damping": float(s.damping[k]),
                "valid": int(s.valid[k]),
                "rejected": int(s.rejected[k]),
                "reset": int(s.reset[k]),
            }
            for n, s in results.items()
            for k in range(len(s))
        )
        write_csv(stage / "estimates.csv", rows, ["t", "estimator", "mass", "damping", "valid", "rejected", "reset"])
        bench = _bench(ests, t_arr, th_arr, g_arr) if args.bench else {}
        summary = {}
        for n, s in results.items():
            last_valid = np.flatnonzero(s.valid)
            summary[n] = {
                "final_mass_kg": float(s.mass[-1]) if len(s) else None,
                "valid_fraction": float(s.valid.mean()) if len(s) else 0.0,
                "first_valid_s": float(s.t[last_valid[0]]) if last_valid.size else None,
                "rejected": int(s.rejected.sum()),
                "resets": int(s.reset.sum()),
            }
        _plot(stage / "estimates.png", results, args.log.name)
        write_config(stage, args, link=repr(link), samples=len(t), summary=summary, bench=bench)
    for n, info in summary.items():
        print(
            f"{n:10s} final m = {info['final_mass_kg']:.4f} kg, valid {100 * info['valid_fraction']:.1f} %, "
            f"{info['rejected']} rejected, {info['resets']} resets"
        )
    for key, value in bench.items():
        print(f"{key}: {value:.3g}")
    print(f"wrote {args.out}")
    return 0


def _bench(ests: dict, t, th, g) -> dict[str, float]:  # type: ignore[type-arg]
    """µs per ``update`` of each estimator (best of 3 over up to 5000 samples) and the offline speed-up."""
    import time

    import estimators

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
    if "algebraic" in ests:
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


def _plot(path: Path, results: dict, title: str) -> None:  # type: ignore[type-arg]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for n, s in results.items():
        axes[0].plot(s.t, np.where(s.valid, s.mass, np.nan), label=n)
        axes[1].plot(s.t, np.where(s.valid, s.damping, np.nan), label=n)
    axes[0].set_ylabel("payload m (kg)")
    axes[1].set_ylabel("damping ν (N·m·s/rad)")
    axes[1].set_xlabel("time (s)")
    axes[0].legend()
    fig.suptitle(f"{title}: valid estimates")
    write_figure(fig, path)
