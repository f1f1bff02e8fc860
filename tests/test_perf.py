"""``flexarm perf`` runs and writes its files (tiny sizes; speed itself is measured by the command, not tested)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from benchmarks import cli
from flexarm_env import compiled


def test_perf_runs_and_writes_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "perf"
    status = cli.main(["perf", "--seconds", "0.01", "--repeats", "1", "--sizes", "2", "--out", str(out), "--json"])
    assert status == 0
    result = json.loads(capsys.readouterr().out)
    rows = list(csv.DictReader((out / "perf.csv").open()))
    backends = ["numpy"] + (["compiled"] if compiled.available() else [])
    assert {(r["section"], r["subject"]) for r in rows} >= {
        ("single", "FlexArm-v0"),
        ("single", "Pendulum-v1"),
        ("vector", "CartPole-v1"),
        *(("vector", f"FlexArm-v0 {b}") for b in backends),
    }
    assert len(result["rows"]) == len(rows)
    assert all(float(r["value"]) > 0 for r in rows)
    assert set(result["ratios"]) == {
        "FlexArm-v0 vs Pendulum-v1",
        "algebraic vs online update",
        *(f"FlexArm-v0 {b} vs CartPole-v1 (N=2)" for b in backends),
    }
    config = json.loads((out / "config.json").read_text())
    assert config["arguments"]["sizes"] == [2] and "versions" in config


def test_perf_rejects_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="seconds"):
        cli.main(["perf", "--seconds", "0", "--out", str(tmp_path)])
    with pytest.raises(ValueError, match="sizes"):
        cli.main(["perf", "--sizes", "0", "--out", str(tmp_path)])
