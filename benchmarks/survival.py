"""How long a uniformly random policy survives on FlexArm-v1, per scenario and action scaling.

An agent explores with something close to ``action_space.sample()``. If that ends every episode
at the strain limit within a few control steps, the agent sees almost nothing of the task. This
command measures, for each scenario and each candidate action scaling:

- ``random``: a new ``action_space.sample()`` every ``control_period`` (the action is held in
  between, exactly as ``frame_skip`` holds it);
- ``resonant``: a bad policy, a full-scale square wave at the first natural frequency of the
  episode's starting payload (``sqrt(c / (m l²))``), which pumps the lightly damped beam mode
  (damping ratio about 0.002): a scaling under which it survives has made the strain limit
  unreachable.

Candidate scalings are the servo offset limit (``offset_limit``, rad at ``|a| = 1``) and,
optionally, a command rate limit as real drives have (``rate_limit``, rad/s on the servo offset,
applied at every 1 ms sample: the drive ramps to each new command instead of stepping to it).
The rate limit is the env's own (``offset_rate``, :func:`flexarm_env.dynamics.slew_offset`).
The envs run at ``frame_skip = 1`` (1 ms samples), in the vector env (equal to single envs).

A policy may also be a controller spec of :func:`controllers.make` (``oracle``, ``fixed``,
``adaptive:algebraic``, ...): it acts at every 1 ms sample, as in ``flexarm vibration``, is
designed on the tier's own model at the candidate's offset limit and rate limit
(``config=env.config``), and shows what an action scaling costs a good controller (its rows carry
the env's control period, 0.001 s, whatever ``--control-periods`` says).

Every case runs on each tier of ``--preset`` (a comma list, ``paper,rig``), the same seeds on each.
Per episode (one arm of the vector env, one seed), the time it ended (s) and how: ``strain
limit``, ``non-finite state`` or ``truncated`` (it lasted the whole scenario; its time is then
censored at the scenario's end). Writes ``survival.csv`` (tidy: one episode a row, its tier in the
``preset`` column), ``survival_summary.csv`` (per tier and case: median and quartiles of the
survival time, fraction ended by the strain limit), ``survival.md`` (a table per tier),
``config.json`` and ``survival.png`` (a row of panels per tier) to ``--out``.

Run it as ``flexarm survival``; ``python -m benchmarks.survival`` still works for one release, with a
deprecation warning.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import controllers
import flexarm_env  # noqa: F401  (registers FlexArm-v1)
from benchmarks import cli
from benchmarks.argtypes import UsageError, number, out_dir, positive_int, seed, tiers
from benchmarks.dataclass_args import deprecation, option
from benchmarks.rollout import run_episodes as rollouts
from benchmarks.runinfo import staged_output, write_config, write_csv, write_figure
from controllers.registry import parse
from flexarm_env import presets
from flexarm_env.vector_env import FlexArmVectorEnv

POLICIES = ("random", "resonant")
SCENARIOS = ("exp1", "exp2", "exp3", "pick_and_place", "mix")
ENDS = ("strain limit", "non-finite state", "truncated")


@dataclass(frozen=True)
class Scaling:
    """One candidate action scaling.

    Parameters
    ----------
    offset_limit : float
        Servo offset at ``|a| = 1`` (rad).
    control_period : float
        Time (s) each policy action is held: 0.001 is the env's default ``frame_skip = 1``, 0.01
        the 100 Hz of ``flexarm train-rl``.
    rate_limit : float
        Largest rate of change of the servo offset (rad/s); ``inf`` for none.
    """

    offset_limit: float
    control_period: float
    rate_limit: float = math.inf

    def __post_init__(self) -> None:
        for name in ("offset_limit", "control_period"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if not self.rate_limit > 0:
            raise ValueError(f"rate_limit must be > 0 rad/s (inf for none), got {self.rate_limit!r}")


def run_episodes(
    scenario: str, scaling: Scaling, policy: str, episodes: int, seed: int, preset: str = "paper"
) -> list[dict[str, Any]]:
    """``episodes`` episodes of ``policy`` on ``scenario`` of tier ``preset`` (seeds ``seed, seed + 1, …``).

    Returns
    -------
    list of dict
        ``seed``, ``duration`` (s, the scenario's), ``survival`` (s, when it ended; the duration
        when truncated) and ``end`` (one of :data:`ENDS`).
    """
    if policy not in POLICIES:
        return _controller_episodes(scenario, scaling, policy, episodes, seed, preset)
    env = gym.make_vec(
        "FlexArm-v1",
        num_envs=episodes,
        vectorization_mode="vector_entry_point",
        scenario=scenario,
        offset_limit=scaling.offset_limit,
        offset_rate=scaling.rate_limit,
        preset=preset,
    )

    base = env.unwrapped
    if not isinstance(base, FlexArmVectorEnv):
        raise TypeError(f"FlexArm-v1's vector entry point gave {type(base).__name__}, not FlexArmVectorEnv")
    dt = base.sensors.dt
    hold = max(1, round(scaling.control_period / dt))
    _, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    scenarios = [s for s in base.scenarios if s is not None]
    assert len(scenarios) == episodes  # every arm has just been reset
    duration = np.array([s.duration for s in scenarios])
    omega = np.array([base.link.natural_frequency(m) for m in info["payload"]])
    alive = np.ones(episodes, dtype=bool)
    survival = duration.copy()
    end = np.full(episodes, "truncated", dtype=object)
    command = np.zeros(episodes)
    k = 0
    while alive.any():
        if k % hold == 0:
            if policy == "random":
                command = env.action_space.sample().reshape(-1).astype(float)
            else:
                command = np.sign(np.sin(omega * k * dt) + 1e-12)
        _, _, terminated, truncated, info = env.step(command.astype(np.float32).reshape(-1, 1))
        k += 1
        ended = alive & (terminated | truncated)
        if ended.any():
            survival[ended] = info["time"][ended]
            failure = info.get("failure")
            for i in np.flatnonzero(ended & terminated).tolist():
                end[i] = failure[i] if failure is not None else "strain limit"
            alive &= ~ended
    env.close()
    return [
        {"seed": seed + i, "duration": float(duration[i]), "survival": float(survival[i]), "end": str(end[i])}
        for i in range(episodes)
    ]


def check_policy(policy: str) -> str:
    """``policy`` if it is one of :data:`POLICIES` or a controller spec, else ValueError naming it."""
    if policy in POLICIES:
        return policy

    try:
        parse(policy)
    except ValueError as err:
        raise ValueError(f"policy must be one of {POLICIES} or a controller spec, got {policy!r} ({err})") from None
    return policy


def _controller_episodes(
    scenario: str, scaling: Scaling, spec: str, episodes: int, seed: int, preset: str
) -> list[dict[str, Any]]:
    """:func:`run_episodes` for a controller: one per arm, acting at every sample."""
    check_policy(spec)
    config = presets.get(preset).replace(
        scenario=scenario, offset_limit=scaling.offset_limit, offset_rate=scaling.rate_limit
    )
    envs = FlexArmVectorEnv(episodes, config=config)
    predictors = [
        controllers.make(spec, dt=envs.dt, offset_limit=envs.offset_limit, config=envs.config) for _ in range(episodes)
    ]
    seeds = [seed + i for i in range(episodes)]
    out = []
    for i, (episode, s) in enumerate(zip(rollouts(predictors, envs, seeds), envs.scenarios)):
        assert s is not None
        failure = episode.meta["failure"]
        end = "truncated" if not episode.meta["terminated"] else (failure or "strain limit")
        survival = s.duration if end == "truncated" else float(episode.t[-1])
        out.append({"seed": seeds[i], "duration": float(s.duration), "survival": survival, "end": str(end)})
    return out


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per tier, scenario, scaling and policy: episodes, median and quartiles of the survival (s), fractions by end."""
    keys = list(dict.fromkeys(_key(r) for r in rows))
    out = []
    for key in keys:
        sel = [r for r in rows if _key(r) == key]
        t = np.array([r["survival"] for r in sel])
        q1, med, q3 = np.percentile(t, [25, 50, 75])
        preset, scenario, offset_limit, control_period, rate_limit, policy = key
        out.append(
            {
                "preset": preset,
                "scenario": scenario,
                "offset_limit": offset_limit,
                "control_period": control_period,
                "rate_limit": rate_limit,
                "policy": policy,
                "episodes": len(sel),
                "median_survival_s": float(med),
                "q1_s": float(q1),
                "q3_s": float(q3),
                "median_duration_s": float(np.median([r["duration"] for r in sel])),
                "strain_limit_fraction": float(np.mean([r["end"] == "strain limit" for r in sel])),
                "nonfinite_fraction": float(np.mean([r["end"] == "non-finite state" for r in sel])),
                "truncated_fraction": float(np.mean([r["end"] == "truncated" for r in sel])),
            }
        )
    return out


def _key(r: dict[str, Any]) -> tuple[Any, ...]:
    return (r["preset"], r["scenario"], r["offset_limit"], r["control_period"], r["rate_limit"], r["policy"])


def markdown_table(summary: list[dict[str, Any]]) -> str:
    """One line per scenario, scaling and policy: median [IQR] survival and the strain-limit fraction."""
    lines = [
        "| scenario | offset_limit (rad) | control period (s) | rate limit (rad/s) | policy | median survival (s) "
        "[IQR] | ended by the strain limit | episode (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for e in summary:
        rate = "none" if math.isinf(e["rate_limit"]) else f"{e['rate_limit']:g}"
        lines.append(
            f"| {e['scenario']} | {e['offset_limit']:g} | {e['control_period']:g} | {rate} | {e['policy']} | "
            f"{e['median_survival_s']:.3f} [{e['q1_s']:.3f}–{e['q3_s']:.3f}] | {e['strain_limit_fraction']:.0%} | "
            f"{e['median_duration_s']:g} |"
        )
    return "\n".join(lines)


def plot(summary: list[dict[str, Any]], out: Path) -> Path:
    """Median survival of the random policy against the offset limit: a row per tier, a panel per control period.

    One line per scenario and rate limit.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tiers = list(dict.fromkeys(e["preset"] for e in summary))
    periods = sorted({e["control_period"] for e in summary})
    fig, axes = plt.subplots(
        len(tiers), len(periods), figsize=(6 * len(periods), 4 * len(tiers)), squeeze=False, sharey=True
    )
    for row, tier in zip(axes, tiers):
        for ax, period in zip(row, periods):
            sel = [e for e in summary if (e["preset"], e["control_period"], e["policy"]) == (tier, period, "random")]
            for scenario, rate in dict.fromkeys((e["scenario"], e["rate_limit"]) for e in sel):
                line = sorted(
                    (e["offset_limit"], e["median_survival_s"])
                    for e in sel
                    if (e["scenario"], e["rate_limit"]) == (scenario, rate)
                )
                label = f"{scenario}, rate limit " + ("none" if math.isinf(rate) else f"{rate:g} rad/s")
                ax.plot(*zip(*line), marker="o", label=label, ls="-" if math.isinf(rate) else "--")
            ax.axhline(1.0, color="k", lw=0.8, ls=":")
            title = f"{tier} tier, control period {period:g} s"
            ax.set(xscale="log", yscale="log", xlabel="offset_limit (rad)", title=title)
            ax.grid(alpha=0.3)
        row[0].set_ylabel("median survival of a random policy (s)")
        if row[-1].get_legend_handles_labels()[1]:  # a controller-only run draws no random policy's line
            row[-1].legend(fontsize=6)
    return write_figure(fig, out / "survival.png")


def _positive(text: str) -> float:
    """A number > 0, infinity included (a rate limit of inf is none)."""
    return number(text, lambda v: v > 0, "expected a number > 0")


@dataclass(frozen=True)
class Config:
    """``flexarm survival``: the scenarios, action scalings and policies to measure.

    Parameters
    ----------
    scenarios : tuple of str
        Scenarios.
    offset_limits : tuple of float
        Candidate servo offsets at |a| = 1 (rad; the env's default is 0.025).
    control_periods : tuple of float
        Action hold times (s).
    rate_limits : tuple of float
        Command rate limits (rad/s; inf for none).
    policies : tuple of str
        Policies: random, resonant or controller specs (oracle, fixed, adaptive:algebraic, ...).
    episodes : int
        Episodes per case, one seed each.
    seed : int
        Seed of the first episode.
    preset : str
        Comma list of the tiers to run on: paper, rig, hard (every case runs on each; a preset
        column tells them apart).
    out : Path
        Output folder.
    """

    scenarios: tuple[str, ...] = option(SCENARIOS, choices=SCENARIOS)
    offset_limits: tuple[float, ...] = option((0.1, 0.05, 0.02, 0.01, 0.005, 0.002), parse=_positive)
    control_periods: tuple[float, ...] = option((0.001, 0.01), parse=_positive)
    rate_limits: tuple[float, ...] = option((math.inf,), parse=_positive)
    policies: tuple[str, ...] = POLICIES
    episodes: int = option(200, parse=positive_int)
    seed: int = option(0, parse=seed)
    preset: str = "paper"
    out: Path = option(Path("runs/survival"), parse=out_dir, recorded=False)


def measure(args: Config, tier: str) -> list[dict[str, Any]]:
    """Every episode of ``args`` on tier ``tier``: the rows of ``survival.csv``, in case order."""
    rows = []
    dt = presets.get(tier).sensors.dt
    for scenario in args.scenarios:
        for period in args.control_periods:
            for rate in args.rate_limits:
                for limit in args.offset_limits:
                    scaling = Scaling(limit, period, rate)
                    for policy in args.policies:
                        if policy not in POLICIES:  # a controller acts every sample: once, at the env's period
                            if period != args.control_periods[0]:
                                continue
                            period_of_row = dt
                        else:
                            period_of_row = period
                        for r in run_episodes(scenario, scaling, policy, args.episodes, args.seed, tier):
                            rows.append(
                                {
                                    "preset": tier,
                                    "scenario": scenario,
                                    "offset_limit": limit,
                                    "control_period": period_of_row,
                                    "rate_limit": rate,
                                    "policy": policy,
                                    **r,
                                }
                            )
    return rows


def report(summary: list[dict[str, Any]], tiers: tuple[str, ...]) -> str:
    """``survival.md``: a table per tier (one line per scenario, scaling and policy)."""
    title = f"# Survival of random and controlled policies on the {' and '.join(tiers)} tier"
    tables = [markdown_table([e for e in summary if e["preset"] == tier]) for tier in tiers]
    if len(tiers) == 1:
        return f"{title}\n\n{tables[0]}\n"
    return f"{title}s\n\n" + "\n\n".join(f"## {tier}\n\n{table}" for tier, table in zip(tiers, tables)) + "\n"


def run(args: Config) -> int:
    """Run every case on each tier; write the outputs (module doc) through :func:`benchmarks.runinfo.staged_output`."""
    presets = tiers(args.preset)
    try:
        for policy in args.policies:
            check_policy(policy)
    except ValueError as err:
        raise UsageError(f"--policies: {err}") from None
    rows = [row for tier in presets for row in measure(args, tier)]
    summary = summarise(rows)
    text = report(summary, presets)
    with staged_output(args.out) as stage:
        write_csv(stage / "survival.csv", rows)
        write_csv(stage / "survival_summary.csv", summary)
        figure = plot(summary, stage)
        (stage / "survival.md").write_text(text)
        write_config(stage, args, presets=list(presets), figures=[figure.name])
    print(text)
    print(f"wrote {args.out}/survival.csv, survival_summary.csv, survival.md, survival.png and config.json")
    return 0


if __name__ == "__main__":
    deprecation("python -m benchmarks.survival is deprecated: run flexarm survival", "benchmarks.survival")
    sys.exit(cli.main(["survival", *sys.argv[1:]]))
