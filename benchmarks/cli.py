"""The ``flexarm`` command: one argparse subcommand per benchmark module.

Each module named in :data:`COMMANDS` provides ``add_arguments(parser)`` and ``run(args) -> int``
and keeps heavy imports inside ``run`` so that ``flexarm --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

#: subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("benchmarks.demo", "run one scenario open loop and plot its sensor traces"),
    "table2": ("benchmarks.table2", "reproduce the paper's Table 2 and Figures 3-8"),
    "estimate": ("benchmarks.estimate_log", "run estimators offline on a recorded CSV log"),
    "vibration": ("benchmarks.vibration", "score controllers on vibration suppression"),
    "train-rl": ("benchmarks.train_rl", "train a stable-baselines3 agent on FlexArm-v0"),
    "perf": ("benchmarks.perf", "measure simulation and estimator speed against Gymnasium references"),
    "calibrate": ("benchmarks.calibrate", "fit the rig tier's free plant values to the paper's Table 2"),
}


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand whose module is installed."""
    parser = argparse.ArgumentParser(prog="flexarm", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module_name, help_text) in COMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as err:
            if err.name == module_name:
                continue
            raise
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``flexarm`` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    return int(args._run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
