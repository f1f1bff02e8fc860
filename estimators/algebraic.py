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
The solution of eq. (13) does not depend on the scale of the sums, so they are used as they are;
only the excitation tests below compare them with ``W = ∫ (τ⁴/12)² dτ = τ⁹/1296``, the same
integral for a unit signal (as ``Σaa >= min² W``, without dividing). The conditioning does not
degrade as the window grows, and nothing overflows for any realistic window (the products of
two sums, ``∝ τ¹⁸``, overflow float64 only past about 10¹⁶ s).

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
noise level ``s(τ) = max(residual_floor, k σ̂ w(τ)) + 12 m̂ l² σθ / τ²`` (the first term is the
noise-adaptive floor below; the second the encoder noise ``σθ`` that reaches ``β`` through its
``τ² θ`` term unfiltered). The test ``|r| / s(τ) > threshold`` is evaluated multiplied out by
``τ⁴/12``, without divisions, in both paths. The sample at which a periodic or
detector reset happens is the first sample of the new window. When the detector alarms, the
estimates since its test first exceeded the threshold are suspect: the held value reverts to the
last valid estimate before that run (NaN if there is none).

Noise-adaptive floor
--------------------
White strain-gauge noise ``n_i`` of standard deviation ``σ`` (N·m) at sample period ``h`` (s)
reaches ``R = q − m̂ a − ν̂ η`` by two routes. (i) Through ``q = ∫∫ τ² Γ``: ``q`` gains
``Σ w_i n_i`` with ``w_i ≈ h (τ − s_i) s_i²`` (s⁴), and ``Σ w_i² ≈ h ∫₀^τ (τ − s)² s⁴ ds = h τ⁷ / 105``.
(ii) Through the tip angle ``θ = θm − Γ/c`` of eq. (4), which ``a`` carries unfiltered in
``l² τ² θ``: ``−m̂ l² τ² n_k / c`` of the current sample, the encoder term's route. The filtered
routes (``z3``, ``ξ``, ``η``) are smaller by about ``sqrt(h/τ)`` and neglected; (i) and (ii) weigh
disjoint samples (the current sample's weight in ``q`` is ``O(h² τ²)``), so the variances add.
Divided by ``τ⁴/12``, the residual ``r`` has the white-noise standard deviation::

    σ w(τ),   w(τ) = 12 sqrt(h / (105 τ) + (m̂ l² / (c τ²))²)      (dimensionless weight norm)

(checked by Monte Carlo on exp2 at σ = 1.6 N·m against the exact recording: within 10 % from
τ = 0.1 s to 7 s; (ii) dominates below about 0.4 s). It is an upper bound on what the detector
sees: the fit of the same window absorbs part of (i). ``σ`` is estimated online from the data,
from the second differences ``d_j = (Γ_j − Γ_{j−1}) − (Γ_{j−1} − Γ_{j−2})`` of the accepted
samples since the estimator started (kept across resets: it is the sensor's)::

    σ̂² = Σ d_j² / (6 (n − 2)),   E[d_j²] = 6 σ² + (h² Γ'')²,   h ≈ h̄ = (t_last − t_first) / (n − 1)

over the ``n`` samples so far (the signal term is about 1 mN·m at 1 kHz on exp2; 0 for ``n < 3``).
Tare bias is not white and not seen by ``σ̂``: ``residual_floor`` covers it. The floor is
``max(residual_floor, k σ̂ w(τ))`` with ``k = noise_floor_factor``, i.e. multiplied out::

    |q − m̂ a − ν̂ η| > τ² (max(c_floor τ², c_noise sqrt(σ̂² h̄ τ³/105 + σ̂² (l² m̂ / c)²)) + c_angle m̂)

``c_floor = threshold · residual_floor / 12``, ``c_noise = threshold · k``, ``c_angle = threshold l² σθ``.
As the adaptive floor is never below the fixed one, it is computed only where the test with the
fixed floor exceeds. Both paths take the same floating-point operations (one sequential
cumulative sum offline), so they stay bit-equal.
"""

from __future__ import annotations

import math
import threading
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
    "tau",
    "g1",
    "g4",
    "g3",
    "g6",
    "g8",
    "g7",
    "z1",
    "z2",
    "z3",
    "z4",
    "z5",
    "z6",
    "z7",
    "z8",
    "paa",
    "pae",
    "pee",
    "paq",
    "peq",
    "saa",
    "sae",
    "see",
    "saq",
    "seq",
)


_RUN_MIN = 2048  # samples of the first run of a window in the offline path
_RUN_MAX = 16384  # and of the longest (the buffers' size)
_NOISE_MAX = 1 << 17  # samples of the recording up to which the torque-noise sums reuse buffers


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
        self.sol = np.empty((5, size))  # scratch of the solve and the detector
        self.use = np.empty(size, dtype=bool)  # scratch: two-parameter fit used, exceedances

    def carry(self, k: int) -> None:
        """Make the running states of sample ``k`` those of sample 0 (the next run continues the window)."""
        for states in (self.b, self.z2, self.s):
            states[:, 0] = states[:, k]


_buffers = threading.local()  # one _Work of _RUN_MAX samples per thread, reused from call to call


def _shared_work(n: int) -> _Work:
    """Buffers for runs of up to ``n`` samples: the thread's own, allocated once.

    A fresh set per :meth:`AlgebraicEstimator.batch` call would take a page fault per 4 kB of
    its 5 MB on first touch, about a tenth of the whole run on a 60 s recording.
    """
    if n > _RUN_MAX:
        return _Work(n)
    work = getattr(_buffers, "work", None)
    if work is None:
        work = _buffers.work = _Work(_RUN_MAX)
    return work


def _window_arrays(
    tau: FloatArray,
    theta: FloatArray,
    gamma: FloatArray,
    l2: float,
    gl: float,
    carry: bool = False,
    cos_theta: FloatArray | None = None,
    work: _Work | None = None,
) -> dict[str, FloatArray]:
    """Eq. (11) filters and eq. (13) sums over a run of samples of one window.

    ``tau`` is the time since the window's origin (s), ``theta`` the eq. (4) tip angle (rad),
    ``gamma`` the torque (N·m), ``cos_theta`` optionally ``cos θ`` already computed. Without
    ``carry`` sample 0 is the window's first (all states zero); with ``carry`` the run continues
    a window: sample 0 is the previous run's last sample, whose running states ``work`` already
    holds at index 0 (:meth:`_Work.carry`). Trapezoidal rule, with the same floating-point
    operations as the online step (``np.cumsum`` accumulates sequentially along a row, and every
    product and sum is taken in the same order). The arrays returned are views into ``work``
    when it is given (overwritten by the next call).
    """
    n = tau.size
    w = work if work is not None and work.size >= n else _Work(n)
    if carry and w is not work:
        raise ValueError("carry needs the work buffers of the previous run")
    hh = w.hh[:n]
    hh[0] = 0.0
    np.subtract(tau[1:], tau[:-1], out=hh[1:, 0])
    hh[1:, 0] *= 0.5
    hh[1:, 1] = hh[1:, 0]
    hh1 = hh[1:]

    def trap(g: FloatArray, out: FloatArray) -> FloatArray:
        # pairs of cumulative trapezoidal integrals: out_k = out_{k-1} + (h_k / 2) (g_{k-1} + g_k)
        if not carry:
            out[:, 0, :] = 0.0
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
    trap(g1, b[:2])
    np.multiply(4.0, tau, out=tmp)
    np.multiply(tmp, theta, out=tmp)
    np.subtract(b[0, :, 0], tmp, out=b[2, :, 0])  # z3' = z4 − 4 τ θ
    np.add(b[0, :, 1], tt, out=b[2, :, 1])  # z7' = z8 + τ² θ
    # z1' = z2 and z5' = z6 are b[1] itself
    z2 = trap(b[1:], w.z2[:, :n])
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
    s = trap(p, w.s[:, :n])
    return {
        "tau": tau,
        "g1": g1[1, :, 0],
        "g4": g1[0, :, 0],
        "g6": g1[1, :, 1],
        "g8": g1[0, :, 1],
        "g3": b[2, :, 0],
        "g7": b[2, :, 1],
        "z1": q,
        "z2": b[1, :, 0],
        "z3": z2[1, :, 0],
        "z4": b[0, :, 0],
        "z5": z2[0, :, 1],
        "z6": b[1, :, 1],
        "z7": e,
        "z8": b[0, :, 1],
        "paa": p[0, :, 0],
        "pae": p[0, :, 1],
        "pee": p[1, :, 0],
        "paq": p[1, :, 1],
        "peq": p[2, :, 0],
        "saa": s[0, :, 0],
        "sae": s[0, :, 1],
        "see": s[1, :, 0],
        "saq": s[1, :, 1],
        "seq": s[2, :, 0],
        "a": a,
        "e": e,
        "q": q,
        "tau2": tau2,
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
    noise_floor_factor : float
        ``k`` of the noise-adaptive floor ``max(residual_floor, k σ̂ w(τ))`` (dimensionless; see
        the module docstring, "Noise-adaptive floor"): the multiple of the estimated standard
        deviation of the normalised residual due to white strain-gauge noise that counts as its
        noise level. The default 1 makes ``threshold`` count those standard deviations, as it
        counts ``σθ`` in the encoder term; 0 gives the fixed floor alone.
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
        noise_floor_factor: float = 1.0,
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
        self.noise_floor_factor = check_positive(noise_floor_factor, "noise_floor_factor", allow_zero=True)
        self._l2 = self.link.length**2
        self._gl = self.link.gravity * self.link.length
        self._c = self.link.stiffness
        # the excitation tests on the unnormalised sums: Σaa >= c_mass τ⁹, det >= c_damp τ⁹ Σaa
        self._c_mass = self.min_mass_excitation**2 / 1296.0
        self._c_damp = self.min_damping_excitation**2 / 1296.0
        if detector is not None:
            # the detector test |q − m̂ a − ν̂ η| > τ² (max(c_floor τ², c_noise sqrt(P̂ τ³/105 + σ̂² (u m̂)²))
            # + c_angle m̂), with P̂ = σ̂² h̄ (see the module docstring)
            self._c_floor = detector.threshold * self.residual_floor / 12.0
            self._c_angle = detector.threshold * self._l2 * self.angle_noise_std
            self._c_noise = detector.threshold * self.noise_floor_factor
            self._u = self._l2 / self._c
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
        # torque-noise estimate, kept across resets: accepted samples so far, the first one's time,
        # the last two torques and the running sum of squared second differences
        self._n_seen = 0
        self._t_first = math.nan
        self._g_1 = self._g_2 = math.nan
        self._d2 = 0.0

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
            s.update(
                tau=tau,
                g1=g1,
                g4=g4,
                g3=g3,
                g6=g6,
                g8=g8,
                g7=g7,
                z1=z1,
                z2=z2,
                z3=z3,
                z4=z4,
                z5=z5,
                z6=z6,
                z7=z7,
                z8=z8,
                paa=paa,
                pae=pae,
                pee=pee,
                paq=paq,
                peq=peq,
                saa=0.0,
                sae=0.0,
                see=0.0,
                saq=0.0,
                seq=0.0,
                a=a,
                e=e,
                q=q,
            )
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
            saa=s["saa"] + 0.5 * h * (s["paa"] + paa),
            sae=s["sae"] + 0.5 * h * (s["pae"] + pae),
            see=s["see"] + 0.5 * h * (s["pee"] + pee),
            saq=s["saq"] + 0.5 * h * (s["paq"] + paq),
            seq=s["seq"] + 0.5 * h * (s["peq"] + peq),
            tau=tau,
            g1=g1,
            g4=g4,
            g3=g3,
            g6=g6,
            g8=g8,
            g7=g7,
            z1=z1,
            z2=z2,
            z3=z3,
            z4=z4,
            z5=z5,
            z6=z6,
            z7=z7,
            z8=z8,
            paa=paa,
            pae=pae,
            pee=pee,
            paq=paq,
            peq=peq,
            a=a,
            e=e,
            q=q,
        )

    def _solve(self, tau: float, saa: float, sae: float, see: float, saq: float, seq: float) -> _Fit:
        """Eq. (13) on the running sums, with the fallbacks of the module docstring (scalar path).

        The same operations as :meth:`_solve_arrays`, on Python floats (faster for one sample).
        """
        prior = self.damping_prior
        if not (tau > 0.0 and tau >= self.min_window and saa > 0.0):
            return _Fit(math.nan, prior, False)
        tau2 = tau * tau
        w9 = tau2 * tau2
        w9 = w9 * w9 * tau  # τ⁹ = 1296 W
        det = saa * see - sae * sae
        m1 = (saq - prior * sae) / saa
        use2 = False
        if self.fit_damping and det > 0.0 and det >= self._c_damp * w9 * saa:
            m2 = (see * saq - sae * seq) / det
            n2 = (saa * seq - sae * saq) / det
            use2 = m2 > 0 and n2 >= 0 and m2 < math.inf and n2 < math.inf
        mass, damping = (m2, n2) if use2 else (m1, prior)
        valid = saa >= self._c_mass * w9 and mass > 0 and mass < math.inf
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
        tau2: FloatArray | None = None,
        out: tuple[FloatArray, FloatArray, BoolArray] | None = None,
    ) -> tuple[FloatArray, FloatArray, BoolArray]:
        """Eq. (13) with the fallbacks over a run of one window: the operations of :meth:`_solve`.

        ``tau`` is non-decreasing (one window), so the samples before ``min_window`` are a prefix.
        Returns mass (kg; NaN before ``min_window``), damping (N·m·s/rad) and valid, written into
        ``out`` when it is given; ``tau2`` optionally ``τ²`` already computed. Call it with
        floating-point warnings silenced (the fits of unidentified samples may divide by zero).
        """
        n = tau.size
        w = work if work is not None and work.size >= n else _Work(n)
        mass, damping, valid = (np.empty(n), np.empty(n), np.empty(n, dtype=bool)) if out is None else out
        prior = self.damping_prior
        # no fit before min_window (τ > 0) nor while Σaa is 0: both prefixes, as τ and Σaa never decrease
        if self.min_window > 0.0:
            k0 = int(np.searchsorted(tau, self.min_window, side="left"))
        else:
            k0 = int(np.searchsorted(tau, 0.0, side="right"))
        k0 = max(k0, int(np.searchsorted(saa, 0.0, side="right")))
        mass[:k0], damping[:k0], valid[:k0] = math.nan, prior, False
        if k0 == n:
            return mass, damping, valid
        k = slice(k0, n)
        A, B, E, Aq, Eq, M, D, V = saa[k], sae[k], see[k], saq[k], seq[k], mass[k], damping[k], valid[k]
        w9, det, tmp = w.sol[:3, : n - k0]
        t2 = np.multiply(tau[k], tau[k], out=tmp) if tau2 is None else tau2[k]
        np.multiply(t2, t2, out=w9)
        np.multiply(w9, w9, out=w9)
        np.multiply(w9, tau[k], out=w9)  # τ⁹ = 1296 W
        np.multiply(self._c_mass, w9, out=tmp)
        np.greater_equal(A, tmp, out=V)  # mass excitation
        single = None  # samples fitted with m alone (None: all)
        if self.fit_damping:
            use2 = w.use[: n - k0]
            np.multiply(A, E, out=det)
            np.multiply(B, B, out=tmp)
            np.subtract(det, tmp, out=det)  # Σaa Σee − Σae²
            np.multiply(self._c_damp, w9, out=tmp)
            np.multiply(tmp, A, out=tmp)
            np.greater_equal(det, tmp, out=use2)  # damping excitation
            use2 &= det > 0.0
            np.multiply(E, Aq, out=M)
            np.multiply(B, Eq, out=tmp)
            np.subtract(M, tmp, out=M)
            np.divide(M, det, out=M)
            np.multiply(A, Eq, out=D)
            np.multiply(B, Aq, out=tmp)
            np.subtract(D, tmp, out=D)
            np.divide(D, det, out=D)
            use2 &= M > 0.0
            use2 &= D >= 0.0
            use2 &= M < math.inf
            use2 &= D < math.inf
            np.logical_not(use2, out=use2)
            single = np.flatnonzero(use2)
            if single.size > (n - k0) // 4:  # many: over the whole run rather than gathered
                use1, single = use2, None
        if single is None:
            m1 = tmp if self.fit_damping else M
            np.multiply(prior, B, out=m1)
            np.subtract(Aq, m1, out=m1)
            np.divide(m1, A, out=m1)  # m alone, ν at its prior
            if self.fit_damping:
                np.copyto(M, m1, where=use1)
                np.copyto(D, prior, where=use1)
            else:
                D[...] = prior
            V &= M > 0.0
            V &= M < math.inf
        elif single.size:  # the two-parameter fits are positive and finite already
            m1 = (Aq[single] - prior * B[single]) / A[single]
            M[single], D[single] = m1, prior
            V[single] &= (m1 > 0.0) & (m1 < math.inf)
        D[np.flatnonzero(~V)] = prior
        return mass, damping, valid

    def _step(self, t: float, theta_m: float, torque: float) -> tuple[float, float, bool, bool]:
        j = self._n_seen  # the torque-noise sums (see _noise_arrays), only used by the detector
        if self.detector is not None:
            if j >= 2:
                d = (torque - self._g_1) - (self._g_1 - self._g_2)
                self._d2 = self._d2 + d * d
            elif j == 0:
                self._t_first = t
            self._g_2, self._g_1 = self._g_1, torque
            self._n_seen = j + 1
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
            over = False
            if active:  # |r| > threshold · s(τ), multiplied out by τ⁴/12 (see _exceedances)
                m_prev = self._m_prev
                resid = abs(s["q"] - m_prev * s["a"] - self._nu_prev * s["e"])
                tau2 = tau * tau
                fixed, angle = self._c_floor * tau2, self._c_angle * m_prev
                over = resid > tau2 * (fixed + angle)
                if over and j >= 2:  # the noise-adaptive floor is >= the fixed one: it can only clear `over`
                    var = self._d2 / (6.0 * (j - 1))  # σ̂² (0 while j < 2: the fixed floor)
                    pw = var * ((t - self._t_first) / j)  # σ̂² h̄
                    mu = self._u * m_prev
                    noise = self._c_noise * math.sqrt(pw * (tau2 * tau) / 105.0 + var * (mu * mu))
                    over = resid > tau2 * (max(fixed, noise) + angle)
            self._count, alarm = det.step_exceedance(self._count, over)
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
        TH = np.divide(G, self._c)
        np.subtract(TM, TH, out=TH)  # eq. (4)
        COS = np.cos(TH)
        if T.size > 1 and not (T[1:] > T[:-1]).all():
            k = int(np.flatnonzero(T[1:] <= T[:-1])[0])
            raise ValueError(f"t must increase strictly: got t={T[k + 1]!r} after t={T[k]!r}")
        n = T.size
        mass = np.empty(n)  # the solve writes each run's fits straight into the outputs
        damping = np.empty(n)
        valid = np.empty(n, dtype=bool)
        reset = np.zeros(n, dtype=bool)
        cand = -1  # last valid sample outside an exceedance run
        alarms: list[tuple[int, int]] = []  # (sample, held source) of each detector alarm
        det = self.detector
        period = self.reset_period
        ev_idx = np.flatnonzero(ev)
        noise = self._noise_sums(G) if det is not None else None
        work = _shared_work(min(_RUN_MAX, n + 1))
        run = _RUN_MIN
        carry = False  # the next run continues the current window (from the previous run's last sample)
        size = 0
        count = 0  # detector count after the previous run's last sample
        origin = 0  # first sample of the current window
        i = 0  # next sample to output
        arr: dict[str, FloatArray] = {}
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            while i < n:
                lo = i - 1 if carry else i  # a continued run starts with the previous sample
                if carry:
                    work.carry(size - 1)
                e = min(n, lo + run)
                k_ev = int(np.searchsorted(ev_idx, lo, side="right"))
                next_ev = int(ev_idx[k_ev]) if k_ev < ev_idx.size else n
                e = min(e, next_ev + 1)  # the next event is the run's last sample
                if period is not None:  # the period reset falls inside the run (exact test below)
                    e = min(e, int(np.searchsorted(T, T[origin] + period)) + 2)
                size = e - lo
                tau = np.subtract(T[lo:e], T[origin], out=work.tau[:size])
                arr = _window_arrays(tau, TH[lo:e], G[lo:e], self._l2, self._gl, carry, COS[lo:e], work)
                m, nu, v = self._solve_arrays(
                    tau,
                    arr["saa"],
                    arr["sae"],
                    arr["see"],
                    arr["saq"],
                    arr["seq"],
                    work,
                    arr["tau2"],
                    (mass[lo:e], damping[lo:e], valid[lo:e]),
                )
                stop, alarm = size, False  # local index of the first sample of the next window
                if next_ev < e:
                    stop = next_ev - lo
                if period is not None:
                    stop = min(stop, int(np.searchsorted(tau[1:], period, side="left")) + 1)
                first = 1 if carry else 0
                if det is not None and size > 1:
                    over = self._exceedances(arr, m, nu, v, work, T, noise, lo)  # samples 1 .. size-1
                    if over.any():
                        c = det.count_runs(over, count)
                        hits = np.flatnonzero(c >= det.confirm)
                        if hits.size and int(hits[0]) + 1 < stop:
                            stop, alarm = int(hits[0]) + 1, True
                        count = int(c[-1])
                        good = v[first:stop].copy()  # valid with a zero count
                        if stop > 1:
                            good[1 - first :] &= ~over[: stop - 1]
                    else:
                        count = 0
                        good = v[first:stop]
                    hit = np.flatnonzero(good)
                    if hit.size:
                        cand = lo + first + int(hit[-1])
                elif det is not None and v[0]:  # a one-sample run: count 0
                    cand = lo
                if stop < size:  # sample lo + stop starts a new window
                    run = _RUN_MIN
                    i = origin = lo + stop
                    reset[i] = True
                    if alarm:
                        alarms.append((i, cand))
                    carry, count = False, 0
                else:
                    run = min(2 * run, _RUN_MAX)
                    i = e
                    carry = True
        if n:  # the fit of the last sample, before the invalid outputs take the held values
            last_fit = (float(mass[-1]), float(damping[-1]), bool(valid[-1]))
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
        if n:
            self._origin = float(T[origin])
            self._m_prev, self._nu_prev, self._fresh = last_fit
            self._count = count
            self._s = {name: float(arr[name][size - 1]) for name in (*_STATE, "a", "e", "q")}
            if cand >= 0:
                self._cand_m, self._cand_nu = float(mass[cand]), float(damping[cand])
            self._t_prev = float(T[-1])
            if noise is not None:  # the torque-noise sums (tracked only with a detector)
                self._n_seen, self._t_first, self._d2 = n, float(T[0]), float(noise[-1])
                self._g_1 = float(G[-1])
                self._g_2 = float(G[-2]) if n >= 2 else math.nan
            k = n_all - 1 if idx is None else int(idx[-1])
            self._last = Estimate(
                float(t[k]), float(out_mass[k]), float(out_damp[k]), bool(out_valid[k]), False, bool(out_reset[k])
            )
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

    @staticmethod
    def _noise_sums(G: FloatArray) -> FloatArray:
        """The running sum ``D_j`` of :meth:`_step`'s torque-noise estimate at every accepted sample.

        Sample ``j`` (from 0, the first accepted sample since the restart) has the second
        differences ``d_i = (Γ_i − Γ_{i−1}) − (Γ_{i−1} − Γ_{i−2})``, ``2 <= i <= j``, summed in
        order (one sequential cumulative sum, the online running sum); ``D_j = 0`` for ``j < 2``.
        """
        n = G.size
        if n > _NOISE_MAX:
            D, d1 = np.empty(n), np.empty(n)
        else:  # the thread's own buffers (fresh ones would cost a page fault per 4 kB, as in _shared_work)
            D, d1 = getattr(_buffers, "noise", None) or (np.empty(_NOISE_MAX), np.empty(_NOISE_MAX))
            _buffers.noise = (D, d1)
        D[:2] = 0.0
        if n >= 3:
            d, d1 = D[2:n], d1[: n - 1]
            np.subtract(G[1:], G[:-1], out=d1)
            np.subtract(d1[1:], d1[:-1], out=d)  # (Γ_i − Γ_{i−1}) − (Γ_{i−1} − Γ_{i−2})
            np.multiply(d, d, out=d)
            np.cumsum(d, out=d)
        return D[: max(n, 1)]

    def _exceedances(
        self,
        arr: dict[str, FloatArray],
        m: FloatArray,
        nu: FloatArray,
        v: BoolArray,
        work: _Work,
        T: FloatArray,
        D: FloatArray,
        lo: int,
    ) -> BoolArray:
        """Samples 1.. of a run whose detector test exceeds its threshold (the test of :meth:`_step`).

        The residual of each sample uses the previous sample's estimate. The test
        ``|r| / s(τ) > threshold`` is taken multiplied out by ``τ⁴/12`` (no division):
        ``|q − m̂ a − ν̂ η| > τ² (max(c_floor τ², c_noise sqrt(σ̂² h̄ τ³/105 + σ̂² (u m̂)²)) + c_angle m̂)``.
        It is taken with the fixed floor first; the noise-adaptive floor, never below it, is
        computed only where that test exceeds (usually few samples), as in :meth:`_step`. The test
        is inactive before the detector's ``min_window`` (a prefix of the run) and after an
        invalid estimate. ``T`` are the recording's accepted times, ``D`` :meth:`_noise_sums` over
        them, ``lo`` the recording's index of the run's sample 0.
        """
        det = self.detector
        assert det is not None
        tau = arr["tau"]
        n = tau.size - 1
        over = np.zeros(n, dtype=bool)
        if det.min_window > 0.0:
            k1 = max(1, int(np.searchsorted(tau, det.min_window, side="left")))
        else:
            k1 = max(1, int(np.searchsorted(tau, 0.0, side="right")))
        if k1 > n:
            return over
        k, kp = slice(k1, n + 1), slice(k1 - 1, n)  # a sample and the one before it
        size = n + 1 - k1
        r, lim, fixed, angle = (work.sol[i, :size] for i in range(4))
        tau2, m_prev = arr["tau2"][k], m[kp]
        np.multiply(m_prev, arr["a"][k], out=r)
        np.subtract(arr["q"][k], r, out=r)
        np.multiply(nu[kp], arr["e"][k], out=lim)
        np.subtract(r, lim, out=r)
        np.abs(r, out=r)  # |q − m̂ a − ν̂ η|
        np.multiply(self._c_floor, tau2, out=fixed)
        np.multiply(self._c_angle, m_prev, out=angle)
        np.add(fixed, angle, out=lim)
        np.multiply(tau2, lim, out=lim)  # threshold · s(τ) · τ⁴/12 with the fixed floor
        ex = over[k1 - 1 :]
        np.greater(r, lim, out=ex)
        ex &= v[kp]  # the previous sample gave a valid estimate
        idx = np.flatnonzero(ex)
        j = idx + (lo + k1)  # the samples' indices in the recording
        keep = j >= 2  # before, σ̂ = 0: the fixed floor
        if not keep.all():
            idx, j = idx[keep], j[keep]
        if idx.size:  # the same operations as _step, on the samples that exceed the fixed floor
            var = D[j] / (6.0 * (j - 1))  # σ̂²
            pw = var * ((T[j] - T[0]) / j)  # σ̂² h̄
            t2 = tau2[idx]
            mu = self._u * m_prev[idx]
            noise = self._c_noise * np.sqrt(pw * (t2 * tau[k][idx]) / 105.0 + var * (mu * mu))
            ex[idx] = r[idx] > t2 * (np.maximum(fixed[idx], noise) + angle[idx])
        return over
