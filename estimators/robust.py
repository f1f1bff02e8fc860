"""Robust inputs: the strain gauge's full scale and a median-absolute-deviation gate on its samples.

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
prediction and pass.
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
    """

    threshold: float = 8.0
    window: int = 63
    floor: float = 0.05

    def __post_init__(self) -> None:
        if not (math.isfinite(self.threshold) and self.threshold > 0):
            raise ValueError(f"OutlierGate.threshold must be finite and > 0, got {self.threshold!r}")
        if isinstance(self.window, bool) or int(self.window) != self.window or self.window < 3 or self.window % 2 == 0:
            raise ValueError(f"OutlierGate.window must be an odd whole number >= 3, got {self.window!r}")
        if not (math.isfinite(self.floor) and self.floor > 0):
            raise ValueError(f"OutlierGate.floor must be finite and > 0 N·m, got {self.floor!r}")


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
            if d > limit:  # only then is the median needed: the scale is never below the floor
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
