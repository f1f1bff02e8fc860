"""argparse value types shared by the benchmark commands (errors name the bad value)."""

from __future__ import annotations

import argparse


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
