"""Statistics that make benchmark tables rank methods: bootstrap confidence intervals and paired tests.

- :func:`median_ci`: a median over seeds with its 95 % bootstrap interval (``scipy.stats.bootstrap``,
  percentile method; a run that never converges counts as ``+inf``, the slowest).
- :func:`normalized_score`: ``(open_loop − method) / (open_loop − oracle)`` on the medians over
  seeds, as Atari's human-normalized score (1: as good as the oracle, 0: no better than open loop),
  with a paired bootstrap interval over seeds (the same episodes resampled for the three).
- :func:`paired_difference`: the paired bootstrap interval of a difference between two methods
  over the same seeds and the Wilcoxon signed-rank test's p-value; :func:`holm` adjusts a family of
  p-values for multiple comparisons (Holm–Bonferroni), which decides "significant" in the tables.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

CONFIDENCE = 0.95
RESAMPLES = 2000
ALPHA = 0.05


@dataclass(frozen=True)
class Interval:
    """An estimate with its bootstrap confidence interval."""

    value: float
    low: float
    high: float

    def text(self, digits: int = 3) -> str:
        """``value [low, high]``."""
        return f"{_fmt(self.value, digits)} [{_fmt(self.low, digits)}, {_fmt(self.high, digits)}]"

    @property
    def excludes_zero(self) -> bool:
        """True when the interval lies wholly on one side of 0."""
        return self.low > 0 or self.high < 0


def _fmt(x: float, digits: int) -> str:
    if math.isinf(x):
        return "∞" if x > 0 else "−∞"
    if math.isnan(x):
        return "–"
    return f"{x:.{digits}f}"


def _bootstrap(
    samples: Sequence[NDArray[np.float64]], statistic: Callable[..., NDArray[np.float64]], seed: int
) -> tuple[float, float]:
    from scipy.stats import bootstrap

    if samples[0].size < 2:
        value = float(statistic(*samples, axis=-1))
        return value, value
    with warnings.catch_warnings(), np.errstate(invalid="ignore", divide="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.simplefilter("ignore", UserWarning)  # degenerate resamples (all equal): the interval is a point
        result = bootstrap(
            tuple(samples),
            statistic,
            paired=len(samples) > 1,
            vectorized=True,
            confidence_level=CONFIDENCE,
            n_resamples=RESAMPLES,
            method="percentile",
            random_state=seed,
        )
    low, high = float(result.confidence_interval.low), float(result.confidence_interval.high)
    value = float(statistic(*samples, axis=-1))
    if math.isnan(low):
        low = value
    if math.isnan(high):
        high = value
    # Resamples that repeat the data give the statistic again, summed in another order: an endpoint
    # off the estimate by rounding alone (a few ulps) is the estimate.
    tol = 1e-12 * max(1.0, abs(value)) if math.isfinite(value) else 0.0
    if value < low <= value + tol:
        low = value
    if value - tol <= high < value:
        high = value
    return low, high


def _median(x: NDArray[np.float64], axis: int = -1) -> NDArray[np.float64]:
    return np.median(x, axis=axis)


def median_ci(values: ArrayLike, seed: int = 0) -> Interval:
    """The median over seeds and its 95 % bootstrap interval; NaN (never converged) counts as +inf."""
    x = np.asarray(values, dtype=float)
    x = np.where(np.isnan(x), np.inf, x)
    low, high = _bootstrap([x], _median, seed)
    return Interval(float(np.median(x)), low, high)


def _score(
    open_loop: NDArray[np.float64], method: NDArray[np.float64], oracle: NDArray[np.float64], axis: int = -1
) -> NDArray[np.float64]:
    ol, m, orc = (np.median(v, axis=axis) for v in (open_loop, method, oracle))
    with np.errstate(divide="ignore", invalid="ignore"):
        return (ol - m) / (ol - orc)


def normalized_score(open_loop: ArrayLike, method: ArrayLike, oracle: ArrayLike, seed: int = 0) -> Interval:
    """``(open_loop − method) / (open_loop − oracle)`` on medians over seeds, with a paired bootstrap interval.

    The three arrays hold one value per seed of a lower-is-better metric on the same episodes.
    NaN where the oracle is no better than open loop (the score is undefined there).
    """
    samples = [np.asarray(v, dtype=float) for v in (open_loop, method, oracle)]
    if any(s.shape != samples[0].shape for s in samples):
        raise ValueError("open_loop, method and oracle need one value per seed, on the same seeds")
    if not np.median(samples[0]) > np.median(samples[2]):
        return Interval(math.nan, math.nan, math.nan)
    low, high = _bootstrap(samples, _score, seed)
    return Interval(float(_score(samples[0], samples[1], samples[2])), low, high)


@dataclass(frozen=True)
class Comparison:
    """A paired comparison of two methods over the same seeds."""

    difference: Interval  # statistic(a) − statistic(b) with its bootstrap interval
    p_value: float  # Wilcoxon signed-rank, two-sided (1.0 when every pair is equal)


def paired_difference(
    a: ArrayLike, b: ArrayLike, statistic: Callable[..., NDArray[np.float64]] = _median, seed: int = 0
) -> Comparison:
    """``statistic(a) − statistic(b)`` with its paired bootstrap interval, and the Wilcoxon signed-rank p-value.

    NaN values (a run that never converged) count as +inf for the statistic and rank last in the test.
    """
    from scipy.stats import wilcoxon

    x, y = (np.asarray(v, dtype=float) for v in (a, b))
    if x.shape != y.shape:
        raise ValueError("a and b need one value per seed, on the same seeds")
    x, y = np.where(np.isnan(x), np.inf, x), np.where(np.isnan(y), np.inf, y)

    def diff(u: NDArray[np.float64], v: NDArray[np.float64], axis: int = -1) -> NDArray[np.float64]:
        with np.errstate(invalid="ignore"):
            return statistic(u, axis=axis) - statistic(v, axis=axis)

    low, high = _bootstrap([x, y], diff, seed)
    # Ranks are finite: a never-converged run is replaced by a value larger than every finite one.
    top = np.nanmax(np.where(np.isfinite(np.r_[x, y]), np.r_[x, y], -np.inf), initial=0.0)
    xf, yf = (np.where(np.isinf(v), 2 * abs(top) + 1, v) for v in (x, y))
    if np.all(xf == yf):
        p = 1.0
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            p = float(wilcoxon(xf, yf, zero_method="wilcox").pvalue)
    return Comparison(Interval(float(diff(x, y)), low, high), p)


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm–Bonferroni adjusted p-values (same order); significant where the adjusted value < :data:`ALPHA`."""
    p = np.asarray(p_values, dtype=float)
    order = np.argsort(p)
    m = p.size
    adjusted = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, (m - rank) * p[i])
        adjusted[i] = min(1.0, running)
    return adjusted.tolist()


__all__ = ["ALPHA", "Comparison", "Interval", "holm", "median_ci", "normalized_score", "paired_difference"]
