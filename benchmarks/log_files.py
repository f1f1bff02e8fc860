r"""The CSV logs of ``flexarm estimate``: reading them and checking that their units are plausible.

:func:`read_log` reads the named columns of a log; :func:`check_units` checks their units. Both
raise :class:`LogError` naming the file and, where there is one, the line of the defect.

What the reader takes, and what it refuses (``flexarm estimate`` exits 2, naming the file and line):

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

Warnings are returned by :func:`check_units`; ``flexarm estimate`` prints them and keeps them in
``config.json`` (``warnings``).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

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
