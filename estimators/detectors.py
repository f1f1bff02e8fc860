"""Blind change detection: decide from the data alone that the payload changed.

:class:`ChangeDetector` holds the tuning of a threshold-and-confirm test, the same for every
estimator: an alarm is raised at the ``confirm``-th consecutive sample whose statistic exceeds
``threshold`` in magnitude while the test is active. The test is active while the estimator's
previous estimate was valid and at least ``min_window`` after its last reset (a fit that is
still settling, or one that does not identify the payload, is not tested). Each estimator
decides what it tests:

- the algebraic estimator: the residual of eq. (10) with the previous sample's estimate,
  divided by its expected noise level (:mod:`estimators.algebraic`, ``docs/estimators.md``);
- RLS: its a-priori residual divided by the residual's predicted standard deviation
  (:mod:`estimators.rls`);
- the EKF: the exponentially weighted mean of its normalised innovations ``e / √S``, divided by
  that mean's standard deviation for white innovations (:mod:`estimators.ekf`).

On an alarm the estimator resets (a new window, or the covariance and the mass state) at that
sample and reports no valid estimate until the new fit identifies the payload. The algebraic
offline path applies the same rule to whole arrays with :meth:`ChangeDetector.active` and
:meth:`ChangeDetector.count_runs`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, overload

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class ChangeDetector:
    """Threshold-and-confirm test on a normalised statistic.

    Parameters
    ----------
    threshold : float
        Alarm level of ``|statistic|`` (dimensionless: the statistics are normalised by their
        noise level).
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

    @overload
    def active(self, armed: bool, elapsed: float) -> bool: ...
    @overload
    def active(self, armed: NDArray[np.bool_], elapsed: NDArray[np.float64]) -> NDArray[np.bool_]: ...

    def active(self, armed: Any, elapsed: Any) -> Any:
        """Whether the test is active: the previous estimate identified (``armed``) and at least
        ``min_window`` since the last reset (``elapsed``, s).

        On one sample (bools and floats, online) or on arrays of them (the algebraic offline path):
        the one statement of the rule, so that both paths gate alike.
        """
        return armed & (elapsed >= self.min_window)

    def step_exceedance(self, count: int, over: bool) -> tuple[int, bool]:
        """One sample: the count of consecutive exceedances after it, and whether it alarms.

        ``over`` is the caller's ``active and |statistic| > threshold``.
        """
        count = count + 1 if over else 0
        return count, count >= self.confirm

    @staticmethod
    def count_runs(over: NDArray[np.bool_], start: int = 0) -> NDArray[np.int64]:
        """:meth:`step_exceedance`'s count after each sample of ``over``, from ``count = start``."""
        k = np.arange(over.size)
        last_not_over = np.maximum.accumulate(np.where(over, -1 - start, k)) if over.size else k
        return k - last_not_over
