"""The reset of many arms in one batched pass against the same arms reset one at a time.

A reset of several arms (``reset(options={"reset_mask": mask})``, or the next-step autoreset of
every arm that ended) writes all of them at once. These tests hold it to resetting each arm on
its own: on one env with one-arm masks (same batch size, so bit for bit), and to one-arm envs
seeded ``seed + i`` (across batch sizes, to :class:`test_compiled.Agreement`'s tolerances), on
every tier and backend, for a scenario that draws nothing (one start for all arms) and for ones
that draw per arm (pick-and-place: a plan per arm; on ``hard`` with motion swaps, blind swaps,
leaks and gauge faults).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from test_compiled import Agreement
from test_vector_env import BACKENDS, SHORT_PNP

from flexarm_env.vector_env import FlexArmVectorEnv

PRESETS = ["paper", "rig", "hard"]
SCENARIOS: dict[str, dict[str, Any]] = {
    "exp1": {"scenario": "exp1"},
    "pick_and_place": SHORT_PNP,
    "pick_and_place_ideal": {**SHORT_PNP, "motor": "ideal"},
}


def outcome_equal(a: tuple[Any, ...], b: tuple[Any, ...]) -> None:
    """Two ``step()`` or ``reset()`` outcomes bit for bit (NaN equal to NaN), infos key by key."""
    *arrays_a, info_a = a
    *arrays_b, info_b = b
    for x, y in zip(arrays_a, arrays_b):
        assert np.array_equal(x, y, equal_nan=True)
    assert info_a.keys() == info_b.keys()
    for key in info_a:
        x, y = np.asarray(info_a[key]), np.asarray(info_b[key])
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), key


def envs_equal(a: FlexArmVectorEnv, b: FlexArmVectorEnv) -> None:
    """The states, readings, references and scenarios of two envs bit for bit."""
    assert np.array_equal(a.state, b.state, equal_nan=True)
    assert np.array_equal(a.measurements, b.measurements, equal_nan=True)
    assert np.array_equal(a.gauge_reading, b.gauge_reading, equal_nan=True)
    assert np.array_equal(a.reference, b.reference)
    assert np.array_equal(a.sample_index, b.sample_index)
    assert a.scenarios == b.scenarios
    outcome_equal((a.current_info(),), (b.current_info(),))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_masked_reset_of_many_arms_equals_one_at_a_time(scenario: str, preset: str, backend: str) -> None:
    n = 5
    kwargs = {**SCENARIOS[scenario], "preset": preset, "backend": backend}
    batched, single = FlexArmVectorEnv(n, **kwargs), FlexArmVectorEnv(n, **kwargs)
    outcome_equal(batched.reset(seed=3), single.reset(seed=3))
    rng = np.random.default_rng(1)
    for round_ in range(3):
        for _ in range(40):
            actions = rng.uniform(-0.05, 0.05, size=(n, 1)).astype(np.float32)
            outcome_equal(batched.step(actions), single.step(actions))
        mask = np.array([True, False, True, True, round_ == 1])
        # the second round reseeds two of the arms, the others keep their generators
        seeds: list[int | None] | None = [None, None, 40, None, 41] if round_ == 1 else None
        obs, info = batched.reset(seed=seeds, options={"reset_mask": mask})
        for i in np.flatnonzero(mask)[::-1].tolist():  # one arm at a time, in another order
            one = np.zeros(n, dtype=bool)
            one[i] = True
            single.reset(seed=seeds, options={"reset_mask": one})
        assert np.array_equal(obs, single.measurements.astype(np.float32))
        mine = single.current_info()
        for key in info:
            if not key.startswith("_") and info[key].dtype.kind == "f":
                assert np.array_equal(info[key][mask], mine[key][mask]), key
        envs_equal(batched, single)
    for _ in range(300):  # the episodes that follow, autoresets and their draws included
        actions = rng.uniform(-0.05, 0.05, size=(n, 1)).astype(np.float32)
        outcome_equal(batched.step(actions), single.step(actions))
    envs_equal(batched, single)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("scenario", ["exp1", "pick_and_place"])
def test_autoreset_of_arms_ending_together_equals_one_arm_envs(scenario: str, preset: str, backend: str) -> None:
    # Arms that end in the same step autoreset in one pass; one-arm envs seeded seed + i reset alone.
    n, seed = 4, 20
    kwargs: dict[str, Any] = {**SCENARIOS[scenario], "preset": preset, "backend": backend}
    if scenario == "exp1":
        kwargs["max_episode_steps"] = 60  # every arm truncated at the same step, several times
    batched = FlexArmVectorEnv(n, **kwargs)
    alone = [FlexArmVectorEnv(1, **kwargs) for _ in range(n)]
    runs = [Agreement() for _ in range(n)]
    out = batched.reset(seed=seed)
    firsts = [env.reset(seed=seed + i) for i, env in enumerate(alone)]
    for i, (obs, _) in enumerate(firsts):
        assert np.array_equal(out[0][i], obs[0])
    rng = np.random.default_rng(2)
    together = 0
    for _ in range(1400):
        actions = rng.uniform(-0.02, 0.02, size=(n, 1)).astype(np.float32)
        step = batched.step(actions)
        for i, env in enumerate(alone):
            runs[i].add_step(_arm(env.step(actions[i : i + 1])), _arm(step, i))
        ended = step[2] | step[3]
        together += int(ended.sum() > 1)
    for agreement in runs:
        agreement.check()
    assert together > 0  # some autoreset reset several arms at once


def _arm(outcome: tuple[Any, ...], i: int = 0) -> tuple[Any, ...]:
    """Arm ``i`` of a ``step()`` outcome (arrays of length 1, the info's too), without the failure reasons.

    ``failure`` is in a batched info when any arm terminated (its flags are compared instead).
    """
    *arrays, info = outcome
    arm = {key: np.asarray(value)[i : i + 1] for key, value in info.items() if key not in ("failure", "_failure")}
    return (*(a[i : i + 1] for a in arrays), arm)


def test_noise_streams_take_several_samples_as_one_at_a_time() -> None:
    # count=2 (the reset's tare bias and first reading) equals two takes, across block ends too
    from flexarm_env.noise import NoiseStreams

    def streams() -> tuple[NoiseStreams, list[np.random.Generator]]:
        return NoiseStreams(4, (1.0, 0.5), block=3), [np.random.default_rng(s) for s in range(4)]

    (a, rngs_a), (b, rngs_b) = streams(), streams()
    index = np.array([0, 2, 3])
    for k in range(7):
        some = index[: 1 + k % 3]
        together = a.take(rngs_a, some, count=2)
        apart = np.concatenate([b.take(rngs_b, some), b.take(rngs_b, some)])
        assert together.shape == (4, some.size) and np.array_equal(together, apart)
        assert np.array_equal(a.take(rngs_a), b.take(rngs_b))  # every arm, one sample
        assert np.array_equal(a.cursor, b.cursor)
