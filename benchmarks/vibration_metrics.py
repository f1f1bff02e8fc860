"""The metrics of ``flexarm vibration`` (the table of :mod:`benchmarks.vibration`'s doc) and how a move is measured.

:func:`move_windows` splits an episode into its moves and the window after each; :func:`move_metrics`
measures each move from the true tip angle (an oracle used for scoring only). :data:`METRICS` names
them with their units, :data:`SCORED` those normalized against the oracle and :data:`COMPARED` those
on which every pair of controllers is tested. ``flexarm sweep`` scores its controllers with them too.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from benchmarks.rollout import Episode

#: Each metric's display unit.
METRICS: dict[str, str] = {
    "residual_peak": "mrad",
    "residual_rms": "mrad",
    "settling_time": "s",
    "steady_error": "mrad",
    "itae": "mrad·s²",
    "peak_torque": "N·m",
    "effort": "mrad",
}
#: The metrics normalized against the oracle: the tracking ones, which the oracle is designed for and
#: must bound. The residual vibration is reported beside them (and compared between controllers), not
#: normalized: no oracle here minimizes it (fixed's residual peak beats every oracle's on some cells).
SCORED = ("steady_error", "itae")
#: The metrics on which every pair of controllers is tested (:func:`benchmarks.vibration.significance`).
COMPARED = ("residual_rms", "residual_peak", "steady_error", "itae")


def move_windows(scenario: Any) -> list[tuple[float, float, float]]:
    """``(t0, t1, te)`` per motion of the scenario's reference: its start, end, end of the window after it (s).

    Moves that follow each other with no rest between them and no payload event (exp2's periods)
    are one motion.
    """
    events = sorted(e.time for e in scenario.events)
    motions: list[list[float]] = []
    for move in scenario.reference.moves:
        t0, t1 = move.t0, move.t0 + move.duration
        if motions and t0 <= motions[-1][1] + 1e-9 and not any(motions[-1][1] - 1e-9 <= e <= t0 + 1e-9 for e in events):
            motions[-1][1] = t1
        else:
            motions.append([t0, t1])
    out = []
    for k, (t0, t1) in enumerate(motions):
        ends = [scenario.duration] + [e for e in events if e > t1 + 1e-9]
        if k + 1 < len(motions):
            ends.append(motions[k + 1][0])
        out.append((t0, t1, min(ends)))
    return out


def move_metrics(trace: Episode, scenario: Any, band: float) -> list[dict[str, float]]:
    """The metrics of the module doc for every move, in display units; ``band`` in rad."""
    t, err = trace.t, trace.theta_t - trace.theta_ref
    out = []
    for t0, t1, te in move_windows(scenario):
        if t[-1] < te - 1e-6:  # the episode ended (strain limit) before this move's window did: the worst
            whole = t >= t0 - 1e-9
            reached = bool(whole.any())
            out.append(
                {
                    "t0": t0,
                    "t1": t1,
                    "te": te,
                    "lost": 1.0,
                    # the payload the window would have carried, as the scenario schedules it
                    "payload_kg": float(scenario.payload_at(0.5 * (t1 + te))),
                    **{m: math.inf for m in ("residual_peak", "residual_rms", "steady_error", "itae")},
                    "settling_time": math.nan,
                    "peak_torque": float(np.max(np.abs(trace.torque[whole]))) if reached else math.nan,
                    "effort": 1e3 * float(np.sqrt(np.mean(trace.offset[whole] ** 2))) if reached else math.nan,
                }
            )
            continue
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
                "lost": 0.0,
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
