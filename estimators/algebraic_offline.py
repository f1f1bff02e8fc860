"""The algebraic estimator's offline path: a whole recording at once, equal to the online path.

:func:`batch` computes what :meth:`AlgebraicEstimator.update <estimators.algebraic.AlgebraicEstimator.update>`
gives sample by sample (to 1e-9 relative, tested, ``std`` included), with cumulative sums over runs
of samples instead of a Python loop. Each integral of :mod:`estimators.algebraic` is evaluated by
the same functions (:func:`~estimators.algebraic_equations.level1` … :func:`~estimators.algebraic_equations.level4`) on
arrays, and advanced by one sequential ``np.cumsum`` per level, which adds in the same order as the
online loop.

A run ends at the next known reset (event, period); a detector alarm is only found once the run is
computed, so a window's runs start short and double (2048 up to 16384 samples), which bounds the
samples computed past an alarm and thrown away. The cost is O(n), the memory O(n).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from estimators.algebraic_equations import Window, level1, level2, level3, level4, regressors, source_variance
from estimators.base import BoolArray, Estimate, EstimateSeries, FloatArray
from estimators.detectors import ChangeDetector
from estimators.lack_of_fit import FitState
from estimators.noise import EncoderSpan, TorqueNoise
from estimators.robust import GaugeScreen, OutlierGate, ScreenState, screen_array


class OfflineTuning(Protocol):
    """What the offline path reads of :class:`estimators.algebraic.AlgebraicTuning`."""

    @property
    def min_window(self) -> float: ...
    @property
    def fit_damping(self) -> bool: ...
    @property
    def damping_prior_std(self) -> float: ...
    @property
    def max_relative_std(self) -> float: ...
    @property
    def reset_period(self) -> float | None: ...


class OnlineEstimator(Protocol):
    """What the offline path reads of :class:`estimators.algebraic.AlgebraicEstimator` and leaves in it.

    The estimator satisfies it (mypy checks that where its ``batch`` passes itself here); it is
    named here so that this module does not import the estimator module, which imports this one.
    Its tuning (:class:`estimators.algebraic.AlgebraicTuning`) is read; its online state is left where ``update``
    would have left it: the public attributes directly, the rest by :meth:`restore_state`.
    """

    # the tuning, and what the estimator's constructor derived from it and from the model
    @property
    def tuning(self) -> OfflineTuning: ...

    c: float
    l2: float
    gl: float
    damping_prior: float
    torque_bias_std: float
    angle_noise_std: float
    torque_full_scale: float
    gauge_screen: GaugeScreen | None
    outlier_gate: OutlierGate | None
    detector: ChangeDetector | None
    c_mass: float
    c_damp: float
    c_floor: float
    c_angle: float
    c_noise: float
    u: float
    # the online state
    windows: list[Window | None]
    pair_origin: float | None
    cand: tuple[float, float, float]
    alarm_times: list[float]
    noise: TorqueNoise
    encoder: EncoderSpan

    def fit_state(self) -> FitState | None:
        """The lack-of-fit test's running state (:meth:`estimators.base.Estimator.fit_state`)."""

    def restore_state(
        self,
        *,
        last: Estimate | None = None,
        t_prev: float | None = None,
        t_seen: float | None = None,
        pending_reset: bool = False,
        screen: ScreenState | None = None,
    ) -> None:
        """Set the per-sample state ``update`` keeps (None and False: leave it as it is)."""


RUN_MIN = 2048  # samples of the first run of a window
RUN_MAX = 16384  # and of the longest

IndexArray = NDArray[np.intp]


def _trapezoid(z0: list[float], p0: list[float], c: FloatArray, hh: FloatArray) -> FloatArray:
    """Running trapezoidal integrals ``z_k = z_{k−1} + hh_k (c_{k−1} + c_k)`` of the rows of ``c``.

    ``z0`` and ``p0`` are the integrals and integrands before the run's first sample.
    """
    inc = np.empty((c.shape[0], c.shape[1] + 1))
    inc[:, 0] = z0
    inc[:, 1] = p0
    inc[:, 2:] = c[:, :-1]
    inc[:, 1:] += c
    inc[:, 1:] *= hh
    return np.cumsum(inc, axis=1)[:, 1:]


def _running(z0: list[float], c: FloatArray) -> FloatArray:
    """Running sums ``z_k = z_{k−1} + c_k`` of the rows of ``c``, from ``z0``."""
    inc = np.empty((c.shape[0], c.shape[1] + 1))
    inc[:, 0] = z0
    inc[:, 1:] = c
    return np.cumsum(inc, axis=1)[:, 1:]


def advance(
    w: Window,
    tau: FloatArray,
    theta: FloatArray,
    gamma: FloatArray,
    cos: FloatArray,
    sin: FloatArray,
    var_theta: FloatArray | float,
    l2: float,
    gl: float,
) -> dict[str, FloatArray]:
    """:meth:`Window.advance` over a run of samples of one window; ``w`` ends at the run's last sample.

    Returns ``q``, ``a``, ``e`` (shape (n,)), the trapezoidal sums ``s3`` (shape (11, n)) and the
    standard-error sums ``s4`` (shape (20, n)) after each sample.
    """
    tau_prev = tau[0] if w.tau is None else w.tau
    h = np.empty(tau.size)
    h[0] = tau[0] - tau_prev
    np.subtract(tau[1:], tau[:-1], out=h[1:])
    hh = 0.5 * h
    c1 = np.array(level1(tau, theta, gamma, cos))
    z1 = _trapezoid(w.z1, w.p1, c1, hh)
    c2 = np.array(level2(tau, theta, z1[0], z1[1], z1[2], z1[3]))
    z2 = _trapezoid(w.z2, w.p2, c2, hh)
    q, a, e = regressors(l2, gl, tau, theta, z2[0], z2[1], z2[2], z2[3])
    c3 = np.array(level3(tau, q, a, e))
    s3 = _trapezoid(w.s3, w.p3, c3, hh)
    c4 = np.array(level4(l2, gl, h, tau, sin, a, e, s3[5], s3[6], s3[7], s3[8], var_theta))
    s4 = _running(w.s4, c4)
    w.tau = float(tau[-1])
    w.p1, w.z1 = c1[:, -1].tolist(), z1[:, -1].tolist()
    w.p2, w.z2 = c2[:, -1].tolist(), z2[:, -1].tolist()
    w.p3, w.s3 = c3[:, -1].tolist(), s3[:, -1].tolist()
    w.s4 = s4[:, -1].tolist()
    w.q, w.a, w.e = float(q[-1]), float(a[-1]), float(e[-1])
    return {"tau": tau, "q": q, "a": a, "e": e, "s3": s3, "s4": s4}


def fit_arrays(
    est: OnlineEstimator, tau: FloatArray, s3: FloatArray, s4: FloatArray, sigma2: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray, BoolArray]:
    """:meth:`estimators.algebraic.AlgebraicEstimator.fit` over a run.

    Returns ``(mass, damping, std, fitted, excited)`` arrays.
    """
    prior = est.damping_prior
    saa, sae, see, saq, seq = s3[:5]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ok = (tau > 0.0) & (tau >= est.tuning.min_window) & (saa > 0.0)
        w9 = tau * tau
        w9 = w9 * w9
        w9 = w9 * w9 * tau
        mass = (saq - prior * sae) / saa
        gd = sae / saa
        var = _variance(est, 1.0 / saa, 0.0, mass, s3, s4, sigma2) + est.tuning.damping_prior_std**2 * gd * gd
        det = saa * see - sae * sae
        m2 = (see * saq - sae * seq) / det
        n2 = (saa * seq - sae * saq) / det
        use2 = (det > 0.0) & (det >= est.c_damp * w9 * saa) & (m2 > 0) & (n2 >= 0) & (m2 < math.inf) & (n2 < math.inf)
        use2 &= est.tuning.fit_damping
        var2 = _variance(est, see / det, -sae / det, m2, s3, s4, sigma2)
        use2 &= var2 < var
        mass = np.where(use2, m2, mass)
        damping = np.where(use2, n2, prior)
        var = np.where(use2, var2, var)
        fitted = ok & (mass > 0.0) & (mass < math.inf)
        std = np.where(var > 0.0, np.sqrt(np.maximum(var, 0.0)), 0.0)
        excited = fitted & (saa >= est.c_mass * w9)
    mass[~fitted] = math.nan
    damping[~fitted] = prior
    std[~fitted] = math.nan
    return mass, damping, std, fitted, excited


def _variance(
    est: OnlineEstimator,
    ga: FloatArray | float,
    ge: FloatArray | float,
    mass: FloatArray,
    s3: FloatArray,
    s4: FloatArray,
    sigma2: FloatArray,
) -> FloatArray:
    """``AlgebraicEstimator._variance`` over a run."""
    xa, xe, ya, ye, fa, fe = s3[5:]
    if isinstance(ge, float) and ge == 0.0:  # the fit of m alone
        gx, gy, gf = ga * xa, ga * ya, ga * fa
    else:
        gx = ga * xa + ge * xe
        gy = ga * ya + ge * ye
        gf = ga * fa + ge * fe
    vq = source_variance(ga, ge, gx, gy, tuple(s4[:10]))
    vt = source_variance(ga, ge, gx, gy, tuple(s4[10:]))
    return sigma2 * vq + mass * mass * vt + est.torque_bias_std**2 * gf * gf


@dataclass(frozen=True)
class _Run:
    """One window's fits over a run of samples (:func:`_window_run`)."""

    mass: FloatArray
    damping: FloatArray
    std: FloatArray
    valid: BoolArray
    excited: BoolArray  # the mass excitation test has passed by each sample
    count: NDArray[np.int64]  # the detector's consecutive exceedances at each sample
    hit: int  # local index of the window's first alarm in the run (-1: none)


def _window_run(
    est: OnlineEstimator,
    w: Window,
    sl: slice,
    T: FloatArray,
    TH: FloatArray,
    G: FloatArray,
    COS: FloatArray,
    SIN: FloatArray,
    VT: FloatArray,
    SIGMA2: FloatArray,
    D: FloatArray,
) -> _Run:
    """One window over the samples ``sl`` (``w`` advanced to their last): its fits and detector counts."""
    arr = advance(w, T[sl] - w.origin, TH[sl], G[sl], COS[sl], SIN[sl], VT[sl], est.l2, est.gl)
    m, d, s, fitted, excited = fit_arrays(est, arr["tau"], arr["s3"], arr["s4"], SIGMA2[sl])
    excited = np.logical_or.accumulate(excited | w.excited)
    v = fitted & excited & (s <= est.tuning.max_relative_std * m)
    d[~v] = est.damping_prior
    count = np.zeros(m.size, dtype=np.int64)
    hit = -1
    det = est.detector
    if det is not None:
        over = _exceedances(est, arr, m, d, v, (w.was_valid, w.m_prev, w.nu_prev), T, D, sl.start)
        count = det.count_runs(over, w.count)
        hits = np.flatnonzero(count >= det.confirm)
        hit = int(hits[0]) if hits.size else -1
    return _Run(m, d, s, v, excited, count, hit)


def noise_sums(G: FloatArray) -> FloatArray:
    """The running sum of squared second differences of the accepted torques, at every sample.

    Sample ``j`` (from 0) has ``Σ_{2<=i<=j} ((Γ_i − Γ_{i−1}) − (Γ_{i−1} − Γ_{i−2}))²`` (0 for ``j < 2``),
    summed in order as :meth:`estimators.noise.TorqueNoise.update` does.
    """
    D = np.zeros(G.size)
    if G.size >= 3:
        d1 = G[1:] - G[:-1]
        d = d1[1:] - d1[:-1]
        D[2:] = np.cumsum(d * d)
    return D


def encoder_spans(est: OnlineEstimator, TM: FloatArray) -> FloatArray:
    """:meth:`estimators.noise.EncoderSpan.update` at every accepted sample, from the encoder readings ``TM``."""
    enc = est.encoder
    window = enc.window
    n = TM.size
    steps = np.zeros(n)
    steps[1:] = np.abs(np.diff(TM))
    cum = np.cumsum(steps)
    k = np.arange(n)
    lo = np.maximum(k - window, 0)
    moved = cum - cum[lo]  # the last min(k, window) steps
    count = k - lo
    with np.errstate(divide="ignore", invalid="ignore"):
        span = 2.0 * enc.correlation * enc.resolution * count / moved
    return np.where(moved > 0.0, np.clip(span, 1.0, enc.max_span), enc.max_span)


def _exceedances(
    est: OnlineEstimator,
    arr: dict[str, FloatArray],
    mass: FloatArray,
    damping: FloatArray,
    valid: BoolArray,
    prev: tuple[bool, float, float],
    T: FloatArray,
    D: FloatArray,
    lo: int,
) -> BoolArray:
    """The detector test of ``AlgebraicEstimator._exceeds`` at every sample of a run.

    ``prev`` is ``(was_valid, m_prev, nu_prev)`` before the run's first sample, ``T`` the recording's
    accepted times, ``D`` :func:`noise_sums` over them and ``lo`` the index of the run's first sample.
    """
    det = est.detector
    assert det is not None
    tau = arr["tau"]
    was_valid = np.concatenate(([prev[0]], valid[:-1]))
    m_p = np.concatenate(([prev[1]], mass[:-1]))
    nu_p = np.concatenate(([prev[2]], damping[:-1]))
    with np.errstate(invalid="ignore"):
        resid = np.abs(arr["q"] - m_p * arr["a"] - nu_p * arr["e"])
        tau2 = tau * tau
        fixed = est.c_floor * tau2
        angle = est.c_angle * m_p
        over = det.active(was_valid, tau) & (tau > 0.0) & (resid > tau2 * (fixed + angle))
    j = np.flatnonzero(over) + lo  # the samples' indices in the recording
    j = j[j >= 2]  # before, σ̂ = 0: the fixed floor
    if j.size:  # the noise-adaptive floor, >= the fixed one, only where the fixed floor is exceeded
        k = j - lo
        var = D[j] / (6.0 * (j - 1))
        pw = var * ((T[j] - T[0]) / j)
        t2 = tau2[k]
        mu = est.u * m_p[k]
        noise = est.c_noise * np.sqrt(pw * (t2 * tau[k]) / 105.0 + var * (mu * mu))
        over[k] = resid[k] > t2 * (np.maximum(fixed[k], noise) + angle[k])
    return over


def _period_end(T: FloatArray, origin: float, period: float, i: int) -> int:
    """The first index ``k >= i`` with ``T[k] − origin >= period`` (``T.size`` if none): the online test."""
    k = max(int(np.searchsorted(T, origin + period, side="left")), i)
    while k > i and T[k - 1] - origin >= period:
        k -= 1
    while k < T.size and not T[k] - origin >= period:
        k += 1
    return k


def _accepted(
    est: OnlineEstimator, t: FloatArray, theta_m: FloatArray, torque: FloatArray, events: BoolArray
) -> tuple[IndexArray | None, BoolArray, IndexArray, FloatArray, ScreenState | None]:
    """The accepted samples, as the base class screens them, and the events moved onto them.

    Returns the indices of the accepted samples (None: all), their events (an event flagged on a
    rejected sample takes effect at the next accepted one; a gauge that moves again after a frozen
    reading counts as one), the indices of the in-range samples (finite and below full scale),
    the readings less the gauge offset found, and the screening's final state (None where only
    the outlier gate acted: :func:`_left_screen` rebuilds it).
    """
    finite = np.isfinite(t) & np.isfinite(theta_m) & np.isfinite(torque)
    tf = t[finite]
    if tf.size > 1 and not (tf[1:] > tf[:-1]).all():
        k = int(np.flatnonzero(tf[1:] <= tf[:-1])[0])
        raise ValueError(f"t must increase strictly: got t={tf[k + 1]!r} after t={tf[k]!r}")
    with np.errstate(invalid="ignore"):
        ok = finite & (np.abs(torque) < est.torque_full_scale)
    in_range = np.flatnonzero(ok)
    kept, value, resume, state = screen_array(est.gauge_screen, est.outlier_gate, t[in_range], torque[in_range])
    ok[in_range] = kept
    corrected = torque.copy()
    corrected[in_range] = value
    if resume.any():
        events = events.copy()
        events[in_range[resume]] = True
    if ok.all():
        return None, events, in_range, corrected, state
    idx = np.flatnonzero(ok)
    ev_cum: NDArray[np.int_] = np.cumsum(events)  # events up to and including each sample
    ev: BoolArray = np.zeros(idx.size, dtype=bool)
    if idx.size:
        before = np.concatenate(([0], ev_cum[idx[:-1]]))
        ev = (ev_cum[idx] - before) > 0
    return idx, ev, in_range, corrected, state


def batch(
    est: OnlineEstimator,
    t: FloatArray,
    theta_m: FloatArray,
    torque: FloatArray,
    events: BoolArray | None = None,
) -> EstimateSeries:
    """Vectorized offline path over a whole recording; equals ``est.update`` sample by sample.

    The estimator must be freshly restarted (``estimators.run`` does that). On return it holds the
    same state as after the same samples fed to ``update``.

    Parameters
    ----------
    est : OnlineEstimator
        The estimator (:class:`estimators.algebraic.AlgebraicEstimator`), freshly restarted.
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
    idx, ev, in_range, corrected, screened = _accepted(est, t, theta_m, torque, ev_all)
    T, G, TM = (t, corrected, theta_m) if idx is None else (t[idx], corrected[idx], theta_m[idx])
    TH = TM - G / est.c  # eq. (4)
    COS, SIN = np.cos(TH), np.sin(TH)
    D = noise_sums(G)
    n = T.size
    j = np.arange(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        SIGMA2 = np.where(j >= 2, D / (6.0 * (j - 1)), 0.0)
    VT = est.angle_noise_std**2 * encoder_spans(est, TM) + SIGMA2 / (est.c * est.c)
    mass, damping, std = np.empty(n), np.empty(n), np.empty(n)
    valid = np.zeros(n, dtype=bool)
    reset = np.zeros(n, dtype=bool)
    alarmed = np.zeros(n, dtype=bool)  # the detector's alarms
    det = est.detector
    period = est.tuning.reset_period
    half = None if period is None else 0.5 * period
    ev_idx = np.flatnonzero(ev)
    cand = -1  # last valid output with no exceedance run in progress
    alarms: list[tuple[int, int]] = []  # (sample, held source) of each detector alarm
    windows: list[Window | None] = [Window(T[0]) if n else None, None]  # A and B
    t0 = float(T[0]) if n else math.nan  # the last pair reset
    run = RUN_MIN
    i = 0
    while i < n:
        if i > 0 and ev[i]:  # an event: a pair reset at this sample
            windows, t0, run = [Window(T[i]), None], float(T[i]), RUN_MIN
            reset[i] = True
        if period is not None:  # the periodic resets and B's first start, as in the online step
            a, b = windows
            if a is not None and T[i] - a.origin >= period:
                windows[0], run, reset[i] = Window(T[i]), RUN_MIN, True
            if b is None:
                if T[i] - t0 >= half:
                    windows[1], run, reset[i] = Window(T[i]), RUN_MIN, True
            elif T[i] - b.origin >= period:
                windows[1], run, reset[i] = Window(T[i]), RUN_MIN, True
        e = min(n, i + run)
        k_ev = int(np.searchsorted(ev_idx, i, side="right"))
        if k_ev < ev_idx.size:
            e = min(e, int(ev_idx[k_ev]))  # the next event starts the next run
        if period is not None and half is not None:
            for w in windows:
                if w is not None:
                    e = min(e, _period_end(T, w.origin, period, i + 1))
            if windows[1] is None:
                e = min(e, _period_end(T, t0, half, i + 1))
        sl = slice(i, e)
        runs = [_window_run(est, w, sl, T, TH, G, COS, SIN, VT, SIGMA2, D) if w is not None else None for w in windows]
        stop = min([e - i] + [r.hit for r in runs if r is not None and r.hit >= 0])
        alarm = stop < e - i
        # the output: the valid fit of smallest std (A first, B where strictly better)
        ra, rb = runs
        assert ra is not None
        m, d, sd, v = ra.mass, ra.damping, ra.std, ra.valid
        quiet = ra.count == 0
        if rb is not None:
            use_b = rb.valid & (~v | (rb.std < sd))
            m, d, sd = np.where(use_b, rb.mass, m), np.where(use_b, rb.damping, d), np.where(use_b, rb.std, sd)
            v = v | rb.valid
            quiet = quiet & (rb.count == 0)
        keep = slice(i, i + stop)
        mass[keep], damping[keep], std[keep], valid[keep] = m[:stop], d[:stop], sd[:stop], v[:stop]
        if det is not None:
            good = np.flatnonzero(v[:stop] & quiet[:stop])
            if good.size:
                cand = i + int(good[-1])
        if alarm:  # sample i + stop is the alarm: a pair reset there, invalid, holding cand
            k = i + stop
            first = Window(T[k])
            windows, t0, run = [first, None], float(T[k]), RUN_MIN
            _window_run(est, first, slice(k, k + 1), T, TH, G, COS, SIN, VT, SIGMA2, D)
            mass[k], damping[k], std[k], valid[k], reset[k] = math.nan, est.damping_prior, math.nan, False, True
            alarmed[k] = True
            alarms.append((k, cand))
            i = k + 1
            continue
        for w, r in zip(windows, runs):
            if w is not None and r is not None:  # the window's state after the run's last sample
                w.excited, w.was_valid = bool(r.excited[-1]), bool(r.valid[-1])
                w.m_prev, w.nu_prev, w.count = float(r.mass[-1]), float(r.damping[-1]), int(r.count[-1])
        run = min(2 * run, RUN_MAX)
        i = e
    if n:
        reset[0] = bool(ev[0])
    fit = est.fit_state()
    if fit is not None:  # the lack-of-fit test, sample by sample as update() runs it
        for k, row in enumerate(zip(T.tolist(), TM.tolist(), G.tolist(), mass.tolist(), damping.tolist())):
            if fit.update(row[0], fit.align(row[1]), *row[2:]):
                valid[k] = False
    raw = (mass.copy(), std.copy())  # the fit before the validity rule (Estimate.raw_mass, raw_std)
    m_out, d_out, s_out = _held(est, mass, damping, std, valid, alarms)
    out = _expand(t, idx, m_out, d_out, s_out, valid, reset, alarmed, raw)
    # leave the online state where the loop would have left it
    last: Estimate | None = None
    t_prev = t_seen = None
    screen: ScreenState | None = None
    if n:
        est.windows, est.pair_origin = windows, t0
        est.alarm_times = [float(T[k]) for k, _ in alarms]
        if cand >= 0:
            est.cand = (float(mass[cand]), float(damping[cand]), float(std[cand]))
        t_prev = float(T[-1])
        screen = _left_screen(est, t, torque, in_range, idx, screened)
        noise = est.noise
        noise.n, noise.t_first, noise.d2 = n, float(T[0]), float(D[-1])
        enc = est.encoder
        enc.steps.clear()
        enc.steps.extend(np.abs(np.diff(TM[-enc.window - 1 :])).tolist())
        enc.theta_prev = float(TM[-1])
        noise.g_1 = float(G[-1])
        noise.g_2 = float(G[-2]) if n >= 2 else math.nan
        k = n_all - 1 if idx is None else int(idx[-1])
        last = out[k]
    finite = np.flatnonzero(np.isfinite(t) & np.isfinite(theta_m) & np.isfinite(torque))
    if finite.size:
        t_seen = float(t[finite[-1]])
        if not n:
            screen = _left_screen(est, t, torque, in_range, idx, screened)
    pending = False
    if n_all and out.rejected[-1]:
        last = out[n_all - 1]
        tail = ev_all[idx[-1] + 1 :] if idx is not None and idx.size else ev_all
        pending = bool(tail.any())
    est.restore_state(last=last, t_prev=t_prev, t_seen=t_seen, pending_reset=pending, screen=screen)
    return out


def _left_screen(
    est: OnlineEstimator,
    t: FloatArray,
    torque: FloatArray,
    in_range: IndexArray,
    idx: IndexArray | None,
    screened: ScreenState | None,
) -> ScreenState:
    """The screening's state as the online path leaves it after the recording.

    ``screened`` is the state :func:`estimators.robust.screen_array` ran to, if it ran; else only
    the outlier gate acted, on the raw readings, and its state is rebuilt from them, from the
    fresh state of a restarted estimator.
    """
    if screened is not None:
        return screened
    state = ScreenState(est.gauge_screen, est.outlier_gate)
    if state.screen is not None and in_range.size:
        g = torque[in_range]
        same = np.flatnonzero(g != g[-1])
        state.same = int(g.size - 1 - same[-1]) if same.size else int(g.size)
        state.last_raw = float(g[-1])
    gate = state.gate
    if gate is None:
        return state
    kept = np.arange(t.size) if idx is None else idx
    if state.screen is not None and state.screen.retare:
        keep = np.zeros(t.size, dtype=bool)
        keep[kept] = True
        state.history.clear()
        state.history.extend((float(t[k]), float(torque[k]), bool(keep[k])) for k in in_range[-5:])
    gate.raw = [(float(t[k]), float(torque[k])) for k in in_range[-2:]]
    gate.kept = [(float(t[k]), float(torque[k])) for k in kept[-2:]]
    gate.spread.clear()
    r = in_range[-(gate.gate.window + 2) :]
    if r.size >= 3:
        tr, gr = t[r], torque[r]
        pred = gr[1:-1] + (gr[1:-1] - gr[:-2]) * ((tr[2:] - tr[1:-1]) / (tr[1:-1] - tr[:-2]))
        gate.spread.extend(np.abs(gr[2:] - pred).tolist())
    return state


def _held(
    est: OnlineEstimator,
    mass: FloatArray,
    damping: FloatArray,
    std: FloatArray,
    valid: BoolArray,
    alarms: list[tuple[int, int]],
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The outputs of ``update``, in place: each sample's own estimate if valid, else the held one.

    An invalid sample holds the last valid estimate before its run of invalid samples, or, after a
    detector alarm inside the run, the value the alarm reverted to (``alarms`` gives each alarm's
    sample and the valid sample it reverts to, -1 for none).
    """
    inv = np.flatnonzero(~valid)
    if not inv.size:
        return mass, damping, std
    j = np.arange(inv.size)
    is_start = np.ones(inv.size, dtype=bool)
    is_start[1:] = inv[1:] != inv[:-1] + 1  # first sample of a run of invalid samples
    src_at = inv - 1  # a run's start holds the valid sample before it (-1: none)
    if alarms:
        pos = np.searchsorted(inv, [k for k, _ in alarms])  # alarm samples are invalid: they are in inv
        src_at[pos] = [c for _, c in alarms]
        is_start[pos] = True
    src = src_at[np.maximum.accumulate(np.where(is_start, j, 0))]
    held = src >= 0
    back = np.maximum(src, 0)
    mass[inv] = np.where(held, mass[back], np.nan)
    damping[inv] = np.where(held, damping[back], est.damping_prior)
    std[inv] = np.where(held, std[back], np.nan)
    return mass, damping, std


def _expand(
    t: FloatArray,
    idx: IndexArray | None,
    mass: FloatArray,
    damping: FloatArray,
    std: FloatArray,
    valid: BoolArray,
    reset: BoolArray,
    alarm: BoolArray,
    raw: tuple[FloatArray, FloatArray],
) -> EstimateSeries:
    """Outputs over every sample: a rejected sample repeats the previous output, invalid (NaN before
    any), with no raw fit (``raw``: the accepted samples' raw mass and std)."""
    n_all = t.size
    if idx is None:
        return EstimateSeries(
            t.copy(), mass, damping, valid, np.zeros(n_all, dtype=bool), reset, std, alarm, raw[0], raw[1]
        )
    raw_out = np.full((2, n_all), np.nan)
    raw_out[0, idx], raw_out[1, idx] = raw
    rej = np.ones(n_all, dtype=bool)
    rej[idx] = False
    prev = np.maximum.accumulate(np.where(rej, -1, np.arange(n_all)))
    back = idx.searchsorted(np.maximum(prev, 0)) if idx.size else np.zeros(n_all, dtype=int)
    has = prev >= 0

    def spread(a: FloatArray) -> FloatArray:
        return np.where(has, a[np.minimum(back, max(a.size - 1, 0))], np.nan) if a.size else np.full(n_all, np.nan)

    out_valid = np.zeros(n_all, dtype=bool)
    out_reset = np.zeros(n_all, dtype=bool)
    out_alarm = np.zeros(n_all, dtype=bool)
    out_valid[idx], out_reset[idx], out_alarm[idx] = valid, reset, alarm
    return EstimateSeries(
        t.copy(),
        spread(mass),
        spread(damping),
        out_valid,
        rej,
        out_reset,
        spread(std),
        out_alarm,
        raw_out[0],
        raw_out[1],
    )


__all__ = ["Estimate", "advance", "batch", "fit_arrays", "noise_sums"]
