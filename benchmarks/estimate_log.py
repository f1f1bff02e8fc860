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

What the reader takes, and what it refuses (exit 2, naming the file and line):

- Encoding: UTF-8 (default; a byte-order mark is skipped) or Latin-1 (``--encoding latin-1``).
  Bytes that are not UTF-8 are refused with their line, suggesting ``--encoding latin-1``.
- Separator: ``,``, ``;`` or a tab, detected from the header (the one that yields the named
  columns), or given with ``--delimiter``. Numbers take a decimal point; a decimal comma is
  refused with a hint.
- Empty cells and ``nan`` are kept as NaN: the estimators reject those samples. A blank row
  between data rows is refused (blank lines at the very end are ignored); so are a column name
  that appears twice in the header, text that is not a number, a short row, and a time that
  does not increase.

Plausibility of the units (skipped with ``--no-unit-check``), on the finite samples:

=============================  ==========================================================  ======
check                          rule                                                        action
=============================  ==========================================================  ======
sample period                  median Δt in [1 µs, 20 ms] (the arm's first mode is          refuse
                               4.5–7.1 Hz; the rig samples at 1 kHz): else the time is
                               probably in ms (Δt = 1) or µs
gaps                           largest Δt > 10 × the median                                warn
angle range                    \|θm\| <= 2π rad (degrees without ``--degrees``: 45° reads   refuse
                               as 45 rad)
angle rate                     99th percentile of \|Δθm/Δt\| <= 50 rad/s                   refuse
degrees given                  with ``--degrees``, \|θm\| < 0.5° everywhere: already rad?  warn
torque range                   99th percentile of \|Γ\| <= 500 N·m (ten times the strain   refuse
                               gauge's 50 N·m full scale: N·mm or raw counts?)
torque signal                  \|Γ\| < 1 mN·m everywhere (kN·m, or a dead channel)        warn
=============================  ==========================================================  ======

Warnings are printed and kept in ``config.json`` (``warnings``).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from benchmarks.argtypes import UsageError, out_dir, positive_float
from benchmarks.runinfo import write_figure

ENCODINGS = {"utf-8": "utf-8-sig", "latin-1": "latin-1"}
DELIMITERS = {",": ",", ";": ";", "tab": "\t"}
#: Plausibility bounds of the module doc.
PERIOD_RANGE = (1e-6, 0.02)  # s
GAP_FACTOR = 10.0
ANGLE_MAX = 2 * math.pi  # rad
RATE_MAX = 50.0  # rad/s, 99th percentile
DEGREES_TINY = 0.5  # deg
TORQUE_MAX = 500.0  # N·m, 99th percentile
TORQUE_TINY = 1e-3  # N·m


class LogError(ValueError):
    """A malformed log: the message names the line."""


@dataclass
class Log:
    """The columns of a log as read (angle in the file's unit), and how the file was read."""

    t: list[float]
    theta: list[float]
    torque: list[float]
    events: list[bool]
    lines: list[int] = field(default_factory=list)  # the file line of each sample
    delimiter: str = ","
    encoding: str = "utf-8"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="CSV log with a header row")
    parser.add_argument("--time-column", default="t", help="sample time column, seconds (default t)")
    parser.add_argument("--angle-column", default="theta_m", help="motor angle column, rad (default theta_m)")
    parser.add_argument("--torque-column", default="torque", help="strain-gauge torque column, N·m (default torque)")
    parser.add_argument(
        "--event-column", default=None, help="optional gripper column: a change of value is a grasp/release"
    )
    parser.add_argument("--degrees", action="store_true", help="the angle column is in degrees")
    parser.add_argument("--encoding", choices=tuple(ENCODINGS), default="utf-8", help="text encoding (default utf-8)")
    parser.add_argument(
        "--delimiter", choices=("auto", *DELIMITERS), default="auto", help="separator (default: from the header)"
    )
    parser.add_argument(
        "--no-unit-check", action="store_true", help="skip the plausibility checks of the units (see the module doc)"
    )
    parser.add_argument(
        "--estimators",
        default="algebraic,rls,ekf",
        help="comma-separated names (default all); NAME+model is NAME given the --model tier's model",
    )
    parser.add_argument(
        "--model",
        default=None,
        metavar="TIER",
        help="the tier (paper, rig, hard) whose model the NAME+model estimators are given (its link and sensors)",
    )
    parser.add_argument("--length", type=positive_float, default=None, help="link length l, m (default Table 1: 1.045)")
    parser.add_argument(
        "--stiffness", type=positive_float, default=None, help="link stiffness c, N·m/rad (default 2498.2)"
    )
    parser.add_argument("--gravity", type=positive_float, default=None, help="gravity g, m/s² (default 9.81)")
    parser.add_argument(
        "--reset-period",
        type=positive_float,
        default=None,
        help="algebraic: each window's periodic reset, s (default the estimator's, 2 s, as online)",
    )
    parser.add_argument("--bench", action="store_true", help="also time µs per update and the offline speed-up")
    parser.add_argument(
        "--out", type=out_dir, default=Path("runs/estimate"), help="output folder (default runs/estimate)"
    )


def _decode(path: Path, encoding: str) -> str:
    try:
        data = path.read_bytes()
    except OSError as err:
        raise LogError(f"{path}: cannot open: {err.strerror}") from None
    try:
        return data.decode(ENCODINGS[encoding])
    except UnicodeDecodeError as err:
        line = data[: err.start].count(b"\n") + 1
        raise LogError(
            f"{path}: line {line}: byte 0x{data[err.start]:02x} is not {encoding.upper()}; "
            "if the file is Latin-1, add --encoding latin-1"
        ) from None


def _header_delimiter(path: Path, first_line: str, wanted: list[str], choice: str) -> str:
    import csv

    if choice != "auto":
        return DELIMITERS[choice]
    for delimiter in (",", ";", "\t"):
        fields = [h.strip() for h in next(csv.reader([first_line], delimiter=delimiter), [])]
        if all(name in fields for name in wanted):
            return delimiter
    return ","


def read_log(
    path: Path,
    time_col: str,
    angle_col: str,
    torque_col: str,
    event_col: str | None = None,
    encoding: str = "utf-8",
    delimiter: str = "auto",
) -> Log:
    """Read the columns of a CSV log; raise :class:`LogError` naming the file and line of any defect.

    See the module doc for what is taken and what is refused.
    """
    import csv
    import io

    text = _decode(path, encoding)
    wanted = [time_col, angle_col, torque_col] + ([event_col] if event_col else [])
    first_line = text.splitlines()[0] if text else ""
    sep = _header_delimiter(path, first_line, wanted, delimiter)
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=sep)
    try:
        return _read_rows(path, reader, wanted, event_col is not None, sep, encoding)
    except csv.Error as err:
        raise LogError(f"{path}: line {reader.line_num}: {err}") from None


def _read_rows(path: Path, reader, wanted: list[str], has_events: bool, sep: str, encoding: str) -> Log:
    try:
        header = next(reader)
    except StopIteration:
        raise LogError(f"{path}: line 1: empty file, expected a header row") from None
    header = [h.strip() for h in header]
    seen: dict[str, int] = {}
    for k, name in enumerate(header):
        if name and name in seen:
            raise LogError(f"{path}: line 1: column {name!r} appears twice (fields {seen[name] + 1} and {k + 1})")
        seen[name] = k
    for name in wanted:
        if name not in header:
            hint = ""
            if len(header) == 1 and any(c in header[0] for c in ";\t,"):
                hint = " (a single field: give the separator with --delimiter)"
            raise LogError(f"{path}: line 1: no column {name!r} in the header {header}{hint}")
    cols = [header.index(name) for name in wanted]
    log = Log([], [], [], [], delimiter=sep, encoding=encoding)
    previous_gripper: float | None = None
    last_t = -math.inf
    blank: int | None = None
    for row in reader:
        line = reader.line_num
        if not row or all(not c.strip() for c in row):
            blank = line if blank is None else blank
            continue
        if blank is not None:
            raise LogError(f"{path}: line {blank}: blank row between data rows; remove it or fill it in")
        values = []
        for name, c in zip(wanted, cols):
            if c >= len(row):
                raise LogError(f"{path}: line {line}: {len(row)} fields, no value for column {name!r}")
            cell = row[c].strip()
            try:
                values.append(float(cell) if cell else math.nan)
            except ValueError:
                hint = " (a decimal comma? write numbers with a decimal point)" if _decimal_comma(cell) else ""
                raise LogError(f"{path}: line {line}: column {name!r} is not a number: {cell!r}{hint}") from None
        log.t.append(values[0])
        log.theta.append(values[1])
        log.torque.append(values[2])
        log.lines.append(line)
        if has_events:
            gripper = values[3]
            log.events.append(previous_gripper is not None and math.isfinite(gripper) and gripper != previous_gripper)
            if math.isfinite(gripper):
                previous_gripper = gripper
        else:
            log.events.append(False)
        if math.isfinite(values[0]):
            if values[0] <= last_t:
                raise LogError(f"{path}: line {line}: time {values[0]!r} does not increase (previous {last_t!r})")
            last_t = values[0]
    if not log.t:
        raise LogError(f"{path}: line 2: no data rows after the header")
    return log


def _decimal_comma(cell: str) -> bool:
    try:
        float(cell.replace(",", "."))
    except ValueError:
        return False
    return "," in cell


def check_units(path: Path, log: Log, degrees: bool) -> list[str]:
    """The plausibility checks of the module doc: raise :class:`LogError` or return warnings."""
    import numpy as np

    t, theta, torque = (np.asarray(x, dtype=float) for x in (log.t, log.theta, log.torque))
    lines = np.asarray(log.lines)
    warnings: list[str] = []
    ok_t = np.isfinite(t)
    dt = np.diff(t[ok_t])
    if dt.size:
        period = float(np.median(dt))
        low, high = PERIOD_RANGE
        if not low <= period <= high:
            guess = "is it in ms?" if period > high else "is the sample period right?"
            raise LogError(
                f"{path}: the median sample period is {period:g} s, outside [{low:g}, {high:g}] s: the time column "
                f"must be in seconds ({guess})"
            )
        worst = int(np.argmax(dt))
        if dt[worst] > GAP_FACTOR * period:
            line = int(lines[ok_t][worst + 1])
            warnings.append(
                f"{path}: line {line}: a gap of {dt[worst]:g} s in the time ({dt[worst] / period:.0f}× the period)"
            )
    ok_a = np.isfinite(theta)
    if ok_a.any():
        rad = np.radians(theta[ok_a]) if degrees else theta[ok_a]
        peak = float(np.max(np.abs(rad)))
        if peak > ANGLE_MAX:
            k = int(lines[ok_a][int(np.argmax(np.abs(rad)))])
            raise LogError(
                f"{path}: line {k}: angle {float(theta[ok_a][int(np.argmax(np.abs(rad)))]):g} is beyond ±2π rad"
                + ("" if degrees else ": if the column is in degrees, add --degrees")
            )
        both = ok_a & ok_t
        if np.count_nonzero(both) > 2:
            rate = np.abs(np.diff(np.radians(theta[both]) if degrees else theta[both]) / np.diff(t[both]))
            p99 = float(np.percentile(rate, 99))
            if p99 > RATE_MAX:
                raise LogError(
                    f"{path}: the angle moves at {p99:.3g} rad/s (99th percentile), beyond {RATE_MAX:g} rad/s: "
                    "check the units of the time (s) and the angle (rad, or --degrees)"
                )
        if degrees and float(np.max(np.abs(theta[ok_a]))) < DEGREES_TINY:
            warnings.append(f"{path}: every angle is below {DEGREES_TINY}° with --degrees: is the column in rad?")
    ok_g = np.isfinite(torque)
    if ok_g.any():
        p99 = float(np.percentile(np.abs(torque[ok_g]), 99))
        if p99 > TORQUE_MAX:
            raise LogError(
                f"{path}: the torque reaches {p99:.3g} N·m (99th percentile of |Γ|), beyond {TORQUE_MAX:g} N·m: "
                "the column must be in N·m (is it in N·mm or raw counts?)"
            )
        if float(np.max(np.abs(torque[ok_g]))) < TORQUE_TINY:
            warnings.append(f"{path}: every |torque| is below {TORQUE_TINY:g} N·m: kN·m, or a dead channel?")
    return warnings


def run(args: argparse.Namespace) -> int:
    import time

    import numpy as np

    import estimators
    from benchmarks.runinfo import staged_output, write_config, write_csv
    from flexarm_env.params import LinkParams

    names = [n.strip() for n in args.estimators.split(",") if n.strip()]
    if not names:
        raise UsageError("--estimators is empty")
    try:
        defaults = LinkParams()
        link = LinkParams(
            length=defaults.length if args.length is None else args.length,
            stiffness=defaults.stiffness if args.stiffness is None else args.stiffness,
            gravity=defaults.gravity if args.gravity is None else args.gravity,
        )
        # only what the command line sets: the rest are the estimators' defaults, as online
        kwargs = {"algebraic": {"reset_period": args.reset_period}} if args.reset_period is not None else {}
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
    """The estimator of ``NAME`` (the paper's, on ``link``) or ``NAME+model`` (given ``tier``'s model)."""
    import estimators
    from estimators import registry
    from flexarm_env import presets

    name, aware = registry.parse_spec(spec)  # ValueError naming a bad name or option
    extra = kwargs.get(name, {})
    if not aware:
        return estimators.make(name, link=link, **extra)
    if tier is None:
        raise ValueError(f"estimator {spec!r} needs --model TIER (paper, rig or hard)")
    return estimators.make(name, model=presets.get(tier), **extra)


def _bench(ests: dict[str, Any], t, th, g) -> dict[str, float]:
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
    import numpy as np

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
