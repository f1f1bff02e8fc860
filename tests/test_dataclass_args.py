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


def _sizes(text: str) -> tuple[int, ...]:
    """Whole numbers of a comma list; the error names the bad one."""
    try:
        return tuple(int(t) for t in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected whole numbers, got {text!r}") from None


@dataclass(frozen=True)
class Words:
    """A config with an option of several words.

    Parameters
    ----------
    sizes : tuple of int
        Layer sizes, as one comma list or as several words.
    """

    sizes: tuple[int, ...] = dataclass_args.option((4,), parse=_sizes, words=True, metavar="N")


def test_an_option_of_words_reads_them_as_one_comma_list(capsys):
    parser = argparse.ArgumentParser(prog="toy")
    dataclass_args.add_arguments(parser, Words)
    for argv in (["--sizes", "8", "2", "1"], ["--sizes", "8,2,1"], ["--sizes", "8,2", "1"]):
        assert dataclass_args.config_from_args(Words, parser.parse_args(argv)) == Words((8, 2, 1)), argv
    assert dataclass_args.config_from_args(Words, parser.parse_args([])) == Words()
    line = dataclass_args.command_line("toy", Words((8, 2, 1)))
    assert line == ["toy", "--sizes", "8", "2", "1"]
    assert dataclass_args.config_from_args(Words, parser.parse_args(line[1:])) == Words((8, 2, 1))
    with pytest.raises(SystemExit) as stop:
        parser.parse_args(["--sizes", "8", "x"])
    assert stop.value.code == 2
    assert "toy: error: argument --sizes: expected whole numbers, got '8,x'" in capsys.readouterr().err
