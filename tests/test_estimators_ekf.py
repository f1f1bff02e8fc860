"""The EKF on the rig's exp2 data: its end error is the quantization it reports, not a bias.

``flexarm table2`` shows the EKF ending exp2 about -2.4 / -3.1 / +0.5 % off for m1 / m2 / m3
with the same sign for every seed. The cause, measured: the encoder quantization of θm (0.314
mrad per count). Quantizing the noise-free servo recording alone reproduces those numbers; a
white dither of the same variance, or the noise and bias without quantization, leave 0.3 % at
most. The quantization error is set by the trajectory (hence the same for every seed) and is not
white while the arm slows down, and exp2 ends at rest pointing up, where nothing identifies m, so
the random walk on m lets the estimate drift after the last motion. The filter knows this: its own
standard deviation of m at the end is 3.4 / 2.6 / 1.3 %, and the errors lie inside it. These
tests check that consistency, with the 3-sigma bound of a Gaussian error (99.7 %).
"""

import math

import numpy as np
import pytest
from _estimator_cases import noisy

import estimators


@pytest.mark.parametrize("payload", ["m1", "m2", "m3"])
def test_ekf_on_noisy_exp2_stays_within_its_own_three_sigma(payload):
    rec = noisy("exp2", payload)
    est = estimators.make("ekf")
    err = np.empty(rec.t.size)
    sigma = np.empty(rec.t.size)
    for k, (t, th, g) in enumerate(zip(rec.t.tolist(), rec.theta_m.tolist(), rec.torque.tolist())):
        err[k] = est.update(t, th, g).mass - rec.payload[k]
        sigma[k] = math.sqrt(est.P[2, 2])
    z = np.abs(err) / sigma
    late = rec.t > 1.0  # after the prior (2 ± 1 kg) has been replaced by data
    assert z[-1] < 3.0
    assert np.mean(z[late] < 3.0) > 0.997
    # and it is not consistent by claiming to know nothing: valid (sigma <= max_mass_std) at the end
    assert est.estimate.valid and sigma[-1] <= est.max_mass_std
