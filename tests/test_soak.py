"""Soak: one hour at 1 kHz of pick-and-place, every estimator in the adaptive controller's loop.

The soak: 3.6 million closed-loop steps with a payload swap every 5 s (720 swaps), through
each estimator in ``adaptive:<estimator>``. No non-finite observation, action or valid estimate;
every swap re-identified (a valid estimate within 5 % of the new payload) within 1 s; and the
process's resident memory flat once warm (a leak of one small object per step, ~50 B × 3.6e6,
would add ~180 MB).
"""

from __future__ import annotations

import math
import os
import resource

import gymnasium as gym
import numpy as np
import pytest

import controllers
import flexarm_env  # noqa: F401  (registers FlexArm-v1)
from flexarm_env.scenarios import pick_and_place

HOUR_CYCLES = 360  # 2 swaps per cycle, one every move_time + dwell = 5 s: 720 swaps, 3603 s
REIDENTIFY = 1.0  # s
BAND = 0.05
RSS_GROWTH = 20e6  # bytes, after the first 10 simulated minutes


def _rss() -> float:
    """Resident set size now (bytes): /proc/self/statm on Linux, else the peak from ``resource``."""
    try:
        with open("/proc/self/statm") as f:
            return float(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except OSError:
        return float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024.0


def soak(estimator: str, cycles: int = HOUR_CYCLES, seed: int = 0) -> dict[str, object]:
    """Run the hour; return the per-swap re-identification delays (s), RSS samples (bytes) and counts."""
    scenario = pick_and_place(
        rng=np.random.default_rng(seed), cycles=cycles, move_time=2.0, dwell=3.0, payload_range=(1.15, 2.93)
    )
    env = gym.make("FlexArm-v1", scenario=scenario, max_episode_steps=None).unwrapped
    ctrl = controllers.make(f"adaptive:{estimator}", dt=env.dt, offset_limit=env.offset_limit)
    obs, info = env.reset(seed=seed)
    swaps = [e.time for e in scenario.events]
    masses = [e.mass for e in scenario.events]  # the payload after each swap (paper tier: the tip mass)
    delays = np.full(len(swaps), np.inf)
    rss: list[tuple[float, float]] = []
    nonfinite = 0
    start, j, done = True, -1, False
    next_rss = 600.0
    while not done:
        action, _ = ctrl.predict(obs, episode_start=start)
        start = False
        if not np.all(np.isfinite(action)):
            nonfinite += 1
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        assert not terminated, f"{estimator}: {info.get('failure')} at t = {info['time']:.3f} s"
        if not np.all(np.isfinite(obs)):
            nonfinite += 1
        est = ctrl.last_estimate
        t = info["time"]
        while j + 1 < len(swaps) and swaps[j + 1] <= t:
            j += 1  # the last swap at or before t: the payload now is its new one
        if est is not None and est.valid:
            if not (math.isfinite(est.mass) and math.isfinite(est.std)):
                nonfinite += 1
            elif j >= 0 and t > swaps[j] and math.isinf(delays[j]) and abs(est.mass / masses[j] - 1) <= BAND:
                delays[j] = t - swaps[j]
        if t >= next_rss:
            rss.append((t, _rss()))
            next_rss += 600.0
    env.close()
    return {"delays": delays, "rss": rss, "nonfinite": nonfinite, "duration": info["time"], "swaps": len(swaps)}


@pytest.mark.slow
@pytest.mark.parametrize("estimator", ["algebraic", "rls", "ekf"])
def test_an_hour_of_swaps_in_closed_loop(estimator: str) -> None:
    out = soak(estimator)
    delays = out["delays"]
    rss = out["rss"]
    assert out["duration"] == pytest.approx(3603.0)
    assert out["swaps"] == 720 and out["nonfinite"] == 0
    print(
        f"\n{estimator}: re-identified within {REIDENTIFY} s: {np.sum(delays <= REIDENTIFY)}/{delays.size}; "
        f"delay median {np.median(delays):.3f} s, max {np.max(delays):.3f} s; "
        f"RSS {[round(r / 1e6, 1) for _, r in rss]} MB"
    )
    assert np.all(delays <= REIDENTIFY), np.flatnonzero(delays > REIDENTIFY)
    growth = max(r for _, r in rss[1:]) - rss[0][1]
    assert growth < RSS_GROWTH, f"RSS grew by {growth / 1e6:.1f} MB after the first 10 minutes"
