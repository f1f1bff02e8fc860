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
    args = ["table2", "--seeds", "1", "--experiments", "exp3", "--payloads", "m2", "--estimators", "algebraic"]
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
