"""The strain gauge's white-noise level, estimated from the data: ``σ̂²`` from second differences.

Over the accepted samples ``Γ_j`` since the estimator started (kept across resets: it is the
sensor's), with ``d_j = (Γ_j − Γ_{j−1}) − (Γ_{j−1} − Γ_{j−2})``::

    σ̂² = Σ d_j² / (6 (n − 2)),   E[d_j²] = 6 σ² + (h² Γ'')²

The signal term is about 1 mN·m at 1 kHz on exp2, far below the default noise (25 mN·m). Tare
bias is not white and not seen by ``σ̂``.
"""

from __future__ import annotations

import math
from collections import deque


class TorqueNoise:
    """Running second-difference estimate of the strain-gauge noise variance (N·m²)."""

    __slots__ = ("n", "t_first", "g_1", "g_2", "d2")

    def __init__(self) -> None:
        self.n = 0  # accepted samples so far
        self.t_first = math.nan  # time of the first (s)
        self.g_1 = self.g_2 = math.nan  # the last two torques (N·m)
        self.d2 = 0.0  # Σ d_j²

    def update(self, t: float, torque: float) -> None:
        """Add one accepted sample at time ``t`` (s)."""
        n = self.n
        if n >= 2:
            d = (torque - self.g_1) - (self.g_1 - self.g_2)
            self.d2 = self.d2 + d * d
        elif n == 0:
            self.t_first = t
        self.g_2, self.g_1 = self.g_1, torque
        self.n = n + 1

    @property
    def variance(self) -> float:
        """``σ̂²`` (N·m²), 0 before three samples."""
        n = self.n
        return self.d2 / (6.0 * (n - 2)) if n >= 3 else 0.0


class EncoderSpan:
    """How many samples the encoder's quantization error spans, from how fast it counts.

    With ``s̄`` the mean ``|Δθm|`` over the last ``window`` sample intervals (rad per sample), the
    quantization error of an encoder moving ``s̄`` per sample is a sawtooth of period ``res / s̄``
    samples, correlated over about ``κ res / s̄`` (``κ`` = ``correlation``). As white noise of the
    same long-run variance its variance counts the samples it spans::

        span = clip(2 κ res / s̄, 1, max_span)

    1 while the encoder moves a count or more per sample, up to ``max_span`` while it creeps or
    toggles between two counts (the motor held while the beam swings) or rests.
    """

    __slots__ = ("resolution", "correlation", "max_span", "window", "steps", "theta_prev")

    def __init__(self, resolution: float, correlation: float, max_span: float, window: int = 20) -> None:
        self.resolution = resolution
        self.correlation = correlation
        self.max_span = max_span
        self.window = window  # sample intervals averaged over
        self.steps: deque[float] = deque(maxlen=window)  # the last |Δθm| (rad)
        self.theta_prev = math.nan

    def update(self, theta_m: float) -> float:
        """Add one accepted sample's encoder reading (rad); return the span of its error (>= 1)."""
        if self.theta_prev == self.theta_prev:  # not NaN: a previous sample exists
            self.steps.append(abs(theta_m - self.theta_prev))
        self.theta_prev = theta_m
        moved = sum(self.steps)
        if not moved > 0.0:
            return self.max_span
        return min(max(2.0 * self.correlation * self.resolution * len(self.steps) / moved, 1.0), self.max_span)
