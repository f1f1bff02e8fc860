"""Blind change detection: decide from the data alone that the payload changed.

:class:`ChangeDetector` holds the tuning of a threshold-and-confirm test on a residual in
N·m: an alarm is raised at the ``confirm``-th consecutive sample whose residual exceeds
``threshold`` while the test is active. The algebraic estimator feeds it the normalised
residual of the paper's eq. (10) (see :mod:`estimators.algebraic`); the EKF feeds it its
normalised innovation. The same rule is implemented sample by sample (:meth:`ChangeDetector.step`)
and over whole arrays (:meth:`ChangeDetector.first_alarm`) so that the offline path of the
algebraic estimator equals its online path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class ChangeDetector:
    """Threshold-and-confirm test on a residual.

    Parameters
    ----------
    threshold : float
        Alarm level of ``|residual|`` (units of the residual: N·m for the algebraic estimator's
        normalised eq. (10) residual, dimensionless ``|innovation| / sqrt(S)`` for the EKF).
    confirm : int
        Consecutive samples above ``threshold`` needed for an alarm (>= 1).
    min_window : float
        The test is inactive until this long (s) after a reset, while the fit still settles.
    """

    threshold: float = 0.05
    confirm: int = 10
    min_window: float = 0.2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.threshold) and self.threshold > 0):
            raise ValueError(f"ChangeDetector.threshold must be finite and > 0, got {self.threshold!r}")
        if isinstance(self.confirm, bool) or int(self.confirm) != self.confirm or self.confirm < 1:
            raise ValueError(f"ChangeDetector.confirm must be a whole number >= 1, got {self.confirm!r}")
        if not (math.isfinite(self.min_window) and self.min_window >= 0):
            raise ValueError(f"ChangeDetector.min_window must be finite and >= 0 s, got {self.min_window!r}")

    def step(self, count: int, residual: float, active: bool) -> tuple[int, bool]:
        """One sample: the updated count of consecutive exceedances and whether it alarms."""
        return self.step_exceedance(count, active and abs(residual) > self.threshold)

    def step_exceedance(self, count: int, over: bool) -> tuple[int, bool]:
        """:meth:`step` on an exceedance decided by the caller (``|residual| > threshold`` while active)."""
        count = count + 1 if over else 0
        return count, count >= self.confirm

    def counts(self, residual: NDArray[np.float64], active: NDArray[np.bool_], start: int = 0) -> NDArray[np.int64]:
        """Consecutive-exceedance count after each sample: :meth:`step` over arrays from ``count = start``."""
        return self.count_runs(active & (np.abs(residual) > self.threshold), start)

    @staticmethod
    def count_runs(over: NDArray[np.bool_], start: int = 0) -> NDArray[np.int64]:
        """Consecutive-exceedance count after each sample from the exceedances ``over`` themselves.

        ``start`` is the count before the first sample (a run carried over from earlier samples).
        """
        k = np.arange(over.size)
        last_not_over = np.maximum.accumulate(np.where(over, -1 - start, k)) if over.size else k
        return k - last_not_over

    def first_alarm(
        self, residual: NDArray[np.float64], active: NDArray[np.bool_], start: int = 0
    ) -> tuple[int, NDArray[np.int64]]:
        """The index of the first alarm over arrays (or -1), and the counts of :meth:`counts`."""
        c = self.counts(residual, active, start)
        hits = np.flatnonzero(c >= self.confirm)
        return (int(hits[0]) if hits.size else -1), c
