"""RLS's validity at the start of a recording: no warmup while the recording has rested since it.

Against theory and the bound: the state-variable filter starts at rest on the first sample, so
while the arm rests there the regression is the static weighing ``Γ = m g l cos θ`` and exact;
the fit is then valid as soon as its ``std`` is 2 % of the payload, within 3× of the Cramér–Rao
bound's time (issue 21, item 6) on exp3 (at rest and horizontal until the hit at 0.2 s). A
recording that starts in motion waits the warmup, as after a reset.
"""

from __future__ import annotations

import numpy as np
import pytest

import estimators
from estimators.bound import mass_std_bound, time_to_relative
from estimators.rls import REST_TORQUE_SIGMAS, rested_since_start
from flexarm_env import presets, record


def test_rest_is_one_encoder_count_and_the_torque_within_its_noise():
    first, res, sigma = (0.3, 12.0), 1e-3, 0.02
    assert rested_since_start(0.3 + res, 12.0 - REST_TORQUE_SIGMAS * sigma, first, res, sigma)
    assert not rested_since_start(0.3 + 1.01 * res, 12.0, first, res, sigma)
    assert not rested_since_start(0.3, 12.0 + 1.01 * REST_TORQUE_SIGMAS * sigma, first, res, sigma)


@pytest.mark.parametrize(("tier", "payload", "spec"), [("paper", "m2", "rls"), ("rig", "m3", "rls+model")])
def test_at_rest_from_the_start_the_fit_is_valid_within_3x_of_the_bound(tier, payload, spec):
    config = presets.get(tier)
    rec = record("exp3", payload=payload, seed=0, preset=tier)
    est = estimators.from_spec(spec, config)
    s = estimators.run(est, rec.t, rec.theta_m, rec.torque)
    m = float(rec.payload[0])
    bound_t = time_to_relative(rec.t, mass_std_bound(rec, config), rec.payload, rel=0.02)
    valid_t = time_to_relative(rec.t, np.where(s.valid, s.std, np.inf), s.mass, rel=0.02)
    assert bound_t <= rec.dt  # the bound allows 2 % from the first samples, at rest and horizontal
    assert valid_t <= 3 * rec.dt, valid_t  # measured: 1 ms (it was 0.2 s, the warmup, before)
    rest = (rec.t < 0.2) & s.valid  # before the hit: the static weighing, within its std
    assert rest.sum() > 190
    z = (s.mass[rest] - m) / s.std[rest]
    assert np.all(np.abs(z) <= 3.0), np.max(np.abs(z))


def test_a_recording_that_starts_in_motion_waits_the_warmup():
    # exp2 from 3 s, in the middle of a move: the filter's rest start is wrong until it has
    # forgotten it, so no valid estimate before the warmup (measured without the rule: valid at
    # 1 ms and more than 3 std and 5 % off for 0.2 s).
    rec = record("exp2", payload="m1", seed=5)
    k0 = int(round(3.0 / rec.dt))
    t, th, g = rec.t[k0:], rec.theta_m[k0:], rec.torque[k0:]
    assert abs(th[5] - th[0]) > 5 * presets.get("paper").sensors.encoder_resolution  # it moves
    est = estimators.make("rls")
    s = estimators.run(est, t, th, g)
    warmup = est.tuning.warmup
    assert not s.valid[t - t[0] < warmup - 1e-9].any()
    assert s.valid[t - t[0] >= warmup].any()
