"""The ``flexarm`` command: one argparse subcommand per benchmark module.

Each module named in :data:`COMMANDS` is one command of the same skeleton: ``Config``, a frozen
dataclass that is the command line (:mod:`benchmarks.dataclass_args` makes its options and
``--help`` from the fields and their numpydoc), and ``run(config) -> int``, which builds the
cases, runs them, writes the files through :func:`benchmarks.runinfo.staged_output` and prints
the report. ``flexarm CMD`` imports only CMD's module, and ``flexarm --help`` none, so that a
command does not pay for the others' imports; the heavy ones (torch, stable-baselines3,
matplotlib, rliable, dask) wait inside the functions that use them.

Exit status: 0 on success; 2 for a mistake in the arguments or the inputs, printed as one line
``flexarm CMD: error: ...`` that names the bad value (argparse errors and
:class:`benchmarks.argtypes.UsageError`); 1 when cases of a sweep raised (each is printed with its
key and traceback, or on one line when its error says all; the others finished and are
journaled for ``--resume``); 130 after Ctrl-C, printed as one line. SIGTERM stops a command like
Ctrl-C does (exit 143), so that it cleans up its temporary output folder; a command killed outright
(SIGKILL) takes its worker processes with it (:mod:`benchmarks.lifeline`).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import signal
import sys
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

from benchmarks import dataclass_args, runinfo
from benchmarks.argtypes import UsageError
from benchmarks.parallel import SweepFailed

#: subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("benchmarks.demo", "run one scenario open loop and plot its sensor traces"),
    "table2": ("benchmarks.table2", "reproduce the paper's Table 2 and Figures 3-8"),
    "estimate": ("benchmarks.estimate_log", "run estimators offline on a recorded CSV log"),
    "estimators": (
        "benchmarks.estimator_scores",
        "score the payload estimators per tier: std coverage, valid share, change detection, broken gauges",
    ),
    "vibration": ("benchmarks.vibration", "score controllers on vibration suppression"),
    "sweep": ("benchmarks.sweep", "sweep a grid of plant parameters and model errors over estimators and controllers"),
    "overhead": ("benchmarks.overhead", "measure the executor layer's overhead per case: --jobs against Dask"),
    "train-rl": ("benchmarks.train_rl", "train a stable-baselines3 agent on FlexArm-v1"),
    "perf": ("benchmarks.perf", "measure simulation and estimator speed against Gymnasium references"),
    "calibrate": ("benchmarks.calibrate", "fit the rig tier's free plant values to the paper's Table 2"),
    "survival": ("benchmarks.survival", "how long random and controlled policies survive per action scaling"),
}


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line, ``flexarm CMD: error: ...``, exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The top-level parser with every subcommand whose module is installed.

    With ``only``, just that command's module is imported and given its options; the others are
    listed by name and help line alone (``only=""``: none is imported), so that ``flexarm --help``
    and ``flexarm CMD`` do not import every command's dependencies.
    """
    parser = Parser(prog="flexarm", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module_name, help_text) in COMMANDS.items():
        if only is not None and name != only:
            if importlib.util.find_spec(module_name) is not None:
                sub.add_parser(name, help=help_text, description=help_text)
            continue
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as err:
            if err.name == module_name:
                continue
            raise
        p = sub.add_parser(name, help=help_text, description=help_text)
        dataclass_args.add_arguments(p, module.Config)
        p.set_defaults(_run=_runner(module))
    return parser


def _runner(module: Any) -> Callable[[argparse.Namespace], int]:
    """The parsed arguments as the module's ``Config``, given to its ``run``."""

    def run(args: argparse.Namespace) -> int:
        status = int(module.run(dataclass_args.config_from_args(module.Config, args)) or 0)
        for message in getattr(args, dataclass_args.DEPRECATIONS, []):
            print(f"flexarm {args.command}: warning: {message}", file=sys.stderr)
        return status

    return run


def _terminate(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``flexarm`` console script; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(argv[0] if argv and argv[0] in COMMANDS else "").parse_args(argv)
    runinfo.mark_start()  # config.json names the code this run imports, not a later checkout
    previous = signal.getsignal(signal.SIGTERM)
    try:
        signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread: leave SIGTERM alone
        previous = None
    try:
        return int(args._run(args) or 0)
    except UsageError as err:
        print(f"flexarm {args.command}: error: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # stdout closed early (``flexarm ... | head``): the files are already in place
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1
    except SweepFailed as err:
        print(f"flexarm {args.command}: error: {err.report()}", file=sys.stderr)
        if not err.plain:  # after a traceback, the way on; a plain failure's one line says all
            print(f"flexarm {args.command}: the finished cases are journaled; --resume runs the rest", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        journaled = "; the finished cases are journaled, --resume runs the rest" if hasattr(args, "resume") else ""
        print(f"flexarm {args.command}: interrupted{journaled}", file=sys.stderr)
        return 128 + signal.SIGINT
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
