"""Figures reported in the paper, for side-by-side tables."""

from __future__ import annotations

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
