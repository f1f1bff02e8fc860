"""What a model-aware estimator knows of a tier's payloads: how fast its leaks change them.

A leaking object (:func:`flexarm_env.scenarios.pick_and_place` with ``leaks``) loses mass linearly
over the move that carries it: in ``μ = ln m`` the payload's rate ``ρ = μ'`` steps from 0 to
``ln(m1/m0) / d`` at the leak's start and back at its end. Carried as a random walk of ``ρ``, the
steps are matched in second moment, as the gauge's bias jumps are for its offset (compound
Poisson steps ``Δρ`` at a rate ``λ``: ``q_ρ = λ E[Δρ²]``)::

    q_ρ = Σ 2 ρ² / Σ T     (1/s³)

over the leaks of many episodes of the tier's own pick-and-place routine (its
``scenario_defaults``), drawn with a fixed seed: the scenario generator itself says what a leak
is, so nothing of it is written twice here. A tier whose payloads do not leak gives 0.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from flexarm_env import scenarios

#: Episodes of the routine drawn for :func:`leak_rate_variance` (about 0.1 s for 1000).
EPISODES = 1000
#: Seed of those draws: the value is a property of the tier, the same on every call.
SEED = 0


def leak_rate_variance(model: Any) -> float:
    """``q_ρ`` (1/s³): the random walk of ``ρ = (ln m)'`` that the leaks of ``model``'s routine imply.

    Parameters
    ----------
    model : EnvConfig
        The tier: its ``scenario_defaults["pick_and_place"]`` (no entry, or ``leaks`` 0: no leaks).

    Returns
    -------
    float
        ``Σ 2 ρ² / Σ T`` over :data:`EPISODES` episodes of the routine (module doc); 0 without leaks.
    """
    kwargs = dict(model.scenario_defaults.get("pick_and_place", {}))
    if not float(kwargs.get("leaks", 0.0)) > 0.0:
        return 0.0
    # hashable, for the cache: the routine's arguments are numbers and pairs of numbers
    items = tuple(sorted((k, tuple(v) if isinstance(v, (list, tuple)) else v) for k, v in kwargs.items()))
    return _leak_rate_variance(items)


@functools.lru_cache(maxsize=8)
def _leak_rate_variance(items: tuple[tuple[str, Any], ...]) -> float:
    rng = np.random.default_rng(SEED)
    steps = 0.0
    total = 0.0
    for _ in range(EPISODES):
        scenario = scenarios.make_scenario("pick_and_place", None, rng, **dict(items))
        total += scenario.duration
        for event in scenario.events:
            if event.kind == "leak":
                before = scenario.payload_at(math.nextafter(event.time, -math.inf))
                rate = math.log(event.mass / before) / event.duration
                steps += 2.0 * rate * rate  # on at the start, off at the end
    return steps / total
