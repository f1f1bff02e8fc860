"""A command's arguments generated from its frozen config dataclass (CleanRL style).

Each field of the dataclass is one ``--field-name`` option: its type from the field's type hint
(``bool`` gives ``--x`` / ``--no-x``; ``tuple[T, ...]`` takes one or more values; ``T | None``
takes a ``T``), its default from the field's, and its help from the field's entry in the class's
numpydoc ``Parameters`` section. A value the dataclass refuses (a ValueError of its constructor)
is the parser's usage error: one line ``flexarm CMD: error: ...`` naming the value, exit status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import typing
from typing import TypeVar

T = TypeVar("T")

#: The parser that :func:`add_arguments` filled, kept in the parsed arguments to report a bad value.
_PARSER = "_dataclass_parser"


def field_help(config_cls: type) -> dict[str, str]:
    """Each field's description from the numpydoc ``Parameters`` section of ``config_cls``'s docstring.

    A header naming several fields (``a, b : float``) gives each of them the same text. Sphinx
    markup (````x````, ``:role:`x```) becomes plain text for the terminal.
    """
    doc = config_cls.__doc__ or ""
    section = doc.partition("Parameters\n    ----------\n")[2]
    out: dict[str, str] = {}
    names: list[str] = []
    for line in section.splitlines():
        header = re.match(r"^    (\w+(?:, \w+)*) : ", line)
        if header:
            names = header.group(1).split(", ")
            for name in names:
                out[name] = ""
        elif line.startswith("        ") and names:
            for name in names:
                out[name] = (out[name] + " " + line.strip()).strip()
    return {k: re.sub(r"(?::\w+:)?`+([^`]+)`+", r"\1", v) for k, v in out.items()}


def add_arguments(parser: argparse.ArgumentParser, config_cls: type) -> None:
    """One ``--field-name`` option per field of the dataclass ``config_cls``: its type, default and help."""
    hints = typing.get_type_hints(config_cls)
    helps = field_help(config_cls)
    for f in dataclasses.fields(config_cls):
        flag = "--" + f.name.replace("_", "-")
        kind = hints[f.name]
        text = helps.get(f.name, "").replace("%", "%%")
        if kind is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default, help=text)
            continue
        default_text = " ".join(map(str, f.default)) if isinstance(f.default, tuple) else f.default
        text += f" (default: {default_text})"
        if typing.get_origin(kind) is tuple:
            element = typing.get_args(kind)[0]
            parser.add_argument(flag, type=element, nargs="+", default=f.default, metavar="N", help=text)
        else:
            options = [a for a in typing.get_args(kind) if a is not type(None)] or [kind]
            parser.add_argument(flag, type=options[0], default=f.default, help=text)
    parser.set_defaults(**{_PARSER: parser})


def config_from_args(config_cls: type[T], args: argparse.Namespace) -> T:
    """The ``config_cls`` of arguments parsed by a parser that :func:`add_arguments` filled.

    Raises
    ------
    SystemExit
        Status 2, through the parser's ``error`` (its one-line usage message): the dataclass
        refused a value (its ValueError's message, which names the value).
    """
    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(config_cls)}  # type: ignore[arg-type]
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    try:
        return config_cls(**values)
    except ValueError as err:
        parser: argparse.ArgumentParser = getattr(args, _PARSER)
        parser.error(str(err))
