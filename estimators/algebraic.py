"""The paper's algebraic payload estimator: equations (4), (11) and (13), computed online.

The equations and the standard error are written once, in :mod:`estimators.algebraic_equations`.

Two staggered windows
---------------------
Window A starts at a pair reset (the first sample, an event, ``reset()``, a detector alarm), B
half a ``reset_period`` later; each restarts every ``reset_period``. The estimate is the valid
fit of smallest ``std`` of the two, so that a periodic reset hands over to a window already
identified. Each window has its own detector test; an alarm in either resets the pair: the
estimate is invalid at once (holding the last valid value before the exceedance run) and valid
again as soon as the new window A identifies the payload.

The offline (vectorized) path that gives the same numbers is :mod:`estimators.algebraic_offline`.

Given the model
---------------
``AlgebraicEstimator(model=presets.get("rig"))`` fits the beam with mass: ``q`` is replaced by
``q + kθ β(θ) − km β(θm)``, where ``β(x)`` is the transform of ``x''`` (``z3 + τ² x``, with ``x``
through the filters of ``z4`` and ``z3``) and ``kθ``, ``km`` are the beam's known terms
(:class:`estimators.beam_model.BeamTerms`); ``θm`` is first put through the gauge channel's
low-pass and delay. ``m`` is then the static payload ``M + Mb/2``. The standard error keeps the
expressions above, with the tip-angle noise weighted by ``m̂²`` (the extra terms weight it by
``(m̂ − Mb/6)²``, less: that part is overstated by at most the factor ``m̂ / (m̂ − Mb/6)``, 1.045 at
1.15 kg on ``rig``; the encoder's share through ``km β(θm)`` is left out, ``km / (m̂ l²) ≈ 3 %`` of it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from estimators.algebraic_equations import Window, source_variance
from estimators.algebraic_offline import batch
from estimators.base import BoolArray, Estimate, EstimateSeries, Estimator, FloatArray, Tuning
from estimators.beam_model import BeamTerms, ChannelAlignment
from estimators.detectors import ChangeDetector
from estimators.lack_of_fit import FitCheck
from estimators.noise import EncoderSpan, TorqueNoise
from estimators.robust import GaugeScreen, OutlierGate, ScreenState
from flexarm_env.params import LinkParams, SensorParams

#: The detector's fixed floor per unit of the gauge's tare bias (``residual_floor``'s default,
#: dimensionless): 0.0125 N·m on the paper tier's 0.01 N·m.
FLOOR_PER_BIAS = 1.25
#: The least default floor (N·m), the paper tier's: the noise and model error at long windows
#: remain with a bias-free gauge.
MIN_FLOOR = 0.0125


@dataclass(frozen=True)
class AlgebraicTuning(Tuning):
    """The tuning of :class:`AlgebraicEstimator` (the shared fields: :class:`~estimators.base.Tuning`).

    Attributes
    ----------
    payload_hint : float
        Payload (kg) at which ``α`` is taken before the first valid estimate; every later window
        takes it at the last valid estimate. Used only given a ``model``.
    min_window : float
        No estimate before this long (s) after a reset: the trapezoidal filters' relative error
        is about ``(h/τ)²`` and the fit needs a few samples.
    min_mass_excitation : float
        Guard against ill-conditioned fits (N·m/kg): a window counts as excited once the RMS
        torque per kilogram it has seen, ``sqrt(N_aa / ∫ (τ⁴/12)² dτ)``, has reached this; no
        estimate of a window that never was is valid (e.g. at rest pointing straight up).
    fit_damping : bool
        Fit ``ν`` as well (paper eq. 13); False always fits ``m`` alone with ``ν`` at its prior.
    min_damping_excitation : float
        Least RMS weighted tip rate (rad/s) not collinear with the mass regressor for the
        two-parameter fit; below it ``m`` alone is fitted.
    damping_prior : float, optional
        ``ν`` used when it is not fitted (N·m·s/rad); None: the ``link``'s ``damping``.
    reset_period : float, optional
        Each of the two staggered windows restarts every this many seconds (s), the second half a
        period after the first: at a periodic reset the other window, already identified, takes
        over. None: one window, never reset on time.
    residual_floor : float, optional
        Noise level of the normalised residual at long windows (N·m): torque noise, bias, model
        error. None: :data:`FLOOR_PER_BIAS` times the sensors' tare bias ``torque_bias_std``, at
        least :data:`MIN_FLOOR`: 0.0125 N·m for the paper tier's 0.01 N·m, 0.0625 N·m for a
        model-aware estimator on ``rig`` (0.05 N·m). The bias is what the window's fit leaves in the
        residual at long windows.
    noise_floor_factor : float
        ``k`` of the detector's noise-adaptive floor ``max(residual_floor, k σ̂ w(τ))``
        (dimensionless); 0 gives the fixed floor alone.
    damping_prior_std : float
        Standard deviation of ``ν`` about its prior (N·m·s/rad): a term of ``std`` while ``m`` is
        fitted alone, ``(N_aη / N_aa)² σν²``.
    """

    payload_hint: float = 1.69
    min_window: float = 0.05
    min_mass_excitation: float = 0.2
    fit_damping: bool = True
    min_damping_excitation: float = 0.02
    damping_prior: float | None = None
    reset_period: float | None = 2.0
    residual_floor: float | None = None
    noise_floor_factor: float = 1.0
    damping_prior_std: float = 0.1

    POSITIVE = (*Tuning.POSITIVE, "payload_hint", "reset_period", "residual_floor")
    NONNEGATIVE = (
        *Tuning.NONNEGATIVE,
        "min_window",
        "min_mass_excitation",
        "min_damping_excitation",
        "damping_prior",
        "noise_floor_factor",
        "damping_prior_std",
    )
    OPTIONAL = ("damping_prior", "reset_period", "residual_floor")
    FLAGS = ("fit_damping",)


class AlgebraicEstimator(Estimator):
    """Paper §3: algebraic (Brunovsky-filter) least-squares estimate of ``m`` and ``ν``.

    Parameters
    ----------
    link : LinkParams, optional
        Link length ``l``, stiffness ``c`` and gravity ``g`` (default: Table 1). Its ``damping``
        is the default prior of ``ν``. The paper's massless model: a ``beam_mass`` is not used.
    model : EnvConfig, optional
        The model-aware estimator: the tier's own ``link`` (with ``beam_mass``) and ``sensors``
        (:mod:`estimators.beam_model`). The fit takes the beam's two known terms (static mass
        ``M + Mb/2``, the payload it estimates, and dynamic mass ``M + α Mb``), the encoder is put on
        the gauge's time base (its bandwidth and delay), and the sensor figures of ``std`` and of
        the input screening (tare bias, encoder resolution, full scale) are the model's; its bias
        jumps (``model.faults``, permanent offset steps of ``N(0, bias_jump_std²)`` at
        ``bias_jump_rate``) widen the offset's variance in ``std`` by ``rate · std²`` per second
        since the first sample, as they accumulate. Not with
        ``link``. Without it the estimator is the paper's, with the paper tier's sensors. Runs
        sample by sample (no vectorized path).
    sensors : SensorParams, optional
        The gauge and encoder the estimator assumes (:func:`estimators.base.sensor_figures`);
        default ``SensorParams()``, the paper tier's; not with ``model``, which brings its own.
        ``torque_bias_std`` is a term of ``std``; the torque noise is estimated from the data.
    tuning : AlgebraicTuning
        The windows, excitation tests, validity rule and detector floor (:class:`AlgebraicTuning`).
    detector : ChangeDetector or None
        Blind payload-change detector on the eq. (10) residual divided by its noise level
        (dimensionless; see ``docs/estimators.md``); None disables it.
    outlier_gate : OutlierGate or None
        The single-sample outlier test on the torque (:mod:`estimators.robust`); None disables it.
    gauge_screen : GaugeScreen or None
        The tests of the gauge channel (:class:`estimators.robust.GaugeScreen`: frozen readings,
        offset steps); None disables them, as for noise-free data, which repeat at rest.
    fit_check : FitCheck or None
        The lack-of-fit test of the residual (:mod:`estimators.lack_of_fit`): with ``FitCheck()``, a
        fit the model does not explain (a wrong ``link``, an undetected change, a hammer hit) is not
        ``valid``. Off by default (None): it also rejects about 1 s after every hammer hit of a
        `paper`-tier exp3.
    """

    name = "algebraic"
    tuning_type = AlgebraicTuning
    tuning: AlgebraicTuning

    def __init__(
        self,
        link: LinkParams | None = None,
        *,
        model: Any = None,
        sensors: SensorParams | None = None,
        tuning: AlgebraicTuning = AlgebraicTuning(),  # noqa: B008
        detector: ChangeDetector | None = ChangeDetector(threshold=4.0, confirm=3, min_window=0.1),  # noqa: B008
        outlier_gate: OutlierGate | None = OutlierGate(),  # noqa: B008
        gauge_screen: GaugeScreen | None = GaugeScreen(),  # noqa: B008
        fit_check: FitCheck | None = None,
    ) -> None:
        super().__init__()
        self._configure(link, model, sensors, tuning, detector, outlier_gate, gauge_screen, fit_check)
        #: ``ν`` when it is not fitted (N·m·s/rad): the tuning's, else the link's
        self.damping_prior = self.link.damping if tuning.damping_prior is None else tuning.damping_prior
        #: the detector's fixed floor in use (N·m): the tuning's, else from the sensors' tare bias
        self.residual_floor = (
            max(MIN_FLOOR, FLOOR_PER_BIAS * self.torque_bias_std)
            if tuning.residual_floor is None
            else tuning.residual_floor
        )
        self.l2 = self.link.length**2
        self.gl = self.link.gravity * self.link.length
        self.c = self.link.stiffness
        # the excitation tests on the unnormalised sums: N_aa >= c_mass τ⁹, det N >= c_damp τ⁹ N_aa
        self.c_mass = tuning.min_mass_excitation**2 / 1296.0
        self.c_damp = tuning.min_damping_excitation**2 / 1296.0
        if detector is not None:
            # |q − m̂ a − ν̂ η| > τ² (max(c_floor τ², c_noise sqrt(σ̂² h̄ τ³/105 + σ̂² (u m̂)²)) + c_angle m̂)
            self.c_floor = detector.threshold * self.residual_floor / 12.0
            self.c_angle = detector.threshold * self.l2 * self.angle_noise_std
            self.c_noise = detector.threshold * tuning.noise_floor_factor
            self.u = self.l2 / self.c
        self._restart()

    # ------------------------------------------------------------------ state
    def _restart(self) -> None:
        #: the encoder's angle through the gauge channel's filter and delay (model-aware only)
        self.alignment = ChannelAlignment(self.sensors) if self.model_aware else None
        #: the beam's known terms of the current windows (estimators.beam_model.BeamTerms)
        self.beam_terms = BeamTerms.of(self.link, self.tuning.payload_hint) if self.model_aware else None
        #: the two staggered windows: [A, B]; B is None until half a period after a pair reset
        self.windows: list[Window | None] = [None, None]
        self.pair_origin: float | None = None  # time of the last pair reset (s); None before the first sample
        # last valid estimate outside an exceedance run (held after an alarm): mass, damping, std
        self.cand = (math.nan, math.nan, math.nan)
        self.noise = TorqueNoise()  # the strain gauge's noise, kept across resets
        self._bias_var = self.torque_bias_std**2  # variance of the gauge's offset (N·m²)
        self.t_start = math.nan  # time of the first accepted sample (s)
        tn = self.tuning
        self.encoder = EncoderSpan(self.encoder_resolution, tn.quantization_correlation, tn.max_quantization_span)

    def restore_state(
        self,
        *,
        last: Estimate | None = None,
        t_prev: float | None = None,
        t_seen: float | None = None,
        pending_reset: bool = False,
        screen: ScreenState | None = None,
    ) -> None:
        """Set the per-sample state that ``update`` keeps, as the offline path computed it.

        :func:`estimators.algebraic_offline.batch` calls it at the end of a recording, so that the
        estimator continues from there as if it had been fed the samples one by one. A value left
        at None (``pending_reset`` at False) is not changed.

        Parameters
        ----------
        last : Estimate, optional
            The last output (:attr:`~estimators.base.Estimator.estimate`).
        t_prev : float, optional
            Time of the last accepted sample (s).
        t_seen : float, optional
            Time of the last finite sample (s): the next must be later.
        pending_reset : bool
            A reset is due at the next accepted sample (an event fell on rejected samples).
        screen : ScreenState, optional
            The torque screening's state (:class:`estimators.robust.ScreenState`).
        """
        if last is not None:
            self._last = last
        if t_prev is not None:
            self._t_prev = t_prev
        if t_seen is not None:
            self._t_seen = t_seen
        if pending_reset:
            self._pending_reset = True
        if screen is not None:
            self._screen = screen

    def _reset_window(self, t0: float) -> None:
        """A pair reset (start, event, ``reset()``, alarm): window A starts at ``t0``, B half a period later."""
        self.windows = [self._window(t0), None]
        self.pair_origin = t0

    def _window(self, origin: float) -> Window:
        """A new window at ``origin`` (s); model-aware, with the beam's terms at the last valid payload."""
        terms = self.beam_terms
        if terms is None or terms.beam_mass == 0.0:
            return Window(origin)
        mass = self._last.mass
        if self._last.valid and math.isfinite(mass):
            terms = self.beam_terms = BeamTerms.of(self.link, mass)
        return Window(origin, terms.k_theta, terms.k_motor)

    # ------------------------------------------------------------------ one sample
    def fit(
        self, tau: float, s3: list[float], s4: list[float], sigma2: float
    ) -> tuple[float, float, float, bool, bool]:
        """Eq. (13) with its fallback and the standard error, on one window's sums.

        ``m`` alone with ``ν`` at its prior (its uncertainty ``damping_prior_std`` included), or
        ``m`` and ``ν`` together where ``ν`` is excited, positive, and the mass comes out more
        precise. Returns ``(mass, damping, std, fitted, excited)``: ``fitted`` when a fit with
        ``m > 0`` exists (``mass`` NaN otherwise), ``excited`` when the mass excitation test passes
        here. The same operations as :func:`estimators.algebraic_offline.fit_arrays`.
        """
        prior = self.damping_prior
        saa, sae, see, saq, seq = s3[:5]
        if not (tau > 0.0 and tau >= self.tuning.min_window and saa > 0.0):
            return math.nan, prior, math.nan, False, False
        w9 = tau * tau
        w9 = w9 * w9
        w9 = w9 * w9 * tau  # τ⁹ = 1296 ∫ (τ⁴/12)² dτ
        mass, damping = (saq - prior * sae) / saa, prior
        gd = sae / saa  # ν at its prior: its uncertainty enters m through N_aη / N_aa
        var = self._variance(1.0 / saa, 0.0, mass, s3, s4, sigma2) + self.tuning.damping_prior_std**2 * gd * gd
        det = saa * see - sae * sae
        if self.tuning.fit_damping and det > 0.0 and det >= self.c_damp * w9 * saa:
            m2 = (see * saq - sae * seq) / det
            n2 = (saa * seq - sae * saq) / det
            if m2 > 0 and n2 >= 0 and m2 < math.inf and n2 < math.inf:
                var2 = self._variance(see / det, -sae / det, m2, s3, s4, sigma2)
                if var2 < var:
                    mass, damping, var = m2, n2, var2
        if not (mass > 0.0 and mass < math.inf):
            return math.nan, prior, math.nan, False, False
        std = math.sqrt(var) if var > 0.0 else 0.0
        return mass, damping, std, True, saa >= self.c_mass * w9

    def _variance(self, ga: float, ge: float, mass: float, s3: list[float], s4: list[float], sigma2: float) -> float:
        """``var(m̂)`` of the fit ``m̂ = gᵀ ∫ φ q`` (kg²): torque noise, tip-angle noise, tare bias."""
        xa, xe, ya, ye, fa, fe = s3[5:]
        if ge == 0.0:  # the fit of m alone
            gx, gy, gf = ga * xa, ga * ya, ga * fa
        else:
            gx = ga * xa + ge * xe
            gy = ga * ya + ge * ye
            gf = ga * fa + ge * fe
        vq = source_variance(ga, ge, gx, gy, s4[:10])
        vt = source_variance(ga, ge, gx, gy, s4[10:])
        return sigma2 * vq + mass * mass * vt + self._bias_var * gf * gf

    def _step(self, t: float, theta_m: float, torque: float) -> tuple[float, float, bool, bool, float]:
        self.noise.update(t, torque)
        if self.t_start != self.t_start:
            self.t_start = t
        auto = False
        pair_origin = self.pair_origin
        if pair_origin is None:
            self._reset_window(t)
            pair_origin = t
        period = self.tuning.reset_period
        windows = self.windows
        if period is not None:  # the periodic resets, each window on its own clock, B's first start
            a, b = windows
            if a is not None and t - a.origin >= period:
                windows[0], auto = self._window(t), True
            if b is None:
                if t - pair_origin >= 0.5 * period:
                    windows[1], auto = self._window(t), True
            elif t - b.origin >= period:
                windows[1], auto = self._window(t), True
        if self.alignment is not None:  # the encoder on the gauge's time base (estimators.beam_model)
            theta_m = self.alignment.update(theta_m)
        theta = theta_m - torque / self.c  # eq. (4)
        sigma2 = self.noise.variance
        if self.bias_jump_variance_rate:  # the offset's variance: tare bias and the jumps since the start
            self._bias_var = self.torque_bias_std**2 + self.bias_jump_variance_rate * (t - self.t_start)
        var_theta = self.angle_noise_std**2 * self.encoder.update(theta_m) + sigma2 / (self.c * self.c)
        cos, sin = math.cos(theta), math.sin(theta)
        best: tuple[float, float, float] | None = None  # the valid fit of smallest std
        raw = (math.nan, math.nan)  # without a valid fit: window A's (the raw fit, Estimate.raw_mass)
        alarm, quiet = False, True
        for w in windows:
            if w is None:
                continue
            tau = t - w.origin
            w.advance(tau, theta, torque, cos, sin, var_theta, self.l2, self.gl, theta_m)  # w.tau is now tau
            mass, damping, std, fitted, excited = self.fit(tau, w.s3, w.s4, sigma2)
            if w is windows[0] and fitted:
                raw = (mass, std)
            w.excited = w.excited or excited
            valid = fitted and w.excited and std <= self.tuning.max_relative_std * mass
            if not valid:
                damping = self.damping_prior
            elif best is None or std < best[2]:
                best = (mass, damping, std)
            w.count, hit = self._count_exceedance(w.count, w.was_valid, tau, self._exceeds, w, t, tau, sigma2)
            alarm = alarm or hit
            quiet = quiet and w.count == 0
            w.was_valid = valid
            w.m_prev, w.nu_prev = mass, damping
        if alarm:  # this sample becomes the first of a new pair of windows
            self._raise_alarm(t)
            self._reset_window(t)
            first = self.windows[0]
            assert first is not None  # a pair reset starts window A
            first.advance(0.0, theta, torque, cos, sin, var_theta, self.l2, self.gl, theta_m)
            last = self._last
            self._last = Estimate(last.t, *self.cand[:2], last.valid, last.rejected, last.reset, self.cand[2])
            return math.nan, self.damping_prior, False, True, math.nan
        if best is None:
            return raw[0], self.damping_prior, False, auto, raw[1]
        if self.detector is not None and quiet:
            self.cand = best
        return best[0], best[1], True, auto, best[2]

    def _exceeds(self, w: Window, t: float, tau: float, sigma2: float) -> bool:
        """The detector test of this sample: ``|r| > threshold · s(τ)`` multiplied out by ``τ⁴/12``."""
        if not tau > 0.0:
            return False
        m_prev = w.m_prev
        resid = abs(w.q - m_prev * w.a - w.nu_prev * w.e)
        tau2 = tau * tau
        fixed, angle = self.c_floor * tau2, self.c_angle * m_prev
        over = resid > tau2 * (fixed + angle)
        j = self.noise.n - 1  # samples before this one
        if over and j >= 2:  # the noise-adaptive floor is >= the fixed one: it can only clear `over`
            var = self.noise.variance  # σ̂² (0 while j < 2: the fixed floor)
            pw = var * ((t - self.noise.t_first) / j)  # σ̂² h̄
            mu = self.u * m_prev
            noise = self.c_noise * math.sqrt(pw * (tau2 * tau) / 105.0 + var * (mu * mu))
            over = resid > tau2 * (max(fixed, noise) + angle)
        return over

    # ------------------------------------------------------------------ offline path
    def batch(
        self, t: FloatArray, theta_m: FloatArray, torque: FloatArray, events: BoolArray | None = None
    ) -> EstimateSeries:
        """The offline path over a whole recording (:func:`estimators.algebraic_offline.batch`).

        A model-aware estimator has no vectorized path: it runs sample by sample.
        """
        if self.model_aware:
            ev = [False] * len(t) if events is None else [bool(e) for e in events]
            rows = zip(t.tolist(), theta_m.tolist(), torque.tolist(), ev)
            return EstimateSeries.from_estimates([self.update(a, b, c, e) for a, b, c, e in rows])
        return batch(self, t, theta_m, torque, events)
