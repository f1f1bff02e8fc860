"""Frozen, validated parameter sets of the rig: link, motor/drive and sensors.

Every value is in SI units. The link figures are the paper's Table 1; the motor,
drive and sensor figures are documented assumptions (the paper gives none), all
configurable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

#: Payload masses of the paper's Table 1 (kg), by name.
TABLE1_PAYLOADS: dict[str, float] = {"m1": 1.150, "m2": 1.690, "m3": 2.930}


def _check(obj: object, positive: tuple[str, ...] = (), nonnegative: tuple[str, ...] = ()) -> None:
    """Raise ValueError naming the first non-finite, non-positive or negative field."""
    for f in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            continue
        if not math.isfinite(value):
            raise ValueError(f"{type(obj).__name__}.{f.name} must be finite, got {value!r}")
        if f.name in positive and value <= 0:
            raise ValueError(f"{type(obj).__name__}.{f.name} must be > 0, got {value!r}")
        if f.name in nonnegative and value < 0:
            raise ValueError(f"{type(obj).__name__}.{f.name} must be >= 0, got {value!r}")


def check_mass(mass: float, name: str = "payload") -> float:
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
    """

    length: float = 1.045
    stiffness: float = 2498.2
    damping: float = 0.2
    gravity: float = 9.81

    def __post_init__(self) -> None:
        _check(self, positive=("length", "stiffness"), nonnegative=("damping", "gravity"))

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
    """

    inertia: float = 0.5
    viscous: float = 0.5
    coulomb: float = 0.3
    coulomb_velocity: float = 0.01
    torque_limit: float = 80.0
    servo_bandwidth: float = 2 * math.pi * 40.0
    servo_damping: float = 0.8
    servo_integral_time: float = 0.5

    def __post_init__(self) -> None:
        _check(
            self,
            positive=("inertia", "coulomb_velocity", "torque_limit", "servo_bandwidth"),
            nonnegative=("viscous", "coulomb", "servo_damping", "servo_integral_time"),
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
    """

    dt: float = 1e-3
    encoder_counts: int = 20000
    torque_noise_std: float = 0.025
    torque_bias_std: float = 0.01
    torque_full_scale: float = 50.0
    adc_bits: int = 16
    rate_filter_tau: float = 0.005
    quantize: bool = True

    def __post_init__(self) -> None:
        _check(
            self,
            positive=("dt", "encoder_counts", "torque_full_scale", "adc_bits"),
            nonnegative=("torque_noise_std", "torque_bias_std", "rate_filter_tau"),
        )
        for name in ("encoder_counts", "adc_bits"):
            value = getattr(self, name)
            if int(value) != value:
                raise ValueError(f"SensorParams.{name} must be a whole number, got {value!r}")

    @property
    def encoder_resolution(self) -> float:
        """Angle of one encoder count (rad)."""
        return 2.0 * math.pi / self.encoder_counts

    @property
    def torque_lsb(self) -> float:
        """Torque of one ADC step (N·m)."""
        return 2.0 * self.torque_full_scale / 2**self.adc_bits

    def noiseless(self) -> SensorParams:
        """The same sensors with noise, bias and quantization off (ideal readings)."""
        return replace(self, torque_noise_std=0.0, torque_bias_std=0.0, quantize=False)
