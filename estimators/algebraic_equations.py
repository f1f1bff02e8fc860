"""The paper's algebraic identification, equations (4), (10), (11) and (13), and its standard error: once.

The online estimator (:mod:`estimators.algebraic`) calls these functions on one sample, the
offline path (:mod:`estimators.algebraic_offline`) on a run of samples, with the same
floating-point operations; :class:`Window` holds one window's running states.

Equations
---------
Tip angle from the measurements, eq. (4)::

    θ = θm − Γ / c

With ``τ`` the time since the window's origin, the Brunovsky filters of eq. (11), zero initial
states::

    q = z1,  z1' = z2,  z2' = τ² Γ
    β = z3 + τ² θ,  z3' = z4 − 4 τ θ,  z4' = 2 θ
    ξ = z5,  z5' = z6,  z6' = τ² cos θ
    η = z7,  z7' = z8 + τ² θ,  z8' = −2 τ θ

give eq. (10), ``q = m a + ν η`` with ``a = l² β + g l ξ``, and the least-squares fit over the
window, eq. (13)::

    [m, ν]ᵀ = N⁻¹ ∫ φ q dτ,   N = ∫ φ φᵀ dτ,   φ = [a, η]ᵀ

Every integral is advanced by the trapezoidal rule between consecutive samples (second order in
the sample period). Where ``ν`` is not identified (``det N`` small) or the two-parameter fit has no
physical sense (``m <= 0``, ``ν < 0``), ``m`` alone is fitted with ``ν`` at its prior.

Standard error
--------------
With ``g = N⁻¹ e₁`` (``[1/N_aa, 0]`` for the one-parameter fit), ``X = ∫ φ τ``, ``Y = ∫ φ`` and
``F = ∫ φ τ⁴/12`` over the window, the mass error due to white torque noise (``σΓ``, estimated from
the data), white tip-angle noise (``σθ² + σΓ²/c²``) and a tare bias (``σb``) is::

    var(m̂) = σΓ² V_q + m̂² (σθ² + σΓ²/c²) V_θ + σb² (gᵀF)²
    V = Σ_j (gᵀ(α_j X + β_j Y − Z_j))²,   Z_j = α_j X_j + β_j Y_j − d_j φ_j

summed over the samples ``j`` of the window, with ``X_j``, ``Y_j`` the sums up to ``j`` and, per
sample of period ``h``: ``α = h τ²``, ``β = −h τ³``, ``d = 0`` (torque, through ``q``) and
``α = h (2l² − g l τ² sin θ)``, ``β = h τ (g l τ² sin θ − 6 l²)``, ``d = h l² τ²`` (tip angle, through
``β`` and ``ξ``). ``V`` expands into ten running sums per source, so the cost stays O(1) per sample.
The derivation, and the Monte Carlo checks that it is calibrated, are in ``docs/estimators.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

#: Names of the running sums of the trapezoidal rule (level 3) and of the standard error (level 4).
SUMS = ("saa", "sae", "see", "saq", "seq", "xa", "xe", "ya", "ye", "fa", "fe")
STD_SUMS = tuple(
    f"{src}_{name}"
    for src in ("q", "t")
    for name in ("aa", "bb", "ab", "aza", "aze", "bza", "bze", "zaa", "zae", "zee")
)


# ---------------------------------------------------------------------- the equations, once
# Each function takes floats or numpy arrays alike: the online path calls them on one sample,
# the offline path on a run of samples, with the same floating-point operations.
def level1(tau: Any, theta: Any, gamma: Any, cos_theta: Any) -> tuple[Any, ...]:
    """Integrands of ``z2, z4, z6, z8``: ``τ² Γ, 2 θ, τ² cos θ, −2 τ θ``."""
    tau2 = tau * tau
    return tau2 * gamma, 2.0 * theta, tau2 * cos_theta, -2.0 * tau * theta


def level2(tau: Any, theta: Any, z2: Any, z4: Any, z6: Any, z8: Any) -> tuple[Any, ...]:
    """Integrands of ``z1, z3, z5, z7``: ``z2, z4 − 4 τ θ, z6, z8 + τ² θ``."""
    return z2, z4 - 4.0 * tau * theta, z6, z8 + tau * tau * theta


def regressors(l2: float, gl: float, tau: Any, theta: Any, z1: Any, z3: Any, z5: Any, z7: Any) -> tuple[Any, ...]:
    """``q``, ``a = l² β + g l ξ`` and ``η`` of eq. (10)."""
    return z1, l2 * (z3 + tau * tau * theta) + gl * z5, z7


def level3(tau: Any, q: Any, a: Any, e: Any) -> tuple[Any, ...]:
    """Integrands of the trapezoidal sums :data:`SUMS`: ``N``, ``∫ φ q``, ``X``, ``Y`` and ``F``."""
    t4 = tau * tau
    t4 = t4 * t4 / 12.0
    return a * a, a * e, e * e, a * q, e * q, a * tau, e * tau, a, e, a * t4, e * t4


def level4(
    l2: float,
    gl: float,
    h: Any,
    tau: Any,
    sin_theta: Any,
    a: Any,
    e: Any,
    xa: Any,
    xe: Any,
    ya: Any,
    ye: Any,
    var_theta: Any,
) -> tuple[Any, ...]:
    """Increments of the plain sums :data:`STD_SUMS` at one sample of period ``h`` (s).

    ``X = (xa, xe)`` and ``Y = (ya, ye)`` are the trapezoidal sums up to and including the sample.
    For each source, ``(α², β², αβ, α Z, β Z, Z Zᵀ)`` with ``Z = α X + β Y − d φ``; the tip-angle
    source's are weighted by this sample's noise variance ``var_theta`` (rad²).
    """
    al = h * tau * tau  # torque through q = ∫∫ τ² Γ
    be = -al * tau
    za = al * xa + be * ya
    ze = al * xe + be * ye
    gs = gl * tau * tau * sin_theta  # tip angle through β (z3 and τ² θ) and ξ (cos θ)
    w = h * var_theta**0.5
    al2 = w * (2.0 * l2 - gs)
    be2 = w * tau * (gs - 6.0 * l2)
    d = w * l2 * tau * tau
    wa = al2 * xa + be2 * ya - d * a
    we = al2 * xe + be2 * ye - d * e
    return (
        al * al,
        be * be,
        al * be,
        al * za,
        al * ze,
        be * za,
        be * ze,
        za * za,
        za * ze,
        ze * ze,
        al2 * al2,
        be2 * be2,
        al2 * be2,
        al2 * wa,
        al2 * we,
        be2 * wa,
        be2 * we,
        wa * wa,
        wa * we,
        we * we,
    )


def source_variance(ga: Any, ge: Any, gx: Any, gy: Any, s: Sequence[Any]) -> Any:
    """``Σ_j (gᵀ(α_j X + β_j Y − Z_j))²`` from one source's ten sums ``s`` and ``gᵀX``, ``gᵀY``.

    ``ge`` is the float 0 for the fit of ``m`` alone: its terms, exactly zero, are left out.
    """
    saa, sbb, sab, aza, aze, bza, bze, zaa, zae, zee = s
    if isinstance(ge, float) and ge == 0.0:
        return saa * gx * gx + sbb * gy * gy + 2.0 * sab * gx * gy - 2.0 * ga * (gx * aza + gy * bza) + ga * ga * zaa
    return (
        saa * gx * gx
        + sbb * gy * gy
        + 2.0 * sab * gx * gy
        - 2.0 * gx * (ga * aza + ge * aze)
        - 2.0 * gy * (ga * bza + ge * bze)
        + ga * ga * zaa
        + 2.0 * ga * ge * zae
        + ge * ge * zee
    )


# ---------------------------------------------------------------------- one window
class Window:
    """The running states of one window since its origin (s): filters, sums and its detector's state."""

    __slots__ = (
        "origin",
        "tau",
        "p1",
        "z1",
        "p2",
        "z2",
        "p3",
        "s3",
        "s4",
        "q",
        "a",
        "e",
        "excited",
        "was_valid",
        "m_prev",
        "nu_prev",
        "count",
        "k_theta",
        "k_motor",
        "pm1",
        "zm1",
        "pm2",
        "zm2",
    )

    def __init__(self, origin: float, k_theta: float = 0.0, k_motor: float = 0.0) -> None:
        self.origin = origin
        # the beam with mass (estimators.beam_model.BeamTerms, kg·m²): q + kθ β(θ) − km β(θm) replaces q
        self.k_theta, self.k_motor = k_theta, k_motor
        self.pm1 = self.zm1 = 0.0  # β(θm)'s filters: z4's integrand 2 θm and integral (level 1)
        self.pm2 = self.zm2 = 0.0  # z3's integrand z4 − 4 τ θm and integral (level 2)
        self.tau: float | None = None  # τ of the last sample (None: no sample yet)
        self.p1 = [0.0] * 4  # last integrands of level 1 (z2, z4, z6, z8) and their integrals
        self.z1 = [0.0] * 4
        self.p2 = [0.0] * 4  # level 2 (z1, z3, z5, z7)
        self.z2 = [0.0] * 4
        self.p3 = [0.0] * len(SUMS)  # level 3 (trapezoidal sums)
        self.s3 = [0.0] * len(SUMS)
        self.s4 = [0.0] * len(STD_SUMS)  # level 4 (plain sums)
        self.q = self.a = self.e = 0.0
        self.excited = False  # the mass excitation test has passed in this window
        self.was_valid = False  # the previous sample's fit was valid (the detector tests only then)
        self.m_prev = math.nan  # the previous sample's fit (the detector's residual uses it)
        self.nu_prev = math.nan
        self.count = 0  # detector: consecutive exceedances

    def advance(
        self,
        tau: float,
        theta: float,
        gamma: float,
        cos_theta: float,
        sin_theta: float,
        var_theta: float,
        l2: float,
        gl: float,
        theta_m: float = 0.0,
    ) -> None:
        """One trapezoidal step of every integral to ``τ`` (s); ``var_theta`` the tip-angle noise (rad²).

        ``theta_m`` (rad), the motor angle, enters only through the beam's terms (``k_motor``).
        """
        tau_prev = self.tau
        if tau_prev is None:
            if tau > 0.0:  # origin before the first sample: the first sample held back to τ = 0
                self.advance(0.0, theta, gamma, cos_theta, sin_theta, var_theta, l2, gl, theta_m)
                tau_prev = 0.0
            else:
                tau_prev = tau
        h = tau - tau_prev
        hh = 0.5 * h
        c1 = level1(tau, theta, gamma, cos_theta)
        self.z1 = z1 = [z + hh * (p + c) for z, p, c in zip(self.z1, self.p1, c1)]
        c2 = level2(tau, theta, z1[0], z1[1], z1[2], z1[3])
        self.z2 = z2 = [z + hh * (p + c) for z, p, c in zip(self.z2, self.p2, c2)]
        q, a, e = regressors(l2, gl, tau, theta, z2[0], z2[1], z2[2], z2[3])
        if self.k_theta or self.k_motor:  # the beam's known terms, β = z3 + τ² θ of θ and of θm
            p1 = 2.0 * theta_m
            self.zm1 = zm1 = self.zm1 + hh * (self.pm1 + p1)
            p2 = zm1 - 4.0 * tau * theta_m
            self.zm2 = self.zm2 + hh * (self.pm2 + p2)
            self.pm1, self.pm2 = p1, p2
            tau2 = tau * tau
            q = q + self.k_theta * (z2[1] + tau2 * theta) - self.k_motor * (self.zm2 + tau2 * theta_m)
        c3 = level3(tau, q, a, e)
        self.s3 = s3 = [s + hh * (p + c) for s, p, c in zip(self.s3, self.p3, c3)]
        c4 = level4(l2, gl, h, tau, sin_theta, a, e, s3[5], s3[6], s3[7], s3[8], var_theta)
        self.s4 = [s + c for s, c in zip(self.s4, c4)]
        self.p1, self.p2, self.p3 = list(c1), list(c2), list(c3)
        self.tau, self.q, self.a, self.e = tau, q, a, e
