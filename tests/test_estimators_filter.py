"""The state-variable filter of RLS (estimators.differentiation): its discretization and its response."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import cont2discrete

from estimators.differentiation import StateVariableFilter


@pytest.mark.parametrize(("bandwidth", "h"), [(2 * math.pi * 10.0, 1e-3), (2 * math.pi * 10.0, 2.5e-4), (300.0, 4e-3)])
def test_discretization_is_scipys_first_order_hold(bandwidth: float, h: float) -> None:
    """``Φ, Γ₀, Γ₁`` (from the one zero-order hold, dynamics.zoh) equal scipy's first-order hold.

    ``cont2discrete(method="foh")`` returns its result in the shifted state ``ξ = x − Γ₁ u``:
    ``A_d = Φ``, ``D_d = Γ₁`` (C = I, D = 0) and ``B_d = Γ₀ − Γ₁ + Φ Γ₁``. Measured: ``Φ`` and ``Γ₁``
    bit-equal, ``Γ₀`` within 1.3e-16 of its largest entry.
    """
    svf = StateVariableFilter(bandwidth, 1)
    phi, gam0, gam1 = svf.discrete(h)
    w = bandwidth
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-(w**3), -3.0 * w**2, -3.0 * w]])
    b = np.array([[0.0], [0.0], [w**3]])
    ad, bd, _, dd, _ = cont2discrete((a, b, np.eye(3), np.zeros((3, 1))), h, method="foh")
    np.testing.assert_allclose(phi, ad, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(gam1, dd[:, 0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(gam0, bd[:, 0] + gam1 - ad @ gam1, rtol=1e-12, atol=1e-12)
    # A constant input held for ever is a fixed point: F(0) = 1, so [u, 0, 0] (each state in its scale ω^k).
    rest = (phi @ [1.0, 0.0, 0.0] + gam0) / [1.0, w, w * w]
    np.testing.assert_allclose(rest, [1.0, 0.0, 0.0], rtol=0, atol=1e-14)


def test_a_ramp_is_filtered_exactly() -> None:
    """Input ``u = t`` from rest: ``F u = t − 3/ω + e^{−ωt} (3/ω + 2t + ω t²/2)`` and its two derivatives.

    The first-order hold is exact for an input linear between samples, so the samples match the
    closed form to rounding on unequal steps too (measured: within 5e-14 of each state's largest value).
    """
    w = 2 * math.pi * 10.0
    rng = np.random.default_rng(0)
    t = np.concatenate(([0.0], np.cumsum(rng.uniform(0.5e-3, 1.5e-3, 1000))))
    svf = StateVariableFilter(w, 2)
    svf.reset(np.zeros(2))
    got = [svf.x[:, 0].copy()]
    for k in range(1, t.size):
        got.append(svf.step(t[k] - t[k - 1], np.full(2, t[k - 1]), np.full(2, t[k]))[:, 1].copy())
    x = np.array(got)
    e = np.exp(-w * t)
    y = t - 3 / w + e * (3 / w + 2 * t + w * t**2 / 2)
    dy = 1 - e * (1 + w * t + (w * t) ** 2 / 2)
    ddy = w**3 * t**2 * e / 2
    scale = np.array([t[-1], 1.0, np.max(ddy)])
    np.testing.assert_allclose(x / scale, np.column_stack([y, dy, ddy]) / scale, rtol=0, atol=1e-12)
