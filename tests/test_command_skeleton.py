"""Every ``flexarm`` command has one skeleton: a frozen ``Config`` that is its command line, one ``--help`` layout."""

from __future__ import annotations

import dataclasses
import importlib
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from benchmarks import cli, dataclass_args

ROOT = Path(__file__).resolve().parent.parent
COMMANDS = sorted(cli.COMMANDS)
#: The commands that run their cases through benchmarks.parallel (and so take --jobs, --resume, ...).
SWEEPS = ("estimators", "sweep", "table2", "vibration")


def _subparser(name: str):
    parser = cli.build_parser()
    (sub,) = [a for a in parser._actions if a.dest == "command"]
    return sub.choices[name]


@pytest.mark.parametrize("name", COMMANDS)
def test_every_command_is_a_frozen_config_dataclass(name):
    module = importlib.import_module(cli.COMMANDS[name][0])
    config = module.Config()  # every field has a default (a positional one too)
    assert dataclasses.is_dataclass(config)
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.out = "elsewhere"  # type: ignore[misc]
    helps = dataclass_args.field_help(module.Config)
    undocumented = [f.name for f in dataclasses.fields(config) if not helps.get(f.name)]
    assert not undocumented, f"{name}: fields without a numpydoc entry: {undocumented}"


@pytest.mark.parametrize("name", COMMANDS)
def test_every_help_follows_one_pattern(name):
    parser = _subparser(name)
    text = parser.format_help()
    assert text.startswith(f"usage: flexarm {name} ") and "\noptions:\n" in text
    assert "--out" in text
    for action in parser._actions:
        if action.help in (None, "==SUPPRESS==") or action.dest in ("help", "log"):
            continue
        assert action.help and action.help.rstrip(")").strip(), (name, action.dest)
        if action.nargs != 0:  # an option with a value states its default; a flag is off unless given
            assert action.help.endswith(")") and "(default: " in action.help, (name, action.dest, action.help)
    assert ("where the cases run:" in text) == (name in SWEEPS), name
    if name in SWEEPS:
        for flag in ("--jobs", "--scheduler", "--resume", "--no-progress", "--preset", "--seeds"):
            assert flag in text, (name, flag)


@pytest.mark.parametrize("name", [n for n in COMMANDS if n != "estimate"])
def test_the_made_by_line_parses_back_to_the_same_config(name):
    """``command_line`` writes what differs from the defaults; parsing it gives the config again."""
    module = importlib.import_module(cli.COMMANDS[name][0])
    parser = _subparser(name)
    changed = {}
    for f in dataclasses.fields(module.Config):
        if f.type in ("int", int) and f.name not in ("rl_n_envs",):
            changed[f.name] = f.default + 1
        elif f.type in ("bool", bool):
            changed[f.name] = not f.default
    config = dataclasses.replace(module.Config(), **changed)
    argv = dataclass_args.command_line(name, config)
    assert argv[0] == name
    again = dataclass_args.config_from_args(module.Config, parser.parse_args(argv[1:]))
    unrecorded = {k: getattr(config, k) for k in ("out", "no_progress") if hasattr(config, k)}
    assert dataclasses.replace(again, **unrecorded) == config
    if name != "train-rl":  # train-rl's config is also its training record: every field is kept
        assert "--out" not in argv and "--no-progress" not in argv


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["table2", "--seeds", "0"], "'0'"),
        (["vibration", "--band", "-2"], "'-2'"),
        (["sweep", "--threshold", "1.5"], "'1.5'"),
        (["survival", "--episodes", "x"], "'x'"),
        (["estimators", "--jobs", "0"], "'0'"),
        (["perf", "--preset", "paper,lab"], "'lab'"),
        (["demo", "--motor", "steam"], "'steam'"),
    ],
)
def test_a_bad_option_value_exits_2_with_one_line_naming_it(argv, named, capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(argv)
    assert stop.value.code == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(f"flexarm {argv[0]}: error: argument {argv[1]}") and named in line, line


def test_the_old_presets_option_of_perf_warns_and_still_works(monkeypatch, capsys):
    from benchmarks import perf

    seen = []
    monkeypatch.setattr(perf, "run", lambda config: seen.append(config) or 0)
    with pytest.warns(DeprecationWarning, match="--presets is deprecated"):
        assert cli.main(["perf", "--presets", "paper", "rig"]) == 0
    (config,) = seen
    assert config.presets == ("paper", "rig")
    err = capsys.readouterr().err
    assert "flexarm perf: warning: --presets is deprecated: use --preset" in err
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the new form says nothing
        assert cli.main(["perf", "--preset", "paper,rig"]) == 0
    assert seen[-1].preset == "paper,rig" and seen[-1].presets is None
    assert "deprecated" not in capsys.readouterr().err


def test_python_m_benchmarks_survival_warns_and_still_runs(tmp_path):
    argv = ["--scenarios", "exp1", "--offset-limits", "0.025", "--control-periods", "0.01", "--episodes", "1"]
    argv += ["--policies", "random", "--out", str(tmp_path / "s")]
    done = subprocess.run(
        [sys.executable, "-m", "benchmarks.survival", *argv],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={"PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"},
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert "python -m benchmarks.survival is deprecated: run flexarm survival" in done.stderr
    assert (tmp_path / "s" / "survival.csv").is_file()


def test_a_sweep_over_two_tiers_runs_its_grid_on_each(tmp_path):
    import csv

    out, one = tmp_path / "s", tmp_path / "one"
    argv = ["sweep", "--grid", "link.damping_error=0,0.5", "--estimators", "algebraic", "--experiments", "exp1"]
    argv += ["--seeds", "1", "--jobs", "1", "--no-progress"]
    assert cli.main([*argv, "--preset", "paper,rig", "--out", str(out)]) == 0
    with (out / "sweep_summary.csv").open() as f:
        summary = list(csv.DictReader(f))
    cells = {(r["preset"], r["link.damping_error"]) for r in summary}
    assert cells == {(t, v) for t in ("paper", "rig") for v in ("0", "0.5")}
    assert cli.main([*argv, "--preset", "rig", "--out", str(one)]) == 0
    with (one / "sweep.csv").open() as f:
        alone = list(csv.DictReader(f))
    with (out / "sweep.csv").open() as f:
        both = [r for r in csv.DictReader(f) if r.pop("preset") == "rig"]
    assert both == alone  # the rig tier's rows are those of a sweep of the rig tier alone
    assert "Sweep on the paper and rig tiers" in (out / "sweep.md").read_text()
