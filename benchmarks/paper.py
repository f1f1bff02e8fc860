"""The paper's data: Table 2's convergence times and thresholds, and how its cells are measured.

The experiments' evaluation windows (:data:`WINDOWS`), when the estimators start
(:func:`estimator_start`) and a cell's time over seeds (:func:`cell_time`) are the paper's
measurement, shared by ``flexarm table2`` (which reproduces the table) and ``flexarm calibrate``
(which fits the rig tier to it).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: The paper's experiments (Section 5) and the payloads of its Table 1.
EXPERIMENTS = ("exp1", "exp2", "exp3")
PAYLOADS = ("m1", "m2", "m3")

#: Paper Table 2: convergence time (s) of the algebraic estimator to within 10/5/2 % of the
#: payload, by payload name and experiment.
TABLE2: dict[str, dict[str, tuple[float, float, float]]] = {
    "m1": {"exp1": (0.57, 0.77, 1.08), "exp2": (0.68, 0.84, 1.24), "exp3": (0.022, 0.028, 0.030)},
    "m2": {"exp1": (0.33, 0.61, 1.27), "exp2": (0.40, 0.65, 0.88), "exp3": (0.036, 0.132, 0.238)},
    "m3": {"exp1": (0.29, 0.39, 0.58), "exp2": (0.58, 0.73, 1.16), "exp3": (0.048, 0.050, 0.196)},
}

#: The thresholds of Table 2 (relative error).
THRESHOLDS: tuple[float, float, float] = (0.10, 0.05, 0.02)


def paper_time(payload: str, experiment: str, threshold: float) -> float | None:
    """The paper's convergence time (s), or None where the paper has no such cell."""
    row = TABLE2.get(payload, {}).get(experiment)
    if row is None or threshold not in THRESHOLDS:
        return None
    return row[THRESHOLDS.index(threshold)]


#: The recordings' lengths from the estimator's start (s), per experiment: where a cell that never
#: converges is counted.
WINDOWS = {"exp1": 3.0, "exp2": 8.0, "exp3": 2.8}


def estimator_start(scenario: Any, exp3_start: str = "hit") -> float:
    """When the estimators start (s): t = 0, or the first hammer hit of exp3 with ``exp3_start="hit"``."""
    if scenario.name == "exp3" and exp3_start == "hit" and scenario.hits:
        return float(scenario.hits[0].time)
    return 0.0


def cell_time(times: np.ndarray) -> float:
    """A cell's simulated time: the median over seeds (a seed that never converges counts as slowest), NaN
    when that median does not converge."""
    median = float(np.median(np.where(np.isfinite(times), times, np.inf)))
    return median if math.isfinite(median) else math.nan
