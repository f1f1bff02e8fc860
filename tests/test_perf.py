"""``flexarm perf`` runs and writes its files (tiny sizes; speed itself is measured by the command, not tested)."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import flexarm_env  # noqa: F401
from benchmarks import cli, perf
from flexarm_env import compiled, make_scenario


def test_perf_runs_and_writes_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "perf"
    status = cli.main(["perf", "--seconds", "0.01", "--repeats", "1", "--sizes", "2", "--out", str(out), "--json"])
    assert status == 0
    result = json.loads(capsys.readouterr().out)
    rows = list(csv.DictReader((out / "perf.csv").open()))
    assert list(rows[0]) == perf.COLUMNS
    backends = ["numpy"] + (["compiled"] if compiled.available() else [])
    subjects = {(r["section"], r["subject"]) for r in rows}
    assert subjects >= {
        ("single", "FlexArm-v1"),
        ("single", "Pendulum-v1"),
        ("single", "CartPole-v1"),
        ("single", "FlexArm-v1 rig"),
        ("vector", "CartPole-v1"),
        ("vector", "FlexArm-v1 rig numpy"),
        ("zero_action", "FlexArm-v1"),
        ("reset", "FlexArm-v1 reset()"),
        *(("vector", f"FlexArm-v1 {b}") for b in backends),
        *(("zero_action", f"FlexArm-v1 {b}") for b in backends),
        *(("reset", f"FlexArm-v1 {b} {kind}") for b in backends for kind in ("step", "reset_mask", "autoreset")),
    }
    # the headline rows are Gymnasium's random-action benchmark, first in the table
    assert rows[0]["section"] == "single" and rows[0]["workload"] == perf.RANDOM
    assert all(r["workload"] == perf.ZERO for r in rows if r["section"] == "zero_action")
    assert len(result["rows"]) == len(rows)
    assert all(float(r["value"]) > 0 for r in rows)
    assert {
        "FlexArm-v1 vs Pendulum-v1",
        "FlexArm-v1 vs CartPole-v1",
        "estimator_offline: algebraic vs online update",
        "FlexArm-v1 rig vs Pendulum-v1",
        "FlexArm-v1 rig numpy vs CartPole-v1 (N=2)",
        *(f"FlexArm-v1 {b} vs CartPole-v1 (N=2)" for b in backends),
    } <= set(result["ratios"])
    # a reset's ratio is its µs over the step's µs, both in the table
    by_subject = {(r["subject"], r["num_envs"]): r for r in rows if r["section"] == "reset"}
    single = by_subject[("FlexArm-v1 reset()", "")]
    step = by_subject[("FlexArm-v1 step", "")]
    assert float(single["ratio"]) == pytest.approx(float(single["value"]) / float(step["value"]))
    config = json.loads((out / "config.json").read_text())
    assert config["arguments"]["sizes"] == [2] and "versions" in config
    assert config["targets"]["vector_roofline"] == {"rig": {"1024": 0.5}}
    if compiled.available() and compiled.load_counting() is not None:
        _check_roofline_rows(rows)


def _check_roofline_rows(rows: list[dict[str, str]]) -> None:
    """The roofline section: the peak, each tier's counted flops and bound, and per compiled env its figures."""
    roofline = [r for r in rows if r["section"] == "roofline"]
    by = {(r["subject"], r["num_envs"], r["workload"], r["metric"]): r for r in roofline}
    assert all(np.isfinite(float(r["value"])) and float(r["value"]) > 0 for r in roofline)
    (peak,) = [r for r in roofline if r["metric"] == "peak_gflop_per_s"]
    assert 0.1 <= float(peak["value"]) <= 1000 and peak["unit"] == "GFLOP/s"
    for tier, subject in (("paper", "FlexArm-v1 compiled"), ("rig", "FlexArm-v1 rig compiled")):
        kernel = {r["metric"]: r for r in roofline if r["subject"] == f"FlexArm-v1 {tier} kernel"}
        flops = float(kernel["flop_per_arm_step"]["value"])
        assert flops > 100  # cos and expm1 are arithmetic (_elementary.h), in the flops: no call rows
        assert "cos_per_arm_step" not in kernel and "expm1_per_arm_step" not in kernel
        bound = float(kernel["bound_arm_steps_per_s"]["value"])
        assert bound == pytest.approx(float(peak["value"]) * 1e9 / flops)
        assert float(kernel["bound_env_steps_per_s"]["value"]) == pytest.approx(bound)  # frame_skip 1
        assert float(kernel["bound_ns_per_arm_step"]["value"]) == pytest.approx(1e9 / bound)
        ns = float(by[(subject, "2", perf.ZERO, "ns_per_arm_step")]["value"])
        zero = by[(f"{subject}, zero action", "2", perf.ZERO, "env_steps_per_s")]
        random = by[(subject, "2", perf.RANDOM, "env_steps_per_s")]
        assert float(zero["value"]) == pytest.approx(1e9 / ns)
        for row in (zero, random):  # the fraction of the bound reached
            assert row["reference"] == perf.ROOFLINE
            assert float(row["ratio"]) == pytest.approx(float(row["value"]) / bound)


def test_vector_target_on_rig_at_1024_is_the_lower_of_its_aim_and_half_the_roofline_bound() -> None:
    assert perf.target("vector", "rig", 64, bound=0.1) == ">= 0.5"  # no roofline clause at N = 64
    assert perf.target("vector", "paper", 1024, bound=0.1) == ">= 1.0"  # nor on paper
    assert perf.target("vector", "hard", 1024, bound=0.4).startswith(">= 0.2 ")  # half the bound is lower
    assert perf.target("vector", "rig", 1024, bound=3.0).startswith(">= 0.3 ")  # the aim is lower
    assert "roofline" in perf.target("vector", "rig", 1024) and perf.target("vector", "rig", 1024).startswith(">= 0.3")
    assert perf.target("zero_action", "rig", 1024, bound=0.1) == ""
    assert perf.target("random_vs_zero", "rig", 1024, bound=0.1) == ">= 0.7"


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--seconds", "0"], "got 0.0"),
        (["--seconds", "nan"], "got nan"),
        (["--repeats", "0"], "got 0"),
        (["--sizes", "64", "-3"], "got -3"),
        (["--rl-n-envs", "0"], "got 0"),
        (["--rl-steps", "0"], "got 0"),
        (["--rl-preset", "lab"], "'lab'"),
        (["--presets", "paper", "lab"], "'lab'"),
    ],
)
def test_perf_bad_arguments_exit_2_with_one_line(
    argv: list[str], named: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["perf", *argv, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and argv[0] in err and named in err, err
    assert not (tmp_path / "out").exists()  # nothing written


def test_a_failed_perf_run_leaves_the_previous_outputs_intact(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Through ``staged_output``: perf.csv of a run that fails before its config.json never reaches ``--out``."""
    out = tmp_path / "perf"
    out.mkdir()
    (out / "perf.csv").write_text("the previous run's\n")
    row = {c: "" for c in perf.COLUMNS} | {"section": "single", "value": 1.0, "ratio": ""}
    monkeypatch.setattr(perf, "measure_roofline", lambda seconds, tiers: ({}, [], None))
    monkeypatch.setattr(perf, "measure_single", lambda seconds, repeats, tiers: [dict(row)])
    monkeypatch.setattr(perf, "measure_vector", lambda *a: ([], None))
    monkeypatch.setattr(perf, "measure_estimators", lambda seconds, repeats: ([], None))

    def broken(*args: object, **kwargs: object) -> None:
        raise OSError("disk full (injected)")

    monkeypatch.setattr(perf, "write_config", broken)  # fails after perf.csv is written
    with pytest.raises(OSError, match="injected"):
        cli.main(["perf", "--out", str(out)])
    assert [p.name for p in out.iterdir()] == ["perf.csv"]  # no temporary folder left
    assert (out / "perf.csv").read_text() == "the previous run's\n"


def test_perf_unwritable_out_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert cli.main(["perf", "--out", str(blocker / "sub")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out" in err and str(blocker / "sub") in err


@pytest.mark.parametrize("backend", ["numpy"] + (["compiled"] if compiled.available() else []))
@pytest.mark.parametrize(("n", "groups"), [(8, 4), (3, 3)])
def test_autoreset_runner_resets_as_many_arms_every_step(backend: str, n: int, groups: int) -> None:
    """Episodes cut to groups − 1 steps and started in turn: n / groups autoresets at every step."""
    base = make_scenario("exp1")
    short = dataclasses.replace(base, duration=(groups - 1) * 1e-3)
    env = gym.make_vec(
        "FlexArm-v1", num_envs=n, vectorization_mode="vector_entry_point", backend=backend, scenario=short
    )
    run_n, counts = perf._autoreset_runner(env, groups)
    for steps in (1, 5, 17):
        run_n(steps)
    assert counts == {"steps": 23, "resets": 23 * n // groups}
    env.close()


def test_zero_action_runner_times_steps_only() -> None:
    """Each call makes exactly n steps, resetting (untimed) when an episode ends."""
    calls = {"step": 0, "reset": 0}

    class Counting(gym.Wrapper):
        def step(self, action):  # type: ignore[no-untyped-def]
            calls["step"] += 1
            return self.env.step(action)

        def reset(self, **kwargs):  # type: ignore[no-untyped-def]
            calls["reset"] += 1
            return self.env.reset(**kwargs)

    env = Counting(gym.make("CartPole-v1"))  # action 0 ends an episode within a few dozen steps
    run_n = perf._zero_action_runner(env)
    assert run_n(500) > 0
    assert calls["step"] == 500 and calls["reset"] > 5
    np.testing.assert_equal(perf.best_rate(lambda n: n * 1e-3, 0.05, 2), 1e3)


def test_rl_section_rows() -> None:
    pytest.importorskip("stable_baselines3")
    from benchmarks import train_rl

    # a whole-command run of 256 steps (one rollout of 2 envs): an evaluation at 128, 1 scoring episode
    config = train_rl.TrainConfig(preset="rig", n_envs=2, eval_freq=128, score_episodes=1)
    rows = perf.measure_rl(repeats=1, config=config, command_steps=256)
    by = {r["subject"]: r for r in rows}
    ours, old, ref = (
        by[f"PPO {s}"]
        for s in ("FlexArm-v1 rig (FlexArmVecEnv)", "FlexArm-v1 rig (DummyVecEnv)", "CartPole-v1 (DummyVecEnv)")
    )
    command, command_ref = by["PPO FlexArm-v1 rig (flexarm train-rl)"], by["PPO CartPole-v1 (the same pipeline)"]
    assert all(r["section"] == "rl" and r["num_envs"] == 2 and r["value"] > 0 for r in rows)
    assert ours["reference"] == old["reference"] == "PPO CartPole-v1 (DummyVecEnv)" and ref["ratio"] == ""
    assert ours["ratio"] == pytest.approx(ours["value"] / ref["value"]) and ours["target"] == ">= 1.0"
    assert command["reference"] == "PPO CartPole-v1 (the same pipeline)" and command["target"] == ">= 0.7"
    assert command["ratio"] == pytest.approx(command["value"] / command_ref["value"])
    assert "256 steps" in command["workload"] and "1 episodes x 3 policies" in command["workload"]


def test_cartpole_command_trains_evaluates_saves_and_scores(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    from benchmarks.train_rl import TrainConfig

    config = TrainConfig(n_envs=2, steps=512, eval_freq=256, eval_episodes=1, score_episodes=1, progress=False)
    perf.cartpole_command(config, tmp_path)
    evaluations = np.load(tmp_path / "evaluations.npz")
    assert evaluations["timesteps"].tolist() == [256, 512]  # every eval_freq steps, as train-rl's callback
    assert (tmp_path / "best_model.zip").exists() and (tmp_path / "final_model.zip").exists()


@pytest.mark.skipif(not compiled.available(), reason="compiled kernel not built")
def test_vector_rows_resolve_the_roofline_aim_against_the_bound(monkeypatch: pytest.MonkeyPatch) -> None:
    """The compiled rig env's vector row takes the bound of its tier's kernel (the clause moved to N = 2 here)."""
    monkeypatch.setitem(perf.TARGETS, "vector", {"paper": {}, "rig": {2: ">= 0.3"}})
    monkeypatch.setitem(perf.TARGETS, "vector_roofline", {"rig": {2: 0.5}})
    line = perf.Roofline("rig", peak=1.0, counts={"flops": 1e4}, frame_skip=1)  # a bound of 1e5 env-steps/s
    rows, _ = perf.measure_vector(0.01, 1, [2], ("rig",), {"rig": line})
    by = {(r["section"], r["subject"]): r for r in rows if r["workload"] == perf.RANDOM}
    cartpole = by[("vector", "CartPole-v1")]["value"]
    bound = 1e5 / cartpole
    assert by[("vector", "FlexArm-v1 rig compiled")]["target"] == perf.target("vector", "rig", 2, bound)
    assert "roofline" in by[("vector", "FlexArm-v1 rig numpy")]["target"]  # no bound for numpy: the clause alone
    fraction = by[("roofline", "FlexArm-v1 rig compiled")]
    assert fraction["ratio"] == pytest.approx(fraction["value"] / 1e5)
