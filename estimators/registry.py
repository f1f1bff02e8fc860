"""``make(name, **kwargs)`` and ``available()``: the estimators by name."""

from __future__ import annotations

import importlib
from typing import Any

from estimators.base import Estimator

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
        Constructor arguments of the estimator (``link=LinkParams(...)`` and its tuning values).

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
