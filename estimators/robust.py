"""Robust inputs: the strain gauge's full scale, a median-absolute-deviation gate on its samples and
the tests of the gauge itself (:class:`GaugeScreen`: frozen readings, offset steps).

Every estimator screens each finite torque sample before using it:

1. **Full scale.** A reading at or beyond the channel's range, ``|Γ| >= torque_full_scale``, is a
   saturated one: it carries no information about the torque and is rejected.
2. **Single-sample outliers.** The innovation of a sample is its distance to the straight line
   through the two previous in-range samples (the local linear prediction)::

       d_j = Γ_j − (Γ_{j−1} + (Γ_{j−1} − Γ_{j−2}) (t_j − t_{j−1}) / (t_{j−1} − t_{j−2}))

   For white noise ``σ`` at 1 kHz ``d`` is ``√6 σ`` wide (the signal's part, ``h² Γ''``, is about
   1 mN·m). Its robust scale is ``s_j = max(1.4826 · median(|d|), floor)`` over the previous
   ``window`` innovations: one outlier moves a median of 63 values by at most one rank, so the
   scale does not follow it. A sample with ``|d_j| > threshold · s_j`` is an outlier **unless** it
   lies on the line through the two previous *accepted* samples (then the previous sample was the
   outlier, and this one returns to the trend). A rejected sample never enters an estimator's
   sums or state. The innovations of all in-range samples feed the scale, the outliers' too
   (three per outlier: it is robust to them).

A kink of the torque (a hammer hit, a payload swap during motion, ``Γ'`` jumping by ``c Δθt'``)
changes the innovation by ``c Δθt' h`` (below the threshold for the paper's hammer and swaps:
no sample of exp1-exp3, a swap or pick-and-place is rejected); a larger one loses at most one
sample, the next lying on the new line. A step (a bias jump) loses two samples, then the line
through the two samples after it holds again. The first two samples of a recording have no
prediction and pass, and so do the samples before the scale has ``min_count`` innovations.

3. **The gauge** (:class:`GaugeScreen`, :class:`ScreenState`). A reading frozen bit for bit is a
   stuck or dead channel: rejected until it moves, and the estimator starts over there. A step of
   the reading with no step in the motion is a step of the gauge's offset (the coupling torque is
   continuous): found at its edge by the gate (large steps) or, if asked, by a cubic-plus-step
   fit over 32 samples (smaller ones), and subtracted from every later reading.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

MAD_TO_STD = 1.4826  # σ of a normal distribution over its median absolute deviation


@dataclass(frozen=True)
class OutlierGate:
    """Median-absolute-deviation gate on the strain gauge's local-prediction innovations.

    Parameters
    ----------
    threshold : float
        A sample is an outlier beyond this many robust standard deviations (dimensionless).
    window : int
        Innovations over which the median is taken (odd; >= 3).
    floor : float
        Least robust scale (N·m): noise-free data have innovations near zero, and a scale of
        zero would make every change of slope an outlier.
    min_count : int
        Innovations the scale needs before a sample may be rejected (>= 1); until then every
        in-range sample passes. The median of a few innovations is too uncertain for the
        threshold: with none, the scale is the floor, far below a noisy gauge's innovations
        (the rig's 0.33 N·m of noise spreads them over 0.8 N·m).
    """

    threshold: float = 8.0
    window: int = 63
    floor: float = 0.05
    min_count: int = 15

    def __post_init__(self) -> None:
        if not (math.isfinite(self.threshold) and self.threshold > 0):
            raise ValueError(f"OutlierGate.threshold must be finite and > 0, got {self.threshold!r}")
        if isinstance(self.window, bool) or int(self.window) != self.window or self.window < 3 or self.window % 2 == 0:
            raise ValueError(f"OutlierGate.window must be an odd whole number >= 3, got {self.window!r}")
        if not (math.isfinite(self.floor) and self.floor > 0):
            raise ValueError(f"OutlierGate.floor must be finite and > 0 N·m, got {self.floor!r}")
        if (
            isinstance(self.min_count, bool)
            or int(self.min_count) != self.min_count
            or not 1 <= self.min_count <= self.window
        ):
            raise ValueError(
                f"OutlierGate.min_count must be a whole number in [1, window={self.window}], got {self.min_count!r}"
            )


def _prediction(t: float, t1: float, g1: float, t2: float, g2: float) -> float:
    """The line through ``(t2, g2)`` and ``(t1, g1)`` at ``t``."""
    return g1 + (g1 - g2) * ((t - t1) / (t1 - t2))


class GateState:
    """The online gate: the last in-range and accepted samples and the recent innovations."""

    __slots__ = ("gate", "raw", "kept", "spread")

    def __init__(self, gate: OutlierGate) -> None:
        self.gate = gate
        self.raw: list[tuple[float, float]] = []  # the last two in-range samples (t, Γ), newest last
        self.kept: list[tuple[float, float]] = []  # the last two accepted ones
        self.spread: deque[float] = deque(maxlen=gate.window)  # the last |d|

    def accept(self, t: float, torque: float) -> bool:
        """Screen one in-range sample; True when it is kept (the state is updated either way)."""
        gate = self.gate
        keep = True
        if len(self.raw) == 2:
            (t2, g2), (t1, g1) = self.raw
            d = abs(torque - _prediction(t, t1, g1, t2, g2))
            limit = gate.threshold * gate.floor
            if d > limit and len(self.spread) >= gate.min_count:  # the median only then: never below the floor
                limit = gate.threshold * scale(self.spread, gate.floor)
                if d > limit:
                    keep = len(self.kept) == 2 and abs(torque - _prediction(t, *self.kept[1], *self.kept[0])) <= limit
            self.spread.append(d)
        self.raw = [*self.raw[-1:], (t, torque)]
        if keep:
            self.kept = [*self.kept[-1:], (t, torque)]
        return keep


def scale(spread: deque[float] | NDArray[np.float64], floor: float) -> float:
    """``max(1.4826 · median(spread), floor)``; the median of an even count is the lower middle value."""
    n = len(spread)
    if n == 0:
        return floor
    mid = float(np.partition(np.asarray(spread, dtype=float), (n - 1) // 2)[(n - 1) // 2])
    return max(MAD_TO_STD * mid, floor)


def gate_array(gate: OutlierGate, t: NDArray[np.float64], torque: NDArray[np.float64]) -> NDArray[np.bool_]:
    """:meth:`GateState.accept` over in-range samples ``(t, torque)`` from a fresh state: the kept mask."""
    n = t.size
    keep = np.ones(n, dtype=bool)
    if n < 3:
        return keep
    d = np.empty(n)
    d[:2] = math.nan
    with np.errstate(divide="ignore", invalid="ignore"):
        pred = torque[1:-1] + (torque[1:-1] - torque[:-2]) * ((t[2:] - t[1:-1]) / (t[1:-1] - t[:-2]))
    d[2:] = np.abs(torque[2:] - pred)
    candidates = np.flatnonzero(d > gate.threshold * gate.floor)  # d[:2] is NaN: never a candidate
    if not candidates.size:
        return keep
    w = gate.window
    for j in candidates.tolist():
        if j - 2 < gate.min_count:  # too few innovations before it for a scale: it passes
            continue
        limit = gate.threshold * scale(d[max(2, j - w) : j], gate.floor)
        if d[j] <= limit:
            continue
        k1, k2 = _last_two_kept(keep, j)
        if k2 >= 0 and abs(torque[j] - _prediction(t[j], t[k1], torque[k1], t[k2], torque[k2])) <= limit:
            continue
        keep[j] = False
    return keep


def _last_two_kept(keep: NDArray[np.bool_], j: int) -> tuple[int, int]:
    """The two latest kept indices before ``j`` (newest first; -1 where there are not two)."""
    found: list[int] = []
    k = j - 1
    while k >= 0 and len(found) < 2:
        if keep[k]:
            found.append(k)
        k -= 1
    while len(found) < 2:
        found.append(-1)
    return found[0], found[1]


@dataclass(frozen=True)
class GaugeScreen:
    """Tests of the strain-gauge channel itself: a frozen reading and a step of its offset.

    Parameters
    ----------
    stuck_samples : int
        A reading repeated bit for bit this many times in a row is a stuck (or dead) channel
        (>= 2). On a channel with white noise ``σ`` and an ADC step ``q`` two consecutive readings
        agree with probability about ``q / (2 σ √π)`` (1.7 % for the paper's 25 mN·m and 16 bits
        over ±50 N·m), so five in a row happen about once in 10⁷ samples. Noise-free data at rest
        repeat too: give ``gauge_screen=None`` for those.
    retare : bool
        Take out a step of the channel's offset (a bias jump): the sum of the steps found is
        subtracted from every later reading. Needs the outlier gate, which finds the step's edge.
    small_steps : bool
        Also look for steps below the gate's limit, with the cubic-plus-step fit of
        :meth:`ScreenState._gap`. Its noise level comes from the gate's robust scale, which
        assumes white noise: on the ``rig`` tier's band-limited channel with the beam's higher
        modes it finds steps that are not there (exp3's hammer hit read as −2.5 N·m), so it is
        off by default.
    """

    stuck_samples: int = 5
    retare: bool = True
    small_steps: bool = False

    def __post_init__(self) -> None:
        k = self.stuck_samples
        if isinstance(k, bool) or int(k) != k or k < 2:
            raise ValueError(f"GaugeScreen.stuck_samples must be a whole number >= 2, got {k!r}")


class ScreenState:
    """The online screening of in-range torque samples: frozen readings, offset steps, outliers.

    A frozen reading (:attr:`GaugeScreen.stuck_samples` equal readings) is rejected until the
    reading changes; the first sample after it is flagged ``resume``: the data have a gap and the
    estimator starts over there, and the outlier gate starts afresh.

    A step of the offset is a step of ``Γ`` with no step in the motion: the coupling torque
    ``c (θm − θt)`` is continuous (a swap or a hit changes ``θt'``, not ``θt``), so a step is the
    gauge's. The gate rejects the step's first two samples (``d = +Δ, −Δ`` against the local
    line) and accepts the third on the line through them. The step is confirmed when those three
    samples all lie ``Δ`` off the line through the two accepted samples before the step, within
    the gate's limit, and ``|Δ|`` exceeds it; that ``Δ`` is taken out of the readings from then
    on. Once :data:`STEP_FIT` samples after the step are in, ``Δ`` is measured again as the gap
    between straight lines fitted to the :data:`STEP_FIT` samples on either side, at the step
    (the error of a curved signal is then of third order: a quadratic term fits both sides
    alike), and the offset is corrected by the difference.
    """

    __slots__ = ("screen", "gate", "offset", "same", "last_raw", "stuck", "history", "steps", "pending", "fit", "gaps")

    def __init__(self, screen: GaugeScreen | None, gate: OutlierGate | None) -> None:
        self.screen = screen
        self.gate: GateState | None = None if gate is None else GateState(gate)
        self.offset = 0.0  # the offset steps found so far (N·m)
        self.same = 0  # equal readings in a row, this one included
        self.last_raw = math.nan
        self.stuck = False
        # the last in-range samples (t, Γ − offset, kept), newest last
        self.history: deque[tuple[float, float, bool]] = deque(maxlen=STEP_FIT + 3)
        self.steps: list[tuple[float, float]] = []  # (time, size) of each offset step found (s, N·m)
        # a step being measured: (its time, the samples before it, those after it, the provisional size)
        self.pending: tuple[float, list[tuple[float, float]], list[tuple[float, float]], float] | None = None
        self.fit: deque[tuple[float, float]] = deque(maxlen=2 * GAP_HALF)  # the last accepted (t, Γ − offset)
        self.gaps: deque[tuple[float, float, bool]] = deque(maxlen=3)  # (time, gap, significant) of the last fits

    def accept(self, t: float, torque: float) -> tuple[bool, float, bool]:
        """Screen one in-range sample: ``(keep, torque less the offset, resume)``."""
        screen = self.screen
        resume = False
        if screen is not None:
            if torque == self.last_raw:
                self.same += 1
            else:
                self.same = 1
                if self.stuck:  # the reading moves again: start over on it
                    self.stuck, resume = False, True
                    if self.gate is not None:
                        self.gate = GateState(self.gate.gate)
                    self.history.clear()
                    self.pending = None
                    self._clear_fit()
            self.last_raw = torque
            if self.same >= screen.stuck_samples:
                self.stuck = True
                return False, torque - self.offset, False
        value = torque - self.offset
        gate = self.gate
        keep = True if gate is None else gate.accept(t, value)
        if screen is not None and screen.retare and gate is not None:
            value = self._step(t, value, keep)
            if screen.small_steps:
                value = self._gap(t, value, keep)
        return keep, value, resume

    def _clear_fit(self) -> None:
        self.fit.clear()
        self.gaps.clear()

    def _gap(self, t: float, value: float, keep: bool) -> float:
        """The two-sided test for a step too small for the gate; return the sample less any step found.

        A cubic and a step at the middle are fitted to the last ``2 GAP_HALF`` accepted samples,
        equally spaced. The step is significant when it exceeds :data:`STEP_SIGNIFICANCE` of its
        standard deviations for white noise and the fit holds (residual variance within
        :data:`LINE_FIT` times the noise's): a kink (a hit, a swap in motion) is neither and fails
        that test. A significant step that is the largest of three consecutive ones joins the offset.
        """
        if not keep:
            self._clear_fit()
            return value
        fit = self.fit
        if len(fit) >= 2:
            h = fit[-1][0] - fit[-2][0]
            if abs((t - fit[-1][0]) - h) > 0.01 * h:  # not equally spaced: a gap in the data
                self._clear_fit()
        fit.append((t, value))
        if len(fit) < 2 * GAP_HALF:
            return value
        g = np.fromiter((p[1] for p in fit), float, len(fit))
        gap = float(GAP_KERNEL @ g)
        gate = self.gate
        assert gate is not None
        significant = False
        if abs(gap) > STEP_SIGNIFICANCE * GAP_STD * gate.gate.floor / math.sqrt(6.0):  # the least limit
            sigma = scale(gate.spread, gate.gate.floor) / math.sqrt(6.0)  # white noise σ gives d of √6 σ
            r = GAP_RESIDUAL @ g
            significant = abs(gap) > STEP_SIGNIFICANCE * GAP_STD * sigma and float(r @ r) <= (
                LINE_FIT * sigma * sigma * GAP_DOF
            )
        self.gaps.append((0.5 * (fit[GAP_HALF - 1][0] + fit[GAP_HALF][0]), gap, significant))
        if len(self.gaps) < 3:
            return value
        (_, g0, _), (tm, g1, s1), (_, g2, _) = self.gaps
        if not (s1 and abs(g1) >= abs(g0) and abs(g1) > abs(g2)):
            return value
        self.offset += g1
        self.steps.append((tm, g1))
        self._clear_fit()
        self.history.clear()
        return value - g1

    def _step(self, t: float, value: float, keep: bool) -> float:
        """Record the sample; find an offset step, or measure the one found; return the sample less it."""
        if self.pending is not None:
            t_step, before, after, size = self.pending
            after.append((t, value + size))
            if len(after) == STEP_FIT:
                self.pending = None
                exact = _line_at(after, t_step) - _line_at(before, t_step)
                self.offset += exact - size
                value -= exact - size
                self.steps[-1] = (self.steps[-1][0], exact)
                self._clear_fit()
        hist = self.history
        hist.append((t, value, keep))
        if not keep or len(hist) < 5 or self.pending is not None:
            return value
        (t4, g4, k4), (t3, g3, k3), (t2, g2, k2), (t1, g1, k1), _ = list(hist)[-5:]
        if not (k4 and k3) or k2 or k1:
            return value
        h = t3 - t4
        if not (h > 0.0 and max(t2 - t3, t1 - t2, t - t1) <= 1.5 * h):  # consecutive samples, no gap
            return value
        slope = (g3 - g4) / h
        r = [g - (g3 + slope * (ti - t3)) for ti, g in ((t2, g2), (t1, g1), (t, value))]
        step = sum(r) / 3.0
        gate = self.gate
        assert gate is not None
        limit = gate.gate.threshold * scale(gate.spread, gate.gate.floor)
        if not (abs(step) > limit and max(abs(x - step) for x in r) <= limit):
            return value
        self.offset += step
        self.steps.append((t2, step))
        self._clear_fit()
        items = list(hist)[:-3]
        prior: list[tuple[float, float]] = []
        for tb, gb, kb in reversed(items):  # the accepted samples before the step, newest first, no gap
            if prior and prior[-1][0] - tb > 2.5 * h:
                break
            if kb:
                prior.append((tb, gb))
        self.pending = (0.5 * (t3 + t2), prior, [(t2, g2), (t1, g1), (t, value)], step)
        value -= step
        hist.clear()
        hist.append((t3, g3, True))
        hist.append((t, value, True))
        gate.raw = [(t1, g1 - step), (t, value)]
        gate.kept = [(t3, g3), (t, value)]
        return value


#: Samples on either side of an offset step that measure it (:class:`ScreenState`).
STEP_FIT = 12
#: Samples on either side of the middle of the two-sided step test (:meth:`ScreenState._gap`).
GAP_HALF = 16
#: The step is significant beyond this many of its standard deviations.
STEP_SIGNIFICANCE = 6.0
#: The window fits its curve when its residual variance is within this many times the noise's.
LINE_FIT = 4.0


def _step_fit(w: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The least-squares fit of a cubic and a step at the middle to ``2 w`` equally spaced samples.

    Returns the weights giving the step's size and the matrix giving the residuals. A cubic takes
    up the signal's curvature on either side (the error of a smooth signal is of fifth order),
    the step is the offset's.
    """
    u = (np.arange(2 * w) - (w - 0.5)) / w
    x = np.stack([np.ones_like(u), u, u * u, u**3, (u > 0).astype(float)], axis=1)
    pinv = np.linalg.pinv(x)
    return pinv[4], np.eye(2 * w) - x @ pinv


GAP_KERNEL, GAP_RESIDUAL = _step_fit(GAP_HALF)
#: Standard deviation of the step's size for white noise of unit variance.
GAP_STD = float(np.sqrt(GAP_KERNEL @ GAP_KERNEL))
#: Degrees of freedom of the residual: samples less the five parameters.
GAP_DOF = 2 * GAP_HALF - 5


def _line_at(points: list[tuple[float, float]], t: float) -> float:
    """The least-squares straight line through ``(t, Γ)`` points, at ``t`` (one point: its value)."""
    if len(points) < 2:
        return points[0][1]
    ts = np.array([p[0] for p in points])
    gs = np.array([p[1] for p in points])
    tm = float(ts.mean())
    dt = ts - tm
    slope = float(dt @ (gs - gs.mean())) / float(dt @ dt)
    return float(gs.mean()) + slope * (t - tm)


def screen_array(
    screen: GaugeScreen | None, gate: OutlierGate | None, t: NDArray[np.float64], torque: NDArray[np.float64]
) -> tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.bool_], ScreenState | None]:
    """:meth:`ScreenState.accept` over in-range samples from a fresh state.

    Returns the kept mask, the readings less the offset, the ``resume`` flags and the state the
    online screening ends in, or None where nothing but the outlier gate acted (no frozen
    reading, no two rejections in a row): then the gate's mask is :func:`gate_array`'s.
    """
    n = t.size
    keep = gate_array(gate, t, torque) if gate is not None else np.ones(n, dtype=bool)
    resume = np.zeros(n, dtype=bool)
    if screen is None or n < 2:
        return keep, torque, resume, None
    frozen = bool(np.any(np.diff(np.flatnonzero(np.r_[True, torque[1:] != torque[:-1], True])) >= screen.stuck_samples))
    steps = (
        screen.retare
        and gate is not None
        and (_step_candidates(gate, t, torque, keep) or (screen.small_steps and _gap_candidates(gate, t, torque, keep)))
    )
    if not (frozen or steps):
        return keep, torque, resume, None
    state = ScreenState(screen, gate)
    value = np.empty(n)
    for k, (tk, gk) in enumerate(zip(t.tolist(), torque.tolist())):
        keep[k], value[k], resume[k] = state.accept(tk, gk)
    return keep, value, resume, state


def _step_candidates(
    gate: OutlierGate, t: NDArray[np.float64], g: NDArray[np.float64], keep: NDArray[np.bool_]
) -> bool:
    """Whether :meth:`ScreenState._step` could confirm an offset step anywhere in ``(t, g)``.

    The test of ``_step`` at every sample ending the pattern kept, kept, rejected, rejected, kept,
    with a 10 % margin on its limit either way: False means it confirms none (the readings then
    pass as the outlier gate alone leaves them).
    """
    n = t.size
    if n < 5:
        return False
    j = np.arange(4, n)
    pattern = keep[j - 4] & keep[j - 3] & ~keep[j - 2] & ~keep[j - 1] & keep[j]
    j = j[pattern]
    if not j.size:
        return False
    d = np.full(n, np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        d[2:] = np.abs(g[2:] - (g[1:-1] + (g[1:-1] - g[:-2]) * ((t[2:] - t[1:-1]) / (t[1:-1] - t[:-2]))))
    for k in j.tolist():
        t4, t3 = t[k - 4], t[k - 3]
        h = t3 - t4
        if not (h > 0.0 and max(t[k - 2] - t3, t[k - 1] - t[k - 2], t[k] - t[k - 1]) <= 1.5 * h):
            continue
        slope = (g[k - 3] - g[k - 4]) / h
        r = g[k - 2 : k + 1] - (g[k - 3] + slope * (t[k - 2 : k + 1] - t3))
        step = float(r.mean())
        spread = d[max(2, k - gate.window + 1) : k + 1]
        limit = gate.threshold * scale(spread, gate.floor)
        if abs(step) > 0.9 * limit and float(np.max(np.abs(r - step))) <= 1.1 * limit:
            return True
    return False


def _gap_candidates(gate: OutlierGate, t: NDArray[np.float64], g: NDArray[np.float64], keep: NDArray[np.bool_]) -> bool:
    """Whether :meth:`ScreenState._gap` could find a step anywhere in ``(t, g)``.

    Its significance test on every ``2 GAP_HALF`` consecutive accepted samples, whatever their
    spacing, without the test of three in a row, with a 10 % margin on its limits: False means
    it finds none.
    """
    m = 2 * GAP_HALF
    n = t.size
    if n < m:
        return False
    windows = np.lib.stride_tricks.sliding_window_view(g, m)  # window i: samples i … i + m − 1
    gap = windows @ GAP_KERNEL
    bad = np.convolve((~keep).astype(float), np.ones(m), mode="valid") > 0
    least = 0.9 * STEP_SIGNIFICANCE * GAP_STD * gate.floor / math.sqrt(6.0)
    starts = np.flatnonzero((np.abs(gap) > least) & ~bad)
    if not starts.size:
        return False
    d = np.full(n, np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        d[2:] = np.abs(g[2:] - (g[1:-1] + (g[1:-1] - g[:-2]) * ((t[2:] - t[1:-1]) / (t[1:-1] - t[:-2]))))
    r = windows[starts] @ GAP_RESIDUAL.T
    rss = np.einsum("ij,ij->i", r, r)
    for i, rss_i in zip(starts.tolist(), rss.tolist()):
        k = i + m - 1
        sigma = scale(d[max(2, k - gate.window + 1) : k + 1], gate.floor) / math.sqrt(6.0)
        if (
            rss_i <= 1.1 * LINE_FIT * sigma * sigma * GAP_DOF
            and abs(gap[i]) > 0.9 * STEP_SIGNIFICANCE * GAP_STD * sigma
        ):
            return True
    return False
