"""argparse value types shared by the benchmark commands (errors name the bad value)."""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar, overload

T = TypeVar("T")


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
    from flexarm_env import presets  # scipy: off the path of flexarm --help, which imports this module

    try:
        return presets.parse(text)
    except ValueError as err:
        raise UsageError(f"--preset: {err}") from None


def preset_list(text: str) -> str:
    """A ``--preset`` comma list checked as the parser reads it, returned as given (see :func:`tiers`)."""
    return checked(tiers)(text)


@overload
def comma_list(text: str, what: str, choices: Sequence[str] | None = None) -> tuple[str, ...]: ...


@overload
def comma_list(text: str, what: str, choices: None = None, *, item: Callable[[str], T]) -> tuple[T, ...]: ...


@overload
def comma_list(text: str, what: str, choices: Sequence[str], *, item: Callable[[str], T]) -> tuple[str | T, ...]: ...


def comma_list(
    text: str, what: str, choices: Sequence[str] | None = None, *, item: Callable[[str], Any] | None = None
) -> tuple[Any, ...]:
    """The items of the comma list ``text`` given to ``--what`` (``"algebraic,rls"``), in order.

    Blanks around an item and empty items (``"a,,b"``) are dropped.

    Parameters
    ----------
    text : str
        The option's value.
    what : str
        The option's name without the dashes (``estimators``), for the messages.
    choices : sequence of str, optional
        The items allowed, kept as text. Without ``item`` any other is refused; without
        ``choices`` or ``item`` every item is allowed (free-form specs such as ``rl:PATH``).
    item : callable, optional
        Reads an item that is not one of ``choices`` (``float`` for a mass in kg), raising
        ValueError or ``argparse.ArgumentTypeError`` with a message that names it.

    Returns
    -------
    tuple
        The items: the text of each of ``choices``, ``item``'s value of any other.

    Raises
    ------
    UsageError
        ``--what: ...`` naming the bad value: no item at all, an unknown item (with the choices),
        an item that ``item`` refuses (its message), or one given twice.
    """
    words = [s.strip() for s in text.split(",") if s.strip()]
    if not words:
        raise UsageError(f"--{what}: no value in {text!r}")
    out: list[Any] = []
    for word in words:
        if choices is not None and word in choices:
            out.append(word)
        elif item is None and choices is not None:
            unknown = [w for w in words if w not in choices]
            raise UsageError(f"--{what}: unknown {', '.join(map(repr, unknown))}; choose from {', '.join(choices)}")
        elif item is None:
            out.append(word)
        else:
            try:
                out.append(item(word))
            except (ValueError, argparse.ArgumentTypeError) as err:
                raise UsageError(f"--{what}: {err}") from None
    twice = [w for w, v in zip(words, out) if out.count(v) > 1]
    if twice:
        raise UsageError(f"--{what}: {', '.join(map(repr, dict.fromkeys(twice)))} given twice in {text!r}")
    return tuple(out)


def checked(read: Callable[[str], Any]) -> Callable[[str], str]:
    """An option's value type that checks its text with ``read`` as the parser reads it and keeps the text.

    ``read`` raises :class:`UsageError` (``--x: message``, as :func:`comma_list` does); the parser
    reports it as its own error on the option, ``argument --x: message``.
    """

    def parse(text: str) -> str:
        try:
            read(text)
        except UsageError as err:
            raise argparse.ArgumentTypeError(re.sub(r"^--[\w-]+: ", "", str(err))) from None
        return text

    parse.__doc__ = read.__doc__
    return parse
