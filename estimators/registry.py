"""``make(name, **kwargs)``, ``available()`` and ``from_spec``: the estimators by name.

A spec is a name (the paper's massless estimator, ``"algebraic"``) and options after ``+``, each at
most once, in any order: ``+model`` (the same estimator given a tier's own model,
``make(NAME, model=config)``), ``+sensors`` (the massless estimator given the tier's sensors only,
``make(NAME, link=config.link, sensors=config.sensors)``; not with ``+model``, which brings them)
and ``+fit`` (with the lack-of-fit test, ``make(NAME, fit_check=FitCheck())``,
:mod:`estimators.lack_of_fit`). ``"ekf+model+fit"`` is two of them: :func:`parse_spec`,
:func:`from_spec`, :func:`specs`.
"""

from __future__ import annotations

import importlib
import inspect
from typing import Any, NamedTuple

from estimators.base import Estimator
from estimators.lack_of_fit import FitCheck

#: name -> (module, class)
_REGISTRY: dict[str, tuple[str, str]] = {
    "algebraic": ("estimators.algebraic", "AlgebraicEstimator"),
    "rls": ("estimators.rls", "RLSEstimator"),
    "ekf": ("estimators.ekf", "EKFEstimator"),
}


def available() -> list[str]:
    """Names accepted by :func:`make`, in registration order."""
    return list(_REGISTRY)


def _load(name: str) -> type[Estimator]:
    """The class registered under ``name`` (its module imported on first use)."""
    module, cls = _REGISTRY[name]
    klass: type[Estimator] = getattr(importlib.import_module(module), cls)
    return klass


def classes() -> dict[str, type[Estimator]]:
    """The estimator classes by name."""
    return {name: _load(name) for name in available()}


def make(name: str, **kwargs: Any) -> Estimator:
    """Build an estimator by name with its keyword arguments.

    Parameters
    ----------
    name : str
        ``"algebraic"``, ``"rls"`` or ``"ekf"`` (see :func:`available`).
    **kwargs
        Constructor arguments of the estimator (``link=``, ``sensors=`` or ``model=``, ``tuning=`` its
        tuning dataclass, and the tests: ``detector=``, ``outlier_gate=``, ``gauge_screen=``, ``fit_check=``).

    Raises
    ------
    ValueError
        For an unknown name or a bad argument (the message names it).
    """
    names = available()
    if name not in names:
        raise ValueError(f"unknown estimator {name!r}; choose one of {names}")
    klass = _load(name)
    try:
        return klass(**kwargs)
    except TypeError as err:
        raise ValueError(f"bad arguments for estimator {name!r}: {err}") from None


def accepts_model(name: str) -> bool:
    """Whether the estimator ``name`` takes a tier's model (``make(name, model=config)``)."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown estimator {name!r}; choose one of {available()}")
    return "model" in inspect.signature(_load(name)).parameters


def specs() -> list[str]:
    """Every spec: each name, then ``NAME+model`` for each estimator that accepts a model."""
    return available() + [f"{name}+model" for name in available() if accepts_model(name)]


class Spec(NamedTuple):
    """A parsed estimator spec (:func:`parse_spec`).

    Attributes
    ----------
    name : str
        The registered estimator (:func:`available`).
    model : bool
        ``+model``: the estimator is given the env's config as its model.
    fit : bool
        ``+fit``: the estimator runs the lack-of-fit test (``fit_check=FitCheck()``).
    sensors : bool
        ``+sensors``: the massless estimator is given the env's sensors (``sensors=config.sensors``).
    """

    name: str
    model: bool = False
    fit: bool = False
    sensors: bool = False

    def __str__(self) -> str:
        """The canonical spelling: ``NAME[+model|+sensors][+fit]``."""
        return self.name + "+model" * self.model + "+sensors" * self.sensors + "+fit" * self.fit


#: The options a spec may carry after ``+``.
OPTIONS = ("model", "sensors", "fit")


def parse_spec(spec: str) -> Spec:
    """``"NAME"`` and its options (``"NAME+model"``, ``"NAME+sensors+fit"`` …) -> :class:`Spec`.

    Raises
    ------
    ValueError
        Naming the bad spec: not a string, an unknown name or option, an option given twice,
        ``+model`` with ``+sensors``, or ``+model`` for an estimator that takes no model.
    """
    if not isinstance(spec, str):
        raise ValueError(f"estimator spec must be a string, got {spec!r}")
    name, *options = spec.split("+")
    if name not in _REGISTRY:
        raise ValueError(f"unknown estimator {name!r} in {spec!r}; choose one of {available()}")
    for option in options:
        if option not in OPTIONS:
            raise ValueError(
                f"estimator spec {spec!r}: unknown option {option!r} after '+'; choose from {list(OPTIONS)}"
            )
        if options.count(option) > 1:
            raise ValueError(f"estimator spec {spec!r}: option {option!r} given twice")
    parsed = Spec(name, "model" in options, "fit" in options, "sensors" in options)
    if parsed.model and parsed.sensors:
        raise ValueError(f"estimator spec {spec!r}: +model brings the model's sensors; drop +sensors")
    if parsed.model and not accepts_model(name):
        raise ValueError(f"estimator {name!r} takes no model: {spec!r}; choose one of {specs()}")
    return parsed


def spec_kwargs(spec: str, config: Any = None, **kwargs: Any) -> tuple[str, dict[str, Any]]:
    """``(name, kwargs)`` of :func:`make` for the estimator of ``spec`` on an env of ``config`` (an EnvConfig).

    ``NAME+model`` is given ``config`` as its model. ``NAME``, the paper's massless method, is given
    ``config.link`` (unless ``kwargs`` has a ``link``): the one-mass model with the tier's geometry,
    whose standard error then carries the model error of the beam's mass
    (:func:`estimators.base.model_error_std`); its sensor model stays the paper tier's unless
    ``+sensors`` gives it ``config.sensors``. ``+fit`` adds ``fit_check=FitCheck()``. A key of
    ``kwargs`` wins over the one an option would add.

    Raises
    ------
    ValueError
        For a bad spec, or ``+model`` or ``+sensors`` without a ``config``.
    """
    name, aware, fit, sensors = parse_spec(spec)
    if sensors:
        if config is None:
            raise ValueError(f"estimator spec {spec!r} needs the env's config for its sensors")
        kwargs = {"sensors": config.sensors, **kwargs}
    if fit:
        kwargs = {"fit_check": FitCheck(), **kwargs}
    if aware:
        if config is None:
            raise ValueError(f"estimator spec {spec!r} needs the env's config for its model")
        kwargs = {**kwargs, "model": config}
    elif config is not None and "link" not in kwargs:
        kwargs = {**kwargs, "link": config.link}
    return name, kwargs


def from_spec(spec: str, config: Any = None, **kwargs: Any) -> Estimator:
    """Build the estimator of ``spec`` for an env of ``config`` (:func:`spec_kwargs`, then :func:`make`).

    Raises
    ------
    ValueError
        For a bad spec, an option without the ``config`` it needs, or a bad argument.
    """
    name, kw = spec_kwargs(spec, config, **kwargs)
    return make(name, **kw)
