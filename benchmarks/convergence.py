"""Convergence metrics of an estimate series against the true payload (pure functions)."""

from __future__ import annotations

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


def held(values: ArrayLike) -> np.ndarray:
    """``values`` with each NaN after the first finite one replaced by the last finite one before it.

    The raw fit is NaN on a rejected sample (an outlier, a saturated reading): the output of an
    estimator without ``valid`` holds its last value there.
    """
    values = np.asarray(values, float)
    finite = np.isfinite(values)
    last = np.maximum.accumulate(np.where(finite, np.arange(values.size), -1))
    return np.where(last >= 0, values[np.maximum(last, 0)], np.nan)


def final_error(estimate: ArrayLike, truth: ArrayLike) -> float:
    """Signed relative error of the last sample, ``(m̂ − m) / m``."""
    est, true = np.asarray(estimate, float), np.asarray(truth, float)
    return float((est[-1] - true[-1]) / true[-1])
