"""The model-error term of the paper's massless estimators on a beam with mass (:mod:`estimators.base`).

Against theory: the term is half the gap ``(1/2 − α) Mb`` between the static and the first mode's
mass, ``α`` from the clamped beam's frequency equation; on the exact beam every valid estimate of
the one-mass fit lies within two of it; it leaves the fit and ``valid`` as they are and only
widens ``std``, in quadrature, online and offline alike; the paper tier (no beam mass) has none.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
from _estimator_cases import NOISE_FREE

import estimators
from estimators.base import model_error_std
from flexarm_env import presets, record
from flexarm_env.params import LinkParams
from flexarm_env.recording import Recording

RIG = presets.get("rig")
MB = RIG.link.beam_mass  # 0.30 kg
NAMES = ("algebraic", "rls", "ekf")


@cache
def _noise_free_rig() -> Recording:
    return record("exp1", payload="m2", preset="rig", noise=False)


def test_the_term_is_half_the_gap_between_the_static_and_the_dynamic_mass():
    # λ1 = 1.8751 of the clamped-free beam: α = 3/λ1⁴ = 0.24267, so (1/2 − α) Mb / 2 = 0.0386 kg at 0.3 kg
    alpha = 3.0 / 1.8751040687119611**4
    assert model_error_std(MB) == pytest.approx(0.5 * (0.5 - alpha) * MB, rel=1e-12)
    assert model_error_std(MB) == pytest.approx(0.0386, abs=1e-4)
    assert model_error_std(0.0) == 0.0
    for name in NAMES:
        assert estimators.make(name).model_error_std == 0.0
        assert estimators.make(name, link=RIG.link).model_error_std == model_error_std(MB)
        assert estimators.make(name, model=RIG).model_error_std == 0.0  # the model knows the beam


@pytest.mark.parametrize("name", NAMES)
def test_on_the_exact_beam_two_terms_span_the_one_mass_fits_error(name):
    # Noise-free rig exp1: every valid estimate of the massless fit lies within 2 model-error terms
    # of the static payload (the fit reads between M + α Mb and M + Mb/2, module doc of
    # estimators.base; measured: at most 0.068 kg low, the bound is 0.077 kg).
    rec = _noise_free_rig()
    m = float(rec.payload[-1])
    s = estimators.run(estimators.make(name, link=RIG.link, **NOISE_FREE), rec.t, rec.theta_m, rec.torque)
    assert s.valid.mean() > 0.5
    err = np.abs(s.mass - m)[s.valid]
    assert np.max(err) <= 2.0 * model_error_std(MB)
    assert np.all(np.abs(s.mass - m)[s.valid] <= 2.0 * s.std[s.valid])


@pytest.mark.parametrize("name", NAMES)
def test_the_term_widens_std_in_quadrature_and_leaves_the_fit_and_valid_alone(name):
    # One noisy rig recording: with and without the beam's mass in the link, the same masses and
    # flags; std and raw_std are the massless ones with the term added in quadrature.
    rec = record("exp2", payload="m1", seed=3, preset="rig")
    bare = estimators.run(estimators.make(name, link=LinkParams()), rec.t, rec.theta_m, rec.torque)
    est = estimators.make(name, link=RIG.link)
    s = estimators.run(est, rec.t, rec.theta_m, rec.torque)
    assert s.valid.mean() > 0.5
    term = model_error_std(MB)
    for field in ("mass", "raw_mass", "damping"):
        np.testing.assert_array_equal(getattr(s, field), getattr(bare, field), err_msg=field)
    for field in ("valid", "rejected", "reset", "alarm"):
        np.testing.assert_array_equal(getattr(s, field), getattr(bare, field), err_msg=field)
    np.testing.assert_allclose(s.std, np.hypot(bare.std, term), rtol=1e-12)
    np.testing.assert_allclose(s.raw_std, np.hypot(bare.raw_std, term), rtol=1e-12)
    assert est.estimate.std == pytest.approx(float(s.std[-1]), rel=1e-12)


def test_the_offline_path_adds_the_same_term_as_the_online_loop():
    rec = record("exp1", payload="m3", seed=5, preset="rig")
    est = estimators.make("algebraic", link=RIG.link)
    offline = estimators.run(est, rec.t, rec.theta_m, rec.torque)
    last_offline = est.estimate
    online = estimators.run(est, rec.t, rec.theta_m, rec.torque, vectorized=False)
    assert online.valid.any()
    for field in ("std", "raw_std", "mass"):
        np.testing.assert_allclose(getattr(offline, field), getattr(online, field), rtol=1e-9, err_msg=field)
    assert math.isclose(last_offline.std, est.estimate.std, rel_tol=1e-9)


def test_from_spec_gives_the_massless_estimators_the_tiers_link():
    for tier in ("paper", "rig"):
        config = presets.get(tier)
        est = estimators.from_spec("ekf", config)
        assert est.link == config.link and not est.model_aware
        assert est.model_error_std == model_error_std(config.link.beam_mass)
    assert estimators.from_spec("rls", RIG, link=LinkParams()).model_error_std == 0.0  # an explicit link wins
