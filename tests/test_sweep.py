"""``flexarm sweep``: grid points as plants, model error against theory, statistics, the command."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from benchmarks.cli import main
from benchmarks.grid import parse_axis, point_config, points
from benchmarks.sweep import bootstrap_ci
from flexarm_env import LinkParams, SensorParams


def test_a_point_sets_parameters_by_path_and_model_error_by_fraction():
    cfg = point_config("paper", (("sensors.torque_noise_std", 0.4), ("link.stiffness_error", 0.05)))
    assert cfg.sensors.torque_noise_std == 0.4
    assert cfg.link.stiffness == pytest.approx(1.05 * LinkParams().stiffness, rel=1e-15)
    assert cfg.link.length == LinkParams().length and cfg.sensors.torque_bias_std == SensorParams().torque_bias_std
    rig = point_config("rig", {"link.length_error": -0.1, "motor.servo_bandwidth": 100.0})
    assert rig.link.length == pytest.approx(0.9 * LinkParams().length) and rig.motor_params.servo_bandwidth == 100.0
    assert rig.sensors.torque_noise_std == point_config("rig", {}).sensors.torque_noise_std  # the preset's own


def test_axes_parse_and_multiply_out_first_axis_slowest():
    assert parse_axis("link.stiffness_error=-0.05,0,0.05") == ("link.stiffness_error", (-0.05, 0, 0.05))
    assert parse_axis("sensors.adc_bits=12,16") == ("sensors.adc_bits", (12, 16))
    grid = list(points([("a.x", (1, 2)), ("b.y", (10, 20, 30))]))
    assert grid[:4] == [
        (("a.x", 1), ("b.y", 10)),
        (("a.x", 1), ("b.y", 20)),
        (("a.x", 1), ("b.y", 30)),
        (("a.x", 2), ("b.y", 10)),
    ]
    assert len(grid) == 6


def _tip_frequency(stiffness_error: float) -> float:
    """Free oscillation frequency (Hz) of exp3's hammer response, motor held, no noise: from zero crossings."""
    from flexarm_env import record

    cfg = point_config("paper", {"link.stiffness_error": stiffness_error})
    rec = record("exp3", payload="m2", seed=0, config=cfg, motor="ideal", noise=False)
    after = rec.t > rec.scenario.hits[0].time + 0.05
    t, x = rec.t[after], rec.torque[after] - np.mean(rec.torque[after])
    k = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    crossings = t[k] - x[k] * (t[k + 1] - t[k]) / (x[k + 1] - x[k])  # linear interpolation
    return (len(crossings) - 1) / (crossings[-1] - crossings[0])


def test_the_plant_stiffness_error_moves_the_frequency_by_its_square_root():
    """ω = sqrt(c / (m l²)) at the horizontal: +10 % stiffness raises it by sqrt(1.1)."""
    nominal, stiff = _tip_frequency(0.0), _tip_frequency(0.1)
    m, link = 1.69, LinkParams()
    assert nominal == pytest.approx(math.sqrt(link.stiffness / (m * link.length**2)) / (2 * math.pi), rel=5e-3)
    assert stiff / nominal == pytest.approx(math.sqrt(1.1), rel=1e-3)


def test_the_bootstrap_interval_of_a_fraction_matches_the_normal_approximation():
    rng = np.random.default_rng(3)
    values = (rng.random(400) < 0.3).astype(float)
    p = values.mean()
    value, low, high = bootstrap_ci(values, "converged")
    half = 1.96 * math.sqrt(p * (1 - p) / values.size)
    assert value == p
    assert low == pytest.approx(p - half, abs=0.01) and high == pytest.approx(p + half, abs=0.01)
    # the median of a normal sample: half-width ≈ 1.96 sqrt(π/2) σ / sqrt(n)
    x = rng.normal(5.0, 2.0, 400)
    value, low, high = bootstrap_ci(x, "residual_rms")
    assert value == np.median(x)
    assert (high - low) / 2 == pytest.approx(1.96 * math.sqrt(math.pi / 2) * 2.0 / 20.0, rel=0.2)
    assert bootstrap_ci(np.array([1.0]), "residual_rms") == (1.0, 1.0, 1.0)


@pytest.fixture(scope="module")
def grid_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    argv = [
        "sweep",
        "--grid",
        "sensors.torque_noise_std=0.025,0.4",
        "--grid",
        "link.stiffness_error=-0.05,0.05",
        "--estimators",
        "algebraic,rls,ekf",
        "--experiments",
        "exp3",
        "--seeds",
        "2",
        "--jobs",
        "2",
        "--no-progress",
        "--out",
        str(out),
    ]
    return main(argv), out


def test_a_two_axis_grid_with_three_estimators_writes_its_csv_summary_and_figures(grid_run):
    status, out = grid_run
    assert status == 0
    with (out / "sweep.csv").open() as f:
        rows = list(csv.DictReader(f))
    # points × experiments × payloads × seeds × estimators × metrics
    # metrics: convergence_time and converged of the raw fit and of the valid estimate, final_abs_error
    assert len(rows) == 4 * 1 * 1 * 2 * 3 * 5
    assert list(rows[0])[:2] == ["sensors.torque_noise_std", "link.stiffness_error"]
    keys = {
        (r["sensors.torque_noise_std"], r["link.stiffness_error"], r["method"], r["seed"], r["metric"]) for r in rows
    }
    assert len(keys) == len(rows)
    with (out / "sweep_summary.csv").open() as f:
        summary = list(csv.DictReader(f))
    assert len(summary) == 4 * 3 * 5
    for r in summary:
        assert float(r["ci_low"]) <= float(r["value"]) + 1e-12 and float(r["value"]) <= float(r["ci_high"]) + 1e-12
    for metric in ("convergence_time", "final_abs_error"):
        assert (out / f"sweep_{metric}.png").stat().st_size > 10_000
    config = json.loads((out / "config.json").read_text())
    assert config["axes"] == {"sensors.torque_noise_std": [0.025, 0.4], "link.stiffness_error": [-0.05, 0.05]}
    assert "### convergence_time (s): median over seeds [95 % CI]" in (out / "sweep.md").read_text()


def test_the_noise_axis_reaches_the_strain_gauge():
    """A grid point's σ is the recording's: second differences of white noise have variance 6 σ²."""
    from benchmarks.grid import point_config
    from flexarm_env import record

    for sigma in (0.1, 0.4):
        config = point_config("paper", (("sensors.torque_noise_std", sigma),))
        assert config.sensors.torque_noise_std == sigma
        rec = record("exp3", payload="m2", seed=0, config=config, motor="ideal")
        rest = rec.t < 0.19  # at rest before the hit: the signal's own second differences are nil
        d = np.diff(rec.torque[rest], 2)
        assert np.sqrt(np.mean(d**2) / 6) == pytest.approx(sigma, rel=0.1)


def test_controllers_are_scored_with_vibrations_metrics(tmp_path):
    out = tmp_path / "ctrl"
    argv = ["sweep", "--grid", "link.stiffness_error=0,0.1", "--controllers", "open_loop,fixed", "--seeds", "1"]
    assert main([*argv, "--jobs", "1", "--no-progress", "--out", str(out)]) == 0
    with (out / "sweep.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 3 * 1 * 2 * 7  # points × exp1 payloads × seeds × controllers × metrics
    assert {r["kind"] for r in rows} == {"controller"} and {r["scenario"] for r in rows} == {
        "exp1 m1",
        "exp1 m2",
        "exp1 m3",
    }
    assert (out / "sweep_residual_rms.png").exists()


@pytest.mark.parametrize(
    "grid,named",
    [
        ("sensors.torque_noise_sd=0.1", "torque_noise_sd"),
        ("sensor.torque_noise_std=0.1", "sensor"),
        ("sensors.torque_noise_std=-0.1", "-0.1"),
        ("sensors.torque_noise_std=0.1,abc", "'abc'"),
        ("link.stiffness_error=-1", "-1"),
        ("link.stiffness", "link.stiffness"),
        ("sensors.torque_noise_std=0.1,0.1", "twice"),
    ],
)
def test_a_bad_axis_exits_2_with_one_line_naming_it(tmp_path, capsys, grid, named):
    out = tmp_path / "o"
    assert main(["sweep", "--grid", grid, "--seeds", "1", "--no-progress", "--out", str(out)]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("flexarm sweep: error: ") and named in line, line
    assert not out.exists()


@pytest.mark.parametrize(
    "argv,named",
    [
        (["--preset", "lab"], "'lab'"),
        (["--estimators", "kalman9"], "kalman9"),
        (["--controllers", "rl:/nonexistent.zip"], "/nonexistent.zip"),
        (["--experiments", "exp4"], "exp4"),
    ],
)
def test_other_mistakes_exit_2(tmp_path, capsys, argv, named):
    out = tmp_path / "o"
    base = ["sweep", "--grid", "link.damping=0.01", "--seeds", "1", "--no-progress", "--out", str(out)]
    assert main([*base, *argv]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert named in line and not out.exists()
    assert main(["sweep", "--seeds", "1", "--out", str(out)]) == 2
    assert "--grid" in capsys.readouterr().err
