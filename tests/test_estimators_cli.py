"""``flexarm estimate LOG.csv`` on a rig-like log and on malformed files."""

import csv
import json

import numpy as np
import pytest
from _estimator_cases import STEP_TIME, noisy, step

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


# ---------------------------------------------------------------------------- the real files users have
def _lines(rec, n=1500, time_scale=1.0, angle=lambda a, t: a, torque=lambda g: g, sep=",", header=None):
    head = header or sep.join(("t", "theta_m", "torque"))
    rows = [
        sep.join((repr(float(t) * time_scale), repr(float(angle(a, t))), repr(float(torque(g)))))
        for t, a, g in zip(rec.t[:n], rec.theta_m[:n], rec.torque[:n])
    ]
    return [head, *rows]


def _estimate(tmp_path, name, text, *options, encoding="utf-8"):
    path = tmp_path / name
    path.write_bytes(text.encode(encoding) if isinstance(text, str) else text)
    out = tmp_path / (name + ".out")
    status = main(["estimate", str(path), "--estimators", "algebraic", "--out", str(out), *options])
    return status, out


def _final_mass(out):
    return json.loads((out / "config.json").read_text())["summary"]["algebraic"]["final_mass_kg"]


@pytest.fixture(scope="module")
def rec():
    return noisy("exp3", "m2")


@pytest.fixture(scope="module")
def rec1():
    """exp1: the arm moves from 90° to 45°."""
    return noisy("exp1", "m2")


def test_a_utf8_byte_order_mark_is_skipped(tmp_path, rec):
    text = "\n".join(_lines(rec)) + "\n"
    plain, out_plain = _estimate(tmp_path, "plain.csv", text)
    bom, out_bom = _estimate(tmp_path, "bom.csv", "\ufeff" + text)
    assert plain == bom == 0
    assert (out_plain / "estimates.csv").read_bytes() == (out_bom / "estimates.csv").read_bytes()
    assert abs(_final_mass(out_bom) / 1.69 - 1) < 0.02


def test_latin1_by_option_and_a_clear_error_without_it(tmp_path, rec, capsys):
    lines = _lines(rec, header="t,theta_m,couple_N·m,température")
    text = "\n".join(line + ",20" if k else line for k, line in enumerate(lines)) + "\n"
    status, _ = _estimate(tmp_path, "latin.csv", text, "--torque-column", "couple_N·m", encoding="latin-1")
    assert status == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "line 1: byte 0xb7 is not UTF-8" in line and "--encoding latin-1" in line
    status, out = _estimate(
        tmp_path, "latin.csv", text, "--torque-column", "couple_N·m", "--encoding", "latin-1", encoding="latin-1"
    )
    assert status == 0 and abs(_final_mass(out) / 1.69 - 1) < 0.02


def test_a_blank_row_between_data_rows_is_refused_with_its_line(tmp_path, rec, capsys):
    lines = _lines(rec)
    status, _ = _estimate(tmp_path, "blank.csv", "\n".join([*lines[:700], "", *lines[700:]]) + "\n")
    assert status == 2
    assert "line 701: blank row between data rows" in capsys.readouterr().err
    status, _ = _estimate(tmp_path, "commas.csv", "\n".join([*lines[:9], ",,", *lines[9:]]) + "\n")
    assert status == 2
    assert "line 10: blank row" in capsys.readouterr().err
    # blank lines at the very end lose nothing: taken
    status, _ = _estimate(tmp_path, "tail.csv", "\n".join(lines) + "\n\n\n")
    assert status == 0


def test_a_duplicate_column_is_refused(tmp_path, rec, capsys):
    lines = _lines(rec, header="t,theta_m,torque,torque")
    text = "\n".join(line + ",0" if k else line for k, line in enumerate(lines)) + "\n"
    status, out = _estimate(tmp_path, "dup.csv", text)
    assert status == 2 and not out.exists()
    assert "line 1: column 'torque' appears twice (fields 3 and 4)" in capsys.readouterr().err


def test_semicolons_are_detected_and_decimal_commas_refused(tmp_path, rec, capsys):
    comma, out_comma = _estimate(tmp_path, "comma.csv", "\n".join(_lines(rec)) + "\n")
    semi, out_semi = _estimate(tmp_path, "semi.csv", "\n".join(_lines(rec, sep=";")) + "\n")
    tab, out_tab = _estimate(tmp_path, "tab.csv", "\n".join(_lines(rec, sep="\t")) + "\n")
    assert comma == semi == tab == 0
    assert (out_comma / "estimates.csv").read_bytes() == (out_semi / "estimates.csv").read_bytes()
    assert (out_comma / "estimates.csv").read_bytes() == (out_tab / "estimates.csv").read_bytes()
    assert json.loads((out_semi / "config.json").read_text())["delimiter"] == ";"
    european = "\n".join(line.replace(".", ",") for line in _lines(rec, sep=";")) + "\n"
    capsys.readouterr()
    status, _ = _estimate(tmp_path, "european.csv", european)
    assert status == 2
    assert "line 2: column 't' is not a number: '0,0' (a decimal comma?" in capsys.readouterr().err
    status, _ = _estimate(tmp_path, "forced.csv", "\n".join(_lines(rec, sep=";")) + "\n", "--delimiter", ",")
    assert status == 2
    assert "a single field: give the separator with --delimiter" in capsys.readouterr().err


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"angle": lambda a, t: np.degrees(a)}, "beyond ±2π rad: if the column is in degrees, add --degrees"),
        ({"time_scale": 1e3}, "the median sample period is 1 s"),
        ({"time_scale": 1e6}, "is it in ms?"),
        ({"torque": lambda g: 1e3 * g}, "is it in N·mm or raw counts?"),
        ({"angle": lambda a, t: 3 * np.sin(2 * np.pi * 50 * t)}, "rad/s (99th percentile), beyond 50 rad/s"),
    ],
    ids=["degrees without --degrees", "time in ms", "time in µs", "torque in N·mm", "a 50 Hz swing of 3 rad"],
)
def test_implausible_units_are_refused(tmp_path, rec1, capsys, kwargs, message):
    text = "\n".join(_lines(rec1, **kwargs)) + "\n"
    status, out = _estimate(tmp_path, "units.csv", text)
    assert status == 2 and not out.exists()
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert message in line, line
    # the check can be switched off, for a log the user knows to be right
    status, _ = _estimate(tmp_path, "units.csv", text, "--no-unit-check")
    assert status == 0


def test_a_gap_and_radians_given_as_degrees_are_warned_about(tmp_path, rec, capsys):
    lines = _lines(rec)
    status, out = _estimate(tmp_path, "gap.csv", "\n".join([*lines[:500], *lines[600:]]) + "\n")
    assert status == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "line 501: a gap of 0.101 s" in err
    assert any("a gap" in w for w in json.loads((out / "config.json").read_text())["warnings"])
    status, out = _estimate(tmp_path, "rad.csv", "\n".join(_lines(rec, angle=lambda a, t: a / 100)) + "\n", "--degrees")
    assert status == 0
    assert "every angle is below 0.5° with --degrees: is the column in rad?" in capsys.readouterr().err


@pytest.mark.parametrize("extra, kwargs", [([], {}), (["--reset-period", "0.5"], {"reset_period": 0.5})])
def test_a_log_is_estimated_as_online_with_the_same_defaults(tmp_path, extra, kwargs):
    # exp2 runs 8 s: the default 2 s periodic resets happen in it, so a CLI default that differs
    # from the estimator's (it once disabled them) changes the estimates.
    import estimators
    from estimators.algebraic import AlgebraicTuning

    rec = noisy("exp2", "m1")
    rows = [(repr(float(t)), repr(float(a)), repr(float(g)), 0) for t, a, g in zip(rec.t, rec.theta_m, rec.torque)]
    log = _write(tmp_path / "rig.csv", rows)
    out = tmp_path / "out"
    assert main(["estimate", str(log), "--out", str(out), "--estimators", "algebraic", *extra]) == 0
    with (out / "estimates.csv").open() as f:
        mass = np.array([float(r["mass"]) if r["mass"] else np.nan for r in csv.DictReader(f)])
    tuning = AlgebraicTuning(**kwargs)
    online = estimators.run(estimators.make("algebraic", tuning=tuning), rec.t, rec.theta_m, rec.torque)
    np.testing.assert_allclose(mass, online.mass, rtol=1e-9, equal_nan=True)


def test_the_csv_carries_std_and_the_figure_its_two_sigma_band(tmp_path, monkeypatch):
    # `std` (kg) next to `mass`, as an independent estimators.run gives it, and
    # the shaded m̂ ± 2·std band around each valid estimate in estimates.png.
    from matplotlib.collections import PolyCollection

    import benchmarks.estimate_log as estimate_log
    import estimators

    figures = []
    real = estimate_log.write_figure
    monkeypatch.setattr(estimate_log, "write_figure", lambda fig, path: (figures.append(fig), real(fig, path))[1])
    rec = noisy("exp3", "m2")
    rows = [(repr(float(t)), repr(float(a)), repr(float(g))) for t, a, g in zip(rec.t, rec.theta_m, rec.torque)]
    log = _write(tmp_path / "rig.csv", rows, header=("t", "theta_m", "torque"))
    out = tmp_path / "out"
    names = ("algebraic", "rls", "ekf")
    assert main(["estimate", str(log), "--out", str(out), "--estimators", ",".join(names)]) == 0
    with (out / "estimates.csv").open() as f:
        reader = csv.DictReader(f)
        table = list(reader)
    assert reader.fieldnames == [
        *("t", "estimator", "mass", "std", "damping", "valid", "rejected", "reset", "alarm", "raw_mass", "raw_std")
    ]
    (fig,) = figures
    bands = {c.get_gid(): c for c in fig.axes[0].collections if isinstance(c, PolyCollection)}
    assert set(bands) == set(names)
    for name in names:
        mine = [r for r in table if r["estimator"] == name]
        mass = np.array([float(r["mass"]) for r in mine])
        std = np.array([float(r["std"]) for r in mine])
        valid = np.array([r["valid"] == "1" for r in mine])
        online = estimators.run(estimators.make(name), rec.t, rec.theta_m, rec.torque)
        np.testing.assert_array_equal(std, online.std)  # the CSV's floats round-trip exactly
        np.testing.assert_array_equal([float(r["raw_mass"]) for r in mine], online.raw_mass)
        np.testing.assert_array_equal(np.isnan(std), np.isnan(mass))
        ok = valid & np.isfinite(std)
        assert ok.sum() > len(mine) // 2 and np.all(std[ok] > 0)
        # the band spans m̂ ± 2·std over the valid samples, and only over them
        vertices = np.concatenate([p.vertices for p in bands[name].get_paths()])
        assert vertices.size > 0
        assert set(vertices[:, 0]) <= set(rec.t[ok])
        assert vertices[:, 1].max() == pytest.approx(np.max(mass[ok] + 2 * std[ok]), abs=1e-12)
        assert vertices[:, 1].min() == pytest.approx(np.min(mass[ok] - 2 * std[ok]), abs=1e-12)


def test_the_csv_marks_a_detected_change_as_alarm_apart_from_the_scheduled_resets(tmp_path):
    # a blind 1.15 -> 2.93 kg swap mid-move (no gripper column) is found by each
    # estimator's detector; the `alarm` column carries that sample only, as Estimate.alarm does,
    # while `reset` also marks the algebraic windows' periodic restarts.
    import estimators

    rec = step(True, 0)
    rows = [(repr(float(t)), repr(float(a)), repr(float(g))) for t, a, g in zip(rec.t, rec.theta_m, rec.torque)]
    log = _write(tmp_path / "swap.csv", rows, header=("t", "theta_m", "torque"))
    out = tmp_path / "out"
    names = ("algebraic", "rls", "ekf")
    assert main(["estimate", str(log), "--out", str(out), "--estimators", ",".join(names)]) == 0
    with (out / "estimates.csv").open() as f:
        table = list(csv.DictReader(f))
    summary = json.loads((out / "config.json").read_text())["summary"]
    for name in names:
        mine = [r for r in table if r["estimator"] == name]
        alarm = np.array([int(r["alarm"]) for r in mine])
        reset = np.array([int(r["reset"]) for r in mine])
        online = estimators.run(estimators.make(name), rec.t, rec.theta_m, rec.torque)
        np.testing.assert_array_equal(alarm.astype(bool), online.alarm)
        (k,) = np.flatnonzero(alarm)  # one alarm, within 0.2 s after the swap
        assert 0.0 < rec.t[k] - STEP_TIME < 0.2
        assert reset[k] == 1  # an alarm restarts the estimator too
        assert summary[name]["alarms"] == 1
    algebraic = np.array([int(r["reset"]) for r in table if r["estimator"] == "algebraic"])
    assert algebraic.sum() > 1  # the periodic restarts (every 1 s, staggered), none of them an alarm


def test_the_model_aware_estimator_runs_beside_the_paper_one(tmp_path, capsys):
    # NAME+model is NAME given the --model tier's model; both kinds in one CSV
    import estimators
    from flexarm_env import presets, record

    rec = record("exp3", payload="m2", seed=0, preset="rig")
    rows = [(repr(float(t)), repr(float(a)), repr(float(g))) for t, a, g in zip(rec.t, rec.theta_m, rec.torque)]
    log = _write(tmp_path / "rig.csv", rows, header=("t", "theta_m", "torque"))
    out = tmp_path / "out"
    args = ["estimate", str(log), "--out", str(out), "--estimators", "algebraic,algebraic+model", "--model", "rig"]
    assert main(args) == 0
    with (out / "estimates.csv").open() as f:
        table = list(csv.DictReader(f))
    for spec, kwargs in (("algebraic", {}), ("algebraic+model", {"model": presets.get("rig")})):
        mass = np.array([float(r["mass"]) if r["mass"] else np.nan for r in table if r["estimator"] == spec])
        online = estimators.run(estimators.make("algebraic", **kwargs), rec.t, rec.theta_m, rec.torque)
        np.testing.assert_array_equal(mass, online.mass)
    # the two differ: the rig's beam and gauge channel are in one of them only
    summary = json.loads((out / "config.json").read_text())["summary"]
    assert summary["algebraic"]["final_mass_kg"] != summary["algebraic+model"]["final_mass_kg"]
    capsys.readouterr()
    assert main(["estimate", str(log), "--out", str(tmp_path / "o2"), "--estimators", "algebraic+model"]) != 0
    assert "needs --model TIER" in capsys.readouterr().err
    bad = ["estimate", str(log), "--out", str(tmp_path / "o3"), "--estimators", "algebraic+beam", "--model", "rig"]
    assert main(bad) != 0
    assert "unknown option 'beam' after '+'" in capsys.readouterr().err
    assert main([*bad[:5], "algebraic+model", "--model", "moon"]) != 0
    assert "unknown preset 'moon'" in capsys.readouterr().err


def test_the_sensors_option_gives_the_paper_estimator_the_tiers_sensors_only(tmp_path, capsys):
    # NAME+sensors is the paper's massless estimator on the log's link, with the --model tier's
    # sensors (the rig's 0.05 N·m tare bias widens its std); without --model it is refused
    import estimators
    from flexarm_env import presets, record

    rec = record("exp2", payload="m1", seed=0, preset="rig")
    rows = [(repr(float(t)), repr(float(a)), repr(float(g))) for t, a, g in zip(rec.t, rec.theta_m, rec.torque)]
    log = _write(tmp_path / "rig.csv", rows, header=("t", "theta_m", "torque"))
    out = tmp_path / "out"
    spec = "algebraic,algebraic+sensors"
    assert main(["estimate", str(log), "--out", str(out), "--estimators", spec, "--model", "rig"]) == 0
    with (out / "estimates.csv").open() as f:
        table = list(csv.DictReader(f))
    sensors = presets.get("rig").sensors
    stds = {}
    for name, kwargs in (("algebraic", {}), ("algebraic+sensors", {"sensors": sensors})):
        mine = [r for r in table if r["estimator"] == name]
        std = np.array([float(r["std"]) if r["std"] else np.nan for r in mine])
        online = estimators.run(estimators.make("algebraic", **kwargs), rec.t, rec.theta_m, rec.torque)
        np.testing.assert_array_equal(std, online.std)
        stds[name] = np.nanmedian(std)
    assert stds["algebraic+sensors"] > stds["algebraic"]
    capsys.readouterr()
    assert main(["estimate", str(log), "--out", str(tmp_path / "o2"), "--estimators", "algebraic+sensors"]) != 0
    assert "needs --model TIER" in capsys.readouterr().err
