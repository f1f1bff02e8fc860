"""The rig's sensors: the outer encoder (θm) and the strain gauge at the link base (Γ).

Pure functions that accept Python floats (with ``xp=math``) or arrays (``xp=numpy``).
The tip angle is not measured on the rig and has no sensor here.
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flexarm_env.params import SensorParams

#: The sample of no fault: an arm's :attr:`TorqueChannel.next_fault` when its schedule is empty.
NO_FAULT = int(np.iinfo(np.int64).max)


def clip(value: Any, low: float, high: float, xp: ModuleType = np) -> Any:
    """``value`` limited to ``[low, high]`` for floats or arrays."""
    if xp is np:
        return np.minimum(np.maximum(value, low), high)  # np.clip, with less call overhead
    return min(max(value, low), high)


def read_encoder(theta_m: Any, sensors: SensorParams, xp: ModuleType = np) -> Any:
    """Encoder reading of the motor angle (rad): rounded to whole counts when quantizing."""
    if not sensors.quantize or (xp is not np and not math.isfinite(theta_m)):  # a diverged state reads as is
        return theta_m
    step = sensors.encoder_resolution
    return step * xp.floor(theta_m / step + 0.5)


def read_torque(gamma: Any, bias: Any, noise: Any, sensors: SensorParams, xp: ModuleType = np) -> Any:
    """Strain-gauge reading (N·m): ``Γ + bias + noise``, quantized to the ADC and saturated.

    Parameters
    ----------
    gamma : float or ndarray
        True coupling torque ``c (θm − θt)`` (N·m).
    bias : float or ndarray
        Offset of this episode (N·m).
    noise : float or ndarray
        White-noise sample already scaled to N·m.
    """
    value = gamma + bias + noise
    if sensors.quantize and (xp is np or math.isfinite(value)):
        step = sensors.torque_lsb
        value = step * xp.floor(value / step + 0.5)
    return clip(value, -sensors.torque_full_scale, sensors.torque_full_scale, xp)


def filter_rate(rate: Any, theta_read: Any, theta_read_prev: Any, dt: float, sensors: SensorParams) -> Any:
    """Motor rate (rad/s) from the encoder: backward difference through a first-order low-pass.

    ``r ← r + α ((θk − θk−1)/dt − r)`` with ``α = dt / (τ + dt)``; ``τ = 0`` gives the raw difference.
    """
    alpha = dt / (sensors.rate_filter_tau + dt)
    return rate + alpha * ((theta_read - theta_read_prev) / dt - rate)


# --------------------------------------------------------------------------- the paper's strain-gauge channel
class PaperChannel:
    """The strain-gauge channel of N arms on the paper tier, with :class:`TorqueChannel`'s interface.

    The reading of a sample is :func:`read_torque` of the true base torque ``Γ``: ``Γ + b + w``,
    the tare bias ``b`` of the episode (:attr:`bias`, set by the env after :meth:`start`) and white
    noise ``w`` from the noise stream, quantized to the ADC and saturated at full scale. No drift,
    mains, bandwidth, delay or faults: the channel has no state of its own but the bias, and its
    gauge never drops out (:meth:`observed` is the reading itself, always fresh).

    Parameters
    ----------
    n : int
        Number of arms.
    sensors : SensorParams
    """

    def __init__(self, n: int, sensors: SensorParams) -> None:
        self.sensors = sensors
        self.bias = np.zeros(n)  # the tare bias of each arm's episode (N·m); the compiled kernel reads it in place
        self._fresh = np.ones(n)
        self._fresh.flags.writeable = False

    @property
    def noise_scales(self) -> tuple[float, ...]:
        """Standard deviations of the noise-stream draws of one sample: the white noise only."""
        return (self.sensors.torque_noise_std,)

    def start(self, i: int, rng: np.random.Generator, n_steps: int, noise: bool) -> None:
        """Arm ``i`` starts an episode: its bias is cleared (the env adds the tare bias); nothing is drawn."""
        self.bias[i] = 0.0

    def prime(self, index: Any, gamma: Any) -> None:
        """Nothing to set at rest: the channel has no filter or delay line."""

    def read(self, gamma: Any, step: NDArray[np.int64], draws: NDArray[np.float64], live: Any = None) -> Any:
        """The readings (N·m) of every arm from the true torques ``gamma`` (N·m) and this sample's ``draws``.

        ``draws`` are the noise stream's standard normals, shape (1, N), or (0, N) without noise.
        The channel keeps no reading: the env keeps those of the arms outside ``live``.
        """
        white = self.sensors.torque_noise_std * draws[0] if draws.shape[0] else 0.0
        return read_torque(gamma, self.bias, white, self.sensors, np)

    def read_arms(self, index: NDArray[np.int64], gamma: Any, step: Any, draws: NDArray[np.float64]) -> Any:
        """:meth:`read` of the arms ``index`` alone: their readings (N·m), ``draws`` of shape (1, k) or (0, k)."""
        white = self.sensors.torque_noise_std * draws[0] if draws.shape[0] else 0.0
        return read_torque(gamma, self.bias[index], white, self.sensors, np)

    def observed(self, raw: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The observation's torque and ``torque_fresh`` from the raw readings ``raw``: ``raw`` itself, fresh."""
        return raw, self._fresh


# --------------------------------------------------------------------------- the rig's strain-gauge channel
def channel_filter(sensors: SensorParams) -> tuple[float, int, float]:
    """The gauge channel's discretized filter: ``(a, lag, frac)``.

    ``a = 1 − exp(−2π fc dt)`` is the one-pole low-pass's coefficient per sample
    (``y ← y + a (x − y)``; 1 with an infinite bandwidth ``fc``, Hz), and the delay ``τ`` (s) is
    ``lag + frac`` samples of ``dt``: ``lag`` whole ones and a fraction ``frac`` in [0, 1), read
    by linear interpolation.
    """
    dt, bandwidth = sensors.dt, sensors.torque_bandwidth
    a = 1.0 if math.isinf(bandwidth) else -math.expm1(-2 * math.pi * bandwidth * dt)
    delay = sensors.torque_delay / dt
    lag = int(math.floor(delay))
    return a, lag, delay - lag


class TorqueChannel:
    """The strain-gauge channel of N arms on the rig tier: per-episode errors, filter, delay, ADC, faults.

    For each sensor sample ``k`` (time ``t = k dt``) and arm, from the true base torque ``Γ``:

    1. tare drift, a random walk: ``d ← d + Δd`` with ``Δd ~ N(0, torque_drift² dt)`` (from the noise
       stream); bias jumps (faults) add to the tare offset ``b`` for good;
    2. the bridge's analog signal ``Γ + b + d + A sin(2π f t + φ)`` (mains pickup, ``A`` and ``φ``
       drawn per episode) through the amplifier's first-order low-pass of bandwidth ``fc``:
       ``y ← y + α (u − y)``, ``α = 1 − exp(−2π fc dt)`` (exact for a signal held over the sample);
    3. the delay ``τ`` behind the encoder: ``y(t − τ)``, interpolated linearly between samples;
    4. white noise (from the noise stream), the ADC's quantization and saturation at full scale
       (:func:`read_torque` with no bias);
    5. faults: a stuck reading repeats the last reading outside a dropout; a dropout is NaN.

    :meth:`read` returns the raw channel, NaN during a dropout (estimators reject such samples).
    The observation reads it through a sample-and-hold, as a DAQ does: :attr:`held` is the last
    reading outside a dropout and :attr:`fresh` is 1 where the last sample's reading is a new one,
    0 where a dropout holds the previous one. A stuck reading is fresh: the DAQ cannot tell it.

    Episode draws from the arm's episode generator at :meth:`start`, in order: (with mains pickup)
    the amplitude factor ``U(0.5, 1.5)`` and the phase ``U(0, 2π)``, then (with faults) each kind's
    Poisson count over the episode and its start times ``U(0, T)``, and the bias jumps' sizes. The
    tare bias ``N(0, torque_bias_std²)`` comes from the sensor stream, as on the paper tier, and is
    added to :attr:`bias` by the env after :meth:`start`.

    Parameters
    ----------
    n : int
        Number of arms.
    sensors : SensorParams
    faults : FaultParams
    """

    def __init__(self, n: int, sensors: SensorParams, faults: Any) -> None:
        self.sensors, self.faults = sensors, faults
        self.alpha, self.lag, self.frac = channel_filter(sensors)
        self.size = self.lag + 2  # ring buffer of the filter's outputs
        self.bias = np.zeros(n)
        self.drift = np.zeros(n)
        self.amplitude = np.zeros(n)
        self.phase = np.zeros(n)
        self.filtered = np.zeros(n)
        self.history = np.zeros((n, self.size))
        self.last = np.zeros(n)
        self.held = np.zeros(n)  # the last reading outside a dropout (N·m)
        self.fresh = np.ones(n)  # 1 where the last reading is new, 0 where a dropout holds ``held``
        self.stuck = np.zeros(n)  # the value a stuck reading repeats
        self.stuck_until = np.full(n, -1, dtype=np.int64)
        self.dropout_until = np.full(n, -1, dtype=np.int64)
        self.schedule: list[list[tuple[int, int, str, float]]] = [[] for _ in range(n)]  # (start, end, kind, value)
        self.next_fault = np.full(n, NO_FAULT)
        #: The mains pickup's angular frequency (rad/s) and the drift increment's standard deviation per
        #: sample (N·m); read by the compiled kernel too, so that there is one copy of these coefficients.
        self.omega = 2 * math.pi * sensors.mains_frequency
        self.drift_scale = sensors.torque_drift * math.sqrt(sensors.dt)

    @property
    def noise_scales(self) -> tuple[float, ...]:
        """Standard deviations of the noise-stream draws of one sample: white noise and, with drift, its increment."""
        s = self.sensors
        scales: tuple[float, ...] = (s.torque_noise_std,)
        if s.torque_drift > 0:
            scales += (s.torque_drift * math.sqrt(s.dt),)
        return scales

    def start(self, i: int, rng: np.random.Generator, n_steps: int, noise: bool) -> None:
        """Arm ``i`` starts an episode of ``n_steps`` samples: the per-episode draws (module order)."""
        s, f = self.sensors, self.faults
        self.bias[i] = 0.0
        if noise and s.mains_amplitude > 0:
            # U(0.5, 1.5) and U(0, 2π) as Generator.uniform draws them (low + range · random(): the same bits),
            # without its argument handling (a third of this method's time on the hard tier)
            self.amplitude[i] = s.mains_amplitude * (0.5 + 1.0 * rng.random())
            self.phase[i] = 0.0 + 2 * math.pi * rng.random()
        else:
            self.amplitude[i] = self.phase[i] = 0.0
        self.drift[i] = 0.0
        self.stuck_until[i] = self.dropout_until[i] = -1
        schedule: list[tuple[int, int, str, float]] = []
        if f.active:
            dt, horizon = s.dt, n_steps * s.dt
            for kind, rate, length in (
                ("dropout", f.dropout_rate, f.dropout_duration),
                ("stuck", f.stuck_rate, f.stuck_duration),
                ("bias", f.bias_jump_rate, 0.0),
            ):
                if rate <= 0:
                    continue
                count = int(rng.poisson(rate * horizon))
                if count == 0:  # (a draw of size 0 takes nothing from the generator)
                    continue
                times = sorted(rng.uniform(0.0, horizon, size=count).tolist())
                sizes = rng.normal(0.0, f.bias_jump_std, size=count).tolist() if kind == "bias" else [0.0] * count
                for t0, size in zip(times, sizes):
                    k0 = max(1, int(math.ceil(t0 / dt)))
                    schedule.append((k0, k0 + max(1, int(round(length / dt))), kind, float(size)))
            schedule.sort()
        self.schedule[i] = schedule
        self.next_fault[i] = schedule[0][0] if schedule else NO_FAULT

    def prime(self, index: Any, gamma: Any) -> None:
        """Set the filter and the delay line of the arms ``index`` at rest on ``gamma`` (N·m), step 0."""
        u = gamma + self.bias[index] + self.amplitude[index] * np.sin(self.phase[index])
        self.filtered[index] = u
        self.history[index] = np.asarray(u)[..., None] if np.ndim(u) else u

    def observed(self, raw: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The observation's torque and ``torque_fresh``: the sample-and-hold :attr:`held` and :attr:`fresh`.

        ``raw`` (the last :meth:`read`) is not needed: the channel holds its own readings.
        """
        return self.held, self.fresh

    def apply_faults(self, step: NDArray[np.int64]) -> None:
        """Start the scheduled faults due at sample ``step`` of each arm: what :meth:`read` applies first.

        Every fault of an arm's schedule (drawn at :meth:`start`) that starts at or before its
        ``step`` is taken off the schedule: a dropout extends :attr:`dropout_until`, a stuck reading
        extends :attr:`stuck_until` (a new one repeats :attr:`held`, the last reading outside a
        dropout), a bias jump adds its size (N·m) to :attr:`bias` for good. :attr:`next_fault`
        becomes the sample of the arm's next fault. With the compiled kernel, which runs the rest of
        the channel, the vector env calls it before the samples where a fault is due.

        Parameters
        ----------
        step : ndarray of int64, shape (N,)
            The sample (count of ``dt``) each arm is about to read; a step below every start, such
            as -1, leaves an arm as it is.
        """
        for i in np.flatnonzero(step >= self.next_fault).tolist():
            k = int(step[i])
            schedule = self.schedule[i]
            while schedule and schedule[0][0] <= k:
                start, end, kind, value = schedule.pop(0)
                if kind == "dropout":
                    self.dropout_until[i] = max(self.dropout_until[i], end)
                elif kind == "stuck":
                    if self.stuck_until[i] < k:  # a new stuck reading repeats the last good reading
                        self.stuck[i] = self.held[i]  # (the last is NaN when it starts in a dropout)
                    self.stuck_until[i] = max(self.stuck_until[i], end)
                else:
                    self.bias[i] += value
            self.next_fault[i] = schedule[0][0] if schedule else NO_FAULT

    def read(self, gamma: Any, step: NDArray[np.int64], draws: NDArray[np.float64], live: Any = None) -> Any:
        """The readings (N·m) of the sample ``step`` (per arm, already advanced) from the true torques ``gamma``.

        ``draws`` are the noise stream's standard normals of this sample, shape (width, N): white
        noise and, with drift, its increment; arms outside a boolean ``live`` mask keep their state
        and last reading.
        """
        if self.faults.active:
            self.apply_faults(step if live is None else np.where(live, step, -1))
        drift, filtered, history, value, held, fresh = self._sample(None, gamma, step, draws, live is not None)
        if live is None:
            self.drift, self.filtered, self.last = drift, filtered, value
            self.held, self.fresh = held, fresh
        else:
            self.drift = np.where(live, drift, self.drift)
            self.filtered = np.where(live, filtered, self.filtered)
            self.history = np.where(live[:, None], history, self.history)
            value = np.where(live, value, self.last)
            self.last = value
            self.held = np.where(live, held, self.held)
            self.fresh = np.where(live, fresh, self.fresh)
        return value

    def read_arms(self, index: NDArray[np.int64], gamma: Any, step: Any, draws: NDArray[np.float64]) -> Any:
        """:meth:`read` of the arms ``index`` alone, in place: their readings (N·m) of the samples ``step``.

        ``gamma`` and ``step`` hold one value per arm of ``index`` (or one for all of them) and
        ``draws`` has shape (width, k); the other arms' state is untouched (what :meth:`read` with
        ``live`` True at ``index`` gives them).
        """
        if self.faults.active:
            due = np.full(self.bias.size, -1, dtype=np.int64)
            due[index] = step
            self.apply_faults(due)
        drift, filtered, history, value, held, fresh = self._sample(index, gamma, step, draws, False)
        self.drift[index], self.filtered[index], self.history[index] = drift, filtered, history
        self.last[index], self.held[index], self.fresh[index] = value, held, fresh
        return value

    def _sample(
        self, index: NDArray[np.int64] | None, gamma: Any, step: Any, draws: NDArray[np.float64], copy: bool
    ) -> tuple[Any, ...]:
        """One sample of the arms ``index`` (None: all) after their faults: drift, filter, delay, noise, ADC, faults.

        Returns the new drift, filter output, delay line (written in place when ``index`` is None and
        not ``copy``), reading, held reading and ``torque_fresh``.
        """
        s = self.sensors

        def arms(values: NDArray[Any]) -> NDArray[Any]:
            return values if index is None else values[index]

        drift = arms(self.drift)
        if draws.shape[0] > 1:
            drift = drift + self.drift_scale * draws[1]
        phase, previous = arms(self.phase), arms(self.filtered)
        u = gamma + arms(self.bias) + drift + arms(self.amplitude) * np.sin(self.omega * (step * s.dt) + phase)
        filtered = previous + self.alpha * (u - previous)
        slot = step % self.size
        rows = np.arange(filtered.size)
        history = self.history[index] if index is not None else self.history.copy() if copy else self.history
        history[rows, slot] = filtered
        delayed = history[rows, (step - self.lag) % self.size]
        if self.frac:
            delayed = (1.0 - self.frac) * delayed + self.frac * history[rows, (step - self.lag - 1) % self.size]
        white = s.torque_noise_std * draws[0] if draws.shape[0] else 0.0
        value = read_torque(delayed, 0.0, white, s, np)
        if self.faults.active:
            value = np.where(step < arms(self.stuck_until), arms(self.stuck), value)
            dropout = step < arms(self.dropout_until)
            value = np.where(dropout, np.nan, value)
            held = np.where(dropout, arms(self.held), value)
            fresh = np.where(dropout, 0.0, 1.0)
        else:
            held, fresh = value, np.ones(value.shape)
        return drift, filtered, history, value, held, fresh
