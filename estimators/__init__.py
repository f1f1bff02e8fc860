"""Online payload estimators behind one interface: the paper's algebraic estimator, RLS and an EKF.

>>> import estimators
>>> est = estimators.make("algebraic")          # Table 1 link, the paper tier's sensors
>>> e = est.update(0.0, 0.0, 17.3)               # t (s), θm (rad), Γ (N·m) -> Estimate(…, valid, …, std)
>>> series = estimators.run(est, t, theta_m, torque)   # doctest: +SKIP
>>> aware = estimators.make("algebraic", model=presets.get("rig"))  # doctest: +SKIP
>>> slow = estimators.make("ekf", tuning=estimators.EKFTuning(mass_random_walk=0.01))

Each estimator is described by the plant's own dataclasses, ``link=`` (:class:`~flexarm_env.params.LinkParams`)
and ``sensors=`` (:class:`~flexarm_env.params.SensorParams`), or ``model=`` (an EnvConfig: a tier's
own model, the beam with mass and the gauge channel, :mod:`estimators.beam_model`), and by its own
frozen tuning, ``tuning=`` (``AlgebraicTuning``, ``RLSTuning``, ``EKFTuning``). Without a model
every estimator is the paper's, massless.

``estimators`` needs only the link parameters of :mod:`flexarm_env.params` and, for the EKF's
process model, the physics kernels of :mod:`flexarm_env.dynamics`; it imports no Gymnasium itself.
"""

from __future__ import annotations

from typing import Any

from estimators.base import Estimate, EstimateSeries, Estimator, run
from estimators.detectors import ChangeDetector
from estimators.lack_of_fit import FitCheck
from estimators.registry import available, classes, from_spec, make, specs
from estimators.robust import OutlierGate

__all__ = [
    "Estimate",
    "EstimateSeries",
    "Estimator",
    "ChangeDetector",
    "FitCheck",
    "OutlierGate",
    "available",
    "classes",
    "from_spec",
    "make",
    "run",
    "specs",
]


def __getattr__(name: str) -> Any:
    """Estimator classes and their tunings on first use (``estimators.EKFEstimator``, ``estimators.EKFTuning``)."""
    from estimators import registry

    classes = registry.classes()
    for cls in classes.values():
        if cls.__name__ == name:
            return cls
        if cls.tuning_type.__name__ == name:
            return cls.tuning_type
    raise AttributeError(f"module 'estimators' has no attribute {name!r}")
