"""Frozen, validated parameter sets of the rig: link, motor/drive and sensors.

Every value is in SI units. The link figures are the paper's Table 1; the motor,
drive and sensor figures are documented assumptions (the paper gives none), all
configurable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

#: Payload masses of the paper's Table 1 (kg), by name.
TABLE1_PAYLOADS: dict[str, float] = {"m1": 1.150, "m2": 1.690, "m3": 2.930}
#: Most assumed modes of the massive beam.
MAX_MODES = 8


def check_fields(
    obj: object,
    positive: tuple[str, ...] = (),
    nonnegative: tuple[str, ...] = (),
    whole: tuple[str, ...] = (),
    flags: tuple[str, ...] = (),
    infinite_ok: tuple[str, ...] = (),
    optional: tuple[str, ...] = (),
    skip: tuple[str, ...] = (),
) -> None:
    """Raise ValueError naming the first field of ``obj`` that is not a valid number.

    Every field must be a real number (``bool`` is not one) unless it is named in ``flags``
    (then it must be a ``bool``); it must be finite unless named in ``infinite_ok`` (then
    ``+inf`` is allowed), whole if named in ``whole``, and > 0 or >= 0 if named in ``positive``
    or ``nonnegative``. A field named in ``optional`` may also be None; one named in ``skip`` is
    not checked here (the caller checks it).
    """
    name_of = type(obj).__name__
    for f in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if f.name in skip or (f.name in optional and value is None):
            continue
        if f.name in flags:
            if not isinstance(value, bool):
                raise ValueError(f"{name_of}.{f.name} must be True or False, got {value!r}")
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{name_of}.{f.name} must be a number, got {value!r}")
        if math.isnan(value) or (math.isinf(value) and not (f.name in infinite_ok and value > 0)):
            raise ValueError(f"{name_of}.{f.name} must be finite, got {value!r}")
        if f.name in whole and int(value) != value:
            raise ValueError(f"{name_of}.{f.name} must be a whole number, got {value!r}")
        if f.name in positive and value <= 0:
            raise ValueError(f"{name_of}.{f.name} must be > 0, got {value!r}")
        if f.name in nonnegative and value < 0:
            raise ValueError(f"{name_of}.{f.name} must be >= 0, got {value!r}")


def check_mass(mass: Any, name: str = "payload") -> float:
    """Return ``mass`` as a float, or raise ValueError if it is not finite and > 0 (kg)."""
    try:
        value = float(mass)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number in kg, got {mass!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite mass > 0 kg, got {mass!r}")
    return value


@dataclass(frozen=True)
class LinkParams:
    """The flexible link of paper eq. (1), Table 1.

    Parameters
    ----------
    length : float
        Beam length ``l`` (m).
    stiffness : float
        Rotational stiffness ``c`` (N·m/rad).
    damping : float
        Viscous damping ``ν`` (N·m·s/rad).
    gravity : float
        Gravitational acceleration ``g`` (m/s²); 0 gives a horizontal arm.
    beam_mass : float
        Mass of the beam itself ``Mb`` (kg), uniformly distributed; 0 is the paper's massless
        beam (eq. 1). With ``Mb > 0`` the link is an Euler–Bernoulli beam by assumed modes
        (:mod:`flexarm_env.beam`), with ``c = 3EI/l`` kept as the paper's rotational stiffness.
    n_modes : int
        Assumed modes of the massive beam (>= 1): the static tip-load shape plus
        ``n_modes − 1`` clamped–pinned modes (only used when ``beam_mass > 0``).
    mode_damping : float
        Damping ratio of the beam's higher modes (dimensionless; only with ``beam_mass > 0``).
        The first mode keeps the paper's ``ν``.
    """

    length: float = 1.045
    stiffness: float = 2498.2
    damping: float = 0.2
    gravity: float = 9.81
    beam_mass: float = 0.0
    n_modes: int = 3
    mode_damping: float = 0.01

    def __post_init__(self) -> None:
        check_fields(
            self,
            positive=("length", "stiffness", "n_modes"),
            nonnegative=("damping", "gravity", "beam_mass", "mode_damping"),
            whole=("n_modes",),
        )
        if self.n_modes > MAX_MODES:
            raise ValueError(f"LinkParams.n_modes must be <= {MAX_MODES}, got {self.n_modes!r}")
        if self.gravity * self.beam_mass * self.length / 2 >= self.stiffness:
            raise ValueError(
                f"LinkParams.beam_mass {self.beam_mass!r} kg is too heavy for stiffness {self.stiffness!r}"
            )

    @property
    def lumped(self) -> bool:
        """True for the paper's massless beam (eq. 1), False for the beam with mass."""
        return self.beam_mass == 0.0

    @property
    def flexural_rigidity(self) -> float:
        """``EI = c l / 3`` (N·m²), from the paper's eq. (2)."""
        return self.stiffness * self.length / 3.0

    def natural_frequency(self, mass: float) -> float:
        """Clamped-base natural frequency ``sqrt(c / (m l²))`` (rad/s), gravity ignored."""
        m = check_mass(mass)
        return math.sqrt(self.stiffness / (m * self.length**2))


@dataclass(frozen=True)
class MotorParams:
    """Actuator reflected to the link side and its position drive (documented assumptions).

    ``J θm'' + B θm' + τc·tanh(θm'/ωc) = u − Γ`` with ``|u| ≤ u_max``. The drive (the
    paper's Maxon EPOS) is a discrete PID position loop running at the sensor sample
    period with acceleration and velocity feed-forward of the reference.

    Parameters
    ----------
    inertia : float
        Reflected rotor and gear inertia ``J`` (kg·m²). Assumed: a Maxon DC motor behind
        a ~1:160 gear reflects about 0.5 kg·m² to the link side.
    viscous : float
        Viscous friction ``B`` (N·m·s/rad).
    coulomb : float
        Coulomb friction ``τc`` (N·m).
    coulomb_velocity : float
        Regularisation velocity ``ωc`` of the Coulomb term (rad/s): ``sign`` is replaced by
        ``tanh(θm'/ωc)`` so that RK4 stays well posed at rest.
    torque_limit : float
        Drive torque limit ``u_max`` (N·m), link side.
    servo_bandwidth : float
        Position-loop natural frequency ``ωs`` (rad/s): ``Kp = J ωs²``.
    servo_damping : float
        Position-loop damping ratio ``ζs``: ``Kd = 2 ζs J ωs``.
    servo_integral_time : float
        Integral time ``Ti`` (s): ``Ki = Kp / Ti``; 0 disables the integrator.
    backlash : float
        Total width of the gear's dead zone between the motor and the link base (rad); 0 is a
        rigid gear (the paper's model). With backlash the drive still closes its loop on the
        motor side, and the outer encoder reads the link base.
    gear_stiffness : float
        Contact stiffness of the gear teeth outside the dead zone (N·m/rad, link side).
    gear_damping : float
        Contact damping of the gear teeth (N·m·s/rad); the contact never pulls.
    hub_inertia : float
        Inertia of the link side of the gear (output shaft, clamp, strain-gauge hub) about the
        axis (kg·m²); with a rigid gear it simply adds to ``inertia``.
    """

    inertia: float = 0.5
    viscous: float = 0.5
    coulomb: float = 0.3
    coulomb_velocity: float = 0.01
    torque_limit: float = 80.0
    servo_bandwidth: float = 2 * math.pi * 40.0
    servo_damping: float = 0.8
    servo_integral_time: float = 0.5
    backlash: float = 0.0
    gear_stiffness: float = 2.0e4
    gear_damping: float = 5.0
    hub_inertia: float = 0.0

    def __post_init__(self) -> None:
        check_fields(
            self,
            positive=("inertia", "coulomb_velocity", "torque_limit", "servo_bandwidth", "gear_stiffness"),
            nonnegative=(
                "viscous",
                "coulomb",
                "servo_damping",
                "servo_integral_time",
                "backlash",
                "gear_damping",
                "hub_inertia",
            ),
        )

    @property
    def kp(self) -> float:
        """Position gain ``Kp`` (N·m/rad)."""
        return self.inertia * self.servo_bandwidth**2

    @property
    def kd(self) -> float:
        """Velocity gain ``Kd`` (N·m·s/rad)."""
        return 2.0 * self.servo_damping * self.inertia * self.servo_bandwidth

    @property
    def ki(self) -> float:
        """Integral gain ``Ki`` (N·m/(rad·s)); 0 without integrator."""
        return self.kp / self.servo_integral_time if self.servo_integral_time > 0 else 0.0


@dataclass(frozen=True)
class SensorParams:
    """The rig's sensors and their sample period (documented assumptions).

    Parameters
    ----------
    dt : float
        Sample period (s) of the acquisition (the paper's PXI) and of the drive loop.
    encoder_counts : int
        Counts per revolution of the outer (link-side) encoder: a 5000-line incremental
        encoder read in quadrature gives 20000, i.e. 0.314 mrad per count.
    torque_noise_std : float
        White noise of the strain-gauge channel (N·m, one sigma): about 0.05 % of the
        full scale, typical of a bridge amplifier at 1 kHz bandwidth.
    torque_bias_std : float
        Residual offset after taring, drawn once per episode (N·m, one sigma).
    torque_full_scale : float
        Strain-gauge channel range ``±full_scale`` (N·m); readings saturate there.
    adc_bits : int
        Resolution of the ADC over the full range (16 bits: 1.5 mN·m per LSB at ±50 N·m).
    rate_filter_tau : float
        Time constant (s) of the first-order filter on the encoder's backward difference
        that gives the observed motor rate.
    quantize : bool
        Quantize the encoder and the ADC (True on the rig).
    torque_drift : float
        Tare drift of the strain-gauge channel, a random walk (N·m/√s); 0 for none.
    mains_amplitude : float
        Mains pickup on the strain-gauge channel (N·m): a sine at ``mains_frequency`` whose
        amplitude is drawn per episode uniformly in ``[0.5, 1.5]`` times this, and its phase
        uniformly; 0 for none.
    mains_frequency : float
        Frequency of the mains pickup (Hz).
    torque_bandwidth : float
        Bandwidth of the bridge amplifier (Hz): a first-order low-pass, discretized exactly for
        a signal held over each sample; ``inf`` for none.
    torque_delay : float
        Delay of the torque sample after the encoder sample (s), interpolated linearly between
        samples; 0 for none.
    """

    dt: float = 1e-3
    encoder_counts: int = 20000
    torque_noise_std: float = 0.025
    torque_bias_std: float = 0.01
    torque_full_scale: float = 50.0
    adc_bits: int = 16
    rate_filter_tau: float = 0.005
    quantize: bool = True
    torque_drift: float = 0.0
    mains_amplitude: float = 0.0
    mains_frequency: float = 50.0
    torque_bandwidth: float = math.inf
    torque_delay: float = 0.0

    def __post_init__(self) -> None:
        check_fields(
            self,
            positive=("dt", "encoder_counts", "torque_full_scale", "adc_bits", "mains_frequency", "torque_bandwidth"),
            nonnegative=(
                "torque_noise_std",
                "torque_bias_std",
                "rate_filter_tau",
                "torque_drift",
                "mains_amplitude",
                "torque_delay",
            ),
            whole=("encoder_counts", "adc_bits"),
            flags=("quantize",),
            infinite_ok=("torque_bandwidth",),
        )
        if not 1 <= self.adc_bits <= 32:
            raise ValueError(f"SensorParams.adc_bits must be between 1 and 32, got {self.adc_bits!r}")
        if self.encoder_counts > 2**32:
            raise ValueError(f"SensorParams.encoder_counts must be <= 2**32, got {self.encoder_counts!r}")
        if self.torque_delay > 100 * self.dt:
            raise ValueError(f"SensorParams.torque_delay must be <= 100 samples (s), got {self.torque_delay!r}")

    @property
    def ideal_channel(self) -> bool:
        """True for the paper tier's strain-gauge channel: white noise, bias, ADC, nothing else."""
        return (
            self.torque_drift == 0.0
            and self.mains_amplitude == 0.0
            and math.isinf(self.torque_bandwidth)
            and self.torque_delay == 0.0
        )

    @property
    def encoder_resolution(self) -> float:
        """Angle of one encoder count (rad)."""
        return 2.0 * math.pi / self.encoder_counts

    @property
    def torque_lsb(self) -> float:
        """Torque of one ADC step (N·m)."""
        return 2.0 * self.torque_full_scale / 2**self.adc_bits

    def noiseless(self) -> SensorParams:
        """The same sensors with every random error and the quantization off (ideal readings).

        The amplifier's bandwidth and the delay are deterministic and stay.
        """
        return replace(
            self, torque_noise_std=0.0, torque_bias_std=0.0, quantize=False, torque_drift=0.0, mains_amplitude=0.0
        )


@dataclass(frozen=True)
class FaultParams:
    """Sensor faults of the ``hard`` tier, on the strain-gauge channel; all off by default.

    Each kind of fault starts at the times of a Poisson process drawn per episode.

    Parameters
    ----------
    dropout_rate : float
        Dropouts per second: the torque sample is NaN (lost) for ``dropout_duration``.
    dropout_duration : float
        Length of a dropout (s), at least one sample.
    stuck_rate : float
        Stuck readings per second: the reading repeats its last value for ``stuck_duration``.
    stuck_duration : float
        Length of a stuck reading (s).
    bias_jump_rate : float
        Bias jumps per second: the channel's offset changes by ``N(0, bias_jump_std²)`` for good.
    bias_jump_std : float
        Size of a bias jump (N·m, one sigma).
    """

    dropout_rate: float = 0.0
    dropout_duration: float = 0.005
    stuck_rate: float = 0.0
    stuck_duration: float = 0.05
    bias_jump_rate: float = 0.0
    bias_jump_std: float = 0.2

    def __post_init__(self) -> None:
        check_fields(
            self,
            positive=("dropout_duration", "stuck_duration"),
            nonnegative=("dropout_rate", "stuck_rate", "bias_jump_rate", "bias_jump_std"),
        )
        for name in ("dropout_rate", "stuck_rate", "bias_jump_rate"):
            if getattr(self, name) > 100.0:
                raise ValueError(f"FaultParams.{name} must be <= 100 per second, got {getattr(self, name)!r}")

    @property
    def active(self) -> bool:
        """True if any fault can happen."""
        return self.dropout_rate > 0 or self.stuck_rate > 0 or self.bias_jump_rate > 0


@dataclass(frozen=True)
class RewardParams:
    """Weights and scales of the per-step reward (see :class:`flexarm_env.env.FlexArmEnv`, Rewards).

    Parameters
    ----------
    tracking, vibration, effort : float
        Weights of the tip-tracking, tip-vibration and effort terms (>= 0).
    tracking_scale : float
        Tip error that costs 1 (rad).
    vibration_scale : float
        Deflection rate that costs 1 (rad/s).
    """

    tracking: float = 1.0
    vibration: float = 0.1
    effort: float = 0.01
    tracking_scale: float = 0.01
    vibration_scale: float = 0.1

    def __post_init__(self) -> None:
        check_fields(
            self, positive=("tracking_scale", "vibration_scale"), nonnegative=("tracking", "vibration", "effort")
        )
