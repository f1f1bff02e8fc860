"""A command's arguments generated from its frozen config dataclass (CleanRL style).

Every ``flexarm`` command is a frozen dataclass, its ``Config``, that *is* its command line:
each field is one ``--field-name`` option. Its type comes from the field's type hint (``bool``
with default False gives the flag ``--x``, with default True ``--x`` / ``--no-x``;
``tuple[T, ...]`` takes one or more values; ``T | None`` takes a ``T``) or from the value type of
:func:`option`; its default from the field's; and its help from the field's entry in the numpydoc
``Parameters`` section of the class or of a base class, followed by ``(default: X)``. So every
command's ``--help`` reads the same way, and the units are those the docstring states.

A value the option's type refuses, or the dataclass's constructor refuses (its ValueError), is
the parser's usage error: one line ``flexarm CMD: error: ...`` naming the value, exit status 2.

The generator is this module rather than ``tyro``: it needs no new dependency, is some hundred
lines, and gives the one-line usage errors and the ``--help`` layout the other commands share.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
import typing
import warnings
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T")

#: The parser that :func:`add_arguments` filled, kept in the parsed arguments to report a bad value.
_PARSER = "_dataclass_parser"
#: The parsed arguments' list of the deprecated flags used, said again once the command has run.
DEPRECATIONS = "_deprecations"
#: The key of a field's :class:`Option` in its ``dataclasses.field`` metadata.
_OPTION = "flexarm_option"


@dataclasses.dataclass(frozen=True)
class Option:
    """How one field of a config dataclass is given on the command line (see :func:`option`)."""

    parse: Callable[[str], Any] | None = None
    choices: tuple[Any, ...] | None = None
    metavar: str | None = None
    group: str | None = None
    positional: bool = False
    append: bool = False
    deprecated: str | None = None
    recorded: bool = True
    aliases: tuple[str, ...] = ()
    words: bool = False


def option(
    default: Any,
    *,
    parse: Callable[[str], Any] | None = None,
    choices: tuple[Any, ...] | None = None,
    metavar: str | None = None,
    group: str | None = None,
    positional: bool = False,
    append: bool = False,
    deprecated: str | None = None,
    recorded: bool = True,
    aliases: tuple[str, ...] = (),
    words: bool = False,
) -> Any:
    """A dataclass field with its command-line details.

    Parameters
    ----------
    default : object
        The field's default (immutable: a tuple, not a list).
    parse : callable, optional
        The value type: text to value, raising ``argparse.ArgumentTypeError`` with a message that
        names the text; by default the field's type hint.
    choices : tuple, optional
        The values allowed.
    metavar : str, optional
        The value's name in ``--help``.
    group : str, optional
        The ``--help`` section the option is listed in (``"where the cases run"``).
    positional : bool
        A positional argument instead of an option.
    append : bool
        The option may be repeated, each time one value (a tuple field).
    deprecated : str, optional
        The field is an old option that still works for one release, left out of ``--help``;
        this says what to use instead. Its use is a ``DeprecationWarning`` and, once the command
        has run, a line ``flexarm CMD: warning: ...`` on stderr (after the report, so that an
        error stays the one line a mistake prints).
    recorded : bool
        Whether :func:`command_line` writes the field (False for the output folder, the
        progress bar and the like, which do not change the results).
    aliases : tuple of str
        Other flags of the same option (``--seeds`` for ``--episodes``).
    words : bool
        The value may also be several words, which ``parse`` reads as one comma list
        (``--seeds 0 1 2`` as ``--seeds 0,1,2``): the old form of an option that took several values.
    """
    spec = Option(parse, choices, metavar, group, positional, append, deprecated, recorded, tuple(aliases), words)
    return dataclasses.field(default=default, metadata={_OPTION: spec})


def _option(f: dataclasses.Field[Any]) -> Option:
    spec = f.metadata.get(_OPTION)
    return spec if isinstance(spec, Option) else Option()


def _ordered(config_cls: type) -> list[dataclasses.Field[Any]]:
    """The fields of ``config_cls``, the command's own first and those of a ``--help`` section after."""
    return sorted(dataclasses.fields(config_cls), key=lambda f: _option(f).group is not None)


def field_help(config_cls: type) -> dict[str, str]:
    """Each field's description from the numpydoc ``Parameters`` sections of ``config_cls`` and its bases.

    A header naming several fields (``a, b : float``) gives each of them the same text. Sphinx
    markup (````x````, ``:role:`x```) becomes plain text for the terminal. A class's own entry
    wins over a base class's.
    """
    out: dict[str, str] = {}
    for cls in reversed(config_cls.__mro__):
        out.update(_parameters(cls.__dict__.get("__doc__") or ""))
    return {k: re.sub(r"(?::\w+:)?`+([^`]+)`+", r"\1", v) for k, v in out.items()}


def _parameters(doc: str) -> dict[str, str]:
    section = doc.partition("Parameters\n    ----------\n")[2]
    out: dict[str, str] = {}
    names: list[str] = []
    for line in section.splitlines():
        header = re.match(r"^    (\w+(?:, \w+)*) : ", line)
        if header:
            names = header.group(1).split(", ")
            for name in names:
                out[name] = ""
        elif re.match(r"^    \S", line):  # the next section's title ends the parameters
            break
        elif line.startswith("        ") and names:
            for name in names:
                out[name] = (out[name] + " " + line.strip()).strip()
    return out


def _default_text(value: Any) -> str:
    if isinstance(value, tuple):
        return " ".join(map(str, value))
    return "none" if value is None else str(value)


class _Deprecated(argparse.Action):
    """An old option: a ``DeprecationWarning``, and a note kept to be printed once the command has run."""

    def __init__(self, *args: Any, note: str = "", **kwargs: Any):
        self.note = note
        super().__init__(*args, **kwargs)

    def __call__(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option: str | None = None
    ) -> None:
        message = f"{option} is deprecated: {self.note}"
        warnings.warn(message, DeprecationWarning, stacklevel=2)
        setattr(namespace, DEPRECATIONS, [*getattr(namespace, DEPRECATIONS, []), message])
        setattr(namespace, self.dest, values)


class _Words(argparse.Action):
    """An option of one or more words, read together as one comma list by the option's type."""

    def __init__(self, *args: Any, read: Callable[[str], Any], **kwargs: Any):
        self.read = read
        super().__init__(*args, **kwargs)

    def __call__(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option: str | None = None
    ) -> None:
        try:
            value = self.read(",".join(values))
        except argparse.ArgumentTypeError as err:
            raise argparse.ArgumentError(self, str(err)) from None
        setattr(namespace, self.dest, value)


def deprecation(message: str, prog: str = "flexarm") -> None:
    """Say that an old form is deprecated: a ``DeprecationWarning`` and one line on stderr."""
    warnings.warn(message, DeprecationWarning, stacklevel=2)
    print(f"{prog}: warning: {message}", file=sys.stderr)


def _unwrap_optional(kind: Any) -> Any:
    """``T`` of ``T | None``; any other type as it is."""
    options = [a for a in typing.get_args(kind) if a is not type(None)]
    return options[0] if len(options) == 1 and type(None) in typing.get_args(kind) else kind


def add_arguments(parser: argparse.ArgumentParser, config_cls: type) -> None:
    """One ``--field-name`` option per field of the dataclass ``config_cls``: its type, default and help."""
    hints = typing.get_type_hints(config_cls)
    helps = field_help(config_cls)
    groups: dict[str, Any] = {}
    for f in _ordered(config_cls):
        spec = _option(f)
        target: Any = parser
        if spec.group is not None:
            target = groups.setdefault(spec.group, parser.add_argument_group(spec.group))
        flag = "--" + f.name.replace("_", "-")
        kind = _unwrap_optional(hints[f.name])
        text = helps.get(f.name, "").replace("%", "%%")
        kwargs: dict[str, Any] = {"help": text}
        if kind is bool:
            action = "store_true" if f.default is False else argparse.BooleanOptionalAction
            target.add_argument(flag, action=action, default=f.default, **kwargs)
            continue
        if not spec.positional:
            kwargs["help"] = text + f" (default: {_default_text(f.default)})".replace("%", "%%")
            kwargs["default"] = f.default
        if spec.choices is not None:
            kwargs["choices"] = spec.choices
        if spec.metavar is not None:
            kwargs["metavar"] = spec.metavar
        if typing.get_origin(kind) is tuple:
            kwargs["type"] = spec.parse or typing.get_args(kind)[0]
            if spec.append:
                kwargs["action"] = "append"
                kwargs["default"] = None  # argparse appends to a default list; the empty tuple comes below
            else:
                kwargs["nargs"] = "+"
                if spec.choices is None:  # a number or a name, as the values' type says
                    kwargs.setdefault("metavar", "N" if typing.get_args(kind)[0] in (int, float) else "NAME")
        else:
            options = [a for a in typing.get_args(kind) if a is not type(None)] or [kind]
            kwargs["type"] = spec.parse or options[0]
        names = [f.name] if spec.positional else [flag, *spec.aliases]
        if spec.words:
            kwargs.update(action=_Words, read=kwargs.pop("type"), nargs="+")
        if spec.deprecated is not None:
            kwargs.update(action=_Deprecated, note=spec.deprecated, help=argparse.SUPPRESS)
        target.add_argument(*names, **{k: v for k, v in kwargs.items() if v is not None or k == "default"})
    parser.set_defaults(**{_PARSER: parser})


def config_from_args(config_cls: type[T], args: argparse.Namespace) -> T:
    """The ``config_cls`` of arguments parsed by a parser that :func:`add_arguments` filled.

    Raises
    ------
    SystemExit
        Status 2, through the parser's ``error`` (its one-line usage message): the dataclass
        refused a value (its ValueError's message, which names the value).
    """
    fields = dataclasses.fields(config_cls)  # type: ignore[arg-type]
    values = {f.name: getattr(args, f.name) for f in fields}
    for f in fields:
        if _option(f).append and values[f.name] is None:
            values[f.name] = f.default
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    try:
        return config_cls(**values)
    except ValueError as err:
        parser: argparse.ArgumentParser = getattr(args, _PARSER)
        parser.error(str(err))


def _value_text(value: Any) -> list[str]:
    if isinstance(value, tuple):
        return [_value_text(v)[0] for v in value]
    if isinstance(value, float):
        return [f"{value:g}"]
    return [str(value)]


def command_line(name: str, config: Any) -> list[str]:
    """``[name, --option, value, ...]``: the options of ``config`` that differ from their defaults.

    The line that makes the run again (the output folder and the progress bar left out), for the
    reports' "Made by" line.
    """
    parts = [name]
    for f in _ordered(type(config)):
        value, spec = getattr(config, f.name), _option(f)
        if not spec.recorded or value == f.default:
            continue
        flag = "--" + f.name.replace("_", "-")
        if isinstance(value, bool):
            parts.append(flag if value else "--no-" + f.name.replace("_", "-"))
        elif spec.positional:
            parts += _value_text(value)
        elif spec.append:
            for item in value:
                parts += [flag, *_value_text(item)]
        else:
            parts += [flag, *_value_text(value)]
    return parts
