"""Convergence metrics of Table 2 on series with a known answer."""

import math

import numpy as np
import pytest

from benchmarks.convergence import convergence_time, final_error, held, within
from benchmarks.paper import TABLE2, paper_time


def test_time_is_last_entry_into_the_band_that_lasts():
    t = np.arange(0, 3.001, 0.001)
    truth = np.full_like(t, 2.0)
    est = 2.0 * (1 + 0.3 * np.exp(-t / 0.2))  # error 30 % e^{-t/0.2}
    expected = {thr: 0.2 * math.log(0.3 / thr) for thr in (0.10, 0.05, 0.02)}
    valid = np.ones_like(t, bool)
    for thr, tc in expected.items():
        assert convergence_time(t, est, valid, truth, thr) == pytest.approx(tc, abs=1.5e-3)
    est2 = est.copy()
    est2[(t > 1.0) & (t < 1.01)] = 3.0  # a late excursion resets the clock
    assert convergence_time(t, est2, valid, truth, 0.02) == pytest.approx(1.01, abs=1.5e-3)
    est3 = est.copy()
    est3[-1] = 2.5
    assert math.isnan(convergence_time(t, est3, valid, truth, 0.10))
    assert convergence_time(t, est, valid, truth, 0.10, window=(0.0, 0.3)) == pytest.approx(expected[0.10], abs=2e-3)
    assert math.isnan(convergence_time(t, est, valid, truth, 0.02, window=(0.0, 0.5)))


def test_invalid_or_nan_samples_do_not_count_as_converged():
    t = np.linspace(0, 1, 11)
    est = np.full(11, 1.0)
    valid = np.ones(11, bool)
    valid[:4] = False
    assert convergence_time(t, est, valid, np.ones(11), 0.05) == pytest.approx(0.4)
    est[6] = np.nan
    assert convergence_time(t, est, np.ones(11, bool), np.ones(11), 0.05) == pytest.approx(0.7)
    assert within([1.0, np.nan], [True, True], [1.0, 1.0], 0.1).tolist() == [True, False]
    with pytest.raises(ValueError, match="window"):
        convergence_time(t, est, valid, np.ones(11), 0.05, window=(5.0, 6.0))


def test_held_keeps_the_last_finite_value_over_nans_and_nan_before_the_first():
    values = np.array([np.nan, np.nan, 1.0, np.nan, 2.0, np.nan, np.nan, 3.0])
    np.testing.assert_array_equal(held(values), [np.nan, np.nan, 1.0, 1.0, 2.0, 2.0, 2.0, 3.0])
    np.testing.assert_array_equal(held([np.nan, np.nan]), [np.nan, np.nan])
    np.testing.assert_array_equal(held([]), [])


def test_final_error_and_paper_table():
    assert final_error([1.0, 2.2], [2.0, 2.0]) == pytest.approx(0.1)
    assert paper_time("m2", "exp3", 0.05) == 0.132
    assert paper_time("m1", "exp1", 0.10) == 0.57 and paper_time("m3", "exp2", 0.02) == 1.16
    assert paper_time("m4", "exp1", 0.1) is None and paper_time("m1", "exp1", 0.03) is None
    # The paper's averages (Section 4.3) follow from its Table 2.
    large = [TABLE2[p][e] for p in TABLE2 for e in ("exp1", "exp2")]
    np.testing.assert_allclose(np.mean(large, axis=0), [0.475, 0.665, 1.035], atol=0.006)
