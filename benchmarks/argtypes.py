"""argparse value types shared by the benchmark commands (errors name the bad value)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path


class UsageError(ValueError):
    """A mistake in a command's arguments or inputs: ``flexarm`` prints the message on one line and exits 2."""


def _whole(text: str, low: int, expected: str) -> int:
    """The whole number ``text`` if it is >= ``low``; else the error ``expected ..., got 'text'``."""
    try:
        value = int(text)
    except ValueError:
        value = low - 1
    if value < low:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """A whole number >= 1."""
    return _whole(text, 1, "a whole number >= 1")


def seed(text: str) -> int:
    """A random seed: a whole number >= 0."""
    return _whole(text, 0, "a seed, a whole number >= 0")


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


def number(text: str, ok: Callable[[float], bool], message: str) -> float:
    """The number ``text`` if ``ok(value)``; else the error ``message, got 'text'`` (NaN is never ok)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if math.isnan(value) or not ok(value):
        raise argparse.ArgumentTypeError(f"{message}, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    return number(text, lambda v: math.isfinite(v) and v > 0, "expected a finite number > 0")


def fraction(text: str) -> float:
    """A number in the open interval (0, 1)."""
    return number(text, lambda v: 0 < v < 1, "expected a fraction in (0, 1)")


def tiers(text: str) -> tuple[str, ...]:
    """The tiers of a ``--preset`` comma list (``paper,rig``), the one form every command takes.

    Raises
    ------
    UsageError
        ``--preset: ...`` naming an unknown tier, or one named twice.
    """
    from flexarm_env import presets  # gymnasium: only once a command runs

    try:
        return presets.parse(text)
    except ValueError as err:
        raise UsageError(f"--preset: {err}") from None


def preset_list(text: str) -> str:
    """A ``--preset`` comma list checked as the parser reads it, returned as given (see :func:`tiers`)."""
    try:
        tiers(text)
    except UsageError as err:
        raise argparse.ArgumentTypeError(str(err).removeprefix("--preset: ")) from None
    return text
