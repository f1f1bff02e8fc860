"""`flexarm estimators` end to end on a tiny run, and its figures against direct computations."""

from __future__ import annotations

import csv
import dataclasses
import json
import math

import numpy as np
import pytest

import estimators
from benchmarks import estimator_scores as scores
from benchmarks.cli import main
from flexarm_env import presets, record

#: The tiny run: the hard tier (calibration, swap-free and blind-swap sets, its faults), the two
#: fast estimators, two calibration episodes (exp1 m1 and m2, seeds 0 and 1), one detection episode.
TINY = ["estimators", "--preset", "hard", "--estimators", "algebraic,algebraic+model", "--episodes", "2"]
TINY += ["--detect-episodes", "1", "--jobs", "1", "--no-progress"]
#: The tests of the tiny run share it: `make test` (--dist loadgroup) keeps them on one worker.
TINY_RUN = pytest.mark.xdist_group("estimator_scores_tiny")


def _rows(path):
    with path.open() as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("estimators")
    status = main([*TINY, "--out", str(out)])
    return status, out


@TINY_RUN
def test_a_tiny_run_writes_its_csvs_config_summary_and_figures(tiny, capsys):
    status, out = tiny
    assert status == 0
    names = {p.name for p in out.iterdir()}
    expected = {"estimators.md", "config.json", "estimators_coverage.png", "estimators_gauges.png"}
    expected |= {f"estimators_{n}.csv" for n in ("episodes", "swaps", "gauges", "summary")}
    assert expected <= names, names
    config = json.loads((out / "config.json").read_text())
    assert config["arguments"]["episodes"] == 2 and config["estimators"] == ["algebraic", "algebraic+model"]
    assert config["git_commit"] and config["versions"]["numpy"]
    text = (out / "estimators.md").read_text()
    sections = ("## Coverage", "## Valid share", "## Time to valid against the bound", "## Detection")
    for section in (*sections, "## Broken gauges", "## The `hard` tier's faults"):
        assert section in text
    episodes = _rows(out / "estimators_episodes.csv")
    # per estimator: 2 calibration, 1 swap-free and 1 pick-and-place episode
    assert sorted((r["estimator"], r["set"]) for r in episodes) == sorted(
        (e, s) for e in ("algebraic", "algebraic+model") for s in ("calibration", "calibration", "swap_free", "swaps")
    )
    gauges = _rows(out / "estimators_gauges.csv")
    assert {r["case"] for r in gauges} == set(scores.GAUGE_CASES) and len(gauges) == 2 * len(scores.GAUGE_CASES)


@TINY_RUN
def test_coverage_and_valid_share_are_direct_counts_on_the_recordings(tiny):
    # Independently: record each calibration episode with `record` (one env), run the estimator,
    # count; the summary's pooled figures are the sums' ratios.
    _, out = tiny
    episodes = [r for r in _rows(out / "estimators_episodes.csv") if r["set"] == "calibration"]
    summary = _rows(out / "estimators_summary.csv")
    hard = presets.get("hard")
    for spec, kwargs in (("algebraic", {"link": hard.link}), ("algebraic+model", {"model": hard})):
        inside = valid = late = late_valid = 0
        for payload, seed in (("m1", 0), ("m2", 1)):
            rec = record("exp1", payload=payload, seed=seed, preset="hard")
            s = estimators.run(estimators.make("algebraic", **kwargs), rec.t, rec.theta_m, rec.torque)
            (row,) = [r for r in episodes if r["estimator"] == spec and r["seed"] == str(seed)]
            assert row["scenario"] == "exp1" and row["payload"] == payload
            n_inside = int(np.sum(s.valid & (np.abs(s.mass - rec.payload) <= 2 * s.std)))
            assert int(row["inside_2std"]) == n_inside and int(row["valid_samples"]) == int(s.valid.sum())
            # time to valid with std/m <= 2 %: the sample after the last one that is not
            miss = np.flatnonzero(~(s.valid & (s.std / s.mass <= 0.02)))
            expected = 0.0 if not miss.size else math.inf if miss[-1] == rec.t.size - 1 else rec.t[miss[-1] + 1]
            assert float(row["time_to_valid_s"]) == pytest.approx(expected)
            inside, valid = inside + n_inside, valid + int(s.valid.sum())
            after = rec.t >= 0.5  # exp1 has no payload change: only the first 0.5 s is left out
            late, late_valid = late + int(after.sum()), late_valid + int((s.valid & after).sum())
        (cov,) = [r for r in summary if r["estimator"] == spec and r["figure"] == "coverage"]
        (share,) = [r for r in summary if r["estimator"] == spec and r["figure"] == "valid_share"]
        assert float(cov["value"]) == pytest.approx(inside / valid, rel=1e-12)
        assert float(cov["low"]) <= float(cov["value"]) <= float(cov["high"])
        assert float(share["value"]) == pytest.approx(late_valid / late, rel=1e-12)


def _series(valid, mass, std, dt=1e-3):
    n = mass.size
    t = np.arange(n) * dt
    zeros = np.zeros(n, dtype=bool)
    return estimators.EstimateSeries(t, mass, np.zeros(n), valid, zeros, zeros, std)


def test_confident_and_wrong_is_the_longest_valid_stretch_off_by_three_std_and_five_percent():
    truth = np.full(1000, 2.0)
    valid = np.ones(1000, dtype=bool)
    mass = truth.copy()
    mass[100:160] = 2.2  # 10 % off for 60 samples (60 ms)
    mass[500:540] = 2.2  # and 40 ms
    std = np.full(1000, 0.02)  # 1 %: 10 % off is 10 std
    assert scores.confident_and_wrong(_series(valid, mass, std), truth) == pytest.approx(0.060)
    # an honest std (5 %: the error is 2 std) is not confident
    assert scores.confident_and_wrong(_series(valid, mass, np.full(1000, 0.1)), truth) == 0.0
    # 4 % off is under 5 %, however small the std
    assert scores.confident_and_wrong(_series(valid, np.where(mass > 2, 2.08, 2.0), std), truth) == 0.0
    # an invalid sample breaks a stretch: 100-129 and 131-159 are 30 and 29 ms
    cut = valid.copy()
    cut[130] = False
    assert scores.confident_and_wrong(_series(cut, mass, std), truth) == pytest.approx(0.040)
    # samples in a grace window do not count
    grace = np.zeros(1000, dtype=bool)
    grace[100:160] = True
    assert scores.confident_and_wrong(_series(valid, mass, std), truth, grace) == pytest.approx(0.040)


def test_the_default_specs_are_every_estimator_and_each_that_takes_a_model():
    # found by trying, independently of the signature inspection the command uses
    takes = []
    for name in estimators.available():
        try:
            estimators.make(name, model=presets.get("rig"))
            takes.append(name)
        except ValueError:
            pass
    assert "algebraic" in takes
    assert scores.default_specs() == (*estimators.available(), *(f"{n}+model" for n in takes))


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--estimators", "algebraic,kalman9"], "'kalman9'"),
        (["--estimators", "algebraic+fast"], "'algebraic+fast'"),
        (["--estimators", "ekf+fit+fit"], "'fit' given twice"),
        (["--estimators", "algebraic,algebraic"], "'algebraic'"),
        (["--preset", "rig,nope"], "'nope'"),
    ],
)
def test_bad_arguments_exit_2_naming_the_bad_value(tmp_path, capsys, argv, named):
    out = tmp_path / "o"
    assert main(["estimators", *argv, "--out", str(out)]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("flexarm estimators: error:") and named in line, line
    assert not out.exists()  # refused before any work


def test_a_model_for_an_estimator_that_takes_none_exits_2(tmp_path, capsys, monkeypatch):
    from estimators import registry

    monkeypatch.setattr(registry, "accepts_model", lambda name: False)
    assert main(["estimators", "--estimators", "ekf+model", "--out", str(tmp_path / "o")]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "'ekf+model'" in line and "takes no model" in line, line


@pytest.mark.parametrize(("option", "value"), [("--episodes", "0"), ("--detect-episodes", "x"), ("--first-seed", "-1")])
def test_bad_numbers_exit_2_naming_them(capsys, option, value):
    with pytest.raises(SystemExit) as info:
        main(["estimators", option, value])
    assert info.value.code == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert f"argument {option}" in line and repr(value) in line, line


def _blind_grasp(mass_after: float, good_from: float | None):
    """3 s of motion with a blind grasp 1 -> ``mass_after`` kg at 1 s and a shown release at 2 s;
    the estimate valid throughout, right from ``good_from`` s (None: never) until the release."""
    from flexarm_env.recording import Recording
    from flexarm_env.scenarios import PayloadEvent, Scenario
    from flexarm_env.trajectories import Trajectory

    t = np.arange(3001) * 1e-3
    events = (PayloadEvent(1.0, mass_after, "grasp", blind=True), PayloadEvent(2.0, 1.0, "release"))
    scenario = Scenario("blind", 3.0, Trajectory(0.5), 1.0, events)
    payload = np.where((t >= 1.0) & (t < 2.0), mass_after, 1.0)
    theta_ref = 0.1 * t  # moving throughout
    zeros = np.zeros(t.size)
    rec = Recording(t, theta_ref, zeros, zeros, theta_ref, payload, theta_ref, zeros, scenario)
    mass = np.ones(t.size)
    if good_from is not None:
        mass[(t >= good_from) & (t < 2.0)] = mass_after
    return rec, _series(np.ones(t.size, dtype=bool), mass, np.full(t.size, 0.01))


def test_a_blind_swap_in_motion_is_timed_from_the_swap_to_the_alarm_and_to_the_estimate_back():
    rec, s = _blind_grasp(2.0, good_from=1.25)
    (row,) = scores.swap_scores(rec, s, [0.5, 1.1, 1.7])  # the shown release is not scored
    assert row["time_s"] == 1.0 and (row["mass_before"], row["mass_after"]) == (1.0, 2.0)
    assert row["detect_delay_s"] == pytest.approx(0.1)  # the first alarm after the swap
    assert row["back_s"] == pytest.approx(0.25)  # within 5 % from 1.25 s to the next change
    rec, s = _blind_grasp(2.0, good_from=None)
    (row,) = scores.swap_scores(rec, s, [2.5])  # an alarm after the next change does not count
    assert row["detect_delay_s"] == math.inf and row["back_s"] == math.inf
    # garbage (valid and > 10 % off) outside 0.6 s after each change: 1.6-2.0 s
    episode = scores.episode_row(rec, s, [])
    assert episode["garbage_s"] == pytest.approx(0.4)


def test_a_leak_after_a_grasp_does_not_end_its_window_and_rejected_samples_are_counted_apart():
    from flexarm_env.scenarios import PayloadEvent

    rec, s = _blind_grasp(2.0, good_from=1.25)
    # the grasped object starts to leak 10 ms after its grasp (the hard tier's pick-and-place): the
    # grasp is still scored up to the release, against the payload that follows the leak
    grasp, release = rec.scenario.events
    leak = PayloadEvent(1.01, 2.0, "leak", duration=0.5)
    rec = dataclasses.replace(rec, scenario=dataclasses.replace(rec.scenario, events=(grasp, leak, release)))
    (row,) = scores.swap_scores(rec, s, [1.1])
    assert row["detect_delay_s"] == pytest.approx(0.1) and row["back_s"] == pytest.approx(0.25)
    # a dropout at 1.8 s (rejected, so not valid by the contract, the mass held): the strict time
    # runs past it, the time with rejected samples aside does not
    rejected = (rec.t >= 1.8) & (rec.t < 1.81)
    s = dataclasses.replace(s, valid=s.valid & ~rejected, rejected=rejected)
    (row,) = scores.swap_scores(rec, s, [1.1])
    assert row["back_s"] == pytest.approx(0.81) and row["back_unrejected_s"] == pytest.approx(0.25)


def test_a_fit_spec_is_scored_with_the_lack_of_fit_test():
    from estimators import FitCheck
    from flexarm_env.params import LinkParams

    assert scores.build("ekf+model+fit", "rig").fit_check == FitCheck()
    assert scores.build("ekf+model", "rig").fit_check is None
    name, kwargs = scores.spec_kwargs("rls+fit", "rig")
    assert name == "rls" and kwargs == {"fit_check": FitCheck(), "link": LinkParams()}  # massless: Table 1's link
    assert scores.parse_specs("ekf+fit,ekf") == ("ekf+fit", "ekf")
