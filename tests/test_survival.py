"""The random-policy survival measurement (benchmarks/survival.py) against single envs and by hand."""

from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector.utils import batch_space

import flexarm_env  # noqa: F401
from benchmarks.cli import main
from benchmarks.survival import Scaling, run_episodes


def test_holding_random_actions_equals_frame_skip_in_single_envs() -> None:
    """Hold 10 ms at 1 ms samples in the vector env = single envs at frame_skip 10, same actions, same seeds."""
    n, seed = 4, 11
    rows = run_episodes("exp1", Scaling(0.05, 0.01), "random", n, seed)
    space = batch_space(gym.spaces.Box(-1.0, 1.0, (1,), np.float32), n)
    space.seed(seed)
    envs = [
        gym.make("FlexArm-v1", scenario="exp1", offset_limit=0.05, offset_rate=math.inf, frame_skip=10)
        for _ in range(n)
    ]
    for i, env in enumerate(envs):
        env.reset(seed=seed + i)
    ended = [None] * n
    while any(e is None for e in ended):
        actions = space.sample()
        for i, env in enumerate(envs):
            if ended[i] is None:
                _, _, terminated, truncated, info = env.step(actions[i])
                if terminated or truncated:
                    ended[i] = (info["time"], info.get("failure", "truncated"))
    assert [(r["survival"], r["end"]) for r in rows] == [(pytest.approx(t, abs=1e-12), e) for t, e in ended]
    assert [r["seed"] for r in rows] == [seed + i for i in range(n)]


def test_tiny_offsets_survive_and_full_scale_offsets_break_the_beam() -> None:
    # 0.1 mrad of random offset loads the beam by at most c · 1e-4 ≈ 0.25 N·m: every episode lasts
    safe = run_episodes("exp1", Scaling(1e-4, 0.01), "random", 3, 0)
    assert all(r["end"] == "truncated" and r["survival"] == r["duration"] == 3.0 for r in safe)
    # 0.1 rad (c · 0.1 ≈ 250 N·m) at 100 Hz: the 45 N·m strain limit within half a second, every time
    broken = run_episodes("exp1", Scaling(0.1, 0.01), "random", 8, 0)
    assert all(r["end"] == "strain limit" and r["survival"] < 0.5 for r in broken)
    # on the rig tier too (its beam has mass and higher modes)
    rig = run_episodes("exp1", Scaling(0.1, 0.01), "random", 2, 0, preset="rig")
    assert all(r["end"] == "strain limit" and r["survival"] < 0.5 for r in rig)
    # the resonant square wave breaks even a 2 mrad offset that random actions do not
    resonant = run_episodes("exp1", Scaling(0.002, 0.001), "resonant", 2, 0)
    assert all(r["end"] == "strain limit" for r in resonant)


def test_command_writes_tidy_rows_summary_and_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["--scenarios", "exp1", "--offset-limits", "0.05", "--control-periods", "0.01", "--episodes", "3"]
    assert main(["survival", *argv, "--rate-limits", "inf", "0.5", "--out", str(tmp_path)]) == 0
    import csv

    rows = list(csv.DictReader((tmp_path / "survival.csv").open()))
    assert len(rows) == 2 * 2 * 3  # rate limits × policies × episodes
    summary = list(csv.DictReader((tmp_path / "survival_summary.csv").open()))
    first = [float(r["survival"]) for r in rows[:3]]
    assert float(summary[0]["median_survival_s"]) == pytest.approx(np.median(first))
    assert json.loads((tmp_path / "config.json").read_text())["arguments"]["episodes"] == 3
    assert (tmp_path / "survival.png").is_file() and "median survival" in capsys.readouterr().out


def test_bad_scaling_is_named() -> None:
    with pytest.raises(ValueError, match="offset_limit"):
        Scaling(0.0, 0.01)
    with pytest.raises(ValueError, match="rate_limit"):
        Scaling(0.02, 0.01, -1.0)
    with pytest.raises(ValueError, match="'walk'"):
        run_episodes("exp1", Scaling(0.02, 0.01), "walk", 1, 0)


def test_a_controller_is_a_policy_and_acts_at_every_sample(tmp_path: Path) -> None:
    # The oracle holds exp3's arm (hammer hit at the largest gravity torque) to the end, where the
    # random policy under the same scaling ends at the strain limit.
    rows = run_episodes("exp3", Scaling(0.025, 0.01), "oracle", 2, 0)
    assert [(r["end"], r["survival"]) for r in rows] == [("truncated", 3.0)] * 2
    broken = run_episodes("exp3", Scaling(0.025, 0.01), "random", 4, 0)
    assert all(r["end"] == "strain limit" for r in broken)
    argv = ["--scenarios", "exp1", "--offset-limits", "0.025", "--control-periods", "0.01", "0.02"]
    assert main(["survival", *argv, "--policies", "oracle", "--episodes", "1", "--out", str(tmp_path)]) == 0
    import csv

    (row,) = list(csv.DictReader((tmp_path / "survival.csv").open()))  # once, not once per control period
    assert float(row["control_period"]) == 0.001 and row["end"] == "truncated"
    assert main(["survival", *argv, "--policies", "walk", "--out", str(tmp_path)]) == 2
    assert main(["survival", *argv, "--preset", "rig,lab", "--out", str(tmp_path)]) == 2


def _rows(path: Path) -> list[dict[str, str]]:
    import csv

    with path.open() as f:
        return list(csv.DictReader(f))


def test_a_run_over_two_tiers_runs_every_case_on_each_as_a_run_of_that_tier_alone(tmp_path: Path) -> None:
    import matplotlib.image

    argv = ["survival", "--scenarios", "exp1", "--offset-limits", "0.05", "--control-periods", "0.01"]
    argv += ["--rate-limits", "inf", "0.5", "--policies", "random", "--episodes", "2"]
    both = tmp_path / "both"
    assert main([*argv, "--preset", "paper,rig", "--out", str(both)]) == 0
    rows, summary = _rows(both / "survival.csv"), _rows(both / "survival_summary.csv")
    assert [r["preset"] for r in rows] == ["paper"] * 4 + ["rig"] * 4  # rate limits × episodes, per tier
    assert [r["preset"] for r in summary] == ["paper", "paper", "rig", "rig"]
    for tier in ("paper", "rig"):
        assert main([*argv, "--preset", tier, "--out", str(tmp_path / tier)]) == 0
        assert [r for r in rows if r["preset"] == tier] == _rows(tmp_path / tier / "survival.csv")
        assert [r for r in summary if r["preset"] == tier] == _rows(tmp_path / tier / "survival_summary.csv")
    # the tiers differ (the rig's beam has mass and higher modes), so the rows are each tier's own
    assert [r["survival"] for r in rows[:4]] != [r["survival"] for r in rows[4:]]
    text = (both / "survival.md").read_text()
    assert text.startswith("# Survival of random and controlled policies on the paper and rig tiers\n")
    assert text.index("## paper\n") < text.index("## rig\n") and text.count("| exp1 |") == 4
    assert json.loads((both / "config.json").read_text())["presets"] == ["paper", "rig"]
    # the figure has a row of panels per tier
    height = {k: matplotlib.image.imread(tmp_path / k / "survival.png").shape[0] for k in ("both", "rig")}
    assert height["both"] > 1.8 * height["rig"]
