"""argparse value types shared by the benchmark commands (errors name the bad value)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path


class UsageError(ValueError):
    """A mistake in a command's arguments or inputs: ``flexarm`` prints the message on one line and exits 2."""


def positive_int(text: str) -> int:
    """A whole number >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return value


def seed(text: str) -> int:
    """A random seed: a whole number >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a seed, a whole number >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a seed, a whole number >= 0, got {text!r}")
    return value


def out_dir(text: str) -> Path:
    """``--out``: a folder path, not empty (whether it can be written is checked when the command writes)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a folder, got an empty path")
    return Path(text)


#: The most seeds per case a sweep takes: every result stays in memory for the tables and figures
#: (about 60 kB per Table 2 seed with its three estimators), so 10 000 seeds hold some 0.6 GB.
MAX_SEEDS = 10_000


def seed_count(text: str) -> int:
    """``--seeds``: a whole number in ``[1, MAX_SEEDS]``."""
    value = positive_int(text)
    if value > MAX_SEEDS:
        raise argparse.ArgumentTypeError(
            f"at most {MAX_SEEDS} seeds (every result is kept in memory for the tables), got {text!r}"
        )
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return value
