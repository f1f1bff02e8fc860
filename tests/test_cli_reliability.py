"""The benchmark commands under misuse: refused axes, honest summaries, locks, kills and interrupts."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_cli import _log

from benchmarks.cli import main
from benchmarks.vibration import Case, Trace, episode_rows, summarise
from benchmarks.vibration_report import _cell, markdown_table
from flexarm_env.scenarios import PayloadEvent, Scenario
from flexarm_env.trajectories import Move, Trajectory


def _status(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as stop:  # argparse
        return int(stop.code)


def _header(path: Path) -> list[str]:
    with path.open(newline="") as f:
        return next(csv.reader(f))


# ---------------------------------------------------------------------------- sweep axes
SWEEP = ["sweep", "--seeds", "1", "--experiments", "exp1", "--no-progress", "--jobs", "1"]


@pytest.mark.parametrize(
    "extra,named",
    [
        (["--grid", "payload=1.0,2.93", "--estimators", "algebraic"], "--grid payload: "),
        (["--grid", "payload=1.0,2.93", "--controllers", "open_loop"], "--grid payload: "),
        (["--grid", "frame_skip=1,2", "--estimators", "algebraic"], "--grid frame_skip: "),
        (["--grid", "reward_weights.tracking=1,5", "--estimators", "algebraic"], "reward_weights.tracking"),
        (["--grid", "reward.tracking=1,5", "--controllers", "open_loop"], "reward.tracking"),
        (["--grid", "strain_limit=1,45", "--estimators", "algebraic"], "--grid strain_limit: "),
        (["--grid", "offset_rate=1,2", "--estimators", "algebraic"], "--grid offset_rate: "),
        # an axis that only the controllers' scores see is refused when estimators run beside them
        (["--grid", "offset_limit=0.02,0.03", "--estimators", "algebraic", "--controllers", "open_loop"], "offset_"),
        # one parameter spelt two ways is one axis given twice
        (["--grid", "motor.backlash=0.001", "--grid", "motor_params.backlash=0.002"], "both set motor.backlash"),
    ],
)
def test_an_axis_that_cannot_change_the_score_is_refused_in_one_line(tmp_path, capsys, extra, named):
    out = tmp_path / "o"
    assert _status([*SWEEP, *extra, "--out", str(out)]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("flexarm sweep: error: ") and named in line, line
    assert not out.exists()


@pytest.mark.parametrize(
    "grid,kind",
    [
        ("link.damping=0.01,0.02", "--estimators"),
        ("faults.dropout_rate=0,1", "--estimators"),
        ("motor_params.backlash_error=0,0.5", "--estimators"),
        ("frame_skip=1,2", "--controllers"),
        ("strain_limit=20,45", "--controllers"),
        ("offset_rate=1,2", "--controllers"),
    ],
)
def test_an_axis_of_the_plant_or_of_the_closed_loop_is_accepted(grid, kind):
    from benchmarks.cli import build_parser
    from benchmarks.sweep import plan_from_args

    argv = ["sweep", "--grid", grid, kind, "algebraic" if kind == "--estimators" else "open_loop"]
    plan = plan_from_args(build_parser().parse_args(argv))
    assert plan.axes[0][0] == grid.split("=")[0]


def test_a_sweep_table_states_its_threshold_and_keeps_its_grid_points_apart(tmp_path):
    out = tmp_path / "o"
    argv = [*SWEEP, "--grid", "link.damping_error=0,0.5", "--estimators", "algebraic", "--threshold", "0.1"]
    assert main([*argv, "--out", str(out)]) == 0
    text = (out / "sweep.md").read_text()
    assert "±10 %" in text and "`--threshold 0.1`" in text and "--threshold 0.1 " in text
    with (out / "sweep_summary.csv").open() as f:
        summary = list(csv.DictReader(f))
    assert {r["link.damping_error"] for r in summary} == {"0", "0.5"}
    assert {r["seeds"] for r in summary} == {"1"}  # one seed per point, as asked


# ---------------------------------------------------------------------------- no CSV with two columns of one name
def test_write_csv_refuses_two_columns_of_one_name(tmp_path):
    from benchmarks.runinfo import write_csv

    with pytest.raises(ValueError, match="two columns named 'payload'"):
        write_csv(tmp_path / "x.csv", [{"payload": 1}], ["payload", "seed", "payload"])
    assert not (tmp_path / "x.csv").exists()


def test_no_command_writes_a_csv_with_two_columns_of_one_name(tmp_path):
    runs = {
        "demo": ["demo", "--scenario", "exp3"],
        "estimate": ["estimate", str(_log(tmp_path / "log.csv", 2000)), "--estimators", "algebraic"],
        "table2": ["table2", "--seeds", "1", "--experiments", "exp3", "--payloads", "m2", "--estimators", "algebraic"],
        "vibration": ["vibration", "--controllers", "open_loop", "--scenarios", "exp1", "--seeds", "1"],
        "sweep": [
            *SWEEP,
            "--grid",
            "link.damping=0.01,0.02",
            "--estimators",
            "algebraic",
            "--controllers",
            "open_loop",
        ],
    }
    for name, argv in runs.items():
        out = tmp_path / name
        if name in ("table2", "vibration"):
            argv = [*argv, "--jobs", "1", "--no-progress"]
        assert main([*argv, "--out", str(out)]) == 0, name
        written = sorted(out.glob("*.csv"))
        assert written, name
        for path in written:
            header = _header(path)
            assert len(header) == len(set(header)), (path.name, header)


# ---------------------------------------------------------------------------- vibration: lost beams
def _two_moves() -> Scenario:
    """Two moves of 1 s, at 0 s and 4 s, with 1 kg; a grasp at 2.5 s schedules 2 kg for the second."""
    moves = (Move(0.0, 1.0, 0.5), Move(4.0, 1.0, -0.5))
    return Scenario("two", 7.0, Trajectory(0.0, moves), 1.0, (PayloadEvent(2.5, 2.0, "grasp"),))


def _lost_episode() -> tuple[Trace, Scenario]:
    """Two moves; the episode ends at 2 s, inside the first move's window [1, 2.5] s: both are lost,
    the second one before it started. The grasp at 2.5 s schedules 2 kg for the second window."""
    scenario = _two_moves()
    t = np.arange(0, 2.0 + 1e-9, 1e-3)
    ref, _, _ = scenario.reference(t)
    ones = np.ones_like(t)
    nan = np.full_like(t, np.nan)
    trace = Trace(t, ref, ref, ref, 30 * ones, 1e-3 * ones, 1e-3 * ones, nan, ones, nan)
    trace.meta["failure"] = "strain limit"
    return trace, scenario


def _finished_episode() -> tuple[Trace, Scenario]:
    scenario = _two_moves()
    t = np.arange(0, 7.0 + 1e-9, 1e-3)
    ref, _, _ = scenario.reference(t)
    ones = np.ones_like(t)
    nan = np.full_like(t, np.nan)
    payload = np.where(t >= 2.5, 2.0, 1.0)
    trace = Trace(t, ref + 2e-3, ref, ref, 10 * ones, 1e-3 * ones, 1e-3 * ones, nan, payload, nan)
    trace.meta["failure"] = None
    return trace, scenario


def test_a_lost_beam_is_counted_and_labelled_lost_in_every_column():
    case = Case("two", "two", 1.0, (0, 1), ("fixed",), preset="paper")
    lost = episode_rows("fixed", case, 0, *_lost_episode())
    assert {r["lost"] for r in lost} == {1}
    # the payload each lost window was scheduled to carry, not NaN
    assert {(r["move"], r["payload_kg"]) for r in lost} == {(0, 1.0), (1, 2.0)}
    summary = summarise(lost)
    by_metric = {e["metric"]: e for e in summary}
    for metric, entry in by_metric.items():
        # what the first move reached of its peak torque and effort is kept; the second never began
        assert (entry["n"], entry["lost"], entry["finite"]) == (2, 2, 1 if metric in ("peak_torque", "effort") else 0)
        assert _cell(entry) == "lost (2/2)", metric
    assert by_metric["peak_torque"]["median"] == pytest.approx(30.0)
    table = markdown_table(summary)
    row = next(line for line in table.splitlines() if line.startswith("| two | fixed |"))
    assert row.count("lost (2/2)") == 7 and "never" not in row


def test_finite_counts_only_finite_values_and_a_half_lost_cell_says_so():
    case = Case("two", "two", 1.0, (0, 1), ("fixed",), preset="paper")
    rows = episode_rows("fixed", case, 0, *_lost_episode()) + episode_rows("fixed", case, 1, *_finished_episode())
    by_metric = {e["metric"]: e for e in summarise(rows)}
    rms = by_metric["residual_rms"]
    assert (rms["n"], rms["finite"], rms["lost"]) == (4, 2, 2)  # the lost moves score +inf: not finite
    assert rms["median"] == pytest.approx(0.0, abs=1e-9)  # lower median of (0, 0, inf, inf)
    assert _cell(rms).endswith("(2/4 lost)")
    settle = by_metric["settling_time"]
    assert (settle["finite"], settle["lost"]) == (0, 2)  # 2 mrad off a 1 mrad band: never settles
    assert _cell(settle) == "never (0/4; 2/4 lost)"


# ---------------------------------------------------------------------------- calibrate
@pytest.mark.parametrize(
    "argv,named",
    [
        (["--params", "link.beam_mass,link.beam_mass"], "'link.beam_mass' given twice"),
        (["--params", "motor.backlash,link.beam_mass,motor.backlash"], "'motor.backlash' given twice"),
        (["--params", "link.beam_mass,motor.gears"], "unknown 'motor.gears'"),
        (["--params", "link.stiffness"], "link.stiffness"),
        (["--start", "lab"], "'lab'"),
        (["--diff-step", "nan"], "nan"),
    ],
)
def test_calibrate_refuses_bad_params_at_once_in_one_line(tmp_path, capsys, argv, named):
    out = tmp_path / "o"
    assert _status(["calibrate", "--seeds", "1", *argv, "--out", str(out)]) == 2
    captured = capsys.readouterr()
    (line,) = captured.err.strip().splitlines()
    assert line.startswith("flexarm calibrate: error: ") and named in line, line
    assert not captured.out and not out.exists()


def test_a_failed_calibration_leaves_the_previous_outputs_intact(tmp_path, monkeypatch):
    """Through ``staged_output``: the CSV files of a run that fails at its figure never reach ``--out``."""
    from benchmarks import calibrate

    medians = {cell: calibrate.paper(cell) for cell in calibrate.cells()}
    monkeypatch.setattr(calibrate, "evaluate", lambda config, seeds: (medians, calibrate.metrics(medians, {})))

    def broken(rows, out):
        raise OSError("disk full (injected)")

    monkeypatch.setattr(calibrate, "_plot", broken)  # after calibration.csv, sensitivity.csv and noise_bar.csv
    out = tmp_path / "o"
    out.mkdir()
    (out / "calibration.csv").write_text("the previous run's\n")
    with pytest.raises(OSError, match="injected"):
        main(["calibrate", "--seeds", "1", "--no-fit", "--params", "link.beam_mass", "--out", str(out)])
    assert [p.name for p in out.iterdir()] == ["calibration.csv"]  # no temporary folder left
    assert (out / "calibration.csv").read_text() == "the previous run's\n"


def test_the_noise_bar_names_the_cells_that_never_converge_instead_of_nan():
    import argparse

    from benchmarks import calibrate
    from benchmarks.paper import THRESHOLDS
    from flexarm_env import presets

    medians = {cell: calibrate.paper(cell) for cell in calibrate.cells()}  # every cell as the paper's
    window = calibrate.WINDOWS
    exact = calibrate.metrics(medians, window)
    large = [calibrate.paper((e, p, 0.05)) for e in ("exp1", "exp2") for p in calibrate.PAYLOADS]
    quasi = [calibrate.paper(("exp3", p, 0.05)) for p in calibrate.PAYLOADS]
    assert exact.within_2x == 27 and exact.large_over_quasistatic == pytest.approx(np.mean(large) / np.mean(quasi))
    assert exact.never_5pct == ()
    medians[("exp3", "m1", 0.05)] = math.nan  # never converges to 5 %
    medians[("exp1", "m3", min(THRESHOLDS))] = math.nan  # never to 2 %: not a cell of the ratio
    never = calibrate.metrics(medians, window)
    assert math.isnan(never.large_over_quasistatic)
    assert never.never_5pct == ("exp3 m1",)
    row = {"noise_scale": 16.0, "torque_noise_std": 0.4, **never.row()}
    rows = [
        {"experiment": e, "payload": p, "threshold": t, "paper_s": calibrate.paper((e, p, t)), "sim_s": v, "ratio": 1.0}
        for (e, p, t), v in medians.items()
    ]
    args = argparse.Namespace(no_fit=True, seeds=1, start="rig", max_evaluations=1)
    names = ("link.beam_mass",)
    sensitivity = [{"parameter": names[0], "factor": 0.5, "value": 0.1, **never.row()}]
    text = calibrate._markdown(names, presets.get("rig"), never, rows, [row], sensitivity, args, 1.0)
    assert "nan" not in text.lower()
    assert text.count("exp3 m1 never") == 3  # the bar, the start preset's row and the sensitivity row


# ---------------------------------------------------------------------------- processes and the output folder
#: A table2 run of 12 one-seed cases, long enough to be caught in the middle.
TABLE2 = ["table2", "--preset", "paper", "--seeds-per-case", "1", "--seeds", "6", "--experiments", "exp1"]
TABLE2 += ["--payloads", "m1,m2", "--estimators", "algebraic,rls", "--no-progress"]


def _start(out: Path, *extra: str, **kwargs: object) -> subprocess.Popen[bytes]:
    command = [sys.executable, "-m", "benchmarks.cli", *TABLE2, *extra, "--out", str(out)]
    return subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, **kwargs)  # type: ignore[call-overload]


def _wait_for_cases(proc: subprocess.Popen[bytes], out: Path, n: int) -> None:
    journal = out / "cases.jsonl"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.exists() and journal.read_bytes().count(b"\n") >= 1 + n:
            return
        time.sleep(0.02)
    raise AssertionError(f"the run ended (rc {proc.returncode}) or stalled before {n} cases were journaled")


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (Linux /proc), children first."""
    found: list[int] = []
    todo = [pid]
    while todo:
        for task in Path(f"/proc/{todo.pop()}/task").glob("*"):
            try:
                children = [int(c) for c in (task / "children").read_text().split()]
            except OSError:
                continue
            new = [c for c in children if c not in found]
            found += new
            todo += new
    return found


def _running(pid: int) -> bool:
    """Alive and not a zombie (an orphan's zombie waits for PID 1, which may not reap it)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads the process tree from Linux /proc")
def test_a_run_killed_with_sigkill_takes_its_fork_server_tracker_and_workers_along(tmp_path):
    out = tmp_path / "o"
    proc = _start(out, "--jobs", "2")
    tree: list[int] = []
    try:
        _wait_for_cases(proc, out, 1)
        tree = _descendants(proc.pid)
        names = [Path(f"/proc/{p}/cmdline").read_bytes() for p in tree]
        assert sum(b"forkserver" in n for n in names) >= 3 and any(b"resource_tracker" in n for n in names), names
        proc.kill()
        proc.wait(timeout=30)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and any(_running(p) for p in tree):
            time.sleep(0.05)
        left = [p for p in tree if _running(p)]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        for p in [p for p in tree if _running(p)]:  # do not leave them behind if the test failed
            with contextlib.suppress(OSError):
                os.kill(p, signal.SIGKILL)
    assert not left, f"still running 5 s after the command died: {left}"
    # and the killed run resumes
    assert main([*TABLE2, "--jobs", "1", "--resume", "--out", str(out)]) == 0


def test_a_second_run_into_the_same_folder_is_refused_and_resume_after_a_kill_is_not(tmp_path, capsys):
    out = tmp_path / "o"
    first = _start(out, "--jobs", "1")
    try:
        _wait_for_cases(first, out, 1)
        capsys.readouterr()
        assert main([*TABLE2, "--jobs", "1", "--out", str(out)]) == 2
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert line.startswith(f"flexarm table2: error: another run (pid {first.pid}) is writing to {out}"), line
        lines = (out / "cases.jsonl").read_text().splitlines()
        assert lines[0].startswith('{"journal"') and not any('"journal"' in x for x in lines[1:])  # untouched
        first.kill()
        first.wait(timeout=30)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait(timeout=30)
    assert main([*TABLE2, "--jobs", "1", "--resume", "--out", str(out)]) == 0  # the lock died with its holder
    assert (out / "table2.csv").exists()


def test_the_lock_is_held_for_the_whole_staged_run_and_released_after(tmp_path):
    from benchmarks.argtypes import UsageError
    from benchmarks.runinfo import staged_output

    out = tmp_path / "o"
    with staged_output(out) as stage:
        (stage / "a.txt").write_text("first")
        with pytest.raises(UsageError, match=rf"another run \(pid {os.getpid()}\) is writing to {out}"):
            with staged_output(out):
                pass
        assert (stage / "a.txt").read_text() == "first"  # the refused run removed nothing
    with staged_output(out) as stage:  # released
        (stage / "b.txt").write_text("second")
    assert (out / "a.txt").read_text() == "first" and (out / "b.txt").read_text() == "second"


def test_ctrl_c_is_one_line_exit_130_and_the_run_resumes_to_the_same_tables(tmp_path):
    out = tmp_path / "o"
    proc = _start(out, "--jobs", "2", start_new_session=True)  # its own process group, as in a terminal
    try:
        _wait_for_cases(proc, out, 2)
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C sends: the command and its workers
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    assert proc.returncode == 130
    lines = err.decode().strip().splitlines()
    assert lines == ["flexarm table2: interrupted; the finished cases are journaled, --resume runs the rest"], lines
    assert not list(out.glob(".incomplete-*")) and not (out / "table2.csv").exists()
    done = (out / "cases.jsonl").read_bytes().count(b"\n") - 1
    assert main([*TABLE2, "--jobs", "1", "--resume", "--out", str(out)]) == 0
    fresh = tmp_path / "fresh"
    assert main([*TABLE2, "--jobs", "1", "--out", str(fresh)]) == 0
    assert done >= 2 and (out / "table2.csv").read_bytes() == (fresh / "table2.csv").read_bytes()


# ---------------------------------------------------------------------------- the journal
SMALL = ["table2", "--preset", "paper", "--seeds-per-case", "1", "--seeds", "2", "--experiments", "exp3"]
SMALL += ["--payloads", "m2", "--estimators", "algebraic", "--jobs", "1", "--no-progress"]


@pytest.fixture
def journaled(tmp_path) -> tuple[Path, list[str]]:
    out = tmp_path / "o"
    assert main([*SMALL, "--out", str(out)]) == 0
    return out, (out / "cases.jsonl").read_text().splitlines()


@pytest.mark.parametrize(
    "edit,named",
    [
        (lambda e: {**e, "result": 42}, "expected a pair"),
        (lambda e: {**e, "result": [42, None]}, "expected a list of rows"),
        (lambda e: {**e, "result": [[{"preset": "paper"}], None]}, "a row has no estimator"),
        (lambda e: {"key": e["key"]}, "expected a key with a result or a pickle"),
        (lambda e: {"key": 7, "result": e["result"]}, "the case key is not a string"),
        (lambda e: {"key": e["key"], "pickle": "../../etc/passwd"}, "is not a pickle of this journal"),
        (lambda e: {"key": e["key"], "pickle": "cases/missing.pickle"}, "cannot read cases/missing.pickle"),
        (lambda e: [1, 2], "not a case of the journal"),
    ],
)
def test_a_journal_line_of_the_wrong_shape_is_one_line_naming_file_and_line(journaled, capsys, edit, named):
    out, lines = journaled
    entry = json.loads(lines[2])
    lines[2] = json.dumps(edit(entry))
    (out / "cases.jsonl").write_text("\n".join(lines) + "\n")
    capsys.readouterr()
    assert main([*SMALL, "--resume", "--out", str(out)]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()[-1:]
    assert line.startswith(f"flexarm table2: error: {out / 'cases.jsonl'}:3: ") and named in line, line
    assert "Traceback" not in capsys.readouterr().err


def test_resume_counts_the_cases_it_resumed_not_the_journal_lines(journaled, capsys):
    out, _ = journaled
    bigger = [a if a != "2" else "3" for a in SMALL]  # --seeds 3: two cases journaled, one to run
    assert main([*bigger, "--out", str(out)]) == 0  # a new journal of 3 cases
    capsys.readouterr()
    assert main([*SMALL, "--resume", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "resumed 2 of 2 cases from" in err and "(1 journaled cases are not cases of this run)" in err, err


def test_a_plant_that_ends_a_recording_is_one_line_naming_the_axis_value(tmp_path, capsys):
    out = tmp_path / "o"
    argv = [*SWEEP, "--grid", "link.gravity=9.81,60", "--estimators", "algebraic", "--out", str(out)]
    assert main(argv) == 1
    err = capsys.readouterr().err
    (line,) = err.strip().splitlines()
    assert line.startswith("flexarm sweep: error: 1 of 2 cases failed (the others finished): --grid link.gravity=60: ")
    assert "exp1 m2 seed 0: recording ended early" in line and "Traceback" not in err
