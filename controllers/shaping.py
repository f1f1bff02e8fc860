"""Input shaping of the reference: the zero-vibration-and-derivative (ZVD) shaper.

A shaper convolves the reference with impulses ``A_i`` at times ``t_i``. The ZVD shaper of a mode
of natural frequency ``ω`` (rad/s) and damping ratio ``ζ`` has three (Singer and Seering, 1990):

    K = exp(−ζ π / sqrt(1 − ζ²)),   T_d = 2π / (ω sqrt(1 − ζ²)),
    A = [1, 2K, K²] / (1 + K)²,     t = [0, T_d/2, T_d],

so a reference shaped by it leaves no residual vibration of that mode, and none to first order in
an error of ``ω`` (the derivative of the residual with respect to ``ω`` is zero too). It delays the
reference by ``T_d``. :class:`ReferenceShaper` applies it online to the observed ``θref`` and
``θref'``, with the history before the episode's start held at the first value.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def zvd(omega: float, zeta: float = 0.0) -> tuple[Array, Array]:
    """ZVD impulses of a mode at ``omega`` (rad/s, > 0) with damping ratio ``zeta`` (in [0, 1)).

    Returns
    -------
    amplitudes : ndarray, shape (3,)
        Summing to 1.
    times : ndarray, shape (3,)
        Delays (s), the first 0.
    """
    if isinstance(omega, bool) or not (isinstance(omega, (int, float)) and math.isfinite(omega) and omega > 0):
        raise ValueError(f"omega must be a finite frequency > 0 rad/s, got {omega!r}")
    if isinstance(zeta, bool) or not (isinstance(zeta, (int, float)) and 0 <= zeta < 1):
        raise ValueError(f"zeta must be a damping ratio in [0, 1), got {zeta!r}")
    root = math.sqrt(1.0 - zeta * zeta)
    k = math.exp(-zeta * math.pi / root)
    period = 2.0 * math.pi / (omega * root)
    amplitudes = np.array([1.0, 2.0 * k, k * k]) / (1.0 + k) ** 2
    return amplitudes, np.array([0.0, 0.5 * period, period])


class ReferenceShaper:
    """The observed reference and its rate, shaped online: ``Σ A_i r(t − t_i)``.

    Parameters
    ----------
    dt : float
        Control period (s); the history is sampled at it and delays between samples interpolated
        linearly.
    max_delay : float
        Longest delay (s) a shaper may ask for.
    """

    def __init__(self, dt: float, max_delay: float) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite period > 0 s, got {dt!r}")
        if not (math.isfinite(max_delay) and max_delay >= 0):
            raise ValueError(f"max_delay must be finite and >= 0 s, got {max_delay!r}")
        self.dt = float(dt)
        self.size = int(math.ceil(max_delay / dt)) + 2
        self._history = np.zeros((self.size, 2))
        self._count = 0

    def reset(self) -> None:
        """Forget the history: the next sample starts an episode."""
        self._count = 0

    def __call__(self, ref: float, ref_rate: float, amplitudes: Array, times: Array) -> tuple[float, float]:
        """Push this period's ``(ref, ref_rate)`` and return the shaped pair (rad, rad/s)."""
        if self._count == 0:
            self._history[:] = (ref, ref_rate)  # at rest before the start
        else:
            self._history = np.roll(self._history, 1, axis=0)
            self._history[0] = (ref, ref_rate)
        self._count += 1
        out = np.zeros(2)
        for a, t in zip(amplitudes, times):
            lag = t / self.dt
            j = int(math.floor(lag))
            if j + 1 >= self.size:
                raise ValueError(f"delay {t!r} s exceeds the shaper's max_delay ({(self.size - 2) * self.dt!r} s)")
            f = lag - j
            out += a * ((1.0 - f) * self._history[j] + f * self._history[j + 1])
        return float(out[0]), float(out[1])


__all__ = ["ReferenceShaper", "zvd"]
