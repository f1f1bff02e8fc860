"""`flexarm table2` end to end on a reduced set (2 seeds)."""

import csv
import json

import numpy as np
import pytest

from benchmarks.cli import main


@pytest.fixture(scope="module")
def table2_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("table2")
    status = main(
        [
            "table2",
            "--preset",
            "paper,rig",
            "--seeds",
            "2",
            "--payloads",
            "m1,m3",
            "--jobs",
            "2",
            "--no-progress",
            "--out",
            str(out),
        ]
    )
    return status, out


def test_writes_tidy_csv_config_table_and_figures(table2_run):
    status, out = table2_run
    assert status == 0
    with (out / "table2.csv").open() as f:
        rows = list(csv.DictReader(f))
    # one row per tier, estimator, experiment, payload, seed and threshold
    assert len(rows) == 2 * 3 * 3 * 2 * 2 * 3
    keys = {(r["preset"], r["estimator"], r["experiment"], r["payload"], r["seed"], r["threshold"]) for r in rows}
    assert len(keys) == len(rows)
    config = json.loads((out / "config.json").read_text())
    assert config["arguments"]["seeds"] == 2 and "numpy" in config["versions"] and "git_commit" in config
    table = (out / "table2.md").read_text()
    # the paper's figures stand beside ours for the algebraic estimator
    for paper_value in ("0.570", "0.770", "1.080", "0.048", "0.050", "0.196"):
        assert paper_value in table
    assert "## Tier `paper`" in table and "## Tier `rig`" in table and "within a factor 2" in table
    with (out / "table2_significance.csv").open() as f:
        tests = list(csv.DictReader(f))
    assert {t["preset"] for t in tests} == {"paper", "rig"} and all(0 <= float(t["p_holm"]) <= 1 for t in tests)
    for fig in (
        "fig3_exp1_sensors",
        "fig4_exp1_estimates",
        "fig5_exp2_sensors",
        "fig6_exp2_estimates",
        "fig7_exp3_sensors",
        "fig8_exp3_estimates",
    ):
        assert (out / f"{fig}.png").stat().st_size > 10_000
        assert (out / f"{fig}_rig.png").stat().st_size > 10_000


def test_algebraic_converges_to_5_percent_on_every_case(table2_run):
    _, out = table2_run
    with (out / "table2.csv").open() as f:
        rows = [
            r
            for r in csv.DictReader(f)
            if r["estimator"] == "algebraic" and float(r["threshold"]) == 0.05 and r["preset"] == "paper"
        ]
    assert len(rows) == 3 * 2 * 2
    assert all(r["converged"] == "True" for r in rows)
    times = np.array([float(r["time_s"]) for r in rows])
    assert np.all(times < 3.0)


def test_jobs_do_not_change_results(tmp_path):
    args = [
        "table2",
        "--preset",
        "paper",
        "--seeds",
        "1",
        "--experiments",
        "exp3",
        "--payloads",
        "m2",
        "--no-progress",
        "--estimators",
        "algebraic",
    ]
    assert main([*args, "--jobs", "1", "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--jobs", "2", "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "a" / "table2.csv").read_text() == (tmp_path / "b" / "table2.csv").read_text()


def test_bad_arguments_get_clear_errors(tmp_path, capsys):
    assert main(["table2", "--estimators", "kalman9", "--out", str(tmp_path / "o")]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("flexarm table2: error:") and "kalman9" in line
    assert not (tmp_path / "o").exists()
    with pytest.raises(SystemExit) as info:
        main(["table2", "--noise", "-1"])
    assert info.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("flexarm table2: error: argument --noise") and "'-1'" in line


def test_noise_sweep_writes_its_table_and_figure(tmp_path):
    from benchmarks.table2 import SWEEP_SCALES

    args = [
        "table2",
        "--preset",
        "paper",
        "--seeds",
        "1",
        "--experiments",
        "exp3",
        "--payloads",
        "m2",
        "--no-progress",
        "--estimators",
        "algebraic",
        "--sweep-noise",
        "--out",
        str(tmp_path),
    ]
    assert main(args) == 0
    with (tmp_path / "sweep_noise.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert sorted(float(r["noise_scale"]) for r in rows) == sorted(SWEEP_SCALES)
    assert (tmp_path / "sweep_noise.png").stat().st_size > 10_000
    assert "Noise sweep" in (tmp_path / "table2.md").read_text()
