"""Model mismatch: the plant's stiffness ``c`` off by ±3 % from Table 1's, which every estimator assumes.

Theory (docs/estimators.md, "Model mismatch"). With the plant's ``c_p = (1 + δ) c``, eq. (4) with
the assumed ``c`` gives ``θ̂ = θm − Γ/c = θt − δ Γ / c_p``. Two limits bound the relative bias
``b = m̂/m − 1`` of a fit of eq. (5) on such data:

- at rest, gravity alone: ``Γ = m g l cos θt = m̂ g l cos θ̂`` gives ``b ≈ −δ m g l sin θt / c_p``;
- a free oscillation, the motor held: ``θ̂ − θ_eq = (1 + δ)(θt − θ_eq)``, so the fitted inertia
  is ``m/(1 + δ)`` and ``b = −δ/(1 + δ)``.

Any fit mixes the two, so ``b`` has the sign of ``−δ`` and ``|b| <= |δ|/(1 + δ)``. Exp1 ends with
1 s at rest at 45°; the algebraic estimate then matches the gravity limit.

``python tests/test_estimators_mismatch.py`` prints the table of measured biases (the MEASURED
values below and in docs/estimators.md).
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

import estimators
from flexarm_env.params import LinkParams
from flexarm_env.recording import Recording, record_batch

TABLE1 = LinkParams()  # what the estimators assume (their default link)
CASES = tuple((s, p) for s in ("exp1", "exp2") for p in ("m1", "m2", "m3"))
DELTAS = (0.03, -0.03)
NAMES = ("algebraic", "rls", "ekf")

#: Measured ``b(δ) − b(0)`` (%, the last sample's estimate; exact model: ideal motor, no sensor noise)
#: for δ = +3 % and −3 %, by ``python tests/test_estimators_mismatch.py``.
MEASURED: dict[str, dict[tuple[str, str], tuple[float, float]]] = {
    "algebraic": {
        ("exp1", "m1"): (-0.0097, +0.0103),
        ("exp1", "m2"): (-0.0142, +0.0151),
        ("exp1", "m3"): (-0.0245, +0.0263),
        ("exp2", "m1"): (-0.0359, +0.0225),
        ("exp2", "m2"): (-0.0658, +0.0181),
        ("exp2", "m3"): (-0.1103, +0.0742),
    },
    "rls": {
        ("exp1", "m1"): (-0.0096, +0.0110),
        ("exp1", "m2"): (-0.0153, +0.0148),
        ("exp1", "m3"): (-0.0202, +0.0249),
        ("exp2", "m1"): (-1.7966, +0.3139),
        ("exp2", "m2"): (-0.5135, +2.2842),
        ("exp2", "m3"): (-0.5774, +0.8290),
    },
    "ekf": {
        ("exp1", "m1"): (-0.0145, +0.0155),
        ("exp1", "m2"): (-0.0210, +0.0223),
        ("exp1", "m3"): (-0.0344, +0.0371),
        ("exp2", "m1"): (-0.5117, +0.0912),
        ("exp2", "m2"): (-0.0858, +0.8989),
        ("exp2", "m3"): (-0.1689, +0.3133),
    },
}
#: The stated margin around a documented value: 10 % of it plus 0.002 percentage points (the data
#: are noise-free and deterministic; the margin allows rounding and small changes of the plant's
#: numerics, not a different bias).
REL_MARGIN, ABS_MARGIN = 0.10, 0.002


@cache
def recordings(delta: float) -> dict[tuple[str, str], Recording]:
    """Exact-model recordings (ideal motor, no sensor noise) of the plant with ``c (1 + δ)``."""
    link = LinkParams(stiffness=TABLE1.stiffness * (1.0 + delta))
    recs = record_batch([(s, p, None) for s, p in CASES], motor="ideal", noise=False, link=link)
    return dict(zip(CASES, recs))


@cache
def final_bias(name: str, delta: float) -> dict[tuple[str, str], tuple[float, bool]]:
    """``m̂/m − 1`` of the last sample (Table 1's link assumed) and whether it is valid."""
    out = {}
    for case, rec in recordings(delta).items():
        s = estimators.run(estimators.make(name), rec.t, rec.theta_m, rec.torque)
        out[case] = (float(s.mass[-1] / rec.payload[-1] - 1.0), bool(s.valid[-1]))
    return out


def mismatch_bias(name: str, delta: float) -> dict[tuple[str, str], float]:
    """The bias the mismatch adds: ``b(δ) − b(0)``."""
    nominal = final_bias(name, 0.0)
    return {case: b - nominal[case][0] for case, (b, _) in final_bias(name, delta).items()}


@pytest.mark.parametrize("name", NAMES)
def test_stiffness_mismatch_bias_is_within_theory_and_as_documented(name: str) -> None:
    for case, (b0, valid) in final_bias(name, 0.0).items():
        assert valid and abs(b0) < 1e-4, (case, b0)  # the exact model: no bias (measured <= 0.0072 %)
    for k, delta in enumerate(DELTAS):
        assert all(valid for _, valid in final_bias(name, delta).values())
        for case, b in mismatch_bias(name, delta).items():
            # theory: the sign of −δ, at most the free oscillation's |δ| / (1 + δ)
            assert b * delta < 0 and abs(b) <= abs(delta) / (1.0 + delta), (case, delta, b)
            documented = MEASURED[name][case][k]
            assert abs(100 * b - documented) <= REL_MARGIN * abs(documented) + ABS_MARGIN, (case, delta, 100 * b)


def test_algebraic_bias_at_rest_is_the_gravity_limit() -> None:
    """Exp1 ends with 1 s at rest: ``b = −δ m g l sin θt / c_p`` (measured within 1 %)."""
    for delta in DELTAS:
        c_p = TABLE1.stiffness * (1.0 + delta)
        for case, b in mismatch_bias("algebraic", delta).items():
            if case[0] != "exp1":
                continue
            rec = recordings(delta)[case]
            m, theta = rec.payload[-1], rec.theta_t[-1]
            theory = -delta * m * TABLE1.gravity * TABLE1.length * math.sin(theta) / c_p
            assert b == pytest.approx(theory, rel=0.05), (case, delta)


if __name__ == "__main__":
    print("| estimator | case | b(0) | δ = +3 % | δ = −3 % | gravity limit +3 % / −3 % |")
    print("|---|---|---|---|---|---|")
    for est_name in NAMES:
        for case in CASES:
            row = [f"{100 * mismatch_bias(est_name, d)[case]:+.4f} %" for d in DELTAS]
            grav = []
            for d in DELTAS:
                rec = recordings(d)[case]
                c_p = TABLE1.stiffness * (1.0 + d)
                g = -d * rec.payload[-1] * TABLE1.gravity * TABLE1.length * np.sin(rec.theta_t[-1]) / c_p
                grav.append(f"{100 * g:+.4f}")
            b0 = 100 * final_bias(est_name, 0.0)[case][0]
            print(f"| {est_name} | {case[0]}/{case[1]} | {b0:+.4f} % | {row[0]} | {row[1]} | {' / '.join(grav)} % |")
