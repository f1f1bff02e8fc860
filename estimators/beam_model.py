"""What a model-aware estimator knows of the rig: the beam's own mass and the gauge channel's lag.

The beam with mass
------------------
On a beam of mass ``Mb`` (uniform) carrying a tip payload ``M``, the strain gauge at the base
reads (first assumed mode, :mod:`flexarm_env.beam`; ``θ = θm − Γ/c`` the tip estimate of eq. 4)::

    Γ = (M + α Mb) l² θ'' + (1/3 − α) Mb l² θm'' + (M + Mb/2) g l cos θ + ν θ'

- gravity loads the gauge as the tip mass ``m = M + Mb/2`` (the beam's weight acts at its middle):
  this is ``info["payload"]``, the quantity every estimator is scored against;
- the first mode sees ``M + α Mb``, with ``α = 3/λ⁴ − M/Mb`` from the clamped tip-mass frequency
  equation ``1 + cos λ cosh λ + (M/Mb) λ (cos λ sinh λ − sin λ cosh λ) = 0``
  (:func:`first_mode_alpha`: 0.243 without a payload, 33/140 = 0.236 for a heavy one): in
  terms of ``θ`` the oscillation of the first mode is ``Γ = −c (θ − θm)`` with ``ω² = c / ((M + α Mb) l²)``;
- a rigid rotation (``θ = θm``) moves the beam's whole inertia ``(M + Mb/3) l²``; the term in
  ``θm''`` gives the difference ``(1/3 − α) Mb``.

Written with the static mass ``m``, the one unknown mass, this is eq. (5) plus two known terms::

    Γ + kθ θ'' − km θm'' = m (l² θ'' + g l cos θ) + ν θ',   kθ = (1/2 − α) Mb l²,  km = (1/3 − α) Mb l²

(:class:`BeamTerms`). With ``Mb = 0`` both vanish and it is the paper's eq. (5) exactly.

The gauge channel
-----------------
The rig's gauge reads through a first-order low-pass and a delay behind the encoder
(:class:`flexarm_env.params.SensorParams` ``torque_bandwidth``, ``torque_delay``). Both are linear,
so passing the encoder's ``θm`` through the same filter and delay (:class:`ChannelAlignment`, the
discretization of :class:`flexarm_env.sensors.TorqueChannel`) puts the two channels on one time base
again; the equation above holds between the aligned signals up to the filter's effect on
``cos θ``, which is second order in the motion within the filter's time constant (0.8 ms).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy.optimize import brentq

from flexarm_env.params import LinkParams, SensorParams
from flexarm_env.sensors import channel_filter

#: ``α`` of a payload much heavier than the beam: the static tip-load shape's Rayleigh quotient.
HEAVY_ALPHA = 33.0 / 140.0
#: ``λ1`` of the clamped-free beam without a payload (``1 + cos λ cosh λ = 0``).
_LAMBDA_FREE = 1.8751040687119611


def frequency_equation(lam: float, mass_ratio: float) -> float:
    """``1 + cos λ cosh λ + μ λ (cos λ sinh λ − sin λ cosh λ)`` of the clamped beam with tip mass ratio ``μ = M/Mb``."""
    return (
        1.0
        + math.cos(lam) * math.cosh(lam)
        + mass_ratio * lam * (math.cos(lam) * math.sinh(lam) - math.sin(lam) * math.cosh(lam))
    )


def first_mode_alpha(tip_mass: float, beam_mass: float) -> float:
    """``α`` of the first mode's mass ``M + α Mb`` (dimensionless), from the frequency equation.

    Parameters
    ----------
    tip_mass : float
        Physical tip payload ``M`` (kg), >= 0.
    beam_mass : float
        Beam mass ``Mb`` (kg), > 0.

    Returns
    -------
    float
        ``3/λ1⁴ − M/Mb``, ``λ1`` the first root of :func:`frequency_equation`: 0.2427 for ``M = 0``,
        falling to :data:`HEAVY_ALPHA` (33/140) as ``M/Mb → ∞``.

    Raises
    ------
    ValueError
        For a negative or non-finite ``tip_mass`` or a ``beam_mass`` that is not > 0.
    """
    m, mb = float(tip_mass), float(beam_mass)
    if not (math.isfinite(m) and m >= 0.0):
        raise ValueError(f"tip_mass must be finite and >= 0, got {tip_mass!r}")
    if not (math.isfinite(mb) and mb > 0.0):
        raise ValueError(f"beam_mass must be finite and > 0, got {beam_mass!r}")
    mu = m / mb
    if mu > 1e6:  # λ⁴ → 3/(μ + 33/140): the root is too small for the equation's cancellation
        return HEAVY_ALPHA
    if mu == 0.0:
        return 3.0 / _LAMBDA_FREE**4 - mu
    # λ1 lies below the free beam's root, where the equation is negative for μ > 0, and above
    # 0.9 (3/(μ + 1/4))^(1/4) (its small-λ expansion 2 − (1/6 + 2μ/3) λ⁴ is still positive there)
    low = 0.9 * (3.0 / (mu + 0.25)) ** 0.25
    lam = brentq(frequency_equation, min(low, 0.9 * _LAMBDA_FREE), _LAMBDA_FREE, args=(mu,), xtol=1e-15)
    return 3.0 / lam**4 - mu


@dataclass(frozen=True)
class BeamTerms:
    """The two known terms of the beam with mass, ``kθ θ'' − km θm''`` (module doc).

    Attributes
    ----------
    beam_mass : float
        ``Mb`` (kg).
    length : float
        ``l`` (m).
    alpha : float
        ``α`` of the first mode (dimensionless).
    """

    beam_mass: float
    length: float
    alpha: float

    @classmethod
    def of(cls, link: LinkParams, payload: float) -> BeamTerms:
        """The terms of ``link`` at the static payload ``m = M + Mb/2`` (kg), ``α`` from the frequency equation.

        ``payload`` at or below ``Mb/2`` (no tip mass) takes ``M = 0``.
        """
        mb = link.beam_mass
        if mb == 0.0:
            return cls(0.0, link.length, 0.0)
        return cls(mb, link.length, first_mode_alpha(max(float(payload) - 0.5 * mb, 0.0), mb))

    @property
    def k_theta(self) -> float:
        """``kθ = (1/2 − α) Mb l²`` (kg·m²): static minus dynamic mass on the tip estimate's acceleration."""
        return (0.5 - self.alpha) * self.beam_mass * self.length**2

    @property
    def k_motor(self) -> float:
        """``km = (1/3 − α) Mb l²`` (kg·m²): the rigid beam's inertia beyond the first mode's."""
        return (1.0 / 3.0 - self.alpha) * self.beam_mass * self.length**2


class ChannelAlignment:
    """The encoder's ``θm`` through the gauge's low-pass and delay (:class:`flexarm_env.sensors.TorqueChannel`'s).

    ``y ← y + a (θm − y)``, ``a = 1 − exp(−2π fc dt)``, then ``y(t − τ)`` interpolated linearly between
    samples; one call of :meth:`update` per sensor sample of period ``dt``. The filter starts at the
    first sample's value (the arm at rest). With an infinite bandwidth and no delay it is the identity.

    Parameters
    ----------
    sensors : SensorParams
        ``dt`` (s), ``torque_bandwidth`` (Hz) and ``torque_delay`` (s).
    """

    def __init__(self, sensors: SensorParams) -> None:
        if not isinstance(sensors, SensorParams):
            raise ValueError(f"sensors must be a SensorParams, got {sensors!r}")
        self.a, self.lag, self.frac = channel_filter(sensors)
        self.identity = self.a == 1.0 and self.lag == 0 and self.frac == 0.0
        self.restart()

    def restart(self) -> None:
        """Forget the history (the next sample starts the filter)."""
        self.y = math.nan
        self.history: list[float] = []

    def update(self, theta_m: float) -> float:
        """The aligned angle (rad) of this sample's ``theta_m`` (rad)."""
        if self.identity:
            return theta_m
        self.y = theta_m if self.y != self.y else self.y + self.a * (theta_m - self.y)
        history = self.history
        history.append(self.y)
        if len(history) > self.lag + 2:
            del history[0]
        n = len(history)
        now = history[max(n - 1 - self.lag, 0)]
        if not self.frac:
            return now
        before = history[max(n - 2 - self.lag, 0)]
        return (1.0 - self.frac) * now + self.frac * before
