"""Convergence metrics of an estimate series against the true payload (pure functions)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike


def within(estimate: ArrayLike, valid: ArrayLike, truth: ArrayLike, threshold: float) -> np.ndarray:
    """Samples whose estimate is valid, finite and within ``threshold`` (relative) of ``truth``."""
    est = np.asarray(estimate, float)
    true = np.asarray(truth, float)
    with np.errstate(invalid="ignore"):
        ok = np.abs(est - true) <= threshold * np.abs(true)
    return ok & np.asarray(valid, bool) & np.isfinite(est)


def convergence_time(
    t: ArrayLike,
    estimate: ArrayLike,
    valid: ArrayLike,
    truth: ArrayLike,
    threshold: float,
    window: tuple[float, float] = (0.0, np.inf),
    start: float = 0.0,
) -> float:
    """Time (s) from ``start`` until the estimate is within ``threshold`` and stays so to the window's end.

    Only samples with ``window[0] <= t <= window[1]`` count. Returns NaN when the last sample
    of the window is not within the band (the run never converges).
    """
    t = np.asarray(t, float)
    inside = (t >= window[0]) & (t <= window[1])
    if not inside.any():
        raise ValueError(f"window {window!r} holds no sample of t in [{t[0]}, {t[-1]}]")
    ok = within(estimate, valid, truth, threshold)[inside]
    times = t[inside]
    if not ok[-1]:
        return float("nan")
    bad = np.flatnonzero(~ok)
    first = 0 if bad.size == 0 else bad[-1] + 1
    return float(times[first] - start)


def final_error(estimate: ArrayLike, truth: ArrayLike) -> float:
    """Signed relative error of the last sample, ``(m̂ − m) / m``."""
    est, true = np.asarray(estimate, float), np.asarray(truth, float)
    return float((est[-1] - true[-1]) / true[-1])


#: The recordings' lengths from the estimator's start (s), per experiment: where a cell that never
#: converges is counted.
WINDOWS = {"exp1": 3.0, "exp2": 8.0, "exp3": 2.8}


def estimator_start(scenario: Any, exp3_start: str = "hit") -> float:
    """When the estimators start (s): t = 0, or the first hammer hit of exp3 with ``exp3_start="hit"``."""
    if scenario.name == "exp3" and exp3_start == "hit" and scenario.hits:
        return float(scenario.hits[0].time)
    return 0.0


def cell_time(times: np.ndarray) -> float:
    """A cell's simulated time: the median over seeds (a seed that never converges counts as slowest), NaN
    when that median does not converge."""
    median = float(np.median(np.where(np.isfinite(times), times, np.inf)))
    return median if math.isfinite(median) else math.nan
