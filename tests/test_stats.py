"""benchmarks.stats: bootstrap intervals that cover, scores that normalize, tests that reject when they should."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks import stats


def test_median_interval_covers_the_true_median_about_95_percent_of_the_time():
    rng = np.random.default_rng(0)
    hits = 0
    for k in range(150):
        sample = rng.lognormal(0.0, 0.5, size=20)  # true median 1
        ci = stats.median_ci(sample, seed=k)
        hits += ci.low <= 1.0 <= ci.high
        assert ci.low <= ci.value <= ci.high
    assert 0.87 <= hits / 150 <= 0.995


def test_never_converged_runs_count_as_slowest():
    ci = stats.median_ci([0.2, 0.3, math.nan, math.nan, math.nan])
    assert math.isinf(ci.value) and math.isinf(ci.high)
    assert stats.median_ci([0.2, 0.3, 0.25, math.nan, 0.28]).value == pytest.approx(0.28)


@pytest.mark.parametrize("share", [0.0, 0.4, 1.0])
def test_normalized_score_is_the_share_of_the_oracles_improvement(share: float):
    rng = np.random.default_rng(1)
    open_loop = rng.uniform(3.0, 5.0, 12)
    oracle = open_loop * rng.uniform(0.05, 0.1, 12)
    method = open_loop - share * (open_loop - oracle)  # exactly that share on every seed
    ci = stats.normalized_score(open_loop, method, oracle)
    assert ci.low - 1e-9 <= share <= ci.high + 1e-9
    assert ci.value == pytest.approx(share, abs=0.08)
    assert math.isnan(stats.normalized_score(oracle, method, open_loop).value)  # oracle no better: undefined


def test_paired_difference_and_holm():
    rng = np.random.default_rng(2)
    a = rng.normal(1.0, 0.2, 15)
    same = stats.paired_difference(a, a)
    assert same.p_value == 1.0 and same.difference.value == 0.0
    shifted = stats.paired_difference(a, a - 0.1 + rng.normal(0, 0.01, 15))
    assert shifted.p_value < 0.01 and shifted.difference.excludes_zero and shifted.difference.low > 0
    noisy = stats.paired_difference(a, a + rng.normal(0, 0.2, 15))
    assert noisy.p_value > 0.05 or not noisy.difference.excludes_zero
    assert stats.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])


def test_an_interval_holds_its_estimate_when_resamples_only_reorder_the_sum():
    # Two seeds (from a rig run) where the resample that repeats the data sums in another order: the
    # upper endpoint came out 2 ulps below the score itself.
    open_loop = [1.413572378596073, 1.413572378596073]
    method = [1.2312214141352307, 0.8261543529270998]
    oracle = [1.0119320430177492, 1.7402530213841416]
    score = stats.normalized_score(open_loop, method, oracle)
    assert score.low <= score.value <= score.high
    assert score.high == score.value and score.low < 0.0
    # a genuinely spread sample keeps its spread interval
    rng = np.random.default_rng(3)
    spread = stats.median_ci(rng.normal(size=40))
    assert spread.high - spread.low > 0.2


# ---------------------------------------------------------------------------- rliable aggregates
def test_run_scores_put_the_oracle_median_at_one_open_loop_at_zero_and_a_lost_beam_last():
    from benchmarks.stats import run_scores

    open_loop, oracle = np.array([10.0, 12.0, 11.0]), np.array([1.0, 3.0, 2.0])
    np.testing.assert_allclose(run_scores(open_loop, oracle, oracle), [10 / 9, 8 / 9, 1.0])
    np.testing.assert_allclose(run_scores(open_loop, open_loop, oracle), [1 / 9, -1 / 9, 0.0])
    lost = run_scores(open_loop, np.array([np.nan, 2.0, np.inf]), oracle)
    assert lost[0] == -np.inf and lost[2] == -np.inf and lost[1] == 1.0
    assert np.isnan(run_scores(oracle, open_loop, open_loop)).all()  # the "oracle" no better: undefined


def test_aggregates_equal_their_definitions():
    from scipy.stats import mannwhitneyu, trim_mean

    from benchmarks.stats import aggregate

    rng = np.random.default_rng(4)
    a = rng.normal(0.9, 0.1, (8, 2))
    b = rng.normal(0.7, 0.2, (8, 2))
    b[0, 0] = -np.inf  # a lost beam
    taus = np.array([0.0, 0.5, 0.8, 1.0])
    out = aggregate({"a": a, "b": b}, thresholds=taus, resamples=40)
    assert out.iqm["a"].value == pytest.approx(trim_mean(a.ravel(), 0.25), rel=1e-12)
    assert out.iqm["a"].low < out.iqm["a"].value < out.iqm["a"].high
    for name, x in (("a", a), ("b", b)):
        np.testing.assert_allclose(out.profile[name][0], [(x > t).mean() for t in taus])
        assert np.all(out.profile[name][1] <= out.profile[name][0] + 1e-12)
        assert np.all(out.profile[name][0] <= out.profile[name][2] + 1e-12)
    # P(a > b) per task is the Mann–Whitney U statistic over n·m pairs (ties count half), averaged over tasks
    u = np.mean([mannwhitneyu(a[:, k], b[:, k]).statistic / (8 * 8) for k in range(2)])
    assert out.improvement[("a", "b")].value == pytest.approx(u, rel=1e-12)
    assert out.improvement[("a", "b")].value + out.improvement[("b", "a")].value == pytest.approx(1.0)


def test_aggregates_are_reproducible_and_refuse_ragged_or_undefined_scores():
    from benchmarks.stats import aggregate

    x = np.random.default_rng(0).random((5, 2))
    one, two = aggregate({"x": x, "y": 1 - x}, resamples=20), aggregate({"x": x, "y": 1 - x}, resamples=20)
    assert one.iqm == two.iqm and one.improvement == two.improvement
    with pytest.raises(ValueError, match="one shape"):
        aggregate({"x": x, "y": x[:4]})
    with pytest.raises(ValueError, match="NaN"):
        aggregate({"x": np.where(x > 0.5, np.nan, x)})


def test_every_bootstrap_interval_is_scipys_percentile_bootstrap_from_one_seeded_generator():
    """median_ci and mean_ci (and so the sweep's bootstrap_ci) are scipy.stats.bootstrap, percentile, 2000
    resamples, drawn from numpy.random.default_rng(seed): one definition for every table."""
    from scipy.stats import bootstrap

    from benchmarks.stats import mean_ci, median_ci
    from benchmarks.sweep import bootstrap_ci

    x = np.random.default_rng(11).normal(3.0, 1.0, 25)
    for ours, fn in ((median_ci(x, seed=4), np.median), (mean_ci(x, seed=4), np.mean)):
        ref = bootstrap(
            (x,), fn, n_resamples=2000, confidence_level=0.95, method="percentile", rng=np.random.default_rng(4)
        )
        assert (ours.value, ours.low, ours.high) == (fn(x), ref.confidence_interval.low, ref.confidence_interval.high)
    assert bootstrap_ci(x, "converged", seed=4) == tuple(vars(mean_ci(x, seed=4)).values())
    assert bootstrap_ci(x, "residual_rms", seed=4) == tuple(vars(median_ci(x, seed=4)).values())
    assert all(math.isnan(v) for v in vars(mean_ci([])).values())


def test_probability_of_improvement_is_rliables():
    from rliable import metrics

    rng = np.random.default_rng(5)
    x, y = rng.normal(0.9, 0.1, (20, 6)), rng.normal(0.85, 0.1, (15, 6))
    x[0, 0] = y[0, 0]  # a tie counts half
    x[3, 2] = -np.inf  # a lost beam ranks last
    assert stats.probability_of_improvement(x, y) == pytest.approx(metrics.probability_of_improvement(x, y), rel=1e-12)
    assert stats.probability_of_improvement(x, x) == pytest.approx(0.5)


def test_ratio_interval_is_the_pooled_share_with_whole_units_resampled():
    ci = stats.ratio_ci([9, 50, 0, 1], [10, 100, 0, 2])
    assert ci.value == pytest.approx(60 / 112) and ci.low <= ci.value <= ci.high
    # units that agree give a point
    assert stats.ratio_ci([5, 50], [10, 100]) == stats.Interval(0.5, 0.5, 0.5)
    # two units: a resample is both of the first (0), both of the second (1) or one of each
    # (10/1010), each pair of draws as likely; the 2.5 % and 97.5 % percentiles are 0 and 1. A
    # bootstrap over samples instead of units would give a narrow interval around 10/1010.
    ci = stats.ratio_ci([0, 10], [1000, 10])
    assert ci.value == pytest.approx(10 / 1010) and (ci.low, ci.high) == (0.0, 1.0)
    assert math.isnan(stats.ratio_ci([0, 0], [0, 0]).value)
    with pytest.raises(ValueError, match="one value per unit"):
        stats.ratio_ci([1, 2], [3])


def test_pairwise_compares_every_pair_on_the_seeds_both_have_and_holm_adjusts_the_family():
    from benchmarks.stats import holm, paired_difference, pairwise

    rng = np.random.default_rng(3)
    values = {(m, cell): {s: float(rng.normal(k, 1)) for s in range(8)} for k, m in enumerate("abc") for cell in "xy"}
    del values[("c", "y")][0]  # c misses seed 0 in cell y: that cell compares the other seven
    cells = [("x",), ("y",)]
    tests = pairwise(values, ["a", "b", "c"], cells, family="all")
    assert [(t.a, t.b, t.cell) for t in tests] == [(a, b, c) for a, b in ("ab", "ac", "bc") for c in cells]
    by_hand = paired_difference(
        [values[("b", "y")][s] for s in range(1, 8)], [values[("c", "y")][s] for s in range(1, 8)]
    )
    assert tests[-1].comparison == by_hand
    assert [t.p_holm for t in tests] == holm([t.comparison.p_value for t in tests])
    per_pair = pairwise(values, ["a", "b", "c"], cells, family="pair")
    assert [t.p_holm for t in per_pair[:2]] == holm([t.comparison.p_value for t in per_pair[:2]])
    assert all(t.significant == (t.p_holm < 0.05) for t in tests + per_pair)
    with pytest.raises(ValueError, match="family"):
        pairwise(values, ["a", "b"], cells, family="tier")
