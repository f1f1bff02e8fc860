"""The Cramér–Rao lower bound on the payload's standard error along a recording.

>>> from flexarm_env import presets, record                               # doctest: +SKIP
>>> rec = record("exp3", payload="m2", preset="paper", noise=False)        # doctest: +SKIP
>>> std = mass_std_bound(rec, presets.get("paper"))                        # doctest: +SKIP
>>> time_to_relative(rec.t, std, rec.payload)                              # doctest: +SKIP

Measurement model
-----------------
The gauge's reading at sample ``k`` is eq. (5) plus the channel's errors::

    Γ_k = m φ_k + ν ψ_k + b + r_k + e_k,   e_k ~ N(0, σ²) white,   b ~ N(0, σb²)
    φ = H[l² θ'' + g l cos θ],   ψ = H[θ']

- ``θ`` (rad) is the true tip angle (``Recording.theta_t``), differentiated by central differences
  (:func:`tip_derivatives`): the bound is a property of the motion, so the noise-free signals
  are used, and the motion is taken as known (the bound is conditional on it).
- ``m`` (kg) is the static payload ``M + Mb/2`` (``info["payload"]``). Given the beam's motion,
  the tip mass loads the gauge as ``M (l² θ'' + g l cos θ)`` (to first order in the deflection)
  whatever the beam's own mass does, so ``φ`` is its regressor on every tier; the beam's own terms
  ``−kθ θ'' + km θm''`` (:mod:`estimators.beam_model`) do not depend on ``m`` given the motion:
  they are in the known ``r_k``, which drops out of the information.
- ``ν`` (N·m·s/rad), the beam damping, is a nuisance parameter with no prior.
- ``b`` (N·m) is the tare bias, drawn once per episode from ``N(0, σb²)`` with
  ``σb = SensorParams.torque_bias_std``: the tier's noise model, so the bound uses it as a prior.
  ``bias_std=math.inf`` (:func:`bound_from_motion`) frees it (no prior), ``0`` makes it known.
- ``σ = SensorParams.torque_noise_std`` (N·m) is the white noise, added after the channel's
  amplifier and delay, as :class:`flexarm_env.sensors.TorqueChannel` adds it.
- ``H`` is that amplifier's first-order low-pass and delay, deterministic and linear with unit DC
  gain: it is applied to the regressors exactly as the channel applies it to the torque
  (:class:`estimators.beam_model.ChannelAlignment`, the channel's discretization); on the paper
  tier it is the identity. ``H[1] = 1``: the bias passes unchanged.

Fisher information
------------------
The model is linear and Gaussian in ``p = (m, ν, b)`` with regressor ``x_k = (φ_k, ψ_k, 1)``. Over
the samples ``t0 <= t_k <= t``::

    F(t) = Σ x_k x_kᵀ / σ² + diag(0, 0, 1/σb²)

(the prior term is the bias's information; by Woodbury, eliminating ``b`` from ``F`` is the same as
treating ``b + e`` as noise of covariance ``σ² I + σb² 11ᵀ``, so this is the exact CRLB of the
linear-Gaussian model for ``(m, ν)``, and least squares with the prior as a pseudo-observation
attains it). The bound is::

    std(m̂) >= sqrt([F⁻¹]_mm) = 1 / sqrt(J),   J = F_mm − F_mn F_nn⁺ F_nm   (kg)

with ``n = (ν, b)`` the nuisances: ``J`` (1/kg²) is the information on ``m`` left once they are
profiled out, ``σ⁻²`` times the squared residual of ``φ`` regressed on ``ψ`` and ``1``. It is
computed from cumulative sums of the products, so every sample's bound costs O(1). Where
``J <= 1e-9 F_mm`` (``φ`` lies in the nuisances' span to rounding) ``m`` is not identifiable and
the bound is ``inf``. ``F`` only grows with ``t``, so the bound never increases.

Results at rest (``ψ = 0``, ``φ = g l cos θ`` constant, ``n`` samples):

- ``ν`` is not identifiable, and does not need to be: its column is zero, so it takes nothing
  from ``m``'s information;
- ``std(m̂) >= sqrt(σ²/n + σb²) / (g l |cos θ|)``: one sample gives ``σ/(g l)`` horizontal with a
  known bias, but however long the rest, never below ``σb/(g l |cos θ|)``;
- with a free bias a constant ``φ`` is indistinguishable from ``b``: the bound is ``inf`` at one
  pose, and two poses of ``n1`` and ``n2`` samples give
  ``σ² (1/n1 + 1/n2) / (g l)² / (cos θ1 − cos θ2)²``;
- at 90° (``cos θ = 0``, exp1's start) nothing identifies ``m``: ``inf`` until the arm moves.

What it leaves out, and why it is still a lower bound
-----------------------------------------------------
- **Drift, mains pickup and bias jumps** (the rig and hard tiers' channel) are additive errors
  independent of ``e`` and of ``m``. An estimator that were told their realization could subtract
  them and face the model above; one that is not told can do no better. Formally, for an estimator
  unbiased on average over them, its bias given the realization has zero mean gradient, and by
  Jensen's inequality on the biased Cramér–Rao bound its mean squared error is at least
  ``[F⁻¹]_mm``. So the bound stays a valid lower bound with them left out; it is only tight where
  they are small against the white noise (rig: drift 1.3 mN·m/√s, mains 0.05 N·m, against
  σ = 0.33 N·m per sample).
- **Quantization, saturation, dropouts and stuck readings** (the hard tier's faults) make the
  reading a function of the reading above and of a fault process independent of ``m``: by the
  data-processing inequality they cannot add information.
- **The channel's bandwidth and delay** are in the model (``H`` above), not left out.
- **The motion is given.** The bound is the information that the gauge gives about ``m`` through
  eq. (5) when the tip angle is known exactly. The equation-error estimators (the algebraic one,
  RLS) use exactly this information, with a tip angle ``θm − Γ/c`` that carries the gauge's noise
  besides. An estimator that also uses how the motion itself depends on ``m`` (the vibration's
  frequency ``sqrt(c/(m l²))``, read as a phase that accumulates, as a state-space filter can) is
  not bound by it: this is the CRLB of eq. (5), not of the whole plant.
- The payload is taken constant over ``[t0, t]``: start ``t0`` at the last change.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimators.beam_model import ChannelAlignment
from flexarm_env.config import EnvConfig
from flexarm_env.params import LinkParams, SensorParams


class Recording(Protocol):
    """What the bound reads of a :class:`flexarm_env.recording.Recording` (the estimators do not import that module).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample times (s).
    theta_t : ndarray, shape (n,)
        True tip angle (rad).
    """

    @property
    def t(self) -> np.ndarray: ...

    @property
    def theta_t(self) -> np.ndarray: ...


FloatArray = NDArray[np.float64]

#: ``J / F_mm`` at or below which ``m`` is taken as not identifiable (the bound is ``inf``).
IDENTIFIABLE_RTOL = 1e-9


def _times(t: ArrayLike, name: str = "t") -> FloatArray:
    """``t`` as a 1-D float array of finite, strictly increasing times (s), or ValueError."""
    times = np.asarray(t, dtype=np.float64)
    if times.ndim != 1 or times.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D array of times (s), got shape {times.shape}")
    bad = np.flatnonzero(~np.isfinite(times))
    if bad.size:
        raise ValueError(f"{name} must be finite: {name}[{bad[0]}] = {times[bad[0]]!r}")
    steps = np.flatnonzero(np.diff(times) <= 0)
    if steps.size:
        k = int(steps[0])
        raise ValueError(
            f"{name} must increase strictly: {name}[{k}] = {times[k]!r}, {name}[{k + 1}] = {times[k + 1]!r}"
        )
    return times


def _samples(values: ArrayLike, n: int, name: str) -> FloatArray:
    """``values`` as a finite 1-D float array of ``n`` samples, or ValueError naming the bad one."""
    x = np.asarray(values, dtype=np.float64)
    if x.shape != (n,):
        raise ValueError(f"{name} must have the shape of t, ({n},), got {x.shape}")
    bad = np.flatnonzero(~np.isfinite(x))
    if bad.size:
        raise ValueError(f"{name} must be finite: {name}[{bad[0]}] = {x[bad[0]]!r}")
    return x


def _start(t0: float) -> float:
    if isinstance(t0, bool) or not isinstance(t0, (int, float, np.floating, np.integer)) or not math.isfinite(t0):
        raise ValueError(f"t0 must be a finite time (s), got {t0!r}")
    return float(t0)


def tip_derivatives(t: ArrayLike, theta: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``θ'`` (rad/s) and ``θ''`` (rad/s²) of a sampled angle, by central differences.

    Second order on a uniform grid (three-point formulas on any strictly increasing ``t``);
    the end samples take their neighbour's second derivative and a one-sided first difference.
    The differences are taken of ``θ − θ[0]``, so that samples at rest give exactly 0: a rate
    left at rounding level (1e-15 rad/s) would make the damping ``ν`` identifiable in name and
    take a sample's information on ``m`` with it.

    Parameters
    ----------
    t : array_like, shape (n,)
        Strictly increasing sample times (s), ``n >= 3``.
    theta : array_like, shape (n,)
        Angle (rad), finite.

    Returns
    -------
    rate, acceleration : ndarray, shape (n,)
    """
    times = _times(t)
    if times.size < 3:
        raise ValueError(f"differentiating needs at least 3 samples, got {times.size}")
    x = _samples(theta, times.size, "theta")
    x = x - x[0]  # so that a sample at rest differentiates to exactly 0, not to rounding
    rate = np.gradient(x, times, edge_order=2)
    h = np.diff(times)
    slope = np.diff(x) / h
    acc = np.empty_like(x)
    acc[1:-1] = 2.0 * np.diff(slope) / (h[1:] + h[:-1])
    acc[0], acc[-1] = acc[1], acc[-2]
    return rate, acc


def regressors(
    t: ArrayLike, theta: ArrayLike, link: LinkParams, sensors: SensorParams
) -> tuple[FloatArray, FloatArray]:
    """The regressors of ``m`` and ``ν`` in the gauge's reading: ``φ`` (m²/s² = N·m/kg) and ``ψ`` (rad/s).

    ``φ = H[l² θ'' + g l cos θ]`` and ``ψ = H[θ']`` of the module doc, ``H`` the gauge channel's
    low-pass and delay of ``sensors`` (:class:`estimators.beam_model.ChannelAlignment`).

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times (s).
    theta : array_like, shape (n,)
        True tip angle (rad).
    link : LinkParams
        ``length`` (m) and ``gravity`` (m/s²).
    sensors : SensorParams
        ``dt``, ``torque_bandwidth`` and ``torque_delay`` of the channel.

    Returns
    -------
    phi, psi : ndarray, shape (n,)
    """
    if not isinstance(link, LinkParams):
        raise ValueError(f"link must be a LinkParams, got {link!r}")
    if not isinstance(sensors, SensorParams):
        raise ValueError(f"sensors must be a SensorParams, got {sensors!r}")
    rate, acc = tip_derivatives(t, theta)
    x = np.asarray(theta, dtype=np.float64)
    length = link.length
    phi = length * length * acc + link.gravity * length * np.cos(x)
    channel = ChannelAlignment(sensors)
    if channel.identity:
        return phi, rate
    out = []
    for signal in (phi, rate):
        channel.restart()
        out.append(np.array([channel.update(float(v)) for v in signal]))
    return out[0], out[1]


def bound_from_regressors(
    t: ArrayLike,
    phi: ArrayLike,
    psi: ArrayLike,
    *,
    noise_std: float,
    bias_std: float,
    t0: float = 0.0,
) -> FloatArray:
    """Cramér–Rao bound (kg) on ``std(m̂)`` of ``Γ = m φ + ν ψ + b + e``, per sample, from the samples in ``[t0, t]``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Strictly increasing sample times (s).
    phi : array_like, shape (n,)
        Regressor of ``m`` (N·m/kg).
    psi : array_like, shape (n,)
        Regressor of ``ν`` (rad/s).
    noise_std : float
        ``σ`` of the white noise ``e`` (N·m), > 0.
    bias_std : float
        Prior standard deviation ``σb`` of the bias ``b`` (N·m): ``0`` for a known bias, ``math.inf``
        for a free one (no prior).
    t0 : float
        Start of the samples used (s).

    Returns
    -------
    ndarray, shape (n,)
        ``sqrt([F⁻¹]_mm)`` (kg); ``inf`` before ``t0`` and where ``m`` is not identifiable.

    Raises
    ------
    ValueError
        Naming a bad ``noise_std``, ``bias_std`` or ``t0``, a shape that differs from ``t``'s, or a
        non-finite sample.
    """
    times = _times(t)
    n = times.size
    f = _samples(phi, n, "phi")
    g = _samples(psi, n, "psi")
    if not (isinstance(noise_std, (int, float)) and math.isfinite(noise_std) and noise_std > 0):
        raise ValueError(f"noise_std must be a finite σ > 0 (N·m), got {noise_std!r}")
    if not (isinstance(bias_std, (int, float)) and not math.isnan(bias_std) and bias_std >= 0):
        raise ValueError(f"bias_std must be >= 0 (N·m; inf for a free bias), got {bias_std!r}")
    start = _start(t0)
    used = times >= start - 1e-9 * float(np.median(np.diff(times))) if n > 1 else times >= start
    w = used.astype(np.float64)
    f, g = f * w, g * w
    # Cumulative information in units of σ⁻² (F σ²): every sample's sums at once.
    s_ff, s_fg, s_gg = np.cumsum(f * f), np.cumsum(f * g), np.cumsum(g * g)
    if bias_std == 0.0:  # known bias: no column to eliminate
        a_ff, a_fg, a_gg = s_ff, s_fg, s_gg
    else:
        s_f, s_g, s_1 = np.cumsum(f), np.cumsum(g), np.cumsum(w)
        prior = 0.0 if math.isinf(bias_std) else (noise_std / bias_std) ** 2
        f_bb = s_1 + prior
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(f_bb > 0, 1.0 / f_bb, 0.0)  # the pseudo-inverse of the bias block
        a_ff, a_fg, a_gg = s_ff - s_f * s_f * inv, s_fg - s_f * s_g * inv, s_gg - s_g * s_g * inv
    # Then ν: where its column carries no information to rounding, there is nothing to eliminate.
    has_nu = a_gg > 1e-12 * s_gg
    with np.errstate(divide="ignore", invalid="ignore"):
        info = a_ff - np.where(has_nu, a_fg * a_fg / np.where(has_nu, a_gg, 1.0), 0.0)
        identified = used & (info > IDENTIFIABLE_RTOL * s_ff)
        out = np.where(identified, noise_std / np.sqrt(np.where(identified, info, 1.0)), np.inf)
    return np.asarray(out, dtype=np.float64)


def bound_from_motion(
    t: ArrayLike,
    theta: ArrayLike,
    *,
    link: LinkParams,
    sensors: SensorParams,
    t0: float = 0.0,
    bias_std: float | None = None,
) -> FloatArray:
    """Cramér–Rao bound (kg) on the payload's standard error along a tip motion, per sample.

    Parameters
    ----------
    t : array_like, shape (n,)
        Strictly increasing sample times (s).
    theta : array_like, shape (n,)
        True tip angle (rad).
    link : LinkParams
        ``length`` (m) and ``gravity`` (m/s²).
    sensors : SensorParams
        The gauge channel: ``torque_noise_std`` (σ, N·m, > 0), ``torque_bias_std`` (the bias prior,
        N·m), ``torque_bandwidth`` (Hz) and ``torque_delay`` (s).
    t0 : float
        Start of the samples used (s).
    bias_std : float, optional
        The bias prior (N·m) instead of ``sensors.torque_bias_std``: ``math.inf`` frees the bias,
        ``0`` makes it known.

    Returns
    -------
    ndarray, shape (n,)
        The bound (kg) from the samples in ``[t0, t]``; ``inf`` where ``m`` is not yet identifiable.
    """
    phi, psi = regressors(t, theta, link, sensors)
    return bound_from_regressors(
        t,
        phi,
        psi,
        noise_std=sensors.torque_noise_std,
        bias_std=sensors.torque_bias_std if bias_std is None else bias_std,
        t0=t0,
    )


def mass_std_bound(rec: Recording, config: EnvConfig, *, t0: float = 0.0) -> NDArray[np.float64]:
    """Cramér–Rao lower bound (kg) on the standard error of the payload m, per sample of rec,
    from the samples in [t0, t] (inf where m is not yet identifiable).

    The tier's noise model (``config.sensors``: white noise, the tare bias as a prior, the channel's
    bandwidth and delay) and the recording's true tip motion (``rec.theta_t``); the module doc
    gives the model and what it leaves out.

    Parameters
    ----------
    rec : flexarm_env.recording.Recording
        The recording (its ``t`` and ``theta_t`` are used).
    config : EnvConfig
        The tier, e.g. ``presets.get("rig")``: ``link`` and ``sensors``.
    t0 : float
        Start of the samples used (s), e.g. the last payload change.

    Returns
    -------
    ndarray, shape (n,)
        The bound (kg), ``inf`` before ``t0`` and while ``m`` is not identifiable.

    Raises
    ------
    ValueError
        For a bad ``t0``, a ``config`` without white gauge noise, mismatched lengths or non-finite samples.
    """
    if not (hasattr(rec, "t") and hasattr(rec, "theta_t")):
        raise ValueError(f"rec must be a Recording (with t and theta_t), got {type(rec).__name__}")
    if not isinstance(config, EnvConfig):
        raise ValueError(f"config must be an EnvConfig, got {type(config).__name__}")
    return bound_from_motion(rec.t, rec.theta_t, link=config.link, sensors=config.sensors, t0=t0)


def time_to_relative(t: ArrayLike, std: ArrayLike, mass: ArrayLike, rel: float = 0.02, t0: float = 0.0) -> float:
    """First time (s, measured from t0) from which std/mass <= rel holds to the end; inf if never.

    Samples before ``t0`` are ignored. A NaN ``std`` or ``mass`` (no estimate yet) does not hold, nor
    does an ``inf`` ``std``; to time an estimator to *valid*, pass ``inf`` where it is not valid.

    Parameters
    ----------
    t : array_like, shape (n,)
        Strictly increasing, finite sample times (s).
    std : array_like, shape (n,)
        Standard errors (kg).
    mass : float or array_like, shape (n,)
        The mass (kg) it is relative to: the true payload, or the estimate.
    rel : float
        The relative threshold, in (0, 1).
    t0 : float
        Start (s).

    Returns
    -------
    float
        ``t_k − t0`` of the first sample ``k`` at or after ``t0`` from which every sample holds;
        ``inf`` if the last one does not.

    Raises
    ------
    ValueError
        For ``rel`` outside (0, 1), a non-finite ``t0`` or ``t``, or shapes that differ from ``t``'s.
    """
    times = _times(t)
    n = times.size
    s = np.asarray(std, dtype=np.float64)
    if s.shape != (n,):
        raise ValueError(f"std must have the shape of t, ({n},), got {s.shape}")
    m = np.asarray(mass, dtype=np.float64)
    if m.ndim == 0:
        m = np.full(n, float(m))
    if m.shape != (n,):
        raise ValueError(f"mass must be a scalar or have the shape of t, ({n},), got {m.shape}")
    if isinstance(rel, bool) or not isinstance(rel, (int, float)) or not (0.0 < rel < 1.0):
        raise ValueError(f"rel must be in (0, 1), got {rel!r}")
    start = _start(t0)
    with np.errstate(invalid="ignore"):
        holds = (s <= rel * m) & (m > 0)
    first = int(np.searchsorted(times, start, side="left"))
    if first >= n or not holds[-1]:
        return math.inf
    failing = np.flatnonzero(~holds[first:])
    k = first if failing.size == 0 else first + int(failing[-1]) + 1
    return float(times[k] - start)
