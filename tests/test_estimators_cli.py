"""``flexarm estimate LOG.csv`` on a rig-like log and on malformed files."""

import csv
import json

import numpy as np
import pytest
from _estimator_cases import noisy

from benchmarks.cli import main


def _write(path, rows, header=("t", "theta_m", "torque", "gripper")):
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return path


def test_estimate_command_writes_csv_plot_and_config(tmp_path):
    rec = noisy("exp3", "m2")
    rows = [(f"{t:.3f}", repr(float(a)), repr(float(g)), 0) for t, a, g in zip(rec.t, rec.theta_m, rec.torque)]
    rows[100] = (rows[100][0], "", rows[100][2], 0)  # a dropped sample: rejected, not fatal
    log = _write(tmp_path / "rig.csv", rows)
    out = tmp_path / "out"
    assert main(["estimate", str(log), "--out", str(out), "--estimators", "algebraic,rls"]) == 0
    with (out / "estimates.csv").open() as f:
        table = list(csv.DictReader(f))
    assert len(table) == 2 * len(rows)
    final = [r for r in table if r["estimator"] == "algebraic"][-1]
    assert abs(float(final["mass"]) / 1.69 - 1) < 0.02 and final["valid"] == "1"
    assert sum(int(r["rejected"]) for r in table) == 2
    assert (out / "estimates.png").stat().st_size > 0
    config = json.loads((out / "config.json").read_text())
    assert config["arguments"]["angle_column"] == "theta_m" and config["samples"] == len(rows)


def test_degrees_and_custom_columns(tmp_path):
    rec = noisy("exp3", "m2")
    n = 1500
    rows = [(float(t), float(np.degrees(a)), float(g)) for t, a, g in zip(rec.t[:n], rec.theta_m[:n], rec.torque[:n])]
    log = _write(tmp_path / "deg.csv", rows, header=("time_s", "angle_deg", "gamma_Nm"))
    out = tmp_path / "out"
    code = main(
        [
            "estimate",
            str(log),
            "--out",
            str(out),
            "--estimators",
            "algebraic",
            "--degrees",
            "--time-column",
            "time_s",
            "--angle-column",
            "angle_deg",
            "--torque-column",
            "gamma_Nm",
        ]
    )
    assert code == 0
    config = json.loads((out / "config.json").read_text())
    assert abs(config["summary"]["algebraic"]["final_mass_kg"] / 1.69 - 1) < 0.02


@pytest.mark.parametrize(
    "rows,message",
    [
        ([("0.0", "0.1", "1.0", 0), ("0.001", "abc", "1.0", 0)], "line 3: column 'theta_m' is not a number: 'abc'"),
        ([("0.0", "0.1", "1.0", 0), ("0.001", "0.1")], "line 3: 2 fields"),
        ([("0.0", "0.1", "1.0", 0), ("0.0", "0.1", "1.0", 0)], "line 3: time 0.0 does not increase"),
    ],
)
def test_malformed_log_names_the_line(tmp_path, capsys, rows, message):
    log = _write(tmp_path / "bad.csv", rows)
    assert main(["estimate", str(log), "--out", str(tmp_path / "o")]) != 0
    assert message in capsys.readouterr().err


def test_missing_column_and_empty_file(tmp_path, capsys):
    log = _write(tmp_path / "cols.csv", [("0", "1", "2", "0")], header=("t", "angle", "torque", "g"))
    assert main(["estimate", str(log), "--out", str(tmp_path / "o")]) == 2
    assert "line 1: no column 'theta_m'" in capsys.readouterr().err
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    assert main(["estimate", str(empty), "--out", str(tmp_path / "o")]) == 2
    assert "line 1: empty file" in capsys.readouterr().err
