"""Statistics that make benchmark tables rank methods: bootstrap confidence intervals and paired tests.

- :func:`median_ci` and :func:`mean_ci`: a median (a run that never converges counts as ``+inf``,
  the slowest) or a mean over seeds with its 95 % bootstrap interval (``scipy.stats.bootstrap``,
  percentile method, 2000 resamples, ``numpy.random.default_rng(seed)``);
- :func:`ratio_ci`: a pooled share ``sum(hits) / sum(counts)`` over units of unequal size (the
  valid samples of episodes) with its 95 % bootstrap interval, the units resampled in pairs;
- :func:`mean_t_ci`: a mean over a few training seeds with its Student-t interval (a bootstrap of
  three values cannot give an interval);
- :func:`normalized_score`: ``(open_loop − method) / (open_loop − oracle)`` on the medians over
  seeds, as Atari's human-normalized score (1: as good as the oracle, 0: no better than open loop),
  with a paired bootstrap interval over seeds (the same episodes resampled for the three).
- :func:`paired_difference`: the paired bootstrap interval of a difference between two methods
  over the same seeds and the Wilcoxon signed-rank test's p-value; :func:`holm` adjusts a family of
  p-values for multiple comparisons (Holm–Bonferroni), which decides "significant" in the tables;
  :func:`pairwise` runs both over every pair of methods and every cell of a table.
- :func:`run_scores` and :func:`aggregate`: scores aggregated over scenarios and seeds the way RL
  researchers read them (Agarwal et al., 2021, through ``rliable``): the interquartile mean with a
  stratified-bootstrap interval, performance profiles, and the probability of improvement of each
  method over each other.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from itertools import combinations
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats
from scipy.stats import bootstrap, wilcoxon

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
            rng=np.random.default_rng(seed),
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
    if x.size == 0:
        return Interval(math.nan, math.nan, math.nan)
    x = np.where(np.isnan(x), np.inf, x)
    low, high = _bootstrap([x], _median, seed)
    return Interval(float(np.median(x)), low, high)


def mean_ci(values: ArrayLike, seed: int = 0) -> Interval:
    """The mean over seeds and its 95 % bootstrap interval (NaN for no values)."""
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        return Interval(math.nan, math.nan, math.nan)
    low, high = _bootstrap([x], _mean, seed)
    return Interval(float(np.mean(x)), low, high)


def _mean(x: NDArray[np.float64], axis: int = -1) -> NDArray[np.float64]:
    return np.mean(x, axis=axis)


def _ratio(hits: NDArray[np.float64], counts: NDArray[np.float64], axis: int = -1) -> NDArray[np.float64]:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sum(hits, axis=axis) / np.sum(counts, axis=axis)


def ratio_ci(hits: ArrayLike, counts: ArrayLike, seed: int = 0) -> Interval:
    """The pooled share ``sum(hits) / sum(counts)`` and its 95 % bootstrap interval over the units.

    One value of each per unit (an episode: its samples that pass, its samples counted); the
    bootstrap resamples whole units, ``hits`` and ``counts`` together, so that the samples of one
    episode, which are correlated, move as one. NaN when nothing is counted.
    """
    h, c = np.asarray(hits, dtype=float), np.asarray(counts, dtype=float)
    if h.shape != c.shape or h.ndim != 1:
        raise ValueError(f"hits and counts need one value per unit, got shapes {h.shape} and {c.shape}")
    if h.size == 0 or not np.sum(c) > 0:
        return Interval(math.nan, math.nan, math.nan)
    low, high = _bootstrap([h, c], _ratio, seed)
    return Interval(float(_ratio(h, c)), low, high)


def mean_t_ci(values: ArrayLike, level: float = CONFIDENCE) -> Interval:
    """The mean and its ``level`` confidence interval (Student's t); NaN bounds for a single value."""
    x = np.asarray(values, dtype=float)
    mean = float(np.mean(x))
    if x.size < 2:
        return Interval(mean, math.nan, math.nan)
    half = float(stats.t.ppf(0.5 + level / 2, x.size - 1) * np.std(x, ddof=1) / math.sqrt(x.size))
    return Interval(mean, mean - half, mean + half)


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


@dataclass(frozen=True)
class PairedTest:
    """One cell's paired comparison of methods ``a`` and ``b`` (:func:`pairwise`)."""

    a: str
    b: str
    cell: tuple[Any, ...]
    comparison: Comparison
    p_holm: float  # Holm-adjusted over the test's family
    significant: bool  # p_holm < ALPHA

    def row(self, cell_names: Sequence[str], unit: str = "") -> dict[str, Any]:
        """A tidy row: ``a``, ``b``, the cell's coordinates named by ``cell_names``, the difference and
        its interval (columns ending in ``unit``: ``"_s"`` gives ``median_difference_s``) and the p-values."""
        return {
            "a": self.a,
            "b": self.b,
            **dict(zip(cell_names, self.cell)),
            f"median_difference{unit}": self.comparison.difference.value,
            f"ci_low{unit}": self.comparison.difference.low,
            f"ci_high{unit}": self.comparison.difference.high,
            "p_value": self.comparison.p_value,
            "p_holm": self.p_holm,
            "significant": self.significant,
        }


def pairwise(
    values: Mapping[tuple[Any, ...], Mapping[int, float]],
    names: Sequence[str],
    cells: Sequence[tuple[Any, ...]],
    family: str = "all",
) -> list[PairedTest]:
    """Every pair of ``names`` compared in every cell on the seeds both have (:func:`paired_difference`).

    Parameters
    ----------
    values : mapping
        ``values[(name, *cell)]``: the value of each seed (seed -> value) of method ``name`` in ``cell``.
    names : sequence of str
        The methods, in order: the pairs are ``(names[i], names[j])`` for ``i < j``.
    cells : sequence of tuple
        The cells, in order; a cell where a pair has fewer than two seeds in common is left out.
    family : str
        What Holm's correction adjusts over: ``"all"`` the tests of every pair and cell, ``"pair"``
        each pair's own cells.

    Returns
    -------
    list of PairedTest
        Pair by pair, cell by cell.
    """
    if family not in ("all", "pair"):
        raise ValueError(f"family must be 'all' or 'pair', got {family!r}")
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1 :]]
    found: list[tuple[str, str, tuple[Any, ...], Comparison]] = []
    for a, b in pairs:
        for cell in cells:
            va, vb = values.get((a, *cell), {}), values.get((b, *cell), {})
            seeds = sorted(set(va) & set(vb))
            if len(seeds) >= 2:
                found.append((a, b, cell, paired_difference([va[s] for s in seeds], [vb[s] for s in seeds])))
    groups = [found] if family == "all" else [[t for t in found if t[:2] == pair] for pair in pairs]
    out: list[PairedTest] = []
    for group in groups:
        for (a, b, cell, cmp), p in zip(group, holm([t[3].p_value for t in group])):
            out.append(PairedTest(a, b, cell, cmp, p, bool(p < ALPHA)))
    return out


def run_scores(open_loop: ArrayLike, method: ArrayLike, oracle: ArrayLike) -> NDArray[np.float64]:
    """One normalized score per seed: ``(median(open_loop) − method) / (median(open_loop) − median(oracle))``.

    As Atari's human-normalized score, every run of a task is normalized by the same two reference
    figures of that task (here the medians over seeds of open loop and of the oracle, for a
    lower-is-better metric): 1 is the oracle's typical run, 0 open loop's. NaN where the oracle's
    median is no better than open loop's; a non-finite metric (a lost beam) scores −inf.
    """
    ol, m, orc = (np.asarray(v, dtype=float) for v in (open_loop, method, oracle))
    if m.ndim != 1 or ol.shape != m.shape or orc.shape != m.shape:
        raise ValueError("open_loop, method and oracle need one value per seed, on the same seeds")
    top, best = float(np.median(ol)), float(np.median(orc))
    if not top > best:
        return np.full(m.shape, math.nan)
    with np.errstate(invalid="ignore"):
        return np.where(np.isfinite(m), (top - m) / (top - best), -np.inf)


@dataclass(frozen=True)
class Aggregate:
    """Aggregates of normalized scores over tasks and runs, per method, with 95 % stratified-bootstrap intervals.

    Attributes
    ----------
    iqm : dict of str to Interval
        The interquartile mean of every run of every task (the mean of the middle 50 %).
    thresholds : ndarray
        The scores τ at which the profiles are evaluated.
    profile : dict of str to (ndarray, ndarray, ndarray)
        The performance profile: the share of runs scoring above each τ, and its interval's low and
        high ends.
    improvement : dict of (str, str) to Interval
        ``P(X > Y)`` for each ordered pair ``(x, y)`` of methods: the probability that a run of ``x``
        scores above a run of ``y`` on the same task (ties count half), averaged over tasks.
    """

    iqm: dict[str, Interval]
    thresholds: NDArray[np.float64]
    profile: dict[str, tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]
    improvement: dict[tuple[str, str], Interval]


def aggregate(
    scores: Mapping[str, ArrayLike], thresholds: ArrayLike | None = None, seed: int = 0, resamples: int = RESAMPLES
) -> Aggregate:
    """Interquartile mean, performance profile and probability of improvement, with ``rliable``.

    Parameters
    ----------
    scores : mapping of str to array of shape (runs, tasks)
        Normalized scores (higher is better, 1 the oracle) of each method: one row per seed, one
        column per task (a tier's scenarios). Every method has the same shape. A lost beam is −inf:
        it ranks last and falls below every threshold.
    thresholds : array, optional
        The τ of the performance profiles (default 0 to 1.2 in steps of 0.05).
    seed : int
        Seed of the bootstrap.
    resamples : int
        Bootstrap resamples.

    Returns
    -------
    Aggregate
    """
    data = {name: np.asarray(v, dtype=float) for name, v in scores.items()}
    shapes = {v.shape for v in data.values()}
    if len(data) < 1 or len(shapes) != 1 or len(shape := shapes.pop()) != 2 or min(shape) < 1:
        raise ValueError(
            "scores need one (runs, tasks) array per method, all of one shape; got shapes "
            f"{ {name: v.shape for name, v in data.items()} }"
        )
    if any(np.isnan(v).any() for v in data.values()):
        raise ValueError("a score is NaN (undefined): leave that task out of the aggregate")
    taus = np.arange(0.0, 1.2 + 1e-9, 0.05) if thresholds is None else np.asarray(thresholds, dtype=float)

    def rng() -> np.random.RandomState:
        # rliable draws its resamples from numpy's global generator (the RandomState it passes to
        # arch is not used for them): seeded here, and restored below.
        np.random.seed(seed)  # noqa: NPY002  (rliable's generator is the global one)
        return np.random.RandomState(seed)

    state = np.random.get_state()  # noqa: NPY002
    try:
        return _rliable_estimates(data, taus, resamples, rng)
    finally:
        np.random.set_state(state)  # noqa: NPY002


def probability_of_improvement(x: ArrayLike, y: ArrayLike) -> float:
    """``P(X > Y)``: over tasks, the mean share of run pairs in which ``x`` scores above ``y`` (ties count half).

    ``rliable.metrics.probability_of_improvement`` (the Mann–Whitney U over ``n·m`` per task,
    averaged over tasks) in one numpy expression: rliable's calls scipy once per task, which its
    bootstrap repeats thousands of times per pair (tested equal).

    Parameters
    ----------
    x, y : array of shape (runs, tasks)
        Two methods' scores; the runs may differ in number, the tasks not.
    """
    a, b = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    above = a[:, None, :] > b[None, :, :]
    ties = a[:, None, :] == b[None, :, :]
    return float(np.mean(above.mean(axis=(0, 1)) + 0.5 * ties.mean(axis=(0, 1))))


def _rliable_estimates(
    data: dict[str, NDArray[np.float64]],
    taus: NDArray[np.float64],
    resamples: int,
    rng: Callable[[], np.random.RandomState],
) -> Aggregate:
    from rliable import library as rly  # heavy: arch, pandas, statsmodels and matplotlib, about 1.5 s
    from rliable import metrics

    def interval(estimate: Mapping[Any, np.ndarray], bounds: Mapping[Any, np.ndarray], key: Any) -> Interval:
        return Interval(float(estimate[key][0]), float(bounds[key][0, 0]), float(bounds[key][1, 0]))

    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        # arch deprecates the RandomState argument that rliable passes on
        warnings.simplefilter("ignore", FutureWarning)
        value, bounds = rly.get_interval_estimates(
            data,
            lambda x: np.array([metrics.aggregate_iqm(x)]),
            reps=resamples,
            confidence_interval_size=CONFIDENCE,
            random_state=rng(),
        )
        iqm = {name: interval(value, bounds, name) for name in data}
        value, bounds = rly.get_interval_estimates(
            data,
            lambda x: rly.score_distributions(x, taus),
            reps=resamples,
            confidence_interval_size=CONFIDENCE,
            random_state=rng(),
        )
        profile = {name: (value[name], bounds[name][0], bounds[name][1]) for name in data}
        pairs = {(x, y): (data[x], data[y]) for x, y in combinations(data, 2)}
        value, bounds = rly.get_interval_estimates(
            pairs,
            lambda x, y: np.array([probability_of_improvement(x, y)]),
            reps=resamples,
            confidence_interval_size=CONFIDENCE,
            random_state=rng(),
        )
    improvement = {}
    for x, y in pairs:  # P(Y > X) = 1 − P(X > Y): one bootstrap per unordered pair
        forward = interval(value, bounds, (x, y))
        improvement[x, y] = forward
        improvement[y, x] = Interval(1.0 - forward.value, 1.0 - forward.high, 1.0 - forward.low)
    return Aggregate(iqm, taus, profile, improvement)


__all__ = [
    "ALPHA",
    "Aggregate",
    "Comparison",
    "Interval",
    "aggregate",
    "holm",
    "mean_ci",
    "mean_t_ci",
    "median_ci",
    "normalized_score",
    "paired_difference",
    "probability_of_improvement",
    "ratio_ci",
    "run_scores",
]
