"""The EKF: log-mass state, the tare-bias state, its own uncertainty on the rig's data."""

import math

import numpy as np
import pytest
from _estimator_cases import NOISE_FREE, exact, noisy

import estimators
from estimators.ekf import EKFTuning


@pytest.mark.parametrize("payload", ["m1", "m2", "m3"])
def test_ekf_on_noisy_exp2_stays_within_its_own_three_sigma(payload):
    rec = noisy("exp2", payload)
    s = estimators.run(estimators.make("ekf"), rec.t, rec.theta_m, rec.torque)
    z = np.abs(s.mass - rec.payload) / s.std
    late = s.valid & (rec.t > 1.0)
    assert late.mean() > 0.85
    assert np.mean(z[late] < 3.0) > 0.997
    assert s.valid[-1] and z[-1] < 3.0 and abs(s.mass[-1] / rec.payload[-1] - 1) < 0.01


def test_the_mass_state_is_its_logarithm_and_std_its_first_order_error():
    rec = exact("exp3", "m2")
    ekf = estimators.make("ekf", **NOISE_FREE)
    for k in range(150):
        e = ekf.update(rec.t[k], rec.theta_m[k], rec.torque[k])
    assert ekf.mass == pytest.approx(math.exp(ekf.x[2]))
    assert e.std == pytest.approx(ekf.mass * math.sqrt(ekf.P[2, 2]))
    assert e.valid and abs(e.mass / 1.69 - 1) < 1e-3


def test_the_tare_bias_is_estimated_where_gravity_changes():
    # exp2 swings between 45° and 90°: m g l cos θ and a constant offset separate.
    rec = noisy("exp2", "m2", seed=3)
    bias = float(np.mean(rec.torque - rec.torque_true))
    ekf = estimators.make("ekf")
    estimators.run(ekf, rec.t, rec.theta_m, rec.torque)
    sigma_b = math.sqrt(ekf.P[ekf.i_bias, ekf.i_bias])
    assert sigma_b < 0.5 * ekf.torque_bias_std  # learnt from the data
    assert abs(ekf.x[ekf.i_bias] - bias) < 3 * sigma_b


def test_bad_arguments_name_the_value():
    with pytest.raises(ValueError, match="mass_prior"):
        EKFTuning(mass_prior=2000.0)
    with pytest.raises(ValueError, match="max_mass"):
        EKFTuning(min_mass=2.0, max_mass=1.0)
    with pytest.raises(ValueError, match="jacobian"):
        EKFTuning(jacobian="complex-step")
