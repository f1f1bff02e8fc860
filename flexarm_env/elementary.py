"""cos, sin and expm1 in plain IEEE arithmetic, the same operations as the compiled kernel's.

The compiled kernel (``_elementary.h``, included by ``_kernel.c``) computes these functions with
the same additions, multiplications, divisions and selects, in the same order, without fused
multiply-adds (the kernel is built with ``-ffp-contract=off``; numpy never contracts). Every step
is an IEEE operation rounded once, so numpy here and the kernel's vectorized loops give the same
bits by construction, with no call to a math library in either.

The algorithms and their coefficients are FreeBSD's msun (fdlibm): ``__kernel_sin``,
``__kernel_cos``, the medium-size branch of ``__ieee754_rem_pio2`` and ``expm1``, written without
branches (every case computed, one selected):

- :func:`cos`, :func:`sin`, :func:`sincos`: ``n = rint(x · 2/π)``, the argument reduced to
  ``|r| <= π/4`` (plus an ulp) as ``r = y0 + y1`` with a three-part Cody–Waite split of ``π/2``
  (``π/2`` to 118 bits), the kernels' polynomials on ``r``, and the quadrant ``n mod 4`` picking
  ``±sin r`` or ``±cos r``. Accurate to within 1 ulp of the true value (against glibc's, the
  C library's correctly rounded in practice: within 1 ulp, tested over ``|x| <= 100``) for
  ``|x| < 2^19 π/2``, beyond which ``n · π/2`` stops being exact; NaN and ±inf give NaN.
- :func:`expm1`: ``exp(x) − 1`` for ``x <= 0`` (the arguments of :func:`tanh`): ``k = rint(x / ln 2)``,
  ``x = k ln 2 + r`` with a two-part ``ln 2``, the rational approximation of ``expm1 r`` and
  ``2^k (1 + expm1 r) − 1``. Within 1 ulp (tested against glibc's). ``x < −40`` is taken as −40,
  whose ``expm1`` rounds to −1 as every such ``x``'s does; NaN stays NaN. Not for ``x > 0``.
- :func:`tanh`: ``−e / (e + 2)`` with ``e = expm1(−2|z|)``, the sign of ``z``: within 3 ulp of
  numpy's ``tanh``, relative precision kept near 0.

The rounding of ``n`` and ``k`` to integers is ``(v + 1.5·2^52) − 1.5·2^52`` (exact for
``|v| < 2^51`` in round-to-nearest), arithmetic that vectorizes on every x86-64 level, and the
quadrant is ``n − 4 rint(n / 4)`` in {−2 … 2}, a float, so the selects compare floats.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: 1.5 · 2^52: ``(v + ROUNDER) − ROUNDER`` is ``rint(v)`` for ``|v| < 2^51`` (round to nearest even).
ROUNDER = float.fromhex("0x1.8p52")
INV_PIO2 = float.fromhex("0x1.45f306dc9c883p-1")  # 2/π
PIO2_1 = float.fromhex("0x1.921fb54400000p+0")  # the first 33 bits of π/2: n · PIO2_1 exact for |n| < 2^20
PIO2_2 = float.fromhex("0x1.0b4611a600000p-34")  # the next 33 bits
PIO2_2T = float.fromhex("0x1.3198a2e037073p-69")  # π/2 − PIO2_1 − PIO2_2, rounded

# __kernel_sin: sin r ≈ r + S1 r³ + … + S6 r¹³ on |r| <= π/4
S1 = float.fromhex("-0x1.5555555555549p-3")
S2 = float.fromhex("0x1.111111110f8a6p-7")
S3 = float.fromhex("-0x1.a01a019c161d5p-13")
S4 = float.fromhex("0x1.71de357b1fe7dp-19")
S5 = float.fromhex("-0x1.ae5e68a2b9cebp-26")
S6 = float.fromhex("0x1.5d93a5acfd57cp-33")
# __kernel_cos: cos r ≈ 1 − r²/2 + C1 r⁴ + … + C6 r¹⁴ on |r| <= π/4
C1 = float.fromhex("0x1.555555555554cp-5")
C2 = float.fromhex("-0x1.6c16c16c15177p-10")
C3 = float.fromhex("0x1.a01a019cb1590p-16")
C4 = float.fromhex("-0x1.27e4f809c52adp-22")
C5 = float.fromhex("0x1.1ee9ebdb4b1c4p-29")
C6 = float.fromhex("-0x1.8fae9be8838d4p-37")

INV_LN2 = float.fromhex("0x1.71547652b82fep+0")  # 1/ln 2
LN2_HI = float.fromhex("0x1.62e42fee00000p-1")  # ln 2's first 32 bits: k · LN2_HI exact for |k| < 2^21
LN2_LO = float.fromhex("0x1.a39ef35793c76p-33")  # ln 2 − LN2_HI, rounded
# expm1's rational approximation on |r| <= ln 2 / 2
Q1 = float.fromhex("-0x1.11111111110f4p-5")
Q2 = float.fromhex("0x1.a01a019fe5585p-10")
Q3 = float.fromhex("-0x1.4ce199eaadbb7p-14")
Q4 = float.fromhex("0x1.0cfca86e65239p-18")
Q5 = float.fromhex("-0x1.afdb76e09c32dp-23")
#: The lowest argument of :func:`expm1`: below it, the result rounds to −1 (expm1(−40) = −1 + 4e−18).
EXPM1_LOW = -40.0
#: 2^52 + 1023: ``k + POW2_BIAS`` holds ``k + 1023`` (a double's exponent field for 2^k) in its low bits.
POW2_BIAS = 4503599627371519.0


def _reduce(x: Array) -> tuple[Array, Array, Array]:
    """``x = n π/2 + y0 + y1``: the reduced argument ``(y0, y1)`` (rad, ``|y0| <= π/4`` + an ulp) and ``n mod 4``.

    The quadrant is returned as ``n − 4 rint(n / 4)``, a float in {−2, −1, 0, 1, 2}.
    """
    fn = (x * INV_PIO2 + ROUNDER) - ROUNDER
    r0 = x - fn * PIO2_1
    w = fn * PIO2_2
    r = r0 - w
    w = fn * PIO2_2T - ((r0 - r) - w)
    y0 = r - w
    y1 = (r - y0) - w
    quadrant = fn - 4.0 * ((fn * 0.25 + ROUNDER) - ROUNDER)
    return y0, y1, quadrant


def _kernel_sin(y0: Array, y1: Array) -> Array:
    """``sin(y0 + y1)`` for ``|y0| <= π/4`` (``__kernel_sin`` with its tail ``y1``)."""
    z = y0 * y0
    w = z * z
    r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6)
    v = z * y0
    return y0 - ((z * (0.5 * y1 - v * r) - y1) - v * S1)


def _kernel_cos(y0: Array, y1: Array) -> Array:
    """``cos(y0 + y1)`` for ``|y0| <= π/4`` (``__kernel_cos`` with its tail ``y1``)."""
    z = y0 * y0
    w = z * z
    r = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6))
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + (z * r - y0 * y1))


def sincos(x: Any) -> tuple[Array, Array]:
    """``(sin x, cos x)`` of the angles ``x`` (rad), one argument reduction for both.

    Parameters
    ----------
    x : array_like
        Angles (rad); accurate for ``|x| < 2^19 π/2``.

    Returns
    -------
    (ndarray, ndarray)
        ``sin x`` and ``cos x`` (dimensionless), float64 arrays of ``x``'s shape, each within 1 ulp.
    """
    y0, y1, q = _reduce(np.asarray(x, dtype=np.float64))
    s, c = _kernel_sin(y0, y1), _kernel_cos(y0, y1)
    odd = (q == 1.0) | (q == -1.0)
    sin_r, cos_r = np.where(odd, c, s), np.where(odd, s, c)
    # sin x is negated in quadrants 2 and 3 (q ∈ {2, −2, −1}), cos x in quadrants 1 and 2 (q ∈ {1, 2, −2})
    sin_x = np.where((q < -0.5) | (q > 1.5), -sin_r, sin_r)
    cos_x = np.where((q > 0.5) | (q < -1.5), -cos_r, cos_r)
    return sin_x, cos_x


def sin(x: Any) -> Array:
    """``sin x`` of the angles ``x`` (rad), within 1 ulp for ``|x| < 2^19 π/2`` (see :func:`sincos`)."""
    return sincos(x)[0]


def cos(x: Any) -> Array:
    """``cos x`` of the angles ``x`` (rad), within 1 ulp for ``|x| < 2^19 π/2`` (see :func:`sincos`)."""
    return sincos(x)[1]


def _pow2(k: Array) -> Array:
    """``2^k`` for whole ``k`` in [−1022, 0], exactly: ``k + 1023`` moved into a double's exponent field."""
    bits = (k + POW2_BIAS).view(np.uint64) << np.uint64(52)
    return bits.view(np.float64)


def expm1(x: Any) -> Array:
    """``exp(x) − 1`` for ``x <= 0`` (dimensionless), within 1 ulp; relative precision kept near 0.

    Parameters
    ----------
    x : array_like
        Arguments ``<= 0``; below −40 the result is −1 (rounded, as the true value's). Not for ``x > 0``.

    Returns
    -------
    ndarray
        ``expm1 x``, float64 of ``x``'s shape; NaN for NaN.
    """
    x = np.asarray(x, dtype=np.float64)
    x = np.where(x < EXPM1_LOW, EXPM1_LOW, x)
    k = (x * INV_LN2 + ROUNDER) - ROUNDER
    hi = x - k * LN2_HI
    lo = k * LN2_LO
    r = hi - lo
    c = (hi - r) - lo
    hfx = 0.5 * r
    hxs = r * hfx
    r1 = 1.0 + hxs * (Q1 + hxs * (Q2 + hxs * (Q3 + hxs * (Q4 + hxs * Q5))))
    t = 3.0 - r1 * hfx
    e = hxs * ((r1 - t) / (6.0 - r * t))
    near = r - (r * e - hxs)  # k = 0: c = 0
    e = (r * (e - c) - c) - hxs
    first = 0.5 * (r - e) - 0.5  # k = −1
    far = (1.0 - (e - r)) * _pow2(k) - 1.0  # k <= −2
    return np.where(k == 0.0, near, np.where(k == -1.0, first, far))


def tanh(z: Any) -> Array:
    """``tanh z`` (dimensionless) as ``−e / (e + 2)``, ``e = expm1(−2|z|)``, with the sign of ``z``: within 3 ulp.

    Parameters
    ----------
    z : array_like
        Arguments (dimensionless); ±inf give ±1, NaN gives NaN.

    Returns
    -------
    ndarray
        ``tanh z``, float64 of ``z``'s shape.
    """
    z = np.asarray(z, dtype=np.float64)
    e = expm1(-2.0 * np.abs(z))
    return np.copysign(-e / (e + 2.0), z)
