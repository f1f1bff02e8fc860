"""Parameter dataclasses: defaults from Table 1, validation that names the bad field."""

import math

import pytest

from flexarm_env.params import TABLE1_PAYLOADS, LinkParams, MotorParams, SensorParams, check_mass


def test_table1_defaults_and_frequencies():
    link = LinkParams()
    assert (link.length, link.stiffness, link.damping, link.gravity) == (1.045, 2498.2, 0.2, 9.81)
    # docs/model.md: 44.6, 36.8 and 27.9 rad/s for the three payloads of Table 1.
    got = [link.natural_frequency(m) for m in TABLE1_PAYLOADS.values()]
    assert got == pytest.approx([44.6, 36.8, 27.9], abs=0.05)


@pytest.mark.parametrize(
    ("cls", "field", "value"),
    [
        (LinkParams, "length", 0.0),
        (LinkParams, "stiffness", -1.0),
        (LinkParams, "damping", -0.1),
        (LinkParams, "gravity", math.nan),
        (LinkParams, "stiffness", math.inf),
        (MotorParams, "inertia", 0.0),
        (MotorParams, "torque_limit", -5.0),
        (MotorParams, "servo_bandwidth", math.nan),
        (SensorParams, "dt", 0.0),
        (SensorParams, "dt", -1e-3),
        (SensorParams, "torque_noise_std", -0.1),
        (SensorParams, "encoder_counts", 100.5),
    ],
)
def test_bad_values_raise_naming_the_field(cls, field, value):
    with pytest.raises(ValueError, match=field):
        cls(**{field: value})


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, "heavy", None])
def test_bad_mass(bad):
    with pytest.raises(ValueError, match="payload"):
        check_mass(bad)


def test_servo_gains_and_sensor_resolution():
    motor = MotorParams()
    assert motor.kp == pytest.approx(motor.inertia * motor.servo_bandwidth**2)
    assert motor.kd == pytest.approx(2 * motor.servo_damping * motor.inertia * motor.servo_bandwidth)
    assert motor.ki == pytest.approx(motor.kp / motor.servo_integral_time)
    assert MotorParams(servo_integral_time=0.0).ki == 0.0
    sensors = SensorParams()
    assert sensors.encoder_resolution == pytest.approx(2 * math.pi / 20000)
    assert sensors.torque_lsb == pytest.approx(100.0 / 65536)
    quiet = sensors.noiseless()
    assert (quiet.torque_noise_std, quiet.torque_bias_std, quiet.quantize) == (0.0, 0.0, False)
