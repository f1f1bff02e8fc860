"""The estimator interface: :class:`Estimate`, :class:`EstimateSeries`, :class:`Estimator`.

Every estimator consumes what the rig measures, one sample at a time: the time ``t`` (s), the
outer encoder's motor angle ``θm`` (rad) and the strain-gauge torque ``Γ`` (N·m). It returns an
:class:`Estimate` of the tip payload ``m`` (kg) and the beam damping ``ν`` (N·m·s/rad).

Conventions shared by every estimator
-------------------------------------
- ``valid`` is False until the data identify the payload, and again after every reset until the
  new window identifies it. While ``valid`` is False, ``mass`` is the **last valid value** (the
  estimate a controller should keep using), or NaN before the first valid estimate; the same
  holds for ``damping``.
- A sample is **rejected** when ``t``, ``θm`` or ``Γ`` is not finite, when ``|Γ|`` is at or beyond
  the strain gauge's full scale (a saturated reading), or when the outlier gate finds ``Γ`` a
  single-sample outlier (:mod:`estimators.robust`). The estimator's state is not touched, and
  the returned estimate is the previous one with ``valid=False`` and ``rejected=True``.
- Time must increase strictly from one finite sample to the next; a sample at or before the
  previous time raises ValueError (a logging error, not noise) and changes nothing.
- The channel itself is screened (:class:`~estimators.robust.GaugeScreen`): a reading frozen for
  ``stuck_samples`` samples (a stuck or dead gauge) is rejected until it moves again, and the
  estimator starts over there (``reset``); a step of the gauge's offset (a bias jump, a burst) is
  taken out of every later reading.
- ``update(..., event=True)`` tells the estimator of a grasp or release (the gripper is known to
  the robot): it resets its window or covariance *before* using the sample.
- ``alarm`` marks a change found by the estimator's own detector, and only that; ``reset`` marks
  every restart (event, ``reset()``, the period of a window, a resumed gauge, an alarm). The
  alarms' times are :attr:`Estimator.alarm_times`.
- ``std`` is the standard error of ``mass``. A massless estimator (the paper's one-mass model)
  given a ``link`` whose beam has mass adds the error of its model in quadrature (the model-error
  term below); ``valid`` is decided on the fit's own standard error, before that term: it says
  that the data identify the fit, and ``std`` says how far the fit may be from the payload.

The model error of a massless estimator on a beam
--------------------------------------------------
On a beam of mass ``Mb`` gravity loads the gauge as the static mass ``m = M + Mb/2``
(``info["payload"]``), while the first mode's inertia is that of ``M + α Mb``
(:mod:`estimators.beam_model`). A one-mass fit of eq. (5) weighs the two by the share of gravity
and of acceleration in its data, so its mass lies between them: up to ``(1/2 − α) Mb`` below the
static mass (0.26 Mb). With ``std_model = (1/2 − α) Mb / 2`` (``α`` of the beam without payload,
the larger gap) two standard errors span that gap::

    std = sqrt(std_fit² + std_model²)

The estimator still does not know the gauge channel's lag or the higher modes: those errors are
not in the term (``NAME+model`` knows them).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimators.beam_model import ChannelAlignment, first_mode_alpha
from estimators.detectors import ChangeDetector
from estimators.lack_of_fit import FitCheck, FitState
from estimators.robust import GaugeScreen, OutlierGate, ScreenState
from flexarm_env.params import LinkParams, SensorParams, check_fields

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class Estimate:
    """One estimator output.

    Attributes
    ----------
    t : float
        Sample time (s).
    mass : float
        Tip payload ``m`` (kg); the last valid value while ``valid`` is False (NaN before the first).
    damping : float
        Beam viscous damping ``ν`` (N·m·s/rad); the prior or last valid value while not identified.
    valid : bool
        True when this sample's data identify the payload.
    rejected : bool
        True when the sample was rejected (non-finite input) and the state left untouched.
    reset : bool
        True when the estimator reset its window or covariance at this sample (event, period,
        change detector, a gauge that moves again after a frozen reading, or ``reset()``).
    std : float
        Standard error of ``mass`` (kg), the model-error term of a massless estimator on a beam
        included (module doc); held with ``mass`` while ``valid`` is False (NaN before the first
        valid estimate).
    alarm : bool
        True when the estimator's change detector found a change of the payload at this sample
        (it also resets there): a detected change, told apart from the scheduled resets.
    raw_mass : float
        The fit's payload at this sample (kg) before the validity rule: what ``mass`` would be if
        ``valid`` were True (NaN on a rejected sample or before the fit has one). A consumer may
        apply its own rule to it with ``raw_std`` (the paper's estimator has no ``valid``: Table 2
        times its raw output).
    raw_std : float
        The standard error of ``raw_mass`` (kg) that the estimator computes, the model-error term
        included (NaN where it has none).
    """

    t: float
    mass: float
    damping: float
    valid: bool
    rejected: bool = False
    reset: bool = False
    std: float = math.nan
    alarm: bool = False
    raw_mass: float = math.nan
    raw_std: float = math.nan


@dataclass(frozen=True)
class EstimateSeries:
    """Estimates over a whole recording, one row per input sample.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample times (s).
    mass : ndarray, shape (n,)
        Payload estimates (kg), same conventions as :class:`Estimate`.
    damping : ndarray, shape (n,)
        Damping estimates (N·m·s/rad).
    valid, rejected, reset : ndarray of bool, shape (n,)
        Flags of :class:`Estimate`.
    std : ndarray, shape (n,)
        Standard errors of ``mass`` (kg); all NaN when not given.
    alarm : ndarray of bool, shape (n,)
        :attr:`Estimate.alarm`; all False when not given.
    raw_mass, raw_std : ndarray, shape (n,)
        :attr:`Estimate.raw_mass` and :attr:`Estimate.raw_std` (kg); all NaN when not given.
    """

    t: FloatArray
    mass: FloatArray
    damping: FloatArray
    valid: BoolArray
    rejected: BoolArray
    reset: BoolArray
    # None means "not given": __post_init__ replaces it with NaNs of t's shape, so after construction the
    # field is always an array (a dataclass cannot default to an array: it is mutable).
    std: FloatArray = None  # type: ignore[assignment]
    alarm: BoolArray = None  # type: ignore[assignment]
    raw_mass: FloatArray = None  # type: ignore[assignment]
    raw_std: FloatArray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        for name in ("std", "raw_mass", "raw_std"):
            if getattr(self, name) is None:
                object.__setattr__(self, name, np.full(np.shape(self.t), np.nan))
        if self.alarm is None:
            object.__setattr__(self, "alarm", np.zeros(np.shape(self.t), dtype=bool))

    def __len__(self) -> int:
        return int(self.t.size)

    def __getitem__(self, k: int) -> Estimate:
        return Estimate(
            float(self.t[k]),
            float(self.mass[k]),
            float(self.damping[k]),
            bool(self.valid[k]),
            bool(self.rejected[k]),
            bool(self.reset[k]),
            float(self.std[k]),
            bool(self.alarm[k]),
            float(self.raw_mass[k]),
            float(self.raw_std[k]),
        )

    @classmethod
    def from_estimates(cls, estimates: list[Estimate]) -> EstimateSeries:
        """Stack a list of :class:`Estimate` into arrays."""
        return cls(
            np.array([e.t for e in estimates], dtype=float),
            np.array([e.mass for e in estimates], dtype=float),
            np.array([e.damping for e in estimates], dtype=float),
            np.array([e.valid for e in estimates], dtype=bool),
            np.array([e.rejected for e in estimates], dtype=bool),
            np.array([e.reset for e in estimates], dtype=bool),
            np.array([e.std for e in estimates], dtype=float),
            np.array([e.alarm for e in estimates], dtype=bool),
            np.array([e.raw_mass for e in estimates], dtype=float),
            np.array([e.raw_std for e in estimates], dtype=float),
        )


def model_error_std(beam_mass: float) -> float:
    """The model-error term of a one-mass fit on a beam of mass ``beam_mass`` (kg): ``(1/2 − α) Mb / 2`` (kg).

    ``α`` of the first mode without payload (:func:`estimators.beam_model.first_mode_alpha`): two
    of these span the gap between the static and the dynamic mass (module doc). 0 for no beam mass.
    """
    mb = float(beam_mass)
    return 0.5 * (0.5 - first_mode_alpha(0.0, mb)) * mb if mb > 0.0 else 0.0


def sensor_figures(sensors: SensorParams) -> tuple[float, float, float, float, float]:
    """The sensor figures an estimator assumes of ``sensors`` (a :class:`~flexarm_env.params.SensorParams`).

    Returns ``(torque_noise_std, angle_noise_std, torque_bias_std, encoder_resolution,
    torque_full_scale)`` in N·m, rad, N·m, rad and N·m: the gauge's white noise and tare bias, the
    encoder's quantization as its angle noise (``encoder_resolution / sqrt(12)``, or 0 for an
    unquantized encoder, ``quantize=False``), its resolution, and the gauge's full scale (a reading
    with ``|Γ|`` at or beyond it is saturated and rejected). ``SensorParams`` has checked them.
    """
    resolution = float(sensors.encoder_resolution)
    return (
        float(sensors.torque_noise_std),
        resolution / math.sqrt(12.0) if sensors.quantize else 0.0,
        float(sensors.torque_bias_std),
        resolution,
        float(sensors.torque_full_scale),
    )


@dataclass(frozen=True)
class Tuning:
    """The tuning every estimator shares: its validity rule and its encoder-noise model.

    Each estimator's own tuning extends it (:class:`~estimators.algebraic.AlgebraicTuning`,
    :class:`~estimators.rls.RLSTuning`, :class:`~estimators.ekf.EKFTuning`) and is passed as
    ``tuning=``. The model itself (``link``, ``sensors`` or ``model=``) is not tuning. A bad field
    raises ValueError naming it (``Class.field``).

    Attributes
    ----------
    max_relative_std : float
        ``valid`` when ``std / mass`` is at most this (dimensionless).
    quantization_correlation : float
        ``κ`` of the encoder's quantization error (:class:`estimators.noise.EncoderSpan`,
        dimensionless, >= 0).
    max_quantization_span : float
        The cap of that error's span (samples, > 0): the encoder's variance is ``σθ²`` times the span.
    """

    max_relative_std: float = 0.02
    quantization_correlation: float = 0.2
    max_quantization_span: float = 50.0

    #: The fields that must be > 0, >= 0, may be None, are flags, or are not numbers (the subclass
    #: checks those itself); each subclass extends them.
    POSITIVE: ClassVar[tuple[str, ...]] = ("max_relative_std", "max_quantization_span")
    NONNEGATIVE: ClassVar[tuple[str, ...]] = ("quantization_correlation",)
    OPTIONAL: ClassVar[tuple[str, ...]] = ()
    FLAGS: ClassVar[tuple[str, ...]] = ()
    OTHER: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        check_fields(
            self,
            positive=self.POSITIVE,
            nonnegative=self.NONNEGATIVE,
            optional=self.OPTIONAL,
            flags=self.FLAGS,
            skip=self.OTHER,
        )


def as_arrays(
    t: ArrayLike, theta_m: ArrayLike, torque: ArrayLike, events: ArrayLike | None = None
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray]:
    """Validate a recording: 1-D arrays of one length; ``events`` a bool array (default all False)."""
    arrays = [np.asarray(a, dtype=float) for a in (t, theta_m, torque)]
    for name, a in zip(("t", "theta_m", "torque"), arrays):
        if a.ndim != 1:
            raise ValueError(f"{name} must be one-dimensional, got shape {a.shape}")
    n = arrays[0].size
    for name, a in zip(("theta_m", "torque"), arrays[1:]):
        if a.size != n:
            raise ValueError(f"{name} has {a.size} samples but t has {n}")
    if events is None:
        ev = np.zeros(n, dtype=bool)
    else:
        ev = np.asarray(events).astype(bool).reshape(-1)
        if ev.size != n:
            raise ValueError(f"events has {ev.size} samples but t has {n}")
    return arrays[0], arrays[1], arrays[2], ev


class Estimator(ABC):
    """An online payload estimator (paper eq. 5's ``m`` and ``ν``) fed one sample at a time.

    Subclasses implement :meth:`_reset_window` (what a reset does), :meth:`_step` (one accepted
    sample) and :meth:`_restart` (back to the constructed state), and call :meth:`_configure`
    from their constructor. The base class validates the inputs,
    rejects non-finite, saturated and outlying samples, screens the gauge (frozen readings,
    offset steps) and keeps the last estimate. A detector is gated by :meth:`_count_exceedance`
    and its alarm raised through :meth:`_raise_alarm`, the same way in every estimator.
    """

    #: ``|Γ|`` at or beyond this is a saturated reading (N·m), the sensors' full scale (:meth:`_configure`).
    torque_full_scale: float = SensorParams().torque_full_scale
    #: The outlier test on the torque (None: none).
    outlier_gate: OutlierGate | None = OutlierGate()
    #: The tests of the gauge channel (None: none).
    gauge_screen: GaugeScreen | None = GaugeScreen()
    #: The lack-of-fit test of the residual (None: none), :mod:`estimators.lack_of_fit`.
    fit_check: FitCheck | None = None
    #: The blind change detector (None: none), :mod:`estimators.detectors`.
    detector: ChangeDetector | None = None
    #: The class of the estimator's tuning (a :class:`Tuning`), given as ``tuning=``.
    tuning_type: ClassVar[type[Tuning]] = Tuning
    #: The estimator's tuning (a ``tuning_type``).
    tuning: Tuning = Tuning()

    #: Name under which :func:`estimators.make` builds the estimator.
    name: str = ""
    #: The model-error term of ``std`` (kg): 0 unless a massless estimator's link has a beam mass
    #: (set by :meth:`_configure_model`, module doc).
    model_error_std: float = 0.0
    #: The encoder's angle on the gauge's time base (model-aware estimators; None: not aligned). It
    #: is fed every finite encoder reading, rejected samples included: the gauge channel's filter
    #: and delay run on whatever the gauge reads.
    alignment: ChannelAlignment | None = None

    def __init__(self) -> None:
        self._last: Estimate = Estimate(math.nan, math.nan, math.nan, False)
        self._t_prev: float | None = None
        self._pending_reset: bool = False
        self._t0: float | None = None
        self._t_seen: float | None = None  # time of the last finite sample
        self._screen = ScreenState(self.gauge_screen, self.outlier_gate)
        #: times of the change detector's alarms since the restart (s)
        self.alarm_times: list[float] = []
        self._alarm_now = False
        self._fit: FitState | None = None  # the lack-of-fit test's state, made at the first sample

    def _configure(
        self,
        link: LinkParams | None,
        model: Any,
        sensors: SensorParams | None,
        tuning: Tuning,
        detector: ChangeDetector | None,
        outlier_gate: OutlierGate | None,
        gauge_screen: GaugeScreen | None,
        fit_check: FitCheck | None,
    ) -> None:
        """Validate and keep what every constructor takes: the model, the tuning and the tests.

        Sets ``link`` (Table 1's by default), ``sensors`` and the figures of
        :func:`sensor_figures` (``torque_noise_std``, ``angle_noise_std``, ``torque_bias_std``,
        ``encoder_resolution``, ``torque_full_scale``), ``tuning`` (a :attr:`tuning_type`), ``detector``
        and the input screening (:meth:`_configure_model` for the model). ValueError names a bad
        argument.
        """
        link, sensors = self._configure_model(link, model, sensors)
        self.link = link if link is not None else LinkParams()
        if not isinstance(self.link, LinkParams):
            raise ValueError(f"link must be a LinkParams, got {link!r}")
        if not isinstance(tuning, self.tuning_type):
            raise ValueError(f"tuning must be a {self.tuning_type.__name__}, got {tuning!r}")
        self.tuning = tuning
        (
            self.torque_noise_std,
            self.angle_noise_std,
            self.torque_bias_std,
            self.encoder_resolution,
            self.torque_full_scale,
        ) = sensor_figures(sensors)
        for value, name, kind in (
            (detector, "detector", ChangeDetector),
            (outlier_gate, "outlier_gate", OutlierGate),
            (gauge_screen, "gauge_screen", GaugeScreen),
            (fit_check, "fit_check", FitCheck),
        ):
            if value is not None and not isinstance(value, kind):
                raise ValueError(f"{name} must be a {kind.__name__} or None, got {value!r}")
        self.detector = detector
        self.outlier_gate = outlier_gate
        self.gauge_screen = gauge_screen
        self.fit_check = fit_check
        self._screen = ScreenState(gauge_screen, outlier_gate)

    def _count_exceedance(
        self, count: int, armed: bool, elapsed: float, exceeds: Callable[..., bool], *args: Any
    ) -> tuple[int, bool]:
        """The change detector's gating, the same in every estimator: ``(count, alarm)`` after a sample.

        The test is active while the previous estimate was identified (``armed``) and at least the
        detector's ``min_window`` (s) after the last reset (``elapsed``, s); only then is
        ``exceeds(*args)`` (the estimator's own test of its statistic) asked. ``count`` is the run of
        consecutive exceedances before the sample (:meth:`ChangeDetector.step_exceedance`). No
        detector: ``(0, False)``.
        """
        det = self.detector
        if det is None:
            return 0, False
        return det.step_exceedance(count, det.active(armed, elapsed) and exceeds(*args))

    def fit_state(self) -> FitState | None:
        """The lack-of-fit test's running state (None without a ``fit_check``), made on first use
        from the estimator's ``link`` and ``sensors``."""
        if self.fit_check is None:
            return None
        if self._fit is None:
            link = getattr(self, "link", None) or LinkParams()
            budget = model_error_std(link.beam_mass)
            self._fit = FitState(self.fit_check, link, self.sensors, self.model_aware, budget)
        return self._fit

    def _configure_model(
        self, link: LinkParams | None, model: Any, sensors: SensorParams | None = None
    ) -> tuple[LinkParams | None, SensorParams]:
        """``link`` and the sensors of a constructor's ``link`` / ``model`` / ``sensors`` arguments;
        sets ``sensors``, ``model_aware``, ``bias_jump_variance_rate`` and ``model_error_std``.

        With a ``model`` (an :class:`~flexarm_env.config.EnvConfig`) its ``link`` and ``sensors``,
        and its bias jumps (``model.faults``); without, ``link`` and ``sensors`` as given (the paper
        tier's sensors, ``SensorParams()``, by default: the massless defaults assume them), and the
        model-error term of a ``link`` with a ``beam_mass`` (module doc). ValueError for a model
        with a link or sensors, or a bad model or sensors.
        """
        if model is not None:
            if link is not None:
                raise ValueError(f"give link or model, not both: link={link!r} with model={model!r}")
            if sensors is not None:
                raise ValueError(f"give sensors or model, not both: sensors={sensors!r} with model={model!r}")
            link = getattr(model, "link", None)
            sensors = getattr(model, "sensors", None)
            if not isinstance(link, LinkParams) or not isinstance(sensors, SensorParams):
                raise ValueError(f"model must be an EnvConfig (with .link and .sensors), got {model!r}")
        elif sensors is None:
            sensors = SensorParams()
        elif not isinstance(sensors, SensorParams):
            raise ValueError(f"sensors must be a SensorParams, got {sensors!r}")
        #: the gauge channel the estimator assumes (the model's, else ``sensors``, else the paper tier's)
        self.sensors = sensors
        #: True when built from a model: the beam's mass and the gauge channel's lag are known
        self.model_aware = model is not None
        faults = getattr(model, "faults", None)
        #: growth of the gauge offset's variance from the model's bias jumps, ``rate · std²`` (N·m²/s)
        self.bias_jump_variance_rate = (
            float(faults.bias_jump_rate) * float(faults.bias_jump_std) ** 2 if faults is not None else 0.0
        )
        beam_mass = link.beam_mass if isinstance(link, LinkParams) else 0.0
        self.model_error_std = model_error_std(beam_mass) if model is None else 0.0
        return link, sensors

    @property
    def torque_offset(self) -> float:
        """The sum of the gauge offset steps found so far (N·m), subtracted from every reading."""
        return self._screen.offset

    # ------------------------------------------------------------------ public API
    @property
    def estimate(self) -> Estimate:
        """The most recent :class:`Estimate` (NaN mass before any sample)."""
        return self._last

    def restart(self) -> None:
        """Forget everything: back to the state right after construction."""
        Estimator.__init__(self)
        self._restart()

    def reset(self, t0: float | None = None) -> None:
        """Reset the estimator's window (algebraic) or covariance (RLS, EKF) before the next sample.

        Parameters
        ----------
        t0 : float, optional
            Time origin of the new window (s); by default the time of the next accepted sample.
            A ``t0`` later than the next sample's time is clipped to it.
        """
        if t0 is not None and not math.isfinite(float(t0)):
            raise ValueError(f"t0 must be finite or None, got {t0!r}")
        self._pending_reset = True
        self._t0 = None if t0 is None else float(t0)

    def update(self, t: float, theta_m: float, torque: float, event: bool = False) -> Estimate:
        """Process one sample.

        Parameters
        ----------
        t : float
            Sample time (s), strictly increasing.
        theta_m : float
            Motor (link base) angle from the encoder (rad).
        torque : float
            Strain-gauge torque ``Γ`` at the link base (N·m).
        event : bool
            A grasp or release happened at this sample: reset before using it.

        Returns
        -------
        Estimate
        """
        t, theta_m, torque = float(t), float(theta_m), float(torque)
        finite = math.isfinite(t) and math.isfinite(theta_m) and math.isfinite(torque)
        if finite and self._t_seen is not None and t <= self._t_seen:
            raise ValueError(f"t must increase strictly: got t={t!r} after t={self._t_seen!r}")
        if finite:
            self._t_seen = t
        keep, resume = False, False
        if finite and abs(torque) < self.torque_full_scale:
            keep, torque, resume = self._screen.accept(t, torque)
        if resume:
            self.reset()
        fit = self.fit_state()
        if not keep:
            if self.alignment is not None and math.isfinite(theta_m):
                self.alignment.update(theta_m)
            if fit is not None and math.isfinite(theta_m):
                fit.align(theta_m)
            if event:
                self.reset()
            last = self._last
            self._last = Estimate(t, last.mass, last.damping, False, True, False, last.std)
            return self._last
        reset = bool(event) or self._pending_reset
        t0 = self._t0 if self._pending_reset else None
        if reset:
            self._reset_window(t if t0 is None else min(t0, t))
            self._pending_reset = False
            self._t0 = None
        self._alarm_now = False
        mass, damping, valid, auto_reset, std = self._step(t, theta_m, torque)
        if fit is not None and fit.update(t, fit.align(theta_m), torque, mass, damping):
            valid = False  # the model does not explain the data (estimators.lack_of_fit)
        if self.model_error_std:
            std = math.hypot(std, self.model_error_std)
        raw_mass, raw_std = mass, std
        self._t_prev = t
        last = self._last
        if not valid:
            mass, std = last.mass, last.std
            damping = last.damping if math.isfinite(last.damping) else damping
        self._last = Estimate(
            t, mass, damping, valid, False, reset or auto_reset, std, self._alarm_now, raw_mass, raw_std
        )
        return self._last

    def _raise_alarm(self, t: float) -> None:
        """The change detector found a change at ``t`` (s): marked ``alarm`` in this sample's estimate."""
        self.alarm_times.append(t)
        self._alarm_now = True

    # ------------------------------------------------------------------ for subclasses
    @abstractmethod
    def _reset_window(self, t0: float) -> None:
        """Reset at window origin ``t0`` (s), before the sample at ``t >= t0`` is used."""

    @abstractmethod
    def _step(self, t: float, theta_m: float, torque: float) -> tuple[float, float, bool, bool, float]:
        """Use one accepted sample; return ``(mass, damping, valid, reset_here, std)``."""

    @abstractmethod
    def _restart(self) -> None:
        """Back to the constructed state (no data seen)."""


def run(
    est: Estimator,
    t: ArrayLike,
    theta_m: ArrayLike,
    torque: ArrayLike,
    events: ArrayLike | None = None,
    vectorized: bool = True,
) -> EstimateSeries:
    """Run an estimator over a whole recording, from its constructed state.

    The estimator is restarted first (nothing seen), then fed every sample in order. Estimators
    with a vectorized offline path (``batch``: the algebraic one) use it when ``vectorized`` is
    True; it gives the same numbers as the sample-by-sample loop (to 1e-9 relative, tested) and
    leaves the estimator in the same state.

    Parameters
    ----------
    est : Estimator
    t : array_like, shape (n,)
        Sample times (s), strictly increasing over the finite samples.
    theta_m : array_like, shape (n,)
        Motor angle (rad).
    torque : array_like, shape (n,)
        Strain-gauge torque ``Γ`` (N·m).
    events : array_like of bool, shape (n,), optional
        Grasp/release flags (``update(..., event=True)``).
    vectorized : bool
        Use the offline path when the estimator has one.

    Returns
    -------
    EstimateSeries
    """
    t_arr, th, gam, ev = as_arrays(t, theta_m, torque, events)
    est.restart()
    batch = getattr(est, "batch", None)
    if vectorized and batch is not None:
        series: EstimateSeries = batch(t_arr, th, gam, ev)
        if est.model_error_std:  # as update() adds it to every sample's std
            series = replace(
                series,
                std=np.hypot(series.std, est.model_error_std),
                raw_std=np.hypot(series.raw_std, est.model_error_std),
            )
            est._last = series[len(series) - 1] if len(series) else est._last
        return series
    out = [est.update(a, b, c, bool(e)) for a, b, c, e in zip(t_arr.tolist(), th.tolist(), gam.tolist(), ev.tolist())]
    return EstimateSeries.from_estimates(out)
