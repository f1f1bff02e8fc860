"""The commands as a user meets them: nothing half-written, one-line errors that name the bad value."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from benchmarks.cli import main


def _snapshot(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.is_file()}


def _log(path: Path, n: int) -> Path:
    """A rig-like log: an arm at rest at 45° with m2 (Γ = m g l cos θ), n samples at 1 kHz."""
    t = np.arange(n) * 1e-3
    theta = np.full(n, np.pi / 4)
    torque = np.full(n, 1.69 * 9.81 * 1.045 * np.cos(np.pi / 4)) + 0.01 * np.sin(40 * t)
    np.savetxt(path, np.column_stack([t, theta, torque]), delimiter=",", header="t,theta_m,torque", comments="")
    return path


# ---------------------------------------------------------------------------- nothing half-written
def test_a_failed_estimate_leaves_the_previous_outputs_intact(tmp_path, monkeypatch):
    import benchmarks.estimate_log as estimate_log

    log = _log(tmp_path / "log.csv", 3000)
    out = tmp_path / "out"
    assert main(["estimate", str(log), "--estimators", "algebraic", "--out", str(out)]) == 0
    before = _snapshot(out)
    assert set(before) == {"estimates.csv", "estimates.png", "config.json"}

    def broken(path, results, title):
        raise OSError("disk full (injected)")

    monkeypatch.setattr(estimate_log, "_plot", broken)  # fails after estimates.csv is written
    with pytest.raises(OSError, match="injected"):
        main(["estimate", str(log), "--estimators", "algebraic,rls", "--out", str(out)])
    assert _snapshot(out) == before
    assert sorted(p.name for p in out.iterdir()) == sorted(before)  # no temporary folder left


def test_an_estimate_killed_mid_write_leaves_the_previous_outputs_and_a_marked_folder(tmp_path):
    small, big = _log(tmp_path / "small.csv", 2000), _log(tmp_path / "big.csv", 400_000)
    out = tmp_path / "out"
    assert main(["estimate", str(small), "--estimators", "algebraic", "--out", str(out)]) == 0
    before = _snapshot(out)
    command = [sys.executable, "-m", "benchmarks.cli", "estimate", str(big), "--estimators", "algebraic"]
    proc = subprocess.Popen([*command, "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            partial = list(out.glob(".incomplete-*/estimates.csv"))
            if partial and partial[0].stat().st_size > 100_000:
                break
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, "estimate finished before it could be killed"
    assert _snapshot(out) == before  # the previous run's files, byte for byte
    (marked,) = out.glob(".incomplete-*")
    assert (marked / "estimates.csv").stat().st_size > 0 and not (marked / "config.json").exists()
    # the next run into the same folder removes the dead run's folder
    assert main(["estimate", str(small), "--estimators", "rls", "--out", str(out)]) == 0
    assert not list(out.glob(".incomplete-*"))
    assert json.loads((out / "config.json").read_text())["arguments"]["estimators"] == "rls"


def test_files_of_an_older_run_that_the_new_one_does_not_write_are_removed(tmp_path):
    args = ["table2", "--preset", "paper", "--seeds", "1", "--experiments", "exp3", "--payloads", "m2"]
    args += ["--estimators", "algebraic"]
    out = tmp_path / "o"
    assert main([*args, "--sweep-noise", "--no-progress", "--out", str(out)]) == 0
    assert (out / "sweep_noise.png").exists() and (out / "sweep_noise.csv").exists()
    (out / "notes.txt").write_text("the user's own file")
    assert main([*args, "--no-progress", "--out", str(out)]) == 0
    config = json.loads((out / "config.json").read_text())
    listed = set(config["files"])
    assert not (out / "sweep_noise.png").exists() and not (out / "sweep_noise.csv").exists()
    assert listed == {p.name for p in out.iterdir() if p.is_file()} - {"cases.jsonl", "notes.txt"}
    assert (out / "notes.txt").read_text() == "the user's own file"
    assert "table2.csv" in listed and "table2_estimates.csv" not in listed  # every sample only with --estimates


# ---------------------------------------------------------------------------- one-line errors, exit 2
def _status(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as stop:  # argparse
        return int(stop.code)


MISTAKES = [
    (["demo", "--payload", "abc"], "'abc'"),
    (["demo", "--payload", "-2"], "'-2'"),
    (["demo", "--seed", "-1"], "'-1'"),
    (["demo", "--scenario", "exp9"], "'exp9'"),
    (["table2", "--seeds", "100000000"], "'100000000'"),
    (["table2", "--estimators", "kalman9"], "kalman9"),
    (["table2", "--experiments", "exp1,exp7"], "exp7"),
    (["table2", "--jobs", "0"], "'0'"),
    (["table2", "--scheduler", "garbage://host:1"], "garbage://host:1"),
    (["table2", "--out", ""], "--out"),
    (["vibration", "--controllers", "rl:/nonexistent/policy.zip"], "/nonexistent/policy.zip"),
    (["vibration", "--controllers", "adaptive:kalman9"], "kalman9"),
    (["vibration", "--controllers", ""], "--controllers"),
    (["vibration", "--seeds", "100000000"], "'100000000'"),
    (["vibration", "--band", "nan"], "'nan'"),
    (["estimate", "{log}", "--length", "-1"], "'-1'"),
    (["estimate", "{log}", "--estimators", "kalman9"], "kalman9"),
    (["estimate", "{log}", "--estimators", ","], "--estimators"),
    (["estimate", "{log}", "--estimators", "algebraic,algebraic"], "'algebraic' given twice"),
    (["estimate", "{log}", "--reset-period", "nan"], "'nan'"),
    (["estimate", "{tmp}/missing.csv"], "missing.csv"),
]


@pytest.mark.parametrize("argv,named", MISTAKES, ids=[" ".join(a) for a, _ in MISTAKES])
def test_every_mistake_exits_2_with_one_line_naming_the_value(tmp_path, capsys, argv, named):
    log = _log(tmp_path / "log.csv", 500)
    out = tmp_path / "out"
    argv = [a.format(log=log, tmp=tmp_path) for a in argv]
    if "--out" not in argv:
        argv += ["--out", str(out)]
    assert _status([*argv, "--no-progress"] if argv[0] in ("table2", "vibration") else argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"flexarm {argv[0]}: error: ") and named in lines[0], lines[0]
    assert not out.exists()  # found before any output folder is made


@pytest.mark.parametrize("command", ["demo", "table2", "vibration", "estimate"])
@pytest.mark.parametrize("kind", ["a file", "below a file"])
def test_an_unwritable_out_exits_2_with_one_line(tmp_path, capsys, command, kind):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("a file where the output folder should be")
    out = blocker if kind == "a file" else blocker / "run"
    argv = {
        "demo": ["demo", "--scenario", "exp3"],
        "table2": [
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
        ],
        "vibration": [
            "vibration",
            "--controllers",
            "open_loop",
            "--scenarios",
            "exp1",
            "--seeds",
            "1",
            "--no-progress",
        ],
        "estimate": ["estimate", str(_log(tmp_path / "log.csv", 500)), "--estimators", "algebraic"],
    }[command]
    assert (
        _status([*argv, "--jobs", "1", "--out", str(out)] if "--no-progress" in argv else [*argv, "--out", str(out)])
        == 2
    )
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(f"flexarm {command}: error: --out ") and str(out) in line and "cannot be written" in line
    assert blocker.read_text() == "a file where the output folder should be"


def test_output_piped_into_head_still_leaves_the_files_in_place(tmp_path):
    """``flexarm table2 ... | head -1``: the report's print hits a closed pipe after the files moved."""
    out = tmp_path / "o"
    argv = ["table2", "--preset", "paper", "--seeds", "1", "--experiments", "exp3", "--payloads", "m2"]
    argv += ["--estimators", "algebraic"]
    command = [sys.executable, "-m", "benchmarks.cli", *argv, "--jobs", "1", "--no-progress", "--out", str(out)]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader is gone before anything is printed
    err = proc.stderr.read().decode()
    proc.wait(timeout=120)
    assert "Traceback" not in err
    assert (out / "table2.csv").exists() and (out / "config.json").exists() and not list(out.glob(".incomplete-*"))


def test_config_names_the_commit_the_command_started_on(tmp_path, monkeypatch):
    # A long run outlives commits made meanwhile: config.json names the checkout at the command's
    # start (the code the run imported), not the one at its end. The checkout moves from "a" to
    # "b" once the estimators have run.
    import estimators
    from benchmarks import runinfo

    checkout = {"commit": "a" * 40}
    monkeypatch.setattr(runinfo, "git_commit", lambda path=None: checkout["commit"])
    real_run = estimators.run

    def run_then_commit(*args, **kwargs):
        series = real_run(*args, **kwargs)
        checkout["commit"] = "b" * 40
        return series

    monkeypatch.setattr(estimators, "run", run_then_commit)
    log = _log(tmp_path / "log.csv", 2000)
    out = tmp_path / "out"
    assert main(["estimate", str(log), "--estimators", "algebraic", "--out", str(out)]) == 0
    assert checkout["commit"] == "b" * 40  # the checkout did move during the run
    assert json.loads((out / "config.json").read_text())["git_commit"] == "a" * 40
