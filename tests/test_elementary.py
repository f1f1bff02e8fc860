"""flexarm_env.elementary (cos, sin, expm1, tanh in plain IEEE arithmetic) and the kernel's copy of it.

Accuracy against independent references: numpy's ``sin``, ``cos`` and ``expm1`` (glibc's, within an
ulp of the true value) and numpy's own ``tanh``, over the arguments the physics sees (angles within a
few rad, and far beyond; the friction's ``expm1(−2|z|)``). Then the kernel's ``_elementary.h``,
through a loop vectorized as the kernel's are, against the numpy functions: bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_env import compiled, elementary

needs_kernel = pytest.mark.skipif(
    not compiled.available(), reason=f"compiled kernel not built: {compiled.unavailable_reason()}"
)


def ulps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The distance in ulps between float64 arrays (the count of doubles between them; ±0 are 0 apart)."""
    ia, ib = np.asarray(a, np.float64).view(np.int64), np.asarray(b, np.float64).view(np.int64)
    lowest = np.int64(np.iinfo(np.int64).min)
    ia = np.where(ia < 0, lowest - ia, ia)  # doubles ordered as integers, negatives below the positives
    ib = np.where(ib < 0, lowest - ib, ib)
    return np.abs(ia - ib)


def angles(seed: int, n: int = 1_000_000) -> np.ndarray:
    """Angles (rad): most within a few rad, as the arm's, some far out and some tiny."""
    rng = np.random.default_rng(seed)
    return np.concatenate(
        [
            rng.uniform(-4.0, 4.0, n // 2),
            rng.uniform(-100.0, 100.0, n // 4),
            rng.uniform(-1e5, 1e5, n // 8),
            rng.uniform(-1e-6, 1e-6, n // 8),
            np.arange(-64, 65) * (np.pi / 4),  # the quadrants' edges, where the reduction cancels most
        ]
    )


def friction_arguments(seed: int, n: int = 1_000_000) -> np.ndarray:
    """``−2|z|`` of the friction's ``z = θm'/v_c``: small and large, down past −40 where ``expm1`` is −1."""
    rng = np.random.default_rng(seed)
    return -np.concatenate([rng.exponential(1.0, n // 2), rng.uniform(0.0, 60.0, n // 2), 2.0 ** -np.arange(60.0)])


def test_sin_and_cos_are_within_an_ulp_of_glibcs() -> None:
    x = angles(0)
    sin_x, cos_x = elementary.sincos(x)
    assert ulps(sin_x, np.sin(x)).max() <= 1
    assert ulps(cos_x, np.cos(x)).max() <= 1
    np.testing.assert_array_equal(elementary.sin(x), sin_x)
    np.testing.assert_array_equal(elementary.cos(x), cos_x)


def test_expm1_is_within_an_ulp_of_glibcs_and_tanh_within_3_of_numpys() -> None:
    x = friction_arguments(1)
    assert ulps(elementary.expm1(x), np.expm1(x)).max() <= 1
    z = np.concatenate([x, -x]) / 2.0
    assert ulps(elementary.tanh(z), np.tanh(z)).max() <= 3


def test_special_values_keep_their_ieee_meaning() -> None:
    with np.errstate(invalid="ignore"):
        sin_x, cos_x = elementary.sincos(np.array([0.0, -0.0, np.inf, -np.inf, np.nan]))
    np.testing.assert_array_equal(np.signbit(sin_x[:2]), [False, True])
    np.testing.assert_array_equal(cos_x[:2], [1.0, 1.0])
    assert np.isnan(sin_x[2:]).all() and np.isnan(cos_x[2:]).all()
    e = elementary.expm1(np.array([-0.0, -np.inf, -1e300, np.nan]))
    assert e[0] == 0.0 and np.signbit(e[0])
    np.testing.assert_array_equal(e[1:3], [-1.0, -1.0])
    assert np.isnan(e[3])
    t = elementary.tanh(np.array([0.0, -0.0, np.inf, -np.inf, 1e-300, np.nan]))
    np.testing.assert_array_equal(t[:5], [0.0, -0.0, 1.0, -1.0, 1e-300])
    np.testing.assert_array_equal(np.signbit(t[:2]), [False, True])
    assert np.isnan(t[5])


def test_scalars_give_0d_arrays_of_the_same_values() -> None:
    assert float(elementary.cos(1.0)) == elementary.cos(np.array([1.0]))[0]
    assert elementary.sin(np.zeros((2, 3))).shape == (2, 3)


@needs_kernel
@pytest.mark.parametrize("name", compiled.ELEMENTARY)
def test_the_kernels_functions_are_numpys_bit_for_bit(name: str) -> None:
    x = friction_arguments(2) if name == "expm1" else angles(3)
    x = np.concatenate([x, [np.nan, -np.inf] if name == "expm1" else [np.nan, np.inf, -np.inf]])
    with np.errstate(invalid="ignore"):
        expected = getattr(elementary, name)(x)
    np.testing.assert_array_equal(compiled.elementary(name, x).view(np.int64), expected.view(np.int64))
