"""`flexarm table2` end to end on a reduced set (2 seeds)."""

import csv
import json

import numpy as np
import pytest

from benchmarks.cli import main

# Each tier's run is one module fixture; `make test` (--dist loadgroup) keeps the tests of one
# run on one xdist worker, so that a run is made once, and the two runs go to both workers.
PAPER = pytest.mark.xdist_group("table2_paper")
RIG = pytest.mark.xdist_group("table2_rig")
FIGURES = ("fig3_exp1_sensors", "fig4_exp1_estimates", "fig5_exp2_sensors", "fig6_exp2_estimates")
FIGURES += ("fig7_exp3_sensors", "fig8_exp3_estimates")


def _run(tmp_path_factory, preset, experiments):
    """A table2 run of one tier at 2 seeds and payloads m1, m3: its status, folder and figures by file name.

    The figures are closed when returned, their artists still readable.
    """
    import benchmarks.table2_report as table2_report

    out = tmp_path_factory.mktemp(f"table2_{preset}")
    figures = {}
    real = table2_report.write_figure

    def keep(fig, path):
        figures[path.name] = fig
        return real(fig, path)

    argv = ["table2", "--preset", preset, "--seeds", "2", "--payloads", "m1,m3", "--experiments", experiments]
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(table2_report, "write_figure", keep)
        status = main([*argv, "--estimates", "--jobs", "1", "--no-progress", "--out", str(out)])
    return status, out, figures


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    """The paper tier on all three experiments."""
    return _run(tmp_path_factory, "paper", "exp1,exp2,exp3")


@pytest.fixture(scope="module")
def rig_run(tmp_path_factory):
    """The rig tier on exp1 and exp3 (its exp2, 8 s of the same code path as the paper's, is left out)."""
    return _run(tmp_path_factory, "rig", "exp1,exp3")


def _check_outputs(run, preset, experiments):
    status, out, _ = run
    assert status == 0
    with (out / "table2.csv").open() as f:
        rows = list(csv.DictReader(f))
    # one row per estimator, measure, experiment, payload, seed and threshold
    assert len(rows) == 3 * 2 * len(experiments) * 2 * 2 * 3
    keys = {
        (r["preset"], r["estimator"], r["measure"], r["experiment"], r["payload"], r["seed"], r["threshold"])
        for r in rows
    }
    assert len(keys) == len(rows) and {r["preset"] for r in rows} == {preset}
    assert {r["measure"] for r in rows} == {"raw", "valid"}
    # the paper's cell stands beside the algebraic estimator's raw-fit rows only
    assert all((r["paper_time_s"] != "") == ((r["estimator"], r["measure"]) == ("algebraic", "raw")) for r in rows)
    # a valid estimate within the band is the raw fit within it (the raw fit is the valid one where valid):
    # the raw fit converges no later
    by_key = {(r["estimator"], r["experiment"], r["payload"], r["seed"], r["threshold"], r["measure"]): r for r in rows}
    for (est, exp, pay, seed, thr, measure), r in by_key.items():
        if measure == "valid" and r["converged"] == "True":
            raw = by_key[(est, exp, pay, seed, thr, "raw")]
            assert raw["converged"] == "True" and float(raw["time_s"]) <= float(r["time_s"]) + 1e-12
    config = json.loads((out / "config.json").read_text())
    assert config["arguments"]["seeds"] == 2 and "numpy" in config["versions"] and "git_commit" in config
    table = (out / "table2.md").read_text()
    # the paper's figures stand beside ours for the algebraic estimator
    paper_cells = {"exp1": ("0.570", "0.770", "1.080"), "exp2": ("0.680", "0.840", "1.240"), "exp3": ("0.048", "0.196")}
    for experiment in experiments:
        for paper_value in paper_cells[experiment]:
            assert paper_value in table
    assert f"## Tier `{preset}`" in table and "within a factor 2" in table
    assert table.index("### Table 2: the raw fit") < table.index("### Time to a valid estimate")
    with (out / "table2_significance.csv").open() as f:
        tests = list(csv.DictReader(f))
    assert {t["preset"] for t in tests} == {preset} and all(0 <= float(t["p_holm"]) <= 1 for t in tests)
    suffix = "" if preset == "paper" else f"_{preset}"
    for fig in FIGURES:
        path = out / f"{fig}{suffix}.png"
        if fig.split("_")[1] in experiments:
            assert path.stat().st_size > 10_000
        else:
            assert not path.exists()


@PAPER
def test_writes_tidy_csv_config_table_and_figures_paper(paper_run):
    _check_outputs(paper_run, "paper", ("exp1", "exp2", "exp3"))


@RIG
def test_writes_tidy_csv_config_table_and_figures_rig(rig_run):
    _check_outputs(rig_run, "rig", ("exp1", "exp3"))


def test_one_run_of_two_tiers_writes_a_section_per_tier(tmp_path):
    argv = ["table2", "--preset", "paper,rig", "--seeds", "1", "--experiments", "exp3", "--payloads", "m2"]
    argv += ["--estimators", "algebraic", "--jobs", "1", "--no-progress", "--out", str(tmp_path)]
    assert main(argv) == 0
    with (tmp_path / "table2.csv").open() as f:
        assert {r["preset"] for r in csv.DictReader(f)} == {"paper", "rig"}
    table = (tmp_path / "table2.md").read_text()
    assert table.index("## Tier `paper`") < table.index("## Tier `rig`")
    assert (tmp_path / "fig7_exp3_sensors.png").exists() and (tmp_path / "fig7_exp3_sensors_rig.png").exists()


@pytest.mark.parametrize(
    "preset, experiment, payload",
    [pytest.param("paper", "exp3", "m3", marks=PAPER), pytest.param("rig", "exp1", "m1", marks=RIG)],
)
def test_estimates_csv_carries_std_and_the_figures_the_two_sigma_band(request, preset, experiment, payload):
    # The data of Figs. 4/6/8 with `std` (kg) next to `mass`, as an independent estimators.run on
    # the same recording gives them, and the shaded m̂ ± 2·std band in the figures.
    from matplotlib.collections import PolyCollection

    import estimators
    from benchmarks.convergence import held
    from benchmarks.grid import point_config
    from benchmarks.table2 import noise_point
    from benchmarks.table2_report import SENSOR_FIGURES
    from flexarm_env import record_batch

    _, out, figures = request.getfixturevalue(f"{preset}_run")
    names = ("algebraic", "rls", "ekf")
    with (out / "table2.csv").open() as f:
        rows = list(csv.DictReader(f))
    with (out / "table2_estimates.csv").open() as f:
        reader = csv.DictReader(f)
        table = list(reader)
    columns = ["preset", "experiment", "payload", "payload_kg", "seed", "estimator", "t", "mass", "std", "valid"]
    columns.append("raw_mass")
    assert reader.fieldnames == columns
    # seed 0 of every experiment, payload and estimator
    groups = {(r["experiment"], r["payload"], r["estimator"]) for r in table}
    experiments = {r["experiment"] for r in table}
    assert len(groups) == len(experiments) * 2 * 3 and {r["seed"] for r in table} == {"0"}
    mass_all = np.array([float(r["mass"]) for r in table])
    assert np.array_equal(np.isnan(np.array([float(r["std"]) for r in table])), np.isnan(mass_all))

    (rec, _) = record_batch(
        [(experiment, payload, 0), (experiment, payload, 1)], config=point_config(preset, noise_point(1.0, preset))
    )
    start = rec.scenario.hits[0].time if experiment == "exp3" else 0.0  # the estimators start at the hammer hit
    keep = rec.t >= start - 1e-9
    fig_no = SENSOR_FIGURES[experiment] + 1
    fig = figures[f"fig{fig_no}_{experiment}_estimates{'' if preset == 'paper' else '_' + preset}.png"]
    for ax, name in zip(fig.axes, names):
        mine = [
            r
            for r in table
            if (r["preset"], r["experiment"], r["payload"], r["estimator"]) == (preset, experiment, payload, name)
        ]
        t = np.array([float(r["t"]) for r in mine])
        mass = np.array([float(r["mass"]) for r in mine])
        std = np.array([float(r["std"]) for r in mine])
        valid = np.array([r["valid"] == "1" for r in mine])
        raw = np.array([float(r["raw_mass"]) for r in mine])
        online = estimators.run(estimators.make(name), rec.t[keep] - start, rec.theta_m[keep], rec.torque[keep])
        np.testing.assert_array_equal(t, rec.t[keep])
        np.testing.assert_array_equal(mass, online.mass)  # the CSV's floats round-trip exactly
        np.testing.assert_array_equal(std, online.std)
        np.testing.assert_array_equal(valid, online.valid)
        np.testing.assert_array_equal(raw, held(online.raw_mass))
        assert np.array_equal(raw[valid], mass[valid])  # where valid, the raw fit is the estimate
        # Table 2's cells of seed 0 are the raw fit's times: within the band from there to the window's end
        truth = rec.payload[keep]
        window = (max(rec.scenario.window[0], start), min(rec.scenario.window[1], float(rec.t[-1])))
        case = (name, "0", experiment, payload)
        cells = {
            (r["threshold"], r["measure"]): r
            for r in rows
            if (r["estimator"], r["seed"], r["experiment"], r["payload"]) == case
        }
        for threshold in (0.10, 0.05, 0.02):
            inside = (t >= window[0]) & (t <= window[1])
            ok = np.abs(raw - truth) <= threshold * truth
            cell = cells[(str(threshold), "raw")]
            if not ok[inside][-1]:
                assert cell["converged"] == "False"
                continue
            first = t[inside][np.flatnonzero(~ok[inside])[-1] + 1] if (~ok[inside]).any() else t[inside][0]
            assert float(cell["time_s"]) == pytest.approx(first - start, abs=1e-12)
        ok = valid & np.isfinite(std)
        assert ok.sum() > len(mine) // 2 and np.all(std[ok] > 0)
        # one band per payload in the estimator's panel; this payload's spans m̂ ± 2·std where valid
        bands = {c.get_gid(): c for c in ax.collections if isinstance(c, PolyCollection)}
        assert set(bands) == {f"{name}:m1", f"{name}:m3"}
        vertices = np.concatenate([p.vertices for p in bands[f"{name}:{payload}"].get_paths()])
        assert vertices.size > 0 and set(vertices[:, 0]) <= set(t[ok])
        assert vertices[:, 1].max() == pytest.approx(np.max(mass[ok] + 2 * std[ok]), abs=1e-12)
        assert vertices[:, 1].min() == pytest.approx(np.min(mass[ok] - 2 * std[ok]), abs=1e-12)


@PAPER
def test_algebraic_converges_to_5_percent_on_every_case(paper_run):
    _, out, _ = paper_run
    with (out / "table2.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r["estimator"] == "algebraic" and float(r["threshold"]) == 0.05]
    assert len(rows) == 3 * 2 * 2 * 2  # both measures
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


def test_a_tier_named_twice_exits_2_with_one_line_naming_it(tmp_path, capsys):
    # The smallest run, so that a --preset accepting the duplicate fails fast instead of running long.
    small = ["--seeds", "1", "--experiments", "exp3", "--payloads", "m2", "--estimators", "algebraic"]
    out = tmp_path / "o"
    assert main(["table2", "--preset", "paper,paper", *small, "--no-progress", "--out", str(out)]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("flexarm table2: error: --preset: ") and "'paper' twice" in line, line
    assert not out.exists()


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


def test_noise_sweep_shares_the_cases_it_has_in_common_with_the_table(tmp_path):
    # With more seeds than one case holds, the sweep at the table's own noise (paper tier, m2)
    # repeats a table case; that run of make bench's size raised "two cases have the same key"
    # after every case had run. Each distinct case now runs once and serves both tables.
    args = ["table2", "--preset", "paper", "--seeds", "2", "--seeds-per-case", "1", "--experiments", "exp3"]
    args += ["--payloads", "m2", "--no-progress", "--estimators", "algebraic", "--sweep-noise", "--out", str(tmp_path)]
    assert main(args) == 0
    with (tmp_path / "table2.csv").open() as f:
        table = {(r["seed"], r["threshold"]): r["time_s"] for r in csv.DictReader(f) if r["measure"] == "raw"}
    with (tmp_path / "sweep_noise.csv").open() as f:
        sweep = [r for r in csv.DictReader(f) if float(r["noise_scale"]) == 1.0]
    assert {r["seed"] for r in sweep} == {"0", "1"}
    for r in sweep:
        assert r["time_s"] == table[(r["seed"], r["threshold"])]


def test_noise_free_recordings_converge_on_every_experiment(tmp_path):
    """A noise-free gauge repeats its reading at rest: table2 --noise off must not take it for a stuck gauge.

    Exact data give the true payload (DESIGN: test estimators on data with a known answer), so every
    cell converges, and the final error is below 0.1 %.
    """
    import csv

    out = tmp_path / "off"
    argv = ["table2", "--preset", "paper", "--seeds", "1", "--payloads", "m2", "--noise", "off"]
    assert main([*argv, "--estimators", "algebraic", "--jobs", "1", "--no-progress", "--out", str(out)]) == 0
    with open(out / "table2.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["experiment"] for r in rows} == {"exp1", "exp2", "exp3"}
    assert all(r["converged"] == "True" for r in rows), [r for r in rows if r["converged"] != "True"]
    assert all(abs(float(r["final_error"])) < 1e-3 for r in rows)


def test_calibrate_times_the_raw_fit_exactly_as_table2s_table_does():
    # flexarm calibrate fits the rig to Table 2: its per-seed times must be table2's raw-fit rows of the
    # algebraic estimator on the same recordings, not the valid-gated ones.
    from benchmarks import calibrate
    from benchmarks.table2 import score_estimators
    from flexarm_env import presets, record_batch

    config = presets.get("rig")
    times = calibrate.convergence_times(config, 1)
    cases = [(exp, pay, 0) for exp in calibrate.EXPERIMENTS for pay in calibrate.PAYLOADS]
    differ = 0
    for (exp, pay, _), rec in zip(cases, record_batch(cases, config=config)):
        rows, _ = score_estimators(rec, ["algebraic"])
        for r in rows:
            (mine,) = times[(exp, pay, r["threshold"])]
            if r["measure"] == "raw":
                np.testing.assert_equal(mine, r["time_s"])
            else:
                differ += not np.array_equal(mine, r["time_s"], equal_nan=True)
    assert differ > 0  # on rig the valid-gated times are another measure
