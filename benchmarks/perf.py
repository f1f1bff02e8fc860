"""``flexarm perf``: simulation, reset and estimator speed, side by side with Gymnasium's references, in one run.

The headline figures are Gymnasium's own benchmark functions,
:func:`gymnasium.utils.performance.benchmark_step` and ``benchmark_vector_step``: a random action
from ``action_space.sample()`` every step, and a reset whenever an episode ends (the vector env's
own next-step autoreset). That is what an exploring agent does. Sections, in one process:

- ``single``: steps/s of ``gym.make("FlexArm-v1")`` (defaults: noise on, 1 ms step), of
  ``Pendulum-v1`` and of ``CartPole-v1``, by ``benchmark_step``; FlexArm's ratio to each. Each
  tier of ``--preset`` other than ``paper`` (the default tier) adds a ``FlexArm-v1 <preset>`` row.
- ``vector``: env-steps/s of ``gym.make_vec(..., vectorization_mode="vector_entry_point")`` for
  ``CartPole-v1`` and for the FlexArm vector env with each backend (``numpy``, the reference,
  and ``compiled``, the optional C kernel, skipped with the reason when not built), at each
  ``--sizes`` N, by ``benchmark_vector_step``; FlexArm's ratio to CartPole. Each other tier of
  ``--preset`` adds a ``FlexArm-v1 <preset> <backend>`` row per backend.
- ``zero_action``: the same envs with action 0 and the time of resets left out (no episode of
  FlexArm ends early with action 0): the cost of a step alone. Labelled as such; never the headline.
- ``reset``: the cost of one arm's reset (µs) against one arm-step (µs, the ``zero_action``
  figure), and their ratio (arm-steps per reset): ``env.reset()`` of the single env; for the
  vector env, ``reset(options={"reset_mask": mask})`` with ``k = max(1, N // 64)`` arms in the
  mask, and next-step autoreset with ``k`` arms ending every step (episodes cut to
  ``min(64, N) − 1`` steps and started in turn), charged as what a resetting arm takes in place
  of its arm-step (it sits the sample out): the time of the steps with resets less the arm-steps
  the other arms take in them, divided by the autoresets counted.
- ``rl`` (with ``--rl``): SB3 PPO with the hyperparameters of ``flexarm train-rl`` on FlexArm-v1
  (tier ``--rl-preset``, default ``rig``; ``--rl-n-envs`` envs, default 8) through
  :class:`controllers.rl_vec_env.FlexArmVecEnv` (and, for comparison, through SB3's ``DummyVecEnv``
  over single envs) against the same PPO on ``CartPole-v1`` (``DummyVecEnv``), in the same process
  (:func:`measure_rl`): ``learn()`` steps/s, and the whole ``flexarm train-rl`` command of
  ``--rl-steps`` steps (training with its periodic evaluations, saving, scoring) against the same
  pipeline on CartPole-v1 (:func:`cartpole_command`).
- ``estimator``: µs per ``update`` of each estimator of ``estimators.available()`` over a
  recorded ``exp2`` episode, and samples/s of the offline (vectorized) path of those that have one.
- ``roofline``: the distance to the limit of each tier's compiled kernel (:func:`measure_roofline`):
  the machine's peak for one core (GFLOP/s, a fused multiply-add loop,
  :func:`flexarm_env.compiled.fma_peak`); the floating-point operations of one arm-step (one
  sensor sample of one arm), counted by the kernel's counting build
  (:func:`flexarm_env.compiled.count_flops`); the bound they give (peak ÷ flops, in arm-steps/s
  and in env-steps/s at the env's ``frame_skip``); and at each ``--sizes`` N the ns per arm-step
  of the ``zero_action`` run and the fraction of the bound that run and the random-action
  headline reach. Skipped, with the reason, without the kernel or its counting build.

Each figure is the best of ``--repeats`` timed runs of about ``--seconds`` each. Writes
``perf.csv`` (tidy, one measurement a row) and ``config.json`` to ``--out``, through
:func:`benchmarks.runinfo.staged_output` (a failed run leaves the previous files); with ``--json``
the results go to stdout as JSON and the table to stderr. A bad argument exits with status 2
and one line naming it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from time import perf_counter
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils.performance import benchmark_step, benchmark_vector_step

import flexarm_env  # noqa: F401  (registers FlexArm-v1)
from benchmarks.argtypes import UsageError, out_dir, preset_list
from benchmarks.dataclass_args import option
from benchmarks.runinfo import staged_output, write_config, write_csv
from benchmarks.train_rl import TrainConfig, build_model, evaluation_callback, make_vec_env, train
from flexarm_env import compiled, make_scenario, presets, record

COLUMNS = ["section", "subject", "num_envs", "workload", "metric", "value", "unit", "reference", "ratio", "target"]
RANDOM = "random actions, resets (Gymnasium benchmark)"
ZERO = "zero action, resets not timed"
#: The vector env's reset rows reset ``max(1, N // RESET_SHARE)`` arms at a time.
RESET_SHARE = 64
SINGLE_REFERENCES = ("Pendulum-v1", "CartPole-v1")
VECTOR_REFERENCE = "CartPole-v1"
ROOFLINE = "roofline bound"
#: What the figures aim at, printed beside them (never used to pass or fail anything): the single
#: env against Pendulum-v1 on every tier; the vector env against CartPole-v1 at N = 64 and 1024 per
#: tier; random actions against zero action (what resets and terminations cost) at N = 1024; PPO
#: training through the native vec env against PPO on CartPole-v1. ``vector_roofline``: on ``rig``
#: and ``hard`` at N = 1024 the vector env's aim is its ``vector`` aim or, if that is lower, this
#: share of the roofline bound ("within 2× of the printed roofline bound").
TARGETS: dict[str, Any] = {
    "single": ">= 1.0",
    "vector": {"paper": {64: ">= 1.5", 1024: ">= 1.0"}, "rig": {64: ">= 0.5", 1024: ">= 0.3"}},
    "vector_roofline": {"rig": {1024: 0.5}},
    "random_vs_zero": {1024: ">= 0.7"},
    "rl": ">= 1.0",
    "rl_command": ">= 0.7",
}
#: Training steps of the rl section's whole-command run: two of train-rl's periodic evaluations (every
#: ``eval_freq`` = 20 000 steps, as in a default 200 000-step run) and its scoring.
RL_COMMAND_STEPS = 40_000


def target(section: str, tier: str = "paper", n: int | None = None, bound: float | None = None) -> str:
    """The aim printed beside a figure of ``section`` on ``tier`` at ``N = n`` ("" where there is none).

    ``bound`` is the roofline bound of the tier's kernel as a ratio to the figure's reference (its
    env-steps/s over CartPole-v1's), or None when it was not measured: where ``TARGETS["vector_roofline"]``
    names a share of it, the aim is the lower of the ``vector`` aim and that share of the bound.
    """
    aim = TARGETS.get(section, "")
    if section == "vector":
        aim = aim.get(tier, aim["rig"])
    if isinstance(aim, dict):
        aim = aim.get(n, "")
    share = TARGETS["vector_roofline"].get(tier, TARGETS["vector_roofline"]["rig"]).get(n) if tier != "paper" else None
    if section != "vector" or share is None or not aim:
        return str(aim)
    if bound is None:
        return f"{aim} (or >= {share:g} x the {ROOFLINE} if lower)"
    level = float(str(aim).removeprefix(">= "))
    return f">= {min(level, share * bound):.2g} (the lower of {level:g} and {share:g} x {ROOFLINE} {bound:.2g})"


@dataclasses.dataclass(frozen=True)
class Config:
    """``flexarm perf``: how long to time each figure, and on which sizes and tiers.

    Parameters
    ----------
    seconds : float
        Time per timed run (s).
    repeats : int
        Timed runs per figure; the best counts.
    sizes : tuple of int
        Vector env sizes N.
    preset : str
        Comma list of the tiers in the headline.
    presets : tuple of str, optional
        The tiers as a list of words, deprecated: ``--preset`` takes them as a comma list.
    out : Path
        Output folder.
    json : bool
        Print the results as JSON on stdout.
    rl : bool
        Add the rl section: SB3 PPO on FlexArm-v1 against the same PPO on CartPole-v1, learn() steps/s and
        the whole train-rl command.
    rl_preset : str
        Tier of the rl section.
    rl_n_envs : int
        n_envs of the rl section.
    rl_steps : int
        Training steps of the rl section's whole-command run.
    """

    seconds: float = 1.0
    repeats: int = 3
    sizes: tuple[int, ...] = (64, 1024)
    preset: str = option("paper,rig,hard", parse=preset_list)
    presets: tuple[str, ...] | None = option(None, deprecated="use --preset with a comma list (--preset paper,rig)")
    out: Path = option(Path("runs/perf"), parse=out_dir, recorded=False)
    json: bool = False
    rl: bool = False
    rl_preset: str = "rig"
    rl_n_envs: int = 8
    rl_steps: int = RL_COMMAND_STEPS


def check_args(args: Config) -> None:
    """Raise ValueError naming the first bad argument."""
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        raise ValueError(f"--seconds must be a finite time > 0 s, got {args.seconds!r}")
    if args.repeats < 1:
        raise ValueError(f"--repeats must be a whole number >= 1, got {args.repeats!r}")
    bad = [n for n in args.sizes if n < 1]
    if bad:
        raise ValueError(f"--sizes must be whole numbers >= 1, got {bad[0]!r}")
    if args.presets is not None:
        unknown = [p for p in args.presets if p not in presets.names()]
        if unknown:
            raise ValueError(f"--presets must be tiers of {presets.names()}, got {unknown[0]!r}")
    if args.rl_n_envs < 1:
        raise ValueError(f"--rl-n-envs must be a whole number >= 1, got {args.rl_n_envs!r}")
    if args.rl_steps < 1:
        raise ValueError(f"--rl-steps must be a whole number >= 1, got {args.rl_steps!r}")
    if args.rl_preset not in presets.names():
        raise ValueError(f"--rl-preset must be a tier of {presets.names()}, got {args.rl_preset!r}")


def _calibrate(run_n: Callable[[int], float], seconds: float) -> int:
    """The ``n`` for which one run of ``run_n(n)`` takes about ``seconds`` (doubling from 1)."""
    n = 1
    while True:
        elapsed = run_n(n)
        if elapsed >= 0.05 * seconds or n >= 1 << 24:
            break
        n *= 2
    return max(1, int(n * seconds / max(elapsed, 1e-9)))


def interleaved_rates(runners: dict[str, Callable[[int], float]], seconds: float, repeats: int) -> dict[str, float]:
    """Best-of-``repeats`` rates (calls/s) of the runners, their timed runs taken in turn.

    ``run_n(n)`` makes ``n`` calls and returns the time they took (s); ``n`` is calibrated so that
    one run lasts about ``seconds``. Taking the runs of figures that are compared in turn
    exposes them to the same load of a shared machine.
    """
    ns = {name: _calibrate(run_n, seconds) for name, run_n in runners.items()}
    best = dict.fromkeys(runners, math.inf)
    for _ in range(repeats):
        for name, run_n in runners.items():
            best[name] = min(best[name], run_n(ns[name]))
    return {name: ns[name] / best[name] for name in runners}


def best_rate(run_n: Callable[[int], float], seconds: float, repeats: int) -> float:
    """Best-of-``repeats`` rate (calls/s) of one runner (see :func:`interleaved_rates`)."""
    return interleaved_rates({"": run_n}, seconds, repeats)[""]


def _gym_rates(benchmark: Callable[..., float], envs: dict[str, Any], seconds: float, repeats: int) -> dict[str, float]:
    """Best of ``repeats`` runs of a Gymnasium benchmark function (steps/s) per env, seeded, the envs in turn."""
    best = dict.fromkeys(envs, 0.0)
    for _ in range(repeats):
        for name, env in envs.items():
            env.action_space.seed(0)
            best[name] = max(best[name], benchmark(env, target_duration=seconds, seed=0))
    return best


def _zero_action_runner(env: Any) -> Callable[[int], float]:
    """``run_n(n)``: ``n`` steps with action 0, timing the steps only (resets happen untimed between episodes)."""
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)

    def run_n(n: int) -> float:
        step, done_steps, elapsed = env.step, 0, 0.0
        while done_steps < n:
            ended = False
            t0 = perf_counter()
            while done_steps < n and not ended:
                _, _, terminated, truncated, _ = step(action)
                done_steps += 1
                ended = bool(np.any(terminated) or np.any(truncated))
            elapsed += perf_counter() - t0
            if ended:
                env.reset()
        return elapsed

    return run_n


def _reset_runner(env: Any, options: list[dict[str, Any]] | None = None) -> Callable[[int], float]:
    """``run_n(n)``: ``n`` calls of ``env.reset()`` (cycling through ``options`` when given)."""
    env.reset(seed=0)

    def run_n(n: int) -> float:
        reset = env.reset
        t0 = perf_counter()
        if options is None:
            for _ in range(n):
                reset()
        else:
            for k in range(n):
                reset(options=options[k % len(options)])
        return perf_counter() - t0

    return run_n


def _autoreset_runner(env: Any, groups: int) -> tuple[Callable[[int], float], dict[str, int]]:
    """``run_n(n)``: ``n`` zero-action steps of ``env`` (episodes of ``groups − 1`` steps) with autoresets.

    The arms start in ``groups`` turns, one a step, so that as many end at every step; the dict
    returned counts the steps taken and the arms autoreset over all timed runs.
    """
    n = env.num_envs
    action = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    turn = np.arange(n) % groups
    env.reset(seed=0)
    ended = np.zeros(n, dtype=bool)
    for g in range(1, groups):
        _, _, terminated, truncated, _ = env.step(action)
        ended = terminated | truncated
        if (turn == g).any():
            env.reset(options={"reset_mask": turn == g})
            ended &= turn != g
    counts = {"steps": 0, "resets": 0}
    state = {"previous": ended}  # arms that ended at the last step: the next step resets them

    def run_n(steps: int) -> float:
        step, resets, previous = env.step, 0, state["previous"]
        t0 = perf_counter()
        for _ in range(steps):
            _, _, terminated, truncated, _ = step(action)
            resets += int(np.count_nonzero(previous))
            previous = terminated | truncated
        elapsed = perf_counter() - t0
        state["previous"] = previous
        counts["steps"] += steps
        counts["resets"] += resets
        return elapsed

    return run_n, counts


def measure_single(seconds: float, repeats: int, presets: tuple[str, ...] = ("paper",)) -> list[dict[str, Any]]:
    """Rows of the ``single`` headline, its ``zero_action`` twin and the single env's ``reset`` rows.

    ``FlexArm-v1`` is the default (``paper``) tier; each other tier of ``presets`` adds a
    ``FlexArm-v1 <preset>`` row to the headline.
    """
    ids = ("FlexArm-v1", *SINGLE_REFERENCES)
    envs = {env_id: gym.make(env_id) for env_id in ids}
    tiers = {f"FlexArm-v1 {p}": gym.make("FlexArm-v1", preset=p) for p in presets if p != "paper"}
    random_rates = _gym_rates(benchmark_step, {**envs, **tiers}, seconds, repeats)
    zero_rates = interleaved_rates({k: _zero_action_runner(env) for k, env in envs.items()}, seconds, repeats)
    # The reset and the step it is compared with, timed in turn in short runs (their ratio is the figure).
    flex = envs["FlexArm-v1"]
    pair = interleaved_rates(
        {"step": _zero_action_runner(flex), "reset": _reset_runner(flex)}, seconds / 10, 10 * repeats
    )
    for env in (*envs.values(), *tiers.values()):
        env.close()
    rows: list[dict[str, Any]] = []
    for section, workload, rates in (("single", RANDOM, random_rates), ("zero_action", ZERO, zero_rates)):
        for subject in ("FlexArm-v1", *(tiers if section == "single" else ())):
            ours = rates[subject]
            for ref in SINGLE_REFERENCES:
                ratio = ours / rates[ref]
                aim = target(section) if ref == "Pendulum-v1" else ""
                rows.append(_row(section, subject, "", workload, "steps_per_s", ours, "1/s", ref, ratio, aim))
        for ref in SINGLE_REFERENCES:
            rows.append(_row(section, ref, "", workload, "steps_per_s", rates[ref], "1/s"))
    step_us, reset_us = 1e6 / pair["step"], 1e6 / pair["reset"]
    rows.append(_row("reset", "FlexArm-v1 step", "", ZERO, "us_per_arm", step_us, "us"))
    rows.append(
        _row(
            "reset",
            "FlexArm-v1 reset()",
            "",
            "env.reset()",
            "us_per_arm",
            reset_us,
            "us",
            "FlexArm-v1 step",
            reset_us / step_us,
        )
    )
    return rows


@dataclasses.dataclass(frozen=True)
class Roofline:
    """The limit of one tier's compiled kernel on this machine: its operations per arm-step against the peak.

    Attributes
    ----------
    tier : str
    peak : float
        The machine's measured peak for one core (GFLOP/s).
    counts : dict of str to float
        The operations of one arm-step (one sensor sample of one arm) by name, and ``flops``
        (:func:`flexarm_env.compiled.count_flops`).
    frame_skip : int
        Sensor samples per env step of the tier's env.
    """

    tier: str
    peak: float
    counts: dict[str, float]
    frame_skip: int

    @property
    def flops(self) -> float:
        """Floating-point operations of one arm-step."""
        return self.counts["flops"]

    @property
    def arm_steps_per_s(self) -> float:
        """The bound: arm-steps/s if every operation ran at the peak (peak ÷ flops)."""
        return self.peak * 1e9 / self.flops

    @property
    def env_steps_per_s(self) -> float:
        """The bound in env-steps/s (sub-env steps) at the env's ``frame_skip``."""
        return self.arm_steps_per_s / self.frame_skip


#: The counters of :func:`flexarm_env.compiled.count_flops` that are calls of math functions, given rows.
NAMED_CALLS = ("sqrt", "cos", "sin", "expm1", "tanh")


def measure_roofline(
    seconds: float, presets: tuple[str, ...] = ("paper",)
) -> tuple[dict[str, Roofline], list[dict[str, Any]], str | None]:
    """The ``roofline`` section's peak, flop and bound rows, per tier of ``presets``.

    The peak is the best of 5 runs of the FMA loop, ``min(0.2, seconds)`` in all; the flops are
    counted over 16 zero-action steps of 8 arms of the tier's vector env (``gym.make_vec`` of
    ``FlexArm-v1`` with ``preset``, as the ``vector`` section makes it) through the counting build.
    Returns the tiers' :class:`Roofline`, the rows, and why the section was skipped (or None).
    """
    if not compiled.available():
        return {}, [], f"roofline skipped: {compiled.unavailable_reason()}"
    if compiled.load_counting() is None:
        return {}, [], f"roofline skipped: {compiled.counting_reason()}"
    peak = compiled.fma_peak(min(0.2, seconds))
    lanes = "4-wide (AVX2)" if compiled.fma_lanes() == 4 else "scalar"
    rows = [
        _row(
            "roofline",
            "machine, one core",
            "",
            f"FMA loop: 12 independent chains, {lanes}, an FMA = 2 flops",
            "peak_gflop_per_s",
            peak,
            "GFLOP/s",
        )
    ]
    lines: dict[str, Roofline] = {}
    for tier in presets:
        env = gym.make_vec("FlexArm-v1", num_envs=8, vectorization_mode="vector_entry_point", preset=tier)
        base: Any = env.unwrapped
        if getattr(base, "kernel", None) is None:
            env.close()
            continue
        env.reset(seed=0)
        counts = compiled.count_flops(base, 16)
        line = lines[tier] = Roofline(tier, peak, counts, int(base.frame_skip))
        env.close()
        subject = f"FlexArm-v1 {tier} kernel"
        parts = ", ".join(f"{name} {counts[name]:.4g}" for name in compiled.FLOP_WEIGHTS if counts[name])
        others = ", ".join(f"{name} {counts[name]:.4g}" for name in ("neg", "cmp", "fabs", "copysign", "floor"))
        counted = f"counted by the kernel's counting build: {parts}; not flops: {others}"
        rows.append(_row("roofline", subject, "", counted, "flop_per_arm_step", line.flops, "flop"))
        for name in NAMED_CALLS:
            if counts[name]:
                rows.append(
                    _row(
                        "roofline",
                        subject,
                        "",
                        "calls (not in the flops)",
                        f"{name}_per_arm_step",
                        counts[name],
                        "calls",
                    )
                )
        bound = f"peak / flops per arm-step, frame_skip {line.frame_skip}"
        rows.append(_row("roofline", subject, "", bound, "bound_ns_per_arm_step", 1e9 / line.arm_steps_per_s, "ns"))
        rows.append(_row("roofline", subject, "", bound, "bound_arm_steps_per_s", line.arm_steps_per_s, "1/s"))
        rows.append(_row("roofline", subject, "", bound, "bound_env_steps_per_s", line.env_steps_per_s, "1/s"))
    return lines, rows, None


def roofline_rows(line: Roofline, subject: str, n: int, random_rate: float, zero_rate: float) -> list[dict[str, Any]]:
    """The ``roofline`` rows of one compiled vector env at size ``n``: ns per arm-step of its zero-action run,
    and the fraction of the bound its zero-action and random-action env-steps/s reach."""
    ns = 1e9 / (zero_rate * line.frame_skip)
    reference = ROOFLINE
    return [
        _row("roofline", subject, n, ZERO, "ns_per_arm_step", ns, "ns"),
        _row(
            "roofline",
            f"{subject}, zero action",
            n,
            ZERO,
            "env_steps_per_s",
            zero_rate,
            "1/s",
            reference,
            zero_rate / line.env_steps_per_s,
        ),
        _row(
            "roofline",
            subject,
            n,
            RANDOM,
            "env_steps_per_s",
            random_rate,
            "1/s",
            reference,
            random_rate / line.env_steps_per_s,
        ),
    ]


def measure_vector(
    seconds: float,
    repeats: int,
    sizes: list[int],
    presets: tuple[str, ...] = ("paper",),
    roofline: dict[str, Roofline] | None = None,
) -> tuple[list[dict[str, Any]], str | None]:
    """Rows of the ``vector`` headline, its ``zero_action`` twin and the vector env's ``reset`` rows.

    ``FlexArm-v1 <backend>`` is the default (``paper``) tier; each other tier of ``presets`` adds
    a ``FlexArm-v1 <preset> <backend>`` row per backend to the headline (the compiled kernel runs
    every tier). With ``roofline`` (:func:`measure_roofline`), each compiled subject of a tier in it
    adds its ``roofline`` rows (:func:`roofline_rows`), and the vector aims that depend on the bound
    are resolved against it. Also returns why the compiled backend was skipped (or None).
    """
    skipped = None if compiled.available() else f"compiled backend skipped: {compiled.unavailable_reason()}"
    backends = ["numpy"] + (["compiled"] if skipped is None else [])
    rows: list[dict[str, Any]] = []
    for n in sizes:
        envs = {}
        for subject in (VECTOR_REFERENCE, *(f"FlexArm-v1 {backend}" for backend in backends)):
            env_id, _, backend = subject.partition(" ")
            kwargs: dict[str, Any] = {"backend": backend} if backend else {}
            envs[subject] = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
        others = [(f"FlexArm-v1 {p} {backend}", p, backend) for p in presets if p != "paper" for backend in backends]
        tiers = {
            label: gym.make_vec(
                "FlexArm-v1", num_envs=n, vectorization_mode="vector_entry_point", preset=p, backend=backend
            )
            for label, p, backend in others
        }
        # Each FlexArm-v1 subject's tier, beside its label: the default subjects are paper's.
        tier_of = {f"FlexArm-v1 {backend}": "paper" for backend in backends} | {label: p for label, p, _ in others}
        timed = {**envs, **tiers}
        random_rates = _gym_rates(benchmark_vector_step, timed, seconds, repeats)
        zero_rates = interleaved_rates({k: _zero_action_runner(env) for k, env in timed.items()}, seconds, repeats)
        zero_rates = {k: n * rate for k, rate in zero_rates.items()}
        for env in timed.values():
            env.close()
        lines = roofline or {}
        for section, workload, rates in (("vector", RANDOM, random_rates), ("zero_action", ZERO, zero_rates)):
            for subject, tier in tier_of.items():
                ratio = rates[subject] / rates[VECTOR_REFERENCE]
                compiled_line = lines.get(tier) if subject.endswith(" compiled") else None
                bound = None if compiled_line is None else compiled_line.env_steps_per_s / rates[VECTOR_REFERENCE]
                aim = target(section, tier, n, bound)
                rows.append(
                    _row(
                        section,
                        subject,
                        n,
                        workload,
                        "env_steps_per_s",
                        rates[subject],
                        "1/s",
                        VECTOR_REFERENCE,
                        ratio,
                        aim,
                    )
                )
            rows.append(_row(section, VECTOR_REFERENCE, n, workload, "env_steps_per_s", rates[VECTOR_REFERENCE], "1/s"))
        for subject in tier_of:
            rows.append(
                _row(
                    "random_vs_zero",
                    subject,
                    n,
                    "random actions with resets ÷ zero action without",
                    "env_steps_per_s",
                    random_rates[subject],
                    "1/s",
                    f"{subject}, zero action",
                    random_rates[subject] / zero_rates[subject],
                    target("random_vs_zero", n=n),
                )
            )
        for subject, tier in tier_of.items():
            if subject.endswith(" compiled") and tier in lines:
                rows += roofline_rows(lines[tier], subject, n, random_rates[subject], zero_rates[subject])
        for backend in backends:
            rows += _vector_reset_rows(n, backend, seconds, repeats)
    return rows, skipped


def _vector_reset_rows(n: int, backend: str, seconds: float, repeats: int) -> list[dict[str, Any]]:
    """The vector env's reset rows at size ``n``: ``k`` arms at a time against the step without resets.

    The step, the masked resets and the steps with autoresets are timed in turn in short runs, so
    that the autoreset figure, which takes the plain step's arm-steps out of the steps with
    resets, sees one load.
    """
    k = max(1, n // RESET_SHARE)
    groups = min(RESET_SHARE, n) if n > 1 else 2
    masks = [{"reset_mask": np.arange(n) // k == g} for g in range(n // k)]
    base = make_scenario("exp1")
    cut = (groups - 1) * 1e-3  # episodes of groups − 1 samples (1 ms each)
    short = dataclasses.replace(base, duration=cut, window=(0.0, cut))

    def make(**kwargs: Any) -> Any:
        return gym.make_vec(
            "FlexArm-v1", num_envs=n, vectorization_mode="vector_entry_point", backend=backend, **kwargs
        )

    plain, masked, ending = make(), make(), make(scenario=short)
    auto_run, counts = _autoreset_runner(ending, groups)
    rates = interleaved_rates(
        {"step": _zero_action_runner(plain), "mask": _reset_runner(masked, masks), "auto": auto_run},
        seconds / 10,
        10 * repeats,
    )
    for env in (plain, masked, ending):
        env.close()
    subject = f"FlexArm-v1 {backend}"
    step_us = 1e6 / rates["step"] / n  # one arm-step: the vector step's time over its N arms
    mask_us = 1e6 / rates["mask"] / k
    resets_per_step = counts["resets"] / counts["steps"]
    # An arm that autoresets sits the step's sample out (Gymnasium's next-step autoreset), so its
    # reset is what it takes in place of its arm-step: the step with resets less the arm-steps the
    # other arms still take. (The time above the whole plain step would charge the reset less the
    # sample it replaces, which is 0 or below where a reset costs no more than a sample.)
    still_us = (n - resets_per_step) * step_us  # per vector step, the arms that do step
    auto_us = (1e6 / rates["auto"] - still_us) / resets_per_step if resets_per_step > 0 else math.nan
    rows = [_row("reset", f"{subject} step", n, ZERO, "us_per_arm", step_us, "us")]
    for kind, workload, value in (
        ("reset_mask", f"reset(options={{'reset_mask': mask}}), {k} of {n} arms", mask_us),
        ("autoreset", f"next-step autoreset, {resets_per_step:.3g} of {n} arms a step", auto_us),
    ):
        ratio = value / step_us
        rows.append(
            _row(
                "reset",
                f"{subject} {kind}",
                n,
                workload,
                "us_per_arm",
                value,
                "us",
                f"{subject} step",
                ratio,
            )
        )
    return rows


def measure_estimators(seconds: float, repeats: int) -> tuple[list[dict[str, Any]], str | None]:
    """Rows for the estimator section, or no rows and the reason when ``estimators`` is missing."""
    try:
        import estimators
    except ImportError as err:
        return [], f"estimators not importable ({err}); estimator section skipped"

    # A 60 s rig-like recording (the offline speed-up is measured on 60 s): exp2, 15 periods.
    rec = record("exp2", payload="m2", seed=0, scenario_kwargs={"periods": 15})
    t, theta_m, torque = rec.t, rec.theta_m, rec.torque
    samples = list(zip(t.tolist(), theta_m.tolist(), torque.tolist()))
    rows: list[dict[str, Any]] = []
    for name in estimators.available():
        est = estimators.make(name)

        def online(n: int, est: Any = est) -> float:
            done, elapsed = 0, 0.0
            while done < n:  # replay the episode from the constructed state as often as needed
                est.restart()
                update = est.update
                t0 = perf_counter()
                for a, b, c in samples[: n - done]:
                    update(a, b, c)
                elapsed += perf_counter() - t0
                done += min(n - done, len(samples))
            return elapsed

        online_rate = best_rate(online, seconds, repeats)
        rows.append(_row("estimator", name, "", "exp2, 60 s", "us_per_update", 1e6 / online_rate, "us"))
        if getattr(est, "batch", None) is not None:

            def offline(n: int, est: Any = est) -> float:
                t0 = perf_counter()
                for _ in range(n):
                    estimators.run(est, t, theta_m, torque)
                return perf_counter() - t0

            rate = best_rate(offline, seconds, repeats) * len(t)
            rows.append(
                _row(
                    "estimator_offline",
                    name,
                    "",
                    "exp2, 60 s",
                    "samples_per_s",
                    rate,
                    "1/s",
                    "online update",
                    rate / online_rate,
                )
            )
    return rows, None


def measure_rl(
    repeats: int, config: TrainConfig, rollouts: int = 1, command_steps: int = RL_COMMAND_STEPS
) -> list[dict[str, Any]]:
    """Rows of the ``rl`` section: SB3 PPO on FlexArm-v1 (``config``'s tier) against PPO on CartPole-v1.

    ``config`` is train-rl's configuration (:class:`benchmarks.train_rl.TrainConfig`) that both sides
    use: its tier (``preset``, one), ``n_envs``, hyperparameters, evaluation and scoring.

    ``learn()``: the same PPO (the hyperparameters of :class:`benchmarks.train_rl.TrainConfig`) and
    ``n_envs`` train on FlexArm-v1 through :class:`controllers.rl_vec_env.FlexArmVecEnv` (the default
    of ``flexarm train-rl``), on FlexArm-v1 through SB3's ``DummyVecEnv`` over single envs, and on
    ``CartPole-v1`` through ``DummyVecEnv`` (SB3's ``make_vec_env``). Each timed run is
    ``model.learn`` over ``rollouts`` rollouts (collection and update), after one untimed; the
    ``3 · repeats`` runs of each are taken in turn and the best counts (a shared machine's load
    comes and goes on the scale of one run).

    The whole command: :func:`benchmarks.train_rl.train` (``flexarm train-rl --preset PRESET
    --n-envs N --steps command_steps`` with ``config``'s other values: training with its periodic
    evaluations, saving and scoring) against :func:`cartpole_command` with the same settings,
    ``repeats`` runs of each in turn, timed end to end, in steps/s; the best of each counts.
    """
    import torch
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env

    preset, n_envs = config.preset, config.n_envs
    config = dataclasses.replace(config, progress=False)
    torch.set_num_threads(config.torch_threads)
    flexarm = "PPO FlexArm-v1 (FlexArmVecEnv)"
    reference = "PPO CartPole-v1 (DummyVecEnv)"
    envs = {
        flexarm: make_vec_env(config, n_envs, 0),
        "PPO FlexArm-v1 (DummyVecEnv)": make_vec_env(dataclasses.replace(config, vec_env="dummy"), n_envs, 0),
        reference: sb3_make_vec_env("CartPole-v1", n_envs=n_envs, seed=0),
    }
    models = {name: build_model(config, env, 0) for name, env in envs.items()}
    steps = rollouts * config.ppo_n_steps * n_envs
    for model in models.values():  # warm up: the first reset, torch's first calls
        model.learn(config.ppo_n_steps * n_envs)
    best = dict.fromkeys(models, 0.0)
    for _ in range(3 * repeats):
        for name, model in models.items():
            t0 = perf_counter()
            model.learn(steps, reset_num_timesteps=False)
            best[name] = max(best[name], steps / (perf_counter() - t0))
    for env in envs.values():
        env.close()
    workload = f"PPO, TrainConfig hyperparameters, {rollouts} rollouts of {config.ppo_n_steps} x {n_envs} steps"
    rows = []
    for name, rate in best.items():
        ratio: float | str = rate / best[reference] if name != reference else ""
        subject = name.replace("FlexArm-v1", f"FlexArm-v1 {preset}")
        aim = target("rl") if name == flexarm else ""
        rows.append(
            _row(
                "rl",
                subject,
                n_envs,
                workload,
                "steps_per_s",
                rate,
                "1/s",
                reference if ratio != "" else "",
                ratio,
                aim,
            )
        )
    command = dataclasses.replace(config, steps=command_steps)
    rates = dict.fromkeys((flexarm, reference), 0.0)
    with tempfile.TemporaryDirectory(prefix="flexarm-perf-rl-") as tmp:
        for k in range(repeats):  # in turn, the best of each (as above)
            t0 = perf_counter()
            train(dataclasses.replace(command, out=Path(tmp) / f"flexarm{k}"))
            rates[flexarm] = max(rates[flexarm], command_steps / (perf_counter() - t0))
            t0 = perf_counter()
            cartpole_command(command, Path(tmp) / f"cartpole{k}")
            rates[reference] = max(rates[reference], command_steps / (perf_counter() - t0))
    workload = (
        f"whole train-rl command: {command_steps} steps, evaluation every {config.eval_freq} "
        f"({config.eval_episodes} episodes), saving, scoring ({config.score_episodes} episodes x 3 policies)"
    )
    rows.append(
        _row(
            "rl",
            f"PPO FlexArm-v1 {preset} (flexarm train-rl)",
            n_envs,
            workload,
            "steps_per_s",
            rates[flexarm],
            "1/s",
            "PPO CartPole-v1 (the same pipeline)",
            rates[flexarm] / rates[reference],
            target("rl_command"),
        )
    )
    rows.append(
        _row(
            "rl",
            "PPO CartPole-v1 (the same pipeline)",
            n_envs,
            workload,
            "steps_per_s",
            rates[reference],
            "1/s",
            "",
            "",
            "",
        )
    )
    return rows


def cartpole_command(config: TrainConfig, out: Path) -> None:
    """``flexarm train-rl``'s pipeline on CartPole-v1: the reference of the rl section's whole command.

    The same PPO (:func:`benchmarks.train_rl.build_model`), ``n_envs`` and ``steps``; train-rl's
    evaluation (:func:`benchmarks.train_rl.evaluation_callback`) on one env, saving the best model;
    the final model saved; then ``score_episodes`` seeded episodes of each of three policies
    (action 0, the best and the final model), as train-rl scores open loop and its two models.
    Files go to ``out``.
    """
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env

    out.mkdir(parents=True, exist_ok=True)
    env = sb3_make_vec_env("CartPole-v1", n_envs=config.n_envs, seed=config.seed_values[0])
    eval_env = sb3_make_vec_env("CartPole-v1", n_envs=1, seed=config.eval_seed)
    model = build_model(config, env, config.seed_values[0])
    model.learn(total_timesteps=config.steps, callback=evaluation_callback(config, out, eval_env))
    env.close()
    eval_env.close()
    model.save(out / "final_model.zip")
    if not (out / "best_model.zip").exists():
        model.save(out / "best_model.zip")
    policies: list[Any] = [None, type(model).load(out / "best_model.zip"), type(model).load(out / "final_model.zip")]
    single = gym.make("CartPole-v1")
    for policy in policies:
        for k in range(config.score_episodes):
            observation, _ = single.reset(seed=config.score_seed + k)
            ended = False
            while not ended:
                action = 0 if policy is None else policy.predict(observation, deterministic=True)[0]
                observation, _, terminated, truncated, _ = single.step(action)
                ended = terminated or truncated
    single.close()


def _row(
    section: str,
    subject: str,
    num_envs: int | str,
    workload: str,
    metric: str,
    value: float,
    unit: str,
    reference: str = "",
    ratio: float | str = "",
    target: str = "",
) -> dict[str, Any]:
    return {
        "section": section,
        "subject": subject,
        "num_envs": num_envs,
        "workload": workload,
        "metric": metric,
        "value": value,
        "unit": unit,
        "reference": reference,
        "ratio": ratio,
        "target": target,
    }


def _ratio_text(ratio: float) -> str:
    """A ratio to 2 decimals, or to 2 significant figures below 0.1 (a fraction of the roofline bound)."""
    return f"{ratio:.2f}" if not abs(ratio) < 0.1 else f"{ratio:.2g}"


def format_table(rows: list[dict[str, Any]]) -> str:
    """The rows as a Markdown table (values to 3 significant figures, ratios to 2 decimals, 2 figures below 0.1)."""
    lines = [
        "| section | subject | N | workload | metric | value | vs | ratio | target |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ratio = _ratio_text(r["ratio"]) if isinstance(r["ratio"], float) else ""
        lines.append(
            f"| {r['section']} | {r['subject']} | {r['num_envs']} | {r['workload']} | {r['metric']} | "
            f"{r['value']:.3g} | {r['reference']} | {ratio} | {r['target']} |"
        )
    return "\n".join(lines)


def headline_ratios(rows: list[dict[str, Any]]) -> dict[str, float]:
    """``"subject vs reference (N=…)"`` → ratio, for every row that has a reference."""
    ratios = {}
    for r in rows:
        if r["reference"]:
            size = f" (N={r['num_envs']})" if r["num_envs"] != "" else ""
            prefix = "" if r["section"] in ("single", "vector", "rl") else f"{r['section']}: "
            ratios[f"{prefix}{r['subject']} vs {r['reference']}{size}"] = r["ratio"]
    return ratios


def run(args: Config) -> int:
    """Run ``flexarm perf``, its files written through :func:`benchmarks.runinfo.staged_output`.

    Raises
    ------
    UsageError
        A bad argument (named) or an ``--out`` that cannot be written, before anything is measured.
    """
    try:
        check_args(args)
    except ValueError as err:
        raise UsageError(str(err)) from None
    with staged_output(args.out) as stage:
        text, result = _measure(args, stage)
    text += f"\nwrote {args.out / 'perf.csv'} and {args.out / 'config.json'}"
    if args.json:
        print(text, file=sys.stderr)
        print(json.dumps(result, indent=2))
    else:
        print(text)
    return 0


def _measure(args: Config, out: Path) -> tuple[str, dict[str, Any]]:
    """Every section's measurements, written to ``out`` (the staged folder); returns the table and the JSON."""
    tiers = tuple(dict.fromkeys(args.presets or args.preset.split(",")))
    lines, roofline, skipped_roofline = measure_roofline(args.seconds, tiers)
    rows = measure_single(args.seconds, args.repeats, tiers)
    vector_rows, skipped_env = measure_vector(args.seconds, args.repeats, list(args.sizes), tiers, lines)
    est_rows, skipped_est = measure_estimators(args.seconds, args.repeats)
    rows += roofline + vector_rows + est_rows
    if args.rl:
        config = TrainConfig(preset=args.rl_preset, n_envs=args.rl_n_envs)
        rows += measure_rl(args.repeats, config, command_steps=args.rl_steps)
    order = [
        "single",
        "vector",
        "random_vs_zero",
        "roofline",
        "rl",
        "reset",
        "zero_action",
        "estimator",
        "estimator_offline",
    ]
    rows.sort(key=lambda r: order.index(r["section"]))  # stable: the headline first
    skipped = "; ".join(reason for reason in (skipped_env, skipped_roofline, skipped_est) if reason) or None
    write_csv(out / "perf.csv", rows, COLUMNS)
    ratios = headline_ratios(rows)
    write_config(out, args, ratios=ratios, targets=TARGETS, skipped=skipped)
    text = format_table(rows) + "\n\nratios: " + ", ".join(f"{k}: {_ratio_text(v)}" for k, v in ratios.items())
    if skipped:
        text += f"\n{skipped}"
    return text, {"rows": rows, "ratios": ratios, "skipped": skipped}
