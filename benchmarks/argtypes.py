"""argparse value types shared by the benchmark commands (errors name the bad value)."""

from __future__ import annotations

import argparse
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
