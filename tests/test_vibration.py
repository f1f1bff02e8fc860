"""The vibration benchmark: its metrics on known signals, the controllers' results, the command."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from benchmarks import cli
from benchmarks.parallel import ExecutorSpec, run_cases
from benchmarks.vibration import Case, Trace, move_metrics, rollout, run_case
from benchmarks.vibration_metrics import move_windows
from flexarm_env.scenarios import PayloadEvent, Scenario
from flexarm_env.trajectories import Move, Trajectory

#: Short pick-and-place: one cycle, the gripper alone (1.15 kg) grasps to 2.93 kg at 75°, moves to
#: 15°, releases back to 1.15 kg and returns: the largest swap of Table 1's range, 7.5 s.
SHORT = dict(
    label="short",
    scenario="pick_and_place",
    payload=1.15,
    seeds=(0,),
    scenario_kwargs=(("cycles", 1), ("payload_range", (2.93, 2.93))),
)
SPECS = ("open_loop", "fixed", "oracle", "adaptive:algebraic")


def _metrics(spec: str, **case: object) -> list[dict[str, float]]:
    c = Case(controllers=(spec,), **case)  # type: ignore[arg-type]
    trace, scenario = rollout(spec, c)
    assert trace.meta["failure"] is None
    return move_metrics(trace, scenario, c.band)


@pytest.fixture(scope="module")
def short_episode() -> dict[str, list[dict[str, float]]]:
    return {spec: _metrics(spec, **SHORT) for spec in SPECS}


def _trace(t, theta_t, theta_ref, theta_m, torque, offset, payload):  # type: ignore[no-untyped-def]
    nan = np.full_like(t, np.nan)
    return Trace(t, theta_t, theta_ref, theta_m, torque, offset, offset, nan, payload, nan)


# ---------------------------------------------------------------------------- metrics on known signals
def test_metrics_of_a_known_signal():
    """A decaying sinusoid about a constant offset: every metric has a closed form."""
    move = Move(0.0, 1.0, 0.5)
    scenario = Scenario("known", 3.0, Trajectory(0.0, (move,)), 1.0, (PayloadEvent(2.5, 2.0, "grasp"),))
    assert move_windows(scenario) == [(0.0, 1.0, 2.5)]
    t = np.arange(0, 3.0 + 1e-9, 1e-3)
    ref, _, _ = scenario.reference(t)
    amp, decay, w, offset = 2e-3, 3.0, 40.0, 0.5e-3
    after = np.clip(t - 1.0, 0.0, None)
    tip = ref + offset + np.where(t > 1.0 + 1e-9, amp * np.exp(-decay * after) * np.cos(w * after), 0.0)
    ones = np.ones_like(t)
    trace = _trace(t, tip, ref, tip + 0.01, 25.0 * np.sin(t), 1e-3 * ones, 1.0 * ones)
    (m,) = move_metrics(trace, scenario, band=1e-3)
    tail = (t >= 1.75) & (t <= 2.5)
    final = np.mean(tip[tail])
    # The first sample after the move is 1 ms in: amp e^{-0.003} cos(0.04) = 0.996 amp.
    assert_allclose(m["residual_peak"], 1e3 * (amp + offset + ref[-1] - final), rtol=5e-3)
    assert_allclose(m["steady_error"], 1e3 * abs(np.mean(tip[tail] - ref[tail])), rtol=1e-12)
    assert abs(m["steady_error"] - 0.5) < 0.01
    # |error| = offset + amp e^{-3τ} cos(40τ) leaves the 1 mrad band for the last time near τ ≈ ln(4)/3.
    assert 0.3 < m["settling_time"] < math.log(4.0) / 3.0 + 0.05
    # ITAE over the move: the tip error is the constant offset there: ∫ τ offset dτ = offset / 2.
    assert_allclose(m["itae"], 1e3 * offset / 2, rtol=1e-9)
    assert_allclose(m["peak_torque"], 25.0, rtol=1e-6)  # |25 sin t| peaks at t = π/2, inside [0, 2.5]
    assert_allclose(m["effort"], 1.0, rtol=1e-12)
    assert m["payload_kg"] == 1.0


def test_settling_is_nan_when_the_tip_never_enters_the_band():
    scenario = Scenario("known", 2.0, Trajectory(0.0, (Move(0.0, 1.0, 0.1),)), 1.0)
    t = np.arange(0, 2.0 + 1e-9, 1e-3)
    ref, _, _ = scenario.reference(t)
    ones = np.ones_like(t)
    trace = _trace(t, ref + 5e-3, ref, ref, ones, 0 * ones, ones)
    (m,) = move_metrics(trace, scenario, band=1e-3)
    assert math.isnan(m["settling_time"])
    assert_allclose(m["steady_error"], 5.0)
    assert_allclose(m["residual_rms"], 0.0, atol=1e-12)


# ---------------------------------------------------------------------------- what must be shown
@pytest.mark.parametrize("metric", ["residual_rms", "residual_peak", "steady_error"])
def test_oracle_cuts_vibration_and_steady_error_tenfold(short_episode, metric):
    for ol, orc in zip(short_episode["open_loop"], short_episode["oracle"]):
        assert ol[metric] >= 10.0 * orc[metric], (metric, ol[metric], orc[metric])


@pytest.mark.parametrize("metric", ["residual_rms", "residual_peak", "steady_error"])
def test_adaptive_algebraic_gets_ninety_percent_of_the_oracle_improvement(short_episode, metric):
    for ol, orc, ad in zip(short_episode["open_loop"], short_episode["oracle"], short_episode["adaptive:algebraic"]):
        share = (ol[metric] - ad[metric]) / (ol[metric] - orc[metric])
        assert share >= 0.9, (metric, share)


def test_fixed_is_clearly_worse_than_adaptive_far_from_nominal(short_episode):
    """The 2.93 kg move of the short episode and exp1 with m3 (2.93 kg), 1.24 kg above nominal."""
    fixed, adaptive = short_episode["fixed"][0], short_episode["adaptive:algebraic"][0]
    assert fixed["payload_kg"] == adaptive["payload_kg"] == 2.93
    assert fixed["steady_error"] > 10.0 * adaptive["steady_error"]
    assert fixed["itae"] > 5.0 * adaptive["itae"]
    case = dict(label="exp1 m3", scenario="exp1", payload="m3", seeds=(1,))
    (f,), (a,) = _metrics("fixed", **case), _metrics("adaptive:algebraic", **case)
    assert f["steady_error"] > 10.0 * a["steady_error"]
    assert f["itae"] > 5.0 * a["itae"]
    assert math.isnan(f["settling_time"]) and a["settling_time"] < 0.5  # fixed never gets within ±1 mrad


# ---------------------------------------------------------------------------- the command
def test_jobs_do_not_change_the_results():
    cases = [Case(f"exp1 {p}", "exp1", p, (seed,), ("open_loop", "fixed")) for p, seed in (("m1", 0), ("m3", 1))]
    one = [row for rows, _ in run_cases(run_case, cases, ExecutorSpec(jobs=1), progress=False) for row in rows]
    two = [row for rows, _ in run_cases(run_case, cases, ExecutorSpec(jobs=2), progress=False) for row in rows]
    assert [{k: v for k, v in r.items() if k != "value"} for r in one] == [
        {k: v for k, v in r.items() if k != "value"} for r in two
    ]
    np.testing.assert_array_equal([r["value"] for r in one], [r["value"] for r in two])  # NaN == NaN here


def test_vibration_command_writes_its_outputs(tmp_path):
    out = tmp_path / "vib"
    status = cli.main(
        [
            "vibration",
            "--preset",
            "paper,rig",
            "--controllers",
            "open_loop,fixed,oracle",
            "--scenarios",
            "exp1",
            "--seeds",
            "2",
            "--jobs",
            "2",
            "--no-progress",
            "--out",
            str(out),
        ]
    )
    assert status == 0
    names = ("vibration.md", "vibration.csv", "vibration_summary.csv", "vibration_scores.csv", "config.json")
    for name in (*names, "vibration_significance.csv", "vibration_paper_exp1_m1.png", "vibration_rig_exp1_m1.png"):
        assert (out / name).exists(), name
    with (out / "vibration.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 3 * 3 * 2 * 7  # tiers × controllers × Table 1 payloads × seeds × metrics (one move)
    assert set(rows[0]) >= {"preset", "controller", "scenario", "seed", "move", "metric", "value", "unit"}
    config = json.loads((out / "config.json").read_text())
    assert config["controllers"] == ["open_loop", "fixed", "oracle"] and config["presets"] == ["paper", "rig"]
    with (out / "vibration_scores.csv").open() as f:
        score_rows = list(csv.DictReader(f))
    # fixed and the oracle are scored against the references on every tier, scenario and scored metric,
    # with an interval; the oracle, the only one in the run, is every cell's reference: 1 where defined
    # (2 tiers × 3 scenarios × the 2 scored metrics × 2 controllers: the residual vibration is not normalized)
    assert len(score_rows) == 2 * 3 * 2 * 2 and {r["controller"] for r in score_rows} == {"fixed", "oracle"}
    assert {r["metric"] for r in score_rows} == {"steady_error", "itae"}
    assert {r["reference"] for r in score_rows} == {"oracle"}
    assert all(
        float(r["score"]) == 1.0 or math.isnan(float(r["score"])) for r in score_rows if r["controller"] == "oracle"
    )
    for r in score_rows:
        if math.isfinite(float(r["score"])):
            assert float(r["ci_low"]) <= float(r["score"]) <= float(r["ci_high"]), r
        else:  # undefined where the oracle is no better than open loop,
            # or −∞ where the controller's episodes ended at the strain limit (the worst)
            assert math.isnan(float(r["score"])) or float(r["score"]) == -math.inf
    paper = {(r["scenario"], r["metric"]): float(r["score"]) for r in score_rows if r["preset"] == "paper"}
    assert all(math.isfinite(paper[(f"exp1 {p}", m)]) for p in ("m1", "m3") for m in ("steady_error", "itae"))
    text = (out / "vibration.md").read_text()
    assert "## Tier `rig`" in text and "| exp1 m3 | oracle |" in text and "Normalized score" in text
    assert "flexarm vibration --preset paper,rig --controllers open_loop,fixed,oracle" in text
    assert cli.main(["vibration", "--controllers", "bogus", "--out", str(out)]) == 2


def test_a_controller_better_on_every_seed_is_significant_among_seven():
    # Seven controllers, 4 scenarios, 10 seeds: "b" is worse than "a" on every seed and metric, the
    # others differ at random. Per pair, Holm over its 16 (scenario, metric) cells: a/b is told apart
    # on all 16 (exact Wilcoxon p = 2/1024 each); over all 21 pairs at once nothing could be.
    from benchmarks.vibration import COMPARED, significance

    rng = np.random.default_rng(0)
    names = ["a", "b", "c", "d", "e", "f", "g"]
    rows = []
    for scen in ("s1", "s2", "s3", "s4"):
        for metric in COMPARED:
            base = rng.uniform(1.0, 2.0, 10)
            for name in names:
                shift = 1.0 if name == "b" else rng.normal(0.0, 0.3, 10)
                for seed in range(10):
                    value = base[seed] + (shift if np.isscalar(shift) else shift[seed])
                    rows.append(
                        {
                            "preset": "paper",
                            "scenario": scen,
                            "controller": name,
                            "metric": metric,
                            "seed": seed,
                            "value": value,
                        }
                    )
    tests, table = significance(rows, names, "paper")
    ab = [t for t in tests if (t["a"], t["b"]) == ("a", "b")]
    assert len(ab) == 16 and all(t["significant"] and t["median_difference"] < 0 for t in ab)
    assert "| a | b | 16 | 0 | 0 |" in table


def test_the_tier_aggregate_is_the_iqm_and_improvement_of_the_run_scores(tmp_path):
    """rliable's aggregate of the vibration scores, against the interquartile mean and P(X > Y) by hand."""
    from scipy.stats import trim_mean

    from benchmarks.vibration import SCORED, aggregate_report, tier_scores

    rng = np.random.default_rng(3)
    level = {"open_loop": 10.0, "oracle": 1.0, "a": 2.0, "b": 4.0}
    rows = [
        {"preset": "rig", "scenario": scen, "controller": c, "metric": metric, "seed": seed, "value": v}
        for scen in ("exp1", "exp2")
        for metric in SCORED
        for c, mean in level.items()
        for seed in range(8)
        for v in [mean * (1 + 0.2 * rng.standard_normal())]
    ]
    rows[-1] = {**rows[-1], "value": math.inf}  # one lost beam of b: scores -inf, ranks last
    data, tasks = tier_scores(rows, ["open_loop", "oracle", "a", "b"], "rig")
    assert len(tasks) == 2 * len(SCORED) and data["a"].shape == (8, len(tasks))
    assert np.isneginf(data["b"][-1, -1]) and np.isfinite(data["b"][:-1]).all()
    tidy, text, figure = aggregate_report(rows, ["open_loop", "oracle", "a", "b"], "rig", tmp_path)
    assert figure is not None and figure.exists()
    by = {(r["controller"], r["statistic"], r["versus"]): r for r in tidy}
    for m in ("a", "b"):
        iqm = by[m, "iqm", ""]
        assert iqm["value"] == pytest.approx(trim_mean(np.sort(data[m].ravel()), 0.25), rel=1e-12)
        assert iqm["ci_low"] <= iqm["value"] <= iqm["ci_high"]
    # P(a > b): over tasks, the share of run pairs where a scores above b (ties half)
    x, y = data["a"], data["b"]
    p = np.mean(
        [np.mean((x[:, t, None] > y[None, :, t]) + 0.5 * (x[:, t, None] == y[None, :, t])) for t in range(len(tasks))]
    )
    assert by["a", "p_improvement", "b"]["value"] == pytest.approx(p, rel=1e-12)
    assert by["b", "p_improvement", "a"]["value"] == pytest.approx(1 - p, rel=1e-12)
    assert p > 0.9 and "| a |" in text  # a (2 against b's 4, between oracle 1 and open loop 10) is the better
    # without the references there is nothing to normalize by
    assert aggregate_report(rows, ["a", "b"], "rig", tmp_path) == ([], "", None)


def test_a_task_with_another_number_of_seeds_is_an_error_naming_it():
    """The runs of a tier are its seeds: a task that lacks one (here b's seed 7 on exp2) is refused, not dropped."""
    from benchmarks.vibration import SCORED, tier_scores

    level = {"open_loop": 10.0, "oracle": 1.0, "a": 2.0, "b": 4.0}
    rows = [
        {"preset": "rig", "scenario": scen, "controller": c, "metric": metric, "seed": seed, "value": v + 0.1 * seed}
        for scen in ("exp1", "exp2")
        for metric in SCORED
        for c, v in level.items()
        for seed in range(8)
        if not (scen == "exp2" and c == "b" and seed == 7)
    ]
    with pytest.raises(ValueError, match=f"tier 'rig': task exp2/{SCORED[0]} has 7 seeds, task exp1/{SCORED[0]} 8"):
        tier_scores(rows, list(level), "rig")
    data, tasks = tier_scores([r for r in rows if r["scenario"] == "exp1"], list(level), "rig")
    assert tasks == [f"exp1/{m}" for m in SCORED] and data["b"].shape == (8, len(SCORED))


def test_exp2_is_one_motion_then_a_rest_and_exp1_keeps_its_move():
    """exp2's four moves follow each other with no rest: one motion over [0, 8] s, scored after it on the 1 s rest."""
    from benchmarks.vibration import EXP2_REST
    from flexarm_env import make_scenario

    assert move_windows(make_scenario("exp2", payload="m2", rest=EXP2_REST)) == [(0.0, 8.0, 9.0)]
    assert move_windows(make_scenario("exp2", payload="m2")) == [(0.0, 8.0, 8.0)]  # the paper's: no window after
    assert move_windows(make_scenario("exp1", payload="m2")) == [(0.0, 2.0, 3.0)]
    pick = make_scenario("pick_and_place", rng=np.random.default_rng(0))
    windows = move_windows(pick)
    assert len(windows) == len(pick.reference.moves)  # dwells between its moves: none merged
    for bad in (-1.0, math.inf):
        with pytest.raises(ValueError, match="rest"):
            make_scenario("exp2", rest=bad)
    with pytest.raises(ValueError, match="periods"):
        make_scenario("exp2", periods=0)


def test_the_scores_reference_is_the_better_oracle_of_each_cell():
    """Where oracle_lqg has the lower median it is the reference (score 1) and the two-loop oracle scores below 1."""
    from benchmarks.vibration import best_oracle, scores

    level = {
        "exp1": {"open_loop": 10.0, "oracle": 2.0, "oracle_lqg": 1.0},
        "exp2": {"open_loop": 10.0, "oracle": 1.0, "oracle_lqg": 4.0},
    }
    rows = [
        {"preset": "rig", "scenario": scen, "controller": c, "metric": "itae", "seed": seed, "value": v + 0.01 * seed}
        for scen, by in level.items()
        for c, v in by.items()
        for seed in range(6)
    ]
    got = {(r["scenario"], r["controller"]): r for r in scores(rows, ["open_loop", "oracle", "oracle_lqg"])}
    assert got["exp1", "oracle_lqg"]["reference"] == "oracle_lqg" and got["exp1", "oracle_lqg"]["score"] == 1.0
    assert got["exp1", "oracle"]["score"] == pytest.approx((10.025 - 2.025) / (10.025 - 1.025))
    assert got["exp2", "oracle"]["reference"] == "oracle" and got["exp2", "oracle_lqg"]["score"] < 1
    assert best_oracle({"open_loop": {0: 1.0}}) is None
    # the ZVD-shaped oracle knows the payload too: where it is the best, it is the reference
    shaped = rows + [
        dict(r, controller="oracle_zvd", value=0.5 + 0.01 * r["seed"]) for r in rows if r["controller"] == "oracle"
    ]
    got = {
        (r["scenario"], r["controller"]): r for r in scores(shaped, ["open_loop", "oracle", "oracle_lqg", "oracle_zvd"])
    }
    assert {got[scen, "oracle"]["reference"] for scen in level} == {"oracle_zvd"}
    assert max(r["score"] for r in got.values()) == 1.0


def test_vibration_and_train_rl_pick_the_same_better_oracle(tmp_path):
    """One rule for both: the lower median over seeds of each episode's mean over its moves.

    Here the two-loop oracle's per-seed means are 2, 2, 10 (median 2) against oracle_lqg's 3, while
    the median over seeds and moves is 4 against 3: the summary's medians alone would pick oracle_lqg.
    """
    from benchmarks import train_rl
    from benchmarks.runinfo import write_csv
    from benchmarks.vibration import scores, summarise

    moves = {
        "open_loop": [(20.0, 20.0)] * 3,
        "oracle": [(0.0, 4.0), (0.0, 4.0), (10.0, 10.0)],
        "oracle_lqg": [(3.0, 3.0)] * 3,
        "rl:a": [(8.0, 8.0)] * 3,
    }
    rows = [
        {"preset": "rig", "scenario": "exp1", "controller": c, "metric": metric, "seed": seed, "move": k, "value": v}
        for metric in ("steady_error", "itae")
        for c, by_seed in moves.items()
        for seed, values in enumerate(by_seed)
        for k, v in enumerate(values)
    ]
    summary = summarise(rows)
    median = {(e["controller"], e["metric"]): e["median"] for e in summary}
    assert median["oracle", "itae"] == 4.0 and median["oracle_lqg", "itae"] == 3.0  # the old rule's pick: lqg
    write_csv(tmp_path / "vibration.csv", rows)
    write_csv(tmp_path / "vibration_summary.csv", summary)
    ours = scores(rows, list(moves))
    theirs = train_rl.vibration_scores(tmp_path / "vibration_summary.csv", ["rl:a"])
    assert [r["oracle"] for r in theirs] == [4.0, 4.0]  # the two-loop oracle's median over seeds and moves
    assert [r["scores"] for r in theirs] == [pytest.approx([(20 - 8) / (20 - 4)])] * 2
    assert {r["reference"] for r in ours} == {r["reference"] for r in theirs} == {"oracle"}
    # a summary of two tiers cannot say whose cells it scores
    write_csv(tmp_path / "two" / "vibration_summary.csv", [*summary, {**summary[0], "preset": "paper"}])
    with pytest.raises(ValueError, match=r"\['paper', 'rig'\]"):
        train_rl.vibration_scores(tmp_path / "two" / "vibration_summary.csv", ["rl:a"])


def test_the_episodes_that_ended_early_are_one_row_per_controller_scenario_and_failure():
    from benchmarks.vibration_report import failure_table

    rows = [
        {"controller": c, "scenario": "exp1", "seed": s, "failure": f}
        for c, s, f in [("a", 0, ""), ("a", 1, "strain limit"), ("a", 1, "strain limit"), ("a", 2, "strain limit")]
        + [("b", 0, ""), ("b", 1, "")]
    ]
    lines = failure_table(rows).splitlines()
    assert lines[2:] == ["| a | exp1 | strain limit | 2/3 | 1, 2 |"]
    assert failure_table([r for r in rows if r["controller"] == "b"]) == ""
