"""The optional compiled kernel (``FlexArmVectorEnv(backend="compiled")``) against the numpy reference.

tests/test_vector_env.py runs every vector-env test with both backends, among them the comparison
with N single FlexArm-v1 envs (Gymnasium's SyncVectorEnv) step for step on every tier. Here: the
compiled backend against the numpy one over many episodes on every tier, its handling of a diverged
arm and of bad actions, its tanh, and how it refuses to run when it cannot.

How equal the backends are, per quantity (:func:`assert_backends_agree`):

- observations (float32, NaN where numpy has NaN), terminations, truncations, failures, events,
  ``time`` and ``payload``: bit for bit;
- rewards, every other info value (``theta_t``, ``theta_t_dot``, ``theta_m_true``, ``torque_true``,
  ``motor_torque``) and every state component: ``|compiled − numpy| <= 1e-12 × the quantity's
  largest magnitude over the run``, a bound the tests hold tighter where they can. ``cos``, ``sin``
  and ``tanh`` are :mod:`flexarm_env.elementary`'s in both backends (tests/test_elementary.py), the
  sensors' mains sine glibc's ``sin`` (numpy's) in both, and everything else is numpy's arithmetic in
  numpy's order: the beam and the lumped plant agree bit for bit (:data:`LUMPED_RTOL`).

``make test`` sets ``FLEXARM_REQUIRE_COMPILED=1``: there a kernel that failed to build is a failure,
not a skip.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pytest

import flexarm_env  # noqa: F401  (registers FlexArm-v1)
from flexarm_env import compiled, presets
from flexarm_env.env import observation_bounds
from flexarm_env.noise import NoiseStreams
from flexarm_env.vector_env import FlexArmVectorEnv

REQUIRED = os.environ.get("FLEXARM_REQUIRE_COMPILED") == "1"
needs_kernel = pytest.mark.skipif(
    not compiled.available() and not REQUIRED, reason=f"compiled kernel not built: {compiled.unavailable_reason()}"
)


def test_kernel_is_built_where_required() -> None:
    if not REQUIRED:
        pytest.skip("FLEXARM_REQUIRE_COMPILED is not set")
    assert compiled.available(), compiled.unavailable_reason()


#: The backends' agreement per quantity, relative to the quantity's largest magnitude over the run.
RTOL = 1e-12
#: The quantities that agree bit for bit.
EXACT = ("obs", "terminated", "truncated", "time", "payload", "payload_changed", "event", "failure")
#: The lumped plant's agreement (paper tier), relative as :data:`RTOL`: none, every bit. Its cos and tanh are
#: flexarm_env.elementary's in both backends, and the rest is numpy's arithmetic in numpy's order.
LUMPED_RTOL = 0.0


class Agreement:
    """The quantities of two runs, step by step, checked at the end by :meth:`check`."""

    def __init__(self) -> None:
        self.runs: dict[str, tuple[list[Any], list[Any]]] = {}

    def add(self, name: str, reference: Any, other: Any) -> None:
        pair = self.runs.setdefault(name, ([], []))
        pair[0].append(np.asarray(reference))
        pair[1].append(np.asarray(other))

    def add_step(self, reference: tuple[Any, ...], other: tuple[Any, ...]) -> None:
        """Both outcomes of one ``step()``: observations, rewards, flags and infos."""
        for name, a, b in zip(("obs", "reward", "terminated", "truncated"), reference, other):
            self.add(name, a, b)
        info_a, info_b = reference[4], other[4]
        assert info_a.keys() == info_b.keys()
        for key in info_a:
            if not key.startswith("_"):
                self.add(key, info_a[key], info_b[key])
            else:
                assert np.array_equal(info_a[key], info_b[key]), key

    def check(self) -> dict[str, float]:
        """Assert :data:`EXACT` quantities bit for bit, the others to :data:`RTOL`; returns the worst errors."""
        worst = {}
        for name, (a_list, b_list) in self.runs.items():
            a, b = np.stack(a_list), np.stack(b_list)
            if name in EXACT or a.dtype.kind in "bO":
                assert a.dtype == b.dtype, name
                same = a == b
                if a.dtype.kind == "f":
                    same |= np.isnan(a) & np.isnan(b)
                assert same.all(), f"{name} differs at (step, ...) {np.argwhere(~same)[:3].tolist()}"
                continue
            finite = np.isfinite(a)
            assert np.array_equal(finite, np.isfinite(b)), name
            a, b = np.where(finite, a, 0.0), np.where(finite, b, 0.0)
            scale = np.abs(a).max(axis=(0, 1)) if name == "state" else np.abs(a).max()
            error = np.abs(a - b).max(axis=(0, 1)) if name == "state" else np.abs(a - b).max()
            relative = np.max(error / np.where(scale > 0, scale, 1.0))
            assert relative <= RTOL, f"{name}: relative error {relative:.3g} > {RTOL} (per component: {error / scale})"
            worst[name] = float(relative)
        return worst


def assert_backends_agree(reference: Any, other: Any, steps: int, actions: Any) -> tuple[dict[str, float], int]:
    """Step two envs with the same ``actions(k)`` and check them with :class:`Agreement`.

    Returns the worst relative errors and the number of episode ends (terminations and truncations).
    """
    agreement = Agreement()
    ends = 0
    for k in range(steps):
        a = actions(k)
        outcome = reference.step(a)
        agreement.add_step(outcome, other.step(a))
        agreement.add("state", reference.unwrapped.state, other.unwrapped.state)
        ends += int(np.sum(outcome[2]) + np.sum(outcome[3]))
    return agreement.check(), ends


@needs_kernel
@pytest.mark.parametrize("noise", [True, False], ids=["noise", "noiseless"])
@pytest.mark.parametrize("motor", ["servo", "ideal"])
@pytest.mark.parametrize("preset", ["paper", "rig", "hard"])
def test_compiled_follows_numpy_backend_over_many_episodes(preset: str, motor: str, noise: bool) -> None:
    # 3.3 s of exp1 (3 s episodes): noise blocks, the hard tier's gauge faults, truncation and autoreset of
    # every arm; 64 arms on the paper tier, 8 on the beam (whose numpy step costs the most).
    n = 64 if preset == "paper" else 8
    envs = {b: FlexArmVectorEnv(n, preset=preset, motor=motor, noise=noise, backend=b) for b in ("numpy", "compiled")}
    assert envs["compiled"].backend == "compiled"
    for env in envs.values():
        env.reset(seed=3)
    rng = np.random.default_rng(1)
    worst, ends = assert_backends_agree(
        envs["numpy"], envs["compiled"], 3300, lambda k: rng.uniform(-0.3, 0.3, size=(n, 1))
    )
    assert ends >= n  # every arm's episode ended and was reset
    if preset != "paper":  # the beam's kernel is numpy's arithmetic with elementary.py's functions: every bit
        assert worst["state"] == 0.0, worst
    else:
        assert max(worst.values()) <= LUMPED_RTOL, worst


@needs_kernel
@pytest.mark.parametrize("preset", ["rig", "hard"])
def test_the_beam_kernel_has_every_plant_variant(preset: str) -> None:
    # The kernel's generic beam (its sizes not known to the compiler): 2 and 5 modes, no backlash, a
    # prescribed base (the ideal motor without backlash), against numpy through an autoreset.
    short = {"scenario": "pick_and_place", "strain_limit": 1e3, "scenario_kwargs": {"move_time": 0.1, "dwell": 0.05}}
    for values, motor in (
        ({"link.n_modes": 2}, "servo"),
        ({"link.n_modes": 5, "motor.backlash": 0.0}, "servo"),
        ({"motor.backlash": 0.0}, "ideal"),
        ({"link.n_modes": 1}, "ideal"),
    ):
        config = presets.get(preset).with_values({**values, **{k: v for k, v in short.items()}})
        envs = {b: FlexArmVectorEnv(3, config=config, motor=motor, backend=b) for b in ("numpy", "compiled")}
        for env in envs.values():
            env.reset(seed=5)
        actions = np.random.default_rng(2).uniform(-0.05, 0.05, size=(700, 3, 1))
        _, ends = assert_backends_agree(envs["numpy"], envs["compiled"], 700, actions.__getitem__)
        assert ends >= 3, values


def _frame_skip_pick_and_place(preset: str, n: int, **env_kwargs: Any) -> tuple[dict[str, float], int]:
    """600 steps of pick_and_place at frame_skip 10 on both backends, checked by :func:`assert_backends_agree`.

    Small actions in the first half (long runs between payload events), the full range in the second.
    """
    config = presets.get(preset).with_values({"scenario": "pick_and_place", "frame_skip": 10})
    envs = {b: FlexArmVectorEnv(n, config=config, backend=b, **env_kwargs) for b in ("numpy", "compiled")}
    for env in envs.values():
        env.reset(seed=21)
    actions = np.random.default_rng(6).uniform(-1.0, 1.0, size=(600, n, 1)) * np.repeat([0.1, 1.0], 300)[:, None, None]
    return assert_backends_agree(envs["numpy"], envs["compiled"], 600, actions.__getitem__)


@needs_kernel
@pytest.mark.parametrize("preset", ["paper", "rig", "hard"])
def test_runs_of_samples_in_one_call_are_numpys_samples(preset: str) -> None:
    # frame_skip = 10: the samples of a step with nothing due run in one call (flexarm_advance_run). Payload
    # swaps, the hard tier's faults, noise blocks that run out, and full-range random actions that strain arms
    # in the middle of a step stop such a run where numpy's loop changes course; every quantity as numpy's.
    n = 16 if preset == "paper" else 6
    # episodes cut at 157 steps: truncations in the first half, terminations in the second
    worst, ends = _frame_skip_pick_and_place(preset, n, max_episode_steps=157)
    assert ends >= 3 * n
    if preset != "paper":
        assert worst["state"] == 0.0, worst


@needs_kernel
@pytest.mark.parametrize("motor", ["servo", "ideal"])
@pytest.mark.parametrize("preset", ["paper", "rig", "hard"])
def test_autoresets_by_the_kernel_are_numpys(preset: str, motor: str) -> None:
    # exp1 draws nothing, so the arms that ended start again from one template in the kernel (flexarm_reset, or on
    # the paper's channel within the step's own call) while the others run: full-range random actions strain arms
    # a few at a time, and noise blocks run out on the way (then the env's own start runs); every quantity as
    # numpy's, which starts them in Python.
    n, steps = (32, 600) if preset == "paper" else (12, 900)
    envs = {b: FlexArmVectorEnv(n, preset=preset, motor=motor, backend=b) for b in ("numpy", "compiled")}
    kernel = envs["compiled"].kernel
    assert kernel is not None
    calls: list[int] = []
    reset = kernel.reset

    def counted(index: np.ndarray, *args: Any) -> None:
        calls.append(len(index))
        reset(index, *args)

    kernel.reset = counted  # type: ignore[method-assign]
    step = kernel.step
    in_step: list[int] = []

    def step_counted(action: np.ndarray, live: Any = None, resetting: Any = None, *args: Any, **kwargs: Any) -> int:
        if resetting is not None:
            in_step.append(int(resetting.sum()))
        return step(action, live, resetting, *args, **kwargs)

    kernel.step = step_counted  # type: ignore[method-assign]
    for env in envs.values():
        env.reset(seed=5)
    actions = np.random.default_rng(2).uniform(-1.0, 1.0, size=(steps, n, 1))
    worst, ends = assert_backends_agree(envs["numpy"], envs["compiled"], steps, actions.__getitem__)
    if preset == "paper":  # the paper's channel draws nothing at a start: the step's own call resets the arms
        assert len(in_step) >= 5 and max(in_step) < n
        calls += in_step
    else:
        assert not in_step
    assert len(calls) >= 5 and max(calls) < n  # the kernel started arms, a few at a time
    assert sum(calls) <= ends
    assert max(worst.values()) == 0.0, worst


@needs_kernel
def test_the_lumped_plant_is_numpys_bit_for_bit() -> None:
    # The paper tier's pick-and-place at frame_skip 10, runs of samples and single samples, full-range actions that
    # strain arms: the lumped plant within LUMPED_RTOL (0) of numpy, every quantity.
    worst, ends = _frame_skip_pick_and_place("paper", 16)
    assert ends >= 16
    assert max(worst.values()) <= LUMPED_RTOL, worst


@needs_kernel
@pytest.mark.parametrize("preset", ["rig", "hard"])
def test_the_rigs_vectorized_beam_is_numpys_in_every_block(preset: str) -> None:
    # The rig's own path (3 modes, backlash, servo: blocks of 64 arms, vectorized across the arms): 70 arms are
    # a full block and a part, random actions of the full range end episodes (strain) and reset arms while the
    # others run (the masked path); every bit of the state as numpy's.
    config = presets.get(preset).with_values({"scenario": "pick_and_place"})
    envs = {b: FlexArmVectorEnv(70, config=config, backend=b) for b in ("numpy", "compiled")}
    for env in envs.values():
        env.reset(seed=11)
    actions = np.random.default_rng(4).uniform(-1.0, 1.0, size=(1500, 70, 1))
    worst, ends = assert_backends_agree(envs["numpy"], envs["compiled"], 1500, actions.__getitem__)
    assert ends >= 10  # resets happened while other arms ran
    assert worst["state"] == 0.0, worst


@needs_kernel
def test_compiled_flags_a_non_finite_state_like_numpy() -> None:
    envs = {b: FlexArmVectorEnv(4, backend=b) for b in ("numpy", "compiled")}
    results = {}
    for backend, env in envs.items():
        env.reset(seed=0)
        env.step(np.zeros((4, 1)))
        x = list(env._x)  # a diverged arm: sub-env 2's tip rate becomes NaN
        x[3] = x[3].copy()
        x[3][2] = np.nan
        env._x, env._stale = tuple(x), True
        results[backend] = env.step(np.zeros((4, 1)))
    (o_n, r_n, te_n, _, i_n), (o_c, r_c, te_c, _, i_c) = results["numpy"], results["compiled"]
    assert np.array_equal(te_c, [False, False, True, False]) and np.array_equal(te_n, te_c)
    assert r_c[2] == r_n[2] == -1e3 and np.array_equal(o_n, o_c)
    assert i_c["failure"][2] == i_n["failure"][2] == "non-finite state"


@needs_kernel
def test_kernel_tanh_within_3_ulp_of_numpy() -> None:
    kernel = compiled.Kernel(1, "servo", 1, *_params())
    z = np.concatenate(
        [
            np.linspace(-40.0, 40.0, 200_001),
            np.geomspace(1e-300, 1.0, 4001),
            -np.geomspace(1e-300, 1.0, 4001),
            [0.0, -0.0, np.inf, -np.inf, 5e-324],
        ]
    )
    got, want = kernel.tanh(z), np.tanh(z)
    ulp = np.abs(got - want) / np.spacing(np.abs(want))
    assert np.max(ulp) <= 3.0
    assert np.array_equal(np.signbit(got[z == 0.0]), np.signbit(z[z == 0.0]))
    assert np.isnan(kernel.tanh(np.array([np.nan]))[0])


def _params() -> tuple[Any, ...]:
    env = FlexArmVectorEnv(1)
    low, high = observation_bounds(env.sensors)  # the bounds the env clips its observation to
    return (
        env.link,
        env.motor_params,
        env.sensors,
        env.offset_limit,
        env.offset_rate,
        env.strain_limit,
        env.reward_weights,
        low,
        high,
    )


@needs_kernel
def test_compiled_refuses_bad_actions_unchanged() -> None:
    envs = {b: FlexArmVectorEnv(2, backend=b) for b in ("numpy", "compiled")}
    for env in envs.values():
        env.reset(seed=0)
        env.step(np.full((2, 1), 0.2))
    before = envs["compiled"].state.copy()
    with pytest.raises(ValueError, match="finite"):
        envs["compiled"].step(np.array([[0.0], [np.inf]]))
    with pytest.raises(ValueError, match="shape"):
        envs["compiled"].step(np.zeros(3))
    assert np.array_equal(envs["compiled"].state, before)
    # and the next step is the numpy backend's next step
    (o_n, *_), (o_c, *_) = (env.step(np.array([5.0, -5.0])) for env in envs.values())  # clipped to ±1
    assert np.array_equal(o_n, o_c)
    np.testing.assert_allclose(envs["compiled"].state, envs["numpy"].state, rtol=0, atol=1e-15)


def test_bad_backend_arguments() -> None:
    with pytest.raises(ValueError, match="backend"):
        FlexArmVectorEnv(2, backend="numba")
    with pytest.raises(ValueError, match="mode"):
        compiled.Kernel(2, "stepper", 1, *_params())


def test_what_the_kernel_does_not_cover_falls_back_to_numpy() -> None:
    # The lumped plant with the rig's gauge channel: auto runs numpy, compiled names what is not covered.
    config = presets.get("paper").with_values({"sensors.torque_drift": 1e-3})
    assert FlexArmVectorEnv(2, config=config).backend == "numpy"
    with pytest.raises(ValueError, match="lumped plant with the rig's gauge channel"):
        FlexArmVectorEnv(2, config=config, backend="compiled")
    faulty = presets.get("paper").with_values({"faults.dropout_rate": 1.0})
    assert FlexArmVectorEnv(2, config=faulty).backend == "numpy"
    for preset in ("paper", "rig", "hard"):  # every tier itself runs compiled where the kernel is built
        assert FlexArmVectorEnv(2, preset=preset).backend == ("compiled" if compiled.available() else "numpy")


def test_library_of_another_version_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    if compiled._library_path() is None:
        pytest.skip("compiled kernel not built")
    monkeypatch.setattr(compiled, "_LIBRARY", None)
    monkeypatch.setattr(compiled, "_ERROR", None)
    monkeypatch.setattr(compiled, "KERNEL_VERSION", compiled.KERNEL_VERSION + 1)
    assert not compiled.available()
    assert "another version" in str(compiled.unavailable_reason())
    with pytest.raises(RuntimeError, match="not available"):
        FlexArmVectorEnv(2, backend="compiled")


@needs_kernel
def test_bind_checks_every_array_before_changing_anything() -> None:
    kernel = compiled.Kernel(3, "servo", 1, *_params())
    good = {name: np.zeros(3) for name in (*compiled.ARM_FLOATS, "gamma")}
    good.update(
        x=np.zeros((4, 3)),
        ref=np.zeros((3, 10)),
        base=np.zeros(3, np.int64),
        step=np.zeros(3, np.int64),
        cursor=np.zeros(3, np.int64),
        n_steps=np.zeros(3, np.int64),
    )
    kernel.bind(good, None, np.zeros(3, np.int64))
    scalars = [name for name, _ in compiled._Batch._fields_ if name not in ("obs_low", "obs_high")]
    before = [getattr(kernel._batch, name) for name in scalars] + [kernel._n_steps_p]
    bad_arrays = [
        ("rate", np.zeros(4)),
        ("step", np.zeros(3)),
        ("ref", np.zeros((2, 10))),
        ("x", np.zeros((3, 3))),
        ("n_steps", np.zeros(3)),
    ]
    for name, bad in bad_arrays:
        with pytest.raises(ValueError, match=name):
            kernel.bind({**good, name: bad}, None, np.zeros(3, np.int64))
        assert [getattr(kernel._batch, name) for name in scalars] + [kernel._n_steps_p] == before


def test_streams_that_draw_nothing_never_advance() -> None:
    # A noise-free env still asks for draws at every reset; the cursors must stay 0 there, the only
    # index the compiled kernel's one-value stand-in block has.
    streams = NoiseStreams(3, ())
    rngs = [np.random.default_rng(i) for i in range(3)]
    assert streams.take(rngs).shape == (0, 3)
    assert streams.take(rngs, np.array([True, False, True])).shape == (0, 3)
    assert streams.take(rngs, np.array([2])).shape == (0, 1)
    assert streams.cursor.tolist() == [0, 0, 0]


@needs_kernel
def test_a_noise_free_kernel_reads_only_its_own_zero_block() -> None:
    # Whatever cursor the caller binds, a kernel without noise reads its one 0.0 at index 0: a
    # cursor of 2**40 would be an address far outside any allocation (a crash, or garbage read as NaN).
    envs = {b: FlexArmVectorEnv(3, backend=b, noise=False) for b in ("numpy", "compiled")}
    for env in envs.values():
        env.reset(seed=0)
    envs["compiled"].noise_streams.cursor[:] = 2**40
    envs["compiled"]._stale = True  # rebind with that cursor
    for _ in range(5):
        obs = {b: env.step(np.full((3, 1), 0.1))[0] for b, env in envs.items()}
        assert np.array_equal(obs["compiled"], obs["numpy"])


# ---------------------------------------------------------------------------------------------------
# The distance to the limit: the counting build's flop counts and the FMA peak (flexarm perf's roofline).

needs_counting = pytest.mark.skipif(
    compiled.load_counting() is None and not REQUIRED,
    reason=f"the kernel's counting build not built: {compiled.counting_reason()}",
)

#: fl_sincos (_elementary.h, counted by hand), which fl_cos is: the reduction (add 2, sub 11, mul 6), the sine's
#: kernel (add 4, sub 4, mul 12 with z and z²), the cosine's (add 7, sub 4, mul 10) and both negations.
FL_COS = {"add": 2 + 4 + 7, "sub": 11 + 4 + 4, "mul": 6 + 12 + 10, "neg": 2}
#: fl_expm1 (_elementary.h, counted by hand): k (add 1, sub 1, mul 1), the reduction (sub 4, mul 2), the rational
#: approximation (add 5, sub 3, mul 10, div 1) and the three cases (sub 10, mul 4).
FL_EXPM1 = {"add": 1 + 5, "sub": 1 + 4 + 3 + 10, "mul": 1 + 2 + 10 + 4, "div": 1}
#: One RK4 step of the lumped plant (lumped_block's substep, counted by hand from _kernel.c): the four evaluations
#: of free_motor (each add 2, sub 6, mul 10, div 4, neg 1, one fl_cos and one tanh from fl_expm1 with its fabs and
#: copysign), the three intermediate states (4 × (mul, add) each) and the four updates x + sixth (k1 + 2 k2 +
#: 2 k3 + k4) (add 4, mul 3 each). half = 0.5 h and sixth = h / 6 are computed once per block and sample.
LUMPED_RK4_STEP = {
    "add": 4 * (2 + FL_COS["add"] + FL_EXPM1["add"]) + 12 + 16,
    "sub": 4 * (6 + FL_COS["sub"] + FL_EXPM1["sub"]),
    "mul": 4 * (10 + FL_COS["mul"] + FL_EXPM1["mul"]) + 12 + 12,
    "div": 4 * (4 + FL_EXPM1["div"]),
    "fma": 0,
    "neg": 4 * (1 + FL_COS["neg"]),
    "cos": 0,
    "expm1": 0,
    "fabs": 4,
    "copysign": 4,
    "sin": 0,
    "tanh": 0,
    "sqrt": 0,
}


def _counts(steps: int = 4, n: int = 4, **kwargs: Any) -> dict[str, float]:
    env = FlexArmVectorEnv(n, backend="compiled", **kwargs)
    env.reset(seed=0)
    return compiled.count_flops(env, steps)


@needs_kernel
@needs_counting
def test_flop_count_of_the_lumped_plant_grows_by_one_hand_counted_rk4_step_per_substep() -> None:
    by_substeps = {s: _counts(preset="paper", substeps=s) for s in (1, 2, 4)}
    for s in (2, 4):
        for name, per_step in LUMPED_RK4_STEP.items():
            assert by_substeps[s][name] - by_substeps[1][name] == pytest.approx((s - 1) * per_step, abs=1e-9), name
    flops = by_substeps[1]["flops"]
    assert flops == pytest.approx(sum(by_substeps[1][k] * w for k, w in compiled.FLOP_WEIGHTS.items()))
    # the rest of the sample (drive, sensors, checks, reward, observation) is a few dozen operations
    assert 0 < flops - sum(v for k, v in LUMPED_RK4_STEP.items() if k in compiled.FLOP_WEIGHTS) < 100


@needs_kernel
@needs_counting
@pytest.mark.parametrize("substeps", [1, 2])
def test_flop_count_of_the_beam_is_quadratic_in_its_modes(substeps: int) -> None:
    """The beam's only D × D loop is the product with the dense inverse mass matrix (beam._solve: D² mul and
    D (D − 1) add), in each of its 4 s + 1 derivatives per sample (four per RK4 substep, one for the gauge);
    every other loop, the stiffness product among them (K is a 2 × 2 block and a diagonal), is linear in the
    D = modes + 1 coordinates. So the flops are quadratic in the modes with second difference 4 (4 s + 1).
    Modes 4 to 7: the generic beam (the rig's 3 modes take the kernel's path written for them, rig_sample_block,
    which skips K's zero entries without comparing them and shares the gauge's trigonometry)."""
    rig = presets.get("rig")
    flops = [
        _counts(steps=2, n=2, config=rig.with_values({"link.n_modes": m, "substeps": substeps}))["flops"]
        for m in (4, 5, 6, 7)
    ]
    second = np.diff(flops, 2)
    np.testing.assert_allclose(second, 4 * (4 * substeps + 1), rtol=0, atol=1e-9)


@needs_kernel
@needs_counting
def test_counting_leaves_the_kernel_as_it_was() -> None:
    env = FlexArmVectorEnv(2, preset="rig", backend="compiled")
    env.reset(seed=0)
    kernel = env.kernel
    assert kernel is not None
    library = kernel._library
    counts = compiled.count_flops(env, 2)
    assert kernel._library is library and counts["flops"] > counts["add"] > 0
    assert counts["fma"] == 0  # the kernel is built without contraction (-ffp-contract=off)
    env.step(np.zeros((2, 1), dtype=np.float32))  # and it still steps
    with pytest.raises(ValueError, match="compiled backend"):
        compiled.count_flops(FlexArmVectorEnv(2, backend="numpy"))


@needs_kernel
def test_fma_peak_is_a_plausible_rate_for_one_core() -> None:
    peak = compiled.fma_peak(0.05)
    assert np.isfinite(peak) and 0.1 <= peak <= 1000
    with pytest.raises(ValueError, match="seconds"):
        compiled.fma_peak(0.0)
