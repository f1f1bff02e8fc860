"""The config-dataclass CLI generator: types, defaults and help from the dataclass; refusals are usage errors."""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import pytest

from benchmarks import dataclass_args


@dataclass(frozen=True)
class Toy:
    """A command's whole configuration.

    Parameters
    ----------
    rate : float
        Step size (1/s), ``> 0``.
    sizes : tuple of int
        Layer sizes.
    limit : float, optional
        A bound (rad).
    low, high : int
        Two ends given one text.
    verbose : bool
        Talk.
    """

    rate: float = 0.5
    sizes: tuple[int, ...] = (4, 2)
    limit: float | None = None
    low: int = 0
    high: int = 9
    verbose: bool = True

    def __post_init__(self) -> None:
        if not self.rate > 0:
            raise ValueError(f"rate must be > 0, got {self.rate!r}")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="toy")
    dataclass_args.add_arguments(parser, Toy)
    return parser


def test_fields_become_typed_options_with_their_docstring_help():
    helps = dataclass_args.field_help(Toy)
    assert helps["rate"] == "Step size (1/s), > 0."
    assert helps["low"] == helps["high"] == "Two ends given one text."
    parser = _parser()
    assert dataclass_args.config_from_args(Toy, parser.parse_args([])) == Toy()
    argv = ["--rate", "2", "--sizes", "8", "8", "8", "--limit", "0.1", "--no-verbose"]
    assert dataclass_args.config_from_args(Toy, parser.parse_args(argv)) == Toy(2.0, (8, 8, 8), 0.1, 0, 9, False)
    assert "(default: 4 2)" in parser.format_help()


def test_a_refused_value_is_the_parsers_usage_error(capsys):
    parser = _parser()
    args = parser.parse_args(["--rate", "-1"])
    with pytest.raises(SystemExit) as stop:
        dataclass_args.config_from_args(Toy, args)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "toy: error: rate must be > 0, got -1.0" in err
