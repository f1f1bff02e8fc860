"""Grid axes over the plant's parameters, and the plant of one grid point.

An axis is ``PATH=v1,v2,...`` with ``PATH`` a dotted parameter path of
:meth:`flexarm_env.config.EnvConfig.with_values` (``sensors.torque_noise_std``, ``link.damping``,
``motor.servo_bandwidth``, ``strain_limit`` …): the plant takes the value as it is.

The estimators' and controllers' model error is an axis of its own: ``PATH_error=x`` makes the
plant's ``PATH`` differ from the preset's value by the fraction ``x``
(``link.stiffness_error=-0.05,0,0.05``: the plant's stiffness is 0.95, 1 and 1.05 times the
preset's), while the estimators and controllers keep assuming the paper's Table 1 — they are
built with their defaults, whatever the plant.

Each command declares, per kind of score, the axes that can change what it scores
(:class:`Scored`: :data:`ESTIMATORS`, :data:`CONTROLLERS`); :func:`check_scored` refuses any other
axis before anything runs, so that no two rows of a table are labelled as different points while
the same thing was scored at both.

:func:`point_config` is the one place where a grid point becomes an env configuration.
"""

from __future__ import annotations

import fnmatch
import itertools
import math
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from benchmarks.argtypes import UsageError
from flexarm_env import presets

ERROR_SUFFIX = "_error"
Point = tuple[tuple[str, Any], ...]
_PATH = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)?$")


def parse_axis(text: str) -> tuple[str, tuple[float | int, ...]]:
    """``"PATH=v1,v2"`` as ``(PATH, (v1, v2))``; whole numbers stay ints. UsageError names a bad one."""
    path, sep, values = text.partition("=")
    path = path.strip()
    if not sep or not _PATH.match(path):
        raise UsageError(f"--grid {text!r}: expected PATH=v1,v2,... with PATH like sensors.torque_noise_std")
    parsed: list[float | int] = []
    for item in (v.strip() for v in values.split(",")):
        try:
            value: float | int = int(item) if re.fullmatch(r"[+-]?\d+", item) else float(item)
        except ValueError:
            raise UsageError(f"--grid {path}: {item!r} is not a number") from None
        if not math.isfinite(value):
            raise UsageError(f"--grid {path}: {item!r} is not finite")
        parsed.append(value)
    if len(set(parsed)) < len(parsed):
        raise UsageError(f"--grid {path}: a value is given twice in {values!r}")
    return path, tuple(parsed)


def points(axes: Sequence[tuple[str, Sequence[Any]]]) -> Iterator[Point]:
    """The grid's points, the first axis varying slowest: ``((path, value), ...)`` each."""
    names = [name for name, _ in axes]
    for values in itertools.product(*(vals for _, vals in axes)):
        yield tuple(zip(names, values))


def point_config(preset: str, point: Point | Mapping[str, Any]) -> Any:
    """The :class:`~flexarm_env.config.EnvConfig` of one grid point: ``preset`` with the point applied.

    Parameters
    ----------
    preset : str
        A tier of :mod:`flexarm_env.presets` (``paper``, ``rig``, ``hard``).
    point : sequence of (path, value) or mapping
        Dotted paths as in :meth:`EnvConfig.with_values`; ``PATH_error`` scales the preset's
        ``PATH`` by ``1 + value``.

    Raises
    ------
    ValueError
        A path or value the config refuses (its message names it).
    """
    config = presets.get(preset)
    values: dict[str, Any] = {}
    for path, value in dict(point).items():
        if path.endswith(ERROR_SUFFIX):
            base = path[: -len(ERROR_SUFFIX)]
            nominal = config.value(base)
            if isinstance(nominal, bool) or not isinstance(nominal, (int, float)):
                raise ValueError(f"{path}: {base} is not a number ({nominal!r}), so it has no relative error")
            if not value > -1:
                raise ValueError(f"{path} must be > -1 (a fraction of {base}), got {value!r}")
            values[base] = nominal * (1.0 + value)
        else:
            values[path] = value
    return config.with_values(values)


def check_axes(preset: str, axes: Sequence[tuple[str, Sequence[Any]]]) -> None:
    """Build the config of every value of every axis once; UsageError names the first bad one."""
    names = [name for name, _ in axes]
    if len(set(names)) < len(names):
        raise UsageError(f"--grid names an axis twice: {names}")
    first: dict[str, str] = {}
    for name in names:
        other = first.setdefault(canonical(name), name)
        if other != name:
            raise UsageError(f"--grid {other} and --grid {name} both set {canonical(name)}")
    for name, values in axes:
        for value in values:
            try:
                point_config(preset, ((name, value),))
            except ValueError as err:
                raise UsageError(f"--grid {name}={value!r}: {err}") from None


#: Spellings of a parameter group that name the same group (:meth:`EnvConfig.with_values`).
_GROUP_ALIASES = {"motor_params": "motor", "reward_weights": "reward"}


def canonical(path: str) -> str:
    """The parameter an axis sets, in one spelling: ``PATH_error`` as ``PATH``, ``motor_params.x`` as ``motor.x``."""
    base = path[: -len(ERROR_SUFFIX)] if path.endswith(ERROR_SUFFIX) else path
    head, dot, name = base.partition(".")
    return f"{_GROUP_ALIASES.get(head, head)}{dot}{name}"


@dataclass(frozen=True)
class Scored:
    """What one kind of score can vary: the axes that change what it scores.

    Parameters
    ----------
    name : str
        The option that asks for this kind of score (``"estimators"``, ``"controllers"``).
    accepts : tuple of str
        :func:`canonical` paths it accepts, ``group.*`` for every field of a parameter group.
    why_not : mapping of str to str
        For paths (or ``group.*``) a user may well try, why they cannot change this score.
    """

    name: str
    accepts: tuple[str, ...]
    why_not: Mapping[str, str] = field(default_factory=dict)

    def refusal(self, path: str) -> str | None:
        """None when the axis ``path`` can change this score, else the reason it cannot."""
        key = canonical(path)
        if any(fnmatch.fnmatchcase(key, pattern) for pattern in self.accepts):
            return None
        for pattern, reason in self.why_not.items():
            if fnmatch.fnmatchcase(key, pattern):
                return reason
        return "it is not a parameter of the plant"


_PLANT = ("link.*", "motor.*", "sensors.*", "faults.*", "substeps")
_NOT_SCORED = {
    "reward.*": "the reward is not scored",
    "payload": "the payload is set per case (--payloads for estimators, each scenario's own for controllers)",
}

#: Table 2's metrics on open-loop recordings through the drive (sweep --estimators).
ESTIMATORS = Scored(
    "estimators",
    _PLANT,
    {
        **_NOT_SCORED,
        "frame_skip": "the estimators read every sensor sample of a recording, so frame_skip stays 1",
        "strain_limit": "a recording runs open loop: the strain limit cannot change it, only cut it short",
        "offset_*": "a recording runs open loop, with no command offset",
    },
)
#: The vibration benchmark's metrics in closed loop (sweep --controllers).
CONTROLLERS = Scored("controllers", (*_PLANT, "strain_limit", "offset_limit", "offset_rate", "frame_skip"), _NOT_SCORED)


def check_scored(axes: Sequence[tuple[str, Sequence[Any]]], scored: Sequence[Scored]) -> None:
    """Refuse an axis that cannot change every one of the scores run at each point (UsageError names it)."""
    for name, _ in axes:
        for kind in scored:
            reason = kind.refusal(name)
            if reason is not None:
                accepted = ", ".join(kind.accepts)
                raise UsageError(
                    f"--grid {name}: not an axis for --{kind.name} ({reason}); --{kind.name} take {accepted}"
                )


__all__ = [
    "CONTROLLERS",
    "ERROR_SUFFIX",
    "ESTIMATORS",
    "Point",
    "Scored",
    "canonical",
    "check_axes",
    "check_scored",
    "parse_axis",
    "point_config",
    "points",
]
