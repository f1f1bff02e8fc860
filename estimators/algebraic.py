"""The paper's algebraic payload estimator: equations (4), (11) and (13), computed online.

Equations
---------
Tip angle from the measurements, eq. (4)::

    θ = θt_e = θm − Γ / c

With ``τ`` the time since the last reset, the Brunovsky filters of eq. (11), zero initial states::

    q = z1,  z1' = z2,  z2' = τ² Γ
    β = z3 + τ² θ,  z3' = z4 − 4 τ θ,  z4' = 2 θ
    ξ = z5,  z5' = z6,  z6' = τ² cos θ
    η = z7,  z7' = z8 + τ² θ,  z8' = −2 τ θ

give eq. (10), ``q = m (l² β + g l ξ) + ν η``, and the least-squares fit over the window since
the reset, eq. (13)::

    [m, ν]ᵀ = (∫ φ φᵀ dτ)⁻¹ ∫ φ q dτ,   φ = [l² β + g l ξ,  η]ᵀ

Discretization
--------------
Every integrator of eq. (11) and every integral of eq. (13) is advanced with the trapezoidal
rule between consecutive samples (``z_k = z_{k−1} + h/2 (f_{k−1} + f_k)``, variable ``h``
allowed), so the running sums cost O(1) per sample and the estimate is second-order accurate
in the sample period (tested: the error falls about 4× when ``dt`` halves). Time is measured
from the last reset, so the filters grow like ``τ⁴`` and the sums like ``τ⁹`` of the window only.
Before solving, the sums are divided by ``W = ∫ (τ⁴/12)² dτ = τ⁹/1296``, the same integral for a
unit signal: the normalised normal equations are O(1) physical quantities ((N·m/kg)², (rad/s)²),
so the conditioning does not degrade as the window grows and nothing overflows for any
realistic window (``τ⁹`` overflows float64 only past 10³⁴ s).

Identifiability and fallbacks
-----------------------------
``sqrt(Σaa / W)`` is the RMS "torque per kilogram" the window has seen (N·m/kg, gravity plus
inertia); below ``min_mass_excitation`` the payload is not identified (``valid=False``; e.g. at
rest pointing straight up, the start of ``exp1``). ``sqrt(det / (Σaa W))`` is the part of the
weighted tip rate (rad/s) not collinear with the mass regressor; below ``min_damping_excitation``
(e.g. at rest before the hammer hit of ``exp3``, where eq. (9) reduces to the static gravity
balance) ``ν`` is not identified and ``m`` alone is fitted with ``ν`` at its prior. A two-parameter
solution with ``m <= 0`` or ``ν < 0`` (no physical sense, paper §3) falls back in the same way.
While ``valid`` is False the reported mass is the last valid one (NaN before the first).

Resets
------
On ``reset()``, on ``update(..., event=True)`` (grasp/release), every ``reset_period`` seconds
of window, and when the blind :class:`~estimators.detectors.ChangeDetector` alarms on the
residual of eq. (10), ``r = (q − m̂ a − ν̂ η) / (τ⁴/12)`` (N·m: the window's weighted mean of the
eq. (5) torque residual), computed with the previous sample's estimate and divided by its expected
noise level ``s(τ) = residual_floor + 12 m̂ l² σθ / τ²`` (the second term is the encoder noise
``σθ`` that reaches ``β`` through its ``τ² θ`` term unfiltered). The sample at which a periodic or
detector reset happens is the first sample of the new window. When the detector alarms, the
estimates since its test first exceeded the threshold are suspect: the held value reverts to the
last valid estimate before that run (NaN if there is none).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from estimators.base import (
    BoolArray,
    Estimate,
    EstimateSeries,
    Estimator,
    FloatArray,
    check_optional_positive,
    check_positive,
)
from estimators.detectors import ChangeDetector
from flexarm_env.params import LinkParams

#: The names of the filter, integrand and running-sum states, in one place for the online and
#: offline paths (see :func:`_window_arrays`).
_STATE = (
    "tau", "g1", "g4", "g3", "g6", "g8", "g7", "z1", "z2", "z3", "z4", "z5", "z6", "z7", "z8",
    "paa", "pae", "pee", "paq", "peq", "saa", "sae", "see", "saq", "seq",
)


_RUN_MIN = 2048  # samples of the first run of a window in the offline path
_RUN_MAX = 16384  # and of the longest (the buffers' size)


@dataclass(frozen=True)
class _Fit:
    mass: float
    damping: float
    valid: bool


class _Work:
    """Buffers of the offline path for runs of up to ``size`` samples, reused from run to run.

    Fresh arrays per run cost a page fault per 4 kB on first touch (about as much as the
    arithmetic). The running sums are stored in pairs, ``(pairs, size, 2)``, so that one
    ``complex128`` cumulative sum advances two of them: a complex sum adds the real and the
    imaginary parts separately, with the same float64 roundings as two real sums, in about
    the time of one (the sequential sum is latency-bound).
    """

    def __init__(self, size: int) -> None:
        self.size = size
        self.tau = np.empty(size)
        self.hh = np.empty((size, 2))  # h/2, twice
        self.tau2 = np.empty(size)
        self.tt = np.empty(size)  # τ² θ
        self.tmp = np.empty(size)
        self.a = np.empty(size)
        self.g1 = np.empty((2, size, 2))  # integrands (z4', z8'), (z2', z6')
        self.b = np.empty((3, size, 2))  # (z4, z8), (z2, z6) = (z1', z5'), (z3', z7')
        self.z2 = np.empty((2, size, 2))  # (z1, z5), (z3, z7)
        self.p = np.zeros((3, size, 2))  # integrands of the sums (saa, sae), (see, saq), (seq, unused 0)
        self.s = np.empty((3, size, 2))  # the sums
        self.sol = np.empty((10, size))  # scratch of the solve and the detector


def _window_arrays(
    tau: FloatArray,
    theta: FloatArray,
    gamma: FloatArray,
    l2: float,
    gl: float,
    init: dict[str, float] | None = None,
    cos_theta: FloatArray | None = None,
    work: _Work | None = None,
) -> dict[str, FloatArray]:
    """Eq. (11) filters and eq. (13) sums over a run of samples of one window.

    ``tau`` is the time since the window's origin (s), ``theta`` the eq. (4) tip angle (rad),
    ``gamma`` the torque (N·m), ``cos_theta`` optionally ``cos θ`` already computed. Without
    ``init`` sample 0 is the window's first (all states zero); with ``init`` (the states after
    sample 0, as :meth:`AlgebraicEstimator._advance` keeps them) the run continues a window.
    Trapezoidal rule, with the same floating-point operations as the online step (``np.cumsum``
    accumulates sequentially along a row, and every product and sum is taken in the same order).
    The arrays returned are views into ``work`` when it is given (overwritten by the next call).
    """
    n = tau.size
    w = work if work is not None and work.size >= n else _Work(n)
    hh = w.hh[:n]
    hh[0] = 0.0
    np.subtract(tau[1:], tau[:-1], out=hh[1:, 0])
    hh[1:, 0] *= 0.5
    hh[1:, 1] = hh[1:, 0]
    hh1 = hh[1:]

    def trap(g: FloatArray, out: FloatArray, names: tuple[str, ...]) -> FloatArray:
        # pairs of cumulative trapezoidal integrals: out_k = out_{k-1} + (h_k / 2) (g_{k-1} + g_k)
        out[:, 0, :] = 0.0 if init is None else np.reshape([init.get(k, 0.0) for k in names], (-1, 2))
        o1 = out[:, 1:]
        np.add(g[:, :-1], g[:, 1:], out=o1)
        np.multiply(o1, hh1, out=o1)
        oc = out.view(np.complex128)[..., 0]
        np.cumsum(oc, axis=1, out=oc)
        return out

    tau2 = np.multiply(tau, tau, out=w.tau2[:n])
    tt = np.multiply(tau2, theta, out=w.tt[:n])
    tmp = w.tmp[:n]
    g1 = w.g1[:, :n]
    np.multiply(2.0, theta, out=g1[0, :, 0])  # z4' = 2 θ
    np.multiply(-2.0, tau, out=tmp)
    np.multiply(tmp, theta, out=g1[0, :, 1])  # z8' = (−2 τ) θ
    np.multiply(tau2, gamma, out=g1[1, :, 0])  # z2' = τ² Γ
    if cos_theta is None:
        cos_theta = np.cos(theta, out=tmp)
    np.multiply(tau2, cos_theta, out=g1[1, :, 1])  # z6' = τ² cos θ
    b = w.b[:, :n]
    trap(g1, b[:2], ("z4", "z8", "z2", "z6"))
    np.multiply(4.0, tau, out=tmp)
    np.multiply(tmp, theta, out=tmp)
    np.subtract(b[0, :, 0], tmp, out=b[2, :, 0])  # z3' = z4 − 4 τ θ
    np.add(b[0, :, 1], tt, out=b[2, :, 1])  # z7' = z8 + τ² θ
    # z1' = z2 and z5' = z6 are b[1] itself
    z2 = trap(b[1:], w.z2[:, :n], ("z1", "z5", "z3", "z7"))
    beta = np.add(z2[1, :, 0], tt, out=tmp)  # β = z3 + τ² θ
    a = np.multiply(z2[0, :, 1], gl, out=w.a[:n])
    np.multiply(beta, l2, out=beta)
    np.add(beta, a, out=a)  # a = l² β + g l ξ
    e, q = z2[1, :, 1], z2[0, :, 0]
    p = w.p[:, :n]
    np.multiply(a, a, out=p[0, :, 0])
    np.multiply(a, e, out=p[0, :, 1])
    np.multiply(e, e, out=p[1, :, 0])
    np.multiply(a, q, out=p[1, :, 1])
    np.multiply(e, q, out=p[2, :, 0])
    s = trap(p, w.s[:, :n], ("saa", "sae", "see", "saq", "seq", ""))
    return {
        "tau": tau, "g1": g1[1, :, 0], "g4": g1[0, :, 0], "g6": g1[1, :, 1], "g8": g1[0, :, 1],
        "g3": b[2, :, 0], "g7": b[2, :, 1],
        "z1": q, "z2": b[1, :, 0], "z3": z2[1, :, 0], "z4": b[0, :, 0], "z5": z2[0, :, 1], "z6": b[1, :, 1],
        "z7": e, "z8": b[0, :, 1],
        "paa": p[0, :, 0], "pae": p[0, :, 1], "pee": p[1, :, 0], "paq": p[1, :, 1], "peq": p[2, :, 0],
        "saa": s[0, :, 0], "sae": s[0, :, 1], "see": s[1, :, 0], "saq": s[1, :, 1], "seq": s[2, :, 0],
        "a": a, "e": e, "q": q, "tau2": tau2,
    }


class AlgebraicEstimator(Estimator):
    """Paper §3: algebraic (Brunovsky-filter) least-squares estimate of ``m`` and ``ν``.

    Parameters
    ----------
    link : LinkParams, optional
        Link length ``l``, stiffness ``c`` and gravity ``g`` (default: Table 1). Its ``damping``
        is the default prior of ``ν``.
    min_window : float
        No estimate before this long (s) after a reset: the trapezoidal filters' relative error
        is about ``(h/τ)²`` and the fit needs a few samples.
    min_mass_excitation : float
        Least RMS torque per kilogram of the window (N·m/kg) for the payload to count as
        identified (``valid``).
    fit_damping : bool
        Fit ``ν`` as well (paper eq. 13); False always fits ``m`` alone with ``ν`` at its prior.
    min_damping_excitation : float
        Least RMS weighted tip rate (rad/s) not collinear with the mass regressor for the
        two-parameter fit; below it ``m`` alone is fitted.
    damping_prior : float, optional
        ``ν`` used when it is not fitted (N·m·s/rad); default ``link.damping``.
    reset_period : float, optional
        Reset the window every this many seconds (s); None never resets on time.
    detector : ChangeDetector or None
        Blind payload-change detector on the eq. (10) residual divided by its noise level
        (dimensionless; see the module docstring); None disables it.
    residual_floor : float
        Noise level of the normalised residual at long windows (N·m): torque noise, bias, model error.
    angle_noise_std : float
        Noise of the tip-angle estimate, dominated by the encoder (rad); the default is the
        quantization of a 20000-count encoder, ``2π / 20000 / sqrt(12)``.
    """

    name = "algebraic"

    def __init__(
        self,
        link: LinkParams | None = None,
        *,
        min_window: float = 0.05,
        min_mass_excitation: float = 0.2,
        fit_damping: bool = True,
        min_damping_excitation: float = 0.02,
        damping_prior: float | None = None,
        reset_period: float | None = None,
        detector: ChangeDetector | None = ChangeDetector(threshold=4.0, confirm=3, min_window=0.1),  # noqa: B008
        residual_floor: float = 0.0125,
        angle_noise_std: float = 2 * math.pi / 20000 / math.sqrt(12.0),
    ) -> None:
        super().__init__()
        self.link = link if link is not None else LinkParams()
        if not isinstance(self.link, LinkParams):
            raise ValueError(f"link must be a LinkParams, got {link!r}")
        if detector is not None and not isinstance(detector, ChangeDetector):
            raise ValueError(f"detector must be a ChangeDetector or None, got {detector!r}")
        self.min_window = check_positive(min_window, "min_window", allow_zero=True)
        self.min_mass_excitation = check_positive(min_mass_excitation, "min_mass_excitation", allow_zero=True)
        self.fit_damping = bool(fit_damping)
        self.min_damping_excitation = check_positive(min_damping_excitation, "min_damping_excitation", True)
        prior = self.link.damping if damping_prior is None else damping_prior
        self.damping_prior = check_positive(prior, "damping_prior", allow_zero=True)
        self.reset_period = check_optional_positive(reset_period, "reset_period")
        self.detector = detector
        self.residual_floor = check_positive(residual_floor, "residual_floor")
        self.angle_noise_std = check_positive(angle_noise_std, "angle_noise_std", allow_zero=True)
        self._l2 = self.link.length**2
        self._gl = self.link.gravity * self.link.length
        self._c = self.link.stiffness
        self._restart()

    # ------------------------------------------------------------------ state
    def _restart(self) -> None:
        self._origin: float | None = None  # window origin (s); None before the first sample
        self._fresh = False  # the previous sample in this window gave a valid estimate
        self._m_prev = math.nan
        self._nu_prev = math.nan
        self._count = 0
        self._cand_m = math.nan  # last valid estimate outside an exceedance run (held after an alarm)
        self._cand_nu = math.nan
        self._s: dict[str, float] = {}

    def _reset_window(self, t0: float) -> None:
        self._origin = t0
        self._s = {}
        self._fresh = False
        self._count = 0

    # ------------------------------------------------------------------ one sample
    def _advance(self, tau: float, theta: float, gamma: float) -> None:
        """Trapezoidal step of eq. (11) and eq. (13)'s sums to ``τ`` (s)."""
        s = self._s
        tau2 = tau * tau
        g1 = tau2 * gamma
        g4 = 2.0 * theta
        g6 = tau2 * math.cos(theta)
        g8 = -2.0 * tau * theta
        if not s:  # first sample of the window, at τ = 0 (all states zero)
            if tau > 0.0:  # origin before the first sample: hold the first sample back to τ = 0
                self._advance(0.0, theta, gamma)
                self._advance(tau, theta, gamma)
                return
            z1 = z2 = z3 = z4 = z5 = z6 = z7 = z8 = 0.0
            g3 = z4 - 4.0 * tau * theta
            g7 = z8 + tau2 * theta
            a = self._l2 * (z3 + tau2 * theta) + self._gl * z5
            e, q = z7, z1
            paa, pae, pee, paq, peq = a * a, a * e, e * e, a * q, e * q
            s.update(tau=tau, g1=g1, g4=g4, g3=g3, g6=g6, g8=g8, g7=g7, z1=z1, z2=z2, z3=z3, z4=z4, z5=z5,
                     z6=z6, z7=z7, z8=z8, paa=paa, pae=pae, pee=pee, paq=paq, peq=peq,
                     saa=0.0, sae=0.0, see=0.0, saq=0.0, seq=0.0, a=a, e=e, q=q)
            return
        h = tau - s["tau"]
        z2 = s["z2"] + 0.5 * h * (s["g1"] + g1)
        z1 = s["z1"] + 0.5 * h * (s["z2"] + z2)
        z4 = s["z4"] + 0.5 * h * (s["g4"] + g4)
        g3 = z4 - 4.0 * tau * theta
        z3 = s["z3"] + 0.5 * h * (s["g3"] + g3)
        z6 = s["z6"] + 0.5 * h * (s["g6"] + g6)
        z5 = s["z5"] + 0.5 * h * (s["z6"] + z6)
        z8 = s["z8"] + 0.5 * h * (s["g8"] + g8)
        g7 = z8 + tau2 * theta
        z7 = s["z7"] + 0.5 * h * (s["g7"] + g7)
        beta = z3 + tau2 * theta
        a = self._l2 * beta + self._gl * z5
        e, q = z7, z1
        paa, pae, pee, paq, peq = a * a, a * e, e * e, a * q, e * q
        s.update(
            saa=s["saa"] + 0.5 * h * (s["paa"] + paa), sae=s["sae"] + 0.5 * h * (s["pae"] + pae),
            see=s["see"] + 0.5 * h * (s["pee"] + pee), saq=s["saq"] + 0.5 * h * (s["paq"] + paq),
            seq=s["seq"] + 0.5 * h * (s["peq"] + peq),
            tau=tau, g1=g1, g4=g4, g3=g3, g6=g6, g8=g8, g7=g7, z1=z1, z2=z2, z3=z3, z4=z4, z5=z5, z6=z6,
            z7=z7, z8=z8, paa=paa, pae=pae, pee=pee, paq=paq, peq=peq, a=a, e=e, q=q,
        )

    def _solve(self, tau: float, saa: float, sae: float, see: float, saq: float, seq: float) -> _Fit:
        """Eq. (13) on the normalised sums, with the fallbacks of the module docstring (scalar path).

        The same operations as :meth:`_solve_arrays`, on Python floats (faster for one sample).
        """
        prior = self.damping_prior
        if not (tau > 0.0 and tau >= self.min_window and saa > 0.0):
            return _Fit(math.nan, prior, False)
        t4 = (tau * tau) * (tau * tau)
        w = t4 * t4 * tau / 1296.0  # ∫ (τ⁴/12)² dτ
        A, B, E, Aq, Eq = saa / w, sae / w, see / w, saq / w, seq / w
        det = A * E - B * B
        m1 = (Aq - prior * B) / A
        use2 = False
        if self.fit_damping and det > 0.0 and math.sqrt(det / A) >= self.min_damping_excitation:
            m2 = (E * Aq - B * Eq) / det
            n2 = (A * Eq - B * Aq) / det
            use2 = m2 > 0 and n2 >= 0 and math.isfinite(m2) and math.isfinite(n2)
        mass, damping = (m2, n2) if use2 else (m1, prior)
        valid = math.sqrt(A) >= self.min_mass_excitation and mass > 0 and math.isfinite(mass)
        return _Fit(mass, damping if valid else prior, valid)

    def _solve_arrays(
        self,
        tau: FloatArray,
        saa: FloatArray,
        sae: FloatArray,
        see: FloatArray,
        saq: FloatArray,
        seq: FloatArray,
        work: _Work | None = None,
    ) -> tuple[FloatArray, FloatArray, BoolArray]:
        """Eq. (13) with the fallbacks over arrays: the operations of :meth:`_solve`, in place.

        Returns mass (kg; NaN before ``min_window``), damping (N·m·s/rad) and valid; the float
        arrays are views into ``work`` when it is given.
        """
        n = tau.size
        w = work if work is not None and work.size >= n else _Work(n)
        wt, A, B, E, Aq, Eq, det, m1, m2, n2 = w.sol[:, :n]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            np.multiply(tau, tau, out=wt)
            np.multiply(wt, wt, out=wt)  # τ⁴
            np.multiply(wt, wt, out=wt)
            np.multiply(wt, tau, out=wt)
            np.divide(wt, 1296.0, out=wt)  # ∫ (τ⁴/12)² dτ
            for src, dst in ((saa, A), (sae, B), (see, E), (saq, Aq), (seq, Eq)):
                np.divide(src, wt, out=dst)
            np.multiply(A, E, out=det)
            np.multiply(B, B, out=wt)
            np.subtract(det, wt, out=det)  # A E − B²
            np.multiply(self.damping_prior, B, out=m1)
            np.subtract(Aq, m1, out=m1)
            np.divide(m1, A, out=m1)  # m alone, ν at its prior
            np.multiply(E, Aq, out=m2)
            np.multiply(B, Eq, out=wt)
            np.subtract(m2, wt, out=m2)
            np.divide(m2, det, out=m2)
            np.multiply(A, Eq, out=n2)
            np.multiply(B, Aq, out=wt)
            np.subtract(n2, wt, out=n2)
            np.divide(n2, det, out=n2)
            ok = (tau >= self.min_window) & (tau > 0.0) & (saa > 0.0)
            mass_ok = np.sqrt(A, out=wt) >= self.min_mass_excitation
            if self.fit_damping:
                np.divide(det, A, out=wt)
                use2 = (det > 0.0) & (np.sqrt(wt, out=wt) >= self.min_damping_excitation)
                use2 &= (m2 > 0) & (n2 >= 0) & np.isfinite(m2) & np.isfinite(n2)
            else:
                use2 = np.zeros(n, dtype=bool)
            np.copyto(m1, m2, where=use2)
            mass = m1
            valid = ok & mass_ok & (mass > 0) & np.isfinite(mass)
            np.copyto(mass, np.nan, where=~ok)
            damping = n2
            np.copyto(damping, self.damping_prior, where=~(use2 & valid))
        return mass, damping, valid

    def _step(self, t: float, theta_m: float, torque: float) -> tuple[float, float, bool, bool]:
        auto = False
        if self._origin is None:
            self._reset_window(t)
        elif self.reset_period is not None and t - self._origin >= self.reset_period:
            self._reset_window(t)
            auto = True
        theta = theta_m - torque / self._c  # eq. (4)
        self._advance(t - self._origin, theta, torque)  # type: ignore[operator]
        s = self._s
        fit = self._solve(s["tau"], s["saa"], s["sae"], s["see"], s["saq"], s["seq"])
        alarm = False
        if self.detector is not None:
            det = self.detector
            tau = s["tau"]
            active = self._fresh and tau >= det.min_window and tau > 0.0
            stat = 0.0
            if active:
                resid = (s["q"] - self._m_prev * s["a"] - self._nu_prev * s["e"]) / (tau**4 / 12.0)
                scale = self.residual_floor + 12.0 * self._m_prev * self._l2 * self.angle_noise_std / (tau * tau)
                stat = resid / scale
            self._count, alarm = det.step(self._count, stat, active)
            if alarm:  # this sample becomes the first of a new window
                self._reset_window(t)
                self._advance(0.0, theta, torque)
                s = self._s
                fit = self._solve(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                auto = True
                last = self._last
                self._last = Estimate(last.t, self._cand_m, self._cand_nu, last.valid, last.rejected, last.reset)
            elif self._count == 0 and fit.valid:
                self._cand_m, self._cand_nu = fit.mass, fit.damping
        self._fresh = fit.valid
        self._m_prev, self._nu_prev = fit.mass, fit.damping
        return fit.mass, fit.damping, fit.valid, auto

    # ------------------------------------------------------------------ offline path
    def batch(
        self, t: FloatArray, theta_m: FloatArray, torque: FloatArray, events: BoolArray | None = None
    ) -> EstimateSeries:
        """Vectorized offline path over a whole recording; equals :meth:`update` sample by sample.

        The estimator must be freshly restarted (``estimators.run`` does that). The recording is
        processed in runs of samples with cumulative sums (:func:`_window_arrays`), each run
        continuing the window's states from the previous one and cut at every reset. A run ends
        at the next known reset (event, period); a detector alarm can only be found once the
        run is computed, so a window's runs start short and double (2048 up to 16384 samples)
        to bound the samples computed past an alarm and thrown away. The cost is O(n), the
        memory O(n) for the outputs plus fixed buffers. On return the estimator holds the same
        state as after the same samples fed to ``update``.

        Parameters
        ----------
        t, theta_m, torque : ndarray, shape (n,)
            Times (s), motor angle (rad), torque (N·m); non-finite samples are rejected.
        events : ndarray of bool, shape (n,), optional
            Grasp/release flags.

        Returns
        -------
        EstimateSeries
        """
        t, theta_m, torque = (np.asarray(a, dtype=float) for a in (t, theta_m, torque))
        n_all = t.size
        ev_all = np.zeros(n_all, dtype=bool) if events is None else np.asarray(events, dtype=bool)
        ok = np.isfinite(t) & np.isfinite(theta_m) & np.isfinite(torque)
        all_ok = bool(ok.all())
        if all_ok:
            idx = None
            ev, T, G, TM = ev_all, t, torque, theta_m
        else:
            idx = np.flatnonzero(ok)
            # an event flagged on a rejected sample takes effect at the next accepted one
            ev_cum = np.cumsum(ev_all)
            ev = np.zeros(idx.size, dtype=bool)
            if idx.size:
                before = np.concatenate(([0], ev_cum[idx[:-1]]))
                ev = (ev_cum[idx] - before) > 0
            T, G, TM = t[idx], torque[idx], theta_m[idx]
        TH = np.subtract(TM, G / self._c)  # eq. (4)
        COS = np.cos(TH)
        if T.size > 1:
            bad = np.flatnonzero(T[1:] <= T[:-1])
            if bad.size:
                k = int(bad[0])
                raise ValueError(f"t must increase strictly: got t={T[k + 1]!r} after t={T[k]!r}")
        n = T.size
        mass = np.empty(n)
        damping = np.empty(n)
        valid = np.empty(n, dtype=bool)
        reset = np.zeros(n, dtype=bool)
        cand = -1  # last valid sample outside an exceedance run
        alarms: list[tuple[int, int]] = []  # (sample, held source) of each detector alarm
        det = self.detector
        period = self.reset_period
        ev_idx = np.flatnonzero(ev)
        work = _Work(min(_RUN_MAX, n + 1))
        run = _RUN_MIN
        init: dict[str, float] | None = None  # states after the previous sample when continuing a window
        origin = 0  # first sample of the current window
        i = 0  # next sample to output
        while i < n:
            lo = i if init is None else i - 1  # a continued run starts with the previous sample
            e = min(n, lo + run)
            k_ev = int(np.searchsorted(ev_idx, lo, side="right"))
            if k_ev < ev_idx.size:  # the next event is the run's last sample
                e = min(e, int(ev_idx[k_ev]) + 1)
            if period is not None:  # the period reset falls inside the run (exact test below)
                e = min(e, int(np.searchsorted(T, T[origin] + period)) + 2)
            size = e - lo
            tau = np.subtract(T[lo:e], T[origin], out=work.tau[:size])
            arr = _window_arrays(tau, TH[lo:e], G[lo:e], self._l2, self._gl, init, COS[lo:e], work)
            m, nu, v = self._solve_arrays(tau, arr["saa"], arr["sae"], arr["see"], arr["saq"], arr["seq"], work)
            stop, alarm = size, False  # local index of the first sample of the next window
            later = np.flatnonzero(ev[lo + 1 : e])
            if later.size:
                stop = int(later[0]) + 1
            if period is not None:
                per = np.flatnonzero(tau[1:] >= period)
                if per.size:
                    stop = min(stop, int(per[0]) + 1)
            first = 0 if init is None else 1
            count = 0  # detector count after the run's last sample
            over = None
            if det is not None and size > 1:
                over = self._exceedances(arr, m, nu, v, work)  # samples 1 .. size-1
                start = 0 if init is None else int(init["count"])
                if over.any():
                    c = det.count_runs(over, start)
                    hits = np.flatnonzero(c >= det.confirm)
                    if hits.size and int(hits[0]) + 1 < stop:
                        stop, alarm = int(hits[0]) + 1, True
                    count = int(c[-1])
                good = v[first:stop].copy()  # valid with a zero count
                if stop > 1:
                    good[1 - first :] &= ~over[: stop - 1]
                hit = np.flatnonzero(good)
                if hit.size:
                    cand = lo + first + int(hit[-1])
            elif det is not None and v[0]:  # a one-sample run: count 0
                cand = lo
            sl = slice(lo + first, lo + stop)
            mass[sl], damping[sl], valid[sl] = m[first:stop], nu[first:stop], v[first:stop]
            if stop < size:  # sample lo + stop starts a new window
                run = _RUN_MIN
                i = origin = lo + stop
                reset[i] = True
                if alarm:
                    alarms.append((i, cand))
                init = None
            else:
                k = size - 1
                init = {name: float(arr[name][k]) for name in (*_STATE, "a", "e", "q")}
                init.update(m=float(m[k]), nu=float(nu[k]), v=float(v[k]), count=float(count))
                run = min(2 * run, _RUN_MAX)
                i = e
        if n:
            reset |= ev
            reset[0] = bool(ev[0])
        m_out, d_out = self._held(mass, damping, valid, alarms)
        rej = ~ok
        if all_ok:
            out_mass, out_damp, out_valid, out_reset = m_out, d_out, valid, reset
        else:
            out_mass = np.full(n_all, np.nan)
            out_damp = np.full(n_all, np.nan)
            out_valid = np.zeros(n_all, dtype=bool)
            out_reset = np.zeros(n_all, dtype=bool)
            out_mass[idx], out_damp[idx], out_valid[idx], out_reset[idx] = m_out, d_out, valid, reset
            # rejected samples repeat the previous output (NaN before the first accepted one)
            prev = np.maximum.accumulate(np.where(ok, np.arange(n_all), -1))
            back = np.maximum(prev, 0)
            out_mass = np.where(rej, np.where(prev >= 0, out_mass[back], np.nan), out_mass)
            out_damp = np.where(rej, np.where(prev >= 0, out_damp[back], np.nan), out_damp)
        # leave the online state where the loop would have left it
        if init is not None:
            self._origin = float(T[origin])
            self._m_prev, self._nu_prev = init.pop("m"), init.pop("nu")
            self._fresh, self._count = bool(init.pop("v")), int(init.pop("count"))
            self._s = init
            if cand >= 0:
                self._cand_m, self._cand_nu = float(mass[cand]), float(damping[cand])
            self._t_prev = float(T[-1])
            k = n_all - 1 if idx is None else int(idx[-1])
            self._last = Estimate(float(t[k]), float(out_mass[k]), float(out_damp[k]), bool(out_valid[k]), False,
                                  bool(out_reset[k]))
        if n_all and rej[-1]:
            self._last = Estimate(float(t[-1]), float(out_mass[-1]), float(out_damp[-1]), False, True, False)
            tail = ev_all[idx[-1] + 1 :] if idx is not None and idx.size else ev_all
            if tail.any():
                self._pending_reset = True
        return EstimateSeries(t.copy(), out_mass, out_damp, out_valid, rej, out_reset)

    def _held(
        self, mass: FloatArray, damping: FloatArray, valid: BoolArray, alarms: list[tuple[int, int]]
    ) -> tuple[FloatArray, FloatArray]:
        """The outputs of :meth:`update`, in place: each sample's own estimate if valid, else the held one.

        An invalid sample holds the last valid estimate before its run of invalid samples, or,
        after a detector alarm inside the run, the value the alarm reverted to (``alarms`` gives
        each alarm's sample and the valid sample it reverts to, -1 for none). Only the invalid
        samples, usually few, are visited.
        """
        m_out, d_out = mass, damping  # filled in place: the sources are valid samples, left as they are
        inv = np.flatnonzero(~valid)
        if not inv.size:
            return m_out, d_out
        j = np.arange(inv.size)
        is_start = np.ones(inv.size, dtype=bool)
        is_start[1:] = inv[1:] != inv[:-1] + 1  # first sample of a run of invalid samples
        src_at = inv - 1  # a run's start holds the valid sample before it (-1: none)
        if alarms:
            k_al = np.array([k for k, _ in alarms])
            pos = np.searchsorted(inv, k_al)  # alarm samples are invalid: they are in inv
            src_at[pos] = [c for _, c in alarms]
            is_start[pos] = True
        src = src_at[np.maximum.accumulate(np.where(is_start, j, 0))]
        held = src >= 0
        back = np.maximum(src, 0)
        m_out[inv] = np.where(held, mass[back], np.nan)
        d_out[inv] = np.where(held, damping[back], self.damping_prior)
        return m_out, d_out

    def _exceedances(self, arr: dict[str, FloatArray], m: FloatArray, nu: FloatArray, v: BoolArray,
                     work: _Work) -> BoolArray:
        """Samples 1.. of a run whose detector test exceeds its threshold (the test of :meth:`_step`).

        The residual of each sample uses the previous sample's estimate; the scratch rows of
        ``work.sol`` not holding ``m`` and ``nu`` are used.
        """
        det = self.detector
        assert det is not None
        tau, tau2 = arr["tau"][1:], arr["tau2"][1:]
        n = tau.size
        r, s = work.sol[0, :n], work.sol[1, :n]
        m_prev, nu_prev = m[:-1], nu[:-1]
        with np.errstate(all="ignore"):
            np.multiply(m_prev, arr["a"][1:], out=r)
            np.subtract(arr["q"][1:], r, out=r)
            np.multiply(nu_prev, arr["e"][1:], out=s)
            np.subtract(r, s, out=r)
            np.multiply(tau2, tau2, out=s)
            np.divide(s, 12.0, out=s)
            np.divide(r, s, out=r)  # (q − m̂ a − ν̂ η) / (τ⁴/12)
            np.multiply(12.0, m_prev, out=s)
            np.multiply(s, self._l2, out=s)
            np.multiply(s, self.angle_noise_std, out=s)
            np.divide(s, tau2, out=s)
            np.add(s, self.residual_floor, out=s)  # its noise level
            np.divide(r, s, out=r)
            over = np.abs(r, out=r) > det.threshold
        over &= v[:-1]  # the previous sample gave a valid estimate
        over &= tau >= det.min_window
        over &= tau > 0.0
        return over
