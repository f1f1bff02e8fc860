"""Controllers by spec string: ``controllers.make("adaptive:rls", dt=env.dt)``.

A spec is ``family`` or ``family:argument``. The built-in families are ``open_loop``,
``fixed``, ``oracle`` and ``adaptive:<estimator>``, with any spec of :func:`estimators.specs`
(``adaptive:algebraic`` runs the paper's massless estimator, ``adaptive:algebraic+model`` the
same estimator given the env's ``config`` as its model). Other modules add families with
:func:`register` — e.g. an ``rl:PATH`` family that loads a saved stable-baselines3 policy — and
the benchmarks need nothing else: every controller is a predictor (``predict(obs, state,
episode_start, deterministic) -> (action, state)``); one that reads the env's ``info`` says so
with ``needs_info = True`` and takes it through ``observe_info(info)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any, Protocol

from controllers.two_loop import TwoLoopController, TwoLoopParams


class Predictor(Protocol):
    """stable-baselines3's predictor protocol, which every controller follows."""

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[Any, Any]: ...


#: A family factory: ``factory(argument, **kwargs)`` with the text after the colon (or None).
Factory = Callable[..., Predictor]

_FAMILIES: dict[str, tuple[Factory, bool, bool]] = {}


def register(family: str, factory: Factory, takes_argument: bool = False, listed: bool = True) -> None:
    """Add a controller family: ``make("family[:argument]", **kwargs)`` calls ``factory(argument, **kwargs)``.

    Parameters
    ----------
    family : str
        Name before the colon; letters, digits and ``_`` only.
    factory : callable
        ``factory(argument, **kwargs) -> Predictor``.
    takes_argument : bool
        The spec must carry ``:argument`` (True) or must not (False).
    listed : bool
        Whether :func:`available` (the benchmarks' default set) names it.
    """
    if not family or not family.replace("_", "").isalnum():
        raise ValueError(f"family must be a non-empty name of letters, digits and '_', got {family!r}")
    if family in _FAMILIES:
        raise ValueError(f"controller family {family!r} is already registered")
    _FAMILIES[family] = (factory, bool(takes_argument), bool(listed))


def parse(spec: str) -> tuple[str, str | None]:
    """Split ``"family:argument"`` into ``(family, argument)``; ``argument`` is None without a colon."""
    if not isinstance(spec, str) or not spec:
        raise ValueError(f"controller spec must be a non-empty string, got {spec!r}")
    family, sep, argument = spec.partition(":")
    if family not in _FAMILIES:
        raise ValueError(f"unknown controller family {family!r} in {spec!r}; choose one of {sorted(_FAMILIES)}")
    takes = _FAMILIES[family][1]
    if takes and not argument:
        raise ValueError(f"controller spec {spec!r} needs an argument: '{family}:<...>'")
    if not takes and sep:
        raise ValueError(f"controller family {family!r} takes no argument, got {spec!r}")
    return family, (argument if sep else None)


def make(spec: str, **kwargs: Any) -> Predictor:
    """Build a controller from its spec (see the module doc).

    Parameters
    ----------
    spec : str
        ``"open_loop"``, ``"fixed"``, ``"oracle"``, ``"adaptive:<estimator>"`` or a
        registered family.
    **kwargs
        Passed to the family's factory; for the built-ins, those of
        :class:`controllers.two_loop.TwoLoopController` (``dt`` required; ``config=env.config``
        designs on the env's own model), and for ``adaptive`` also ``estimator_kwargs`` (a dict
        for :func:`estimators.make`). ``rl:PATH`` accepts ``config`` and ignores it.
    """
    family, argument = parse(spec)
    return _FAMILIES[family][0](argument, **kwargs)


def available() -> tuple[str, ...]:
    """Every spec that :func:`make` builds without a free-form argument (adaptive per estimator)."""
    out: list[str] = []
    for family, (_, takes, listed) in _FAMILIES.items():
        if not listed:
            continue
        if family == "adaptive":
            out.extend(f"adaptive:{name}" for name in _estimator_names())
        elif not takes:
            out.append(family)
    return tuple(out)


def _estimator_names() -> tuple[str, ...]:
    try:
        import estimators
    except ImportError:
        return ()
    return tuple(estimators.specs())


def _two_loop(source: str) -> Factory:
    def factory(argument: str | None, **kwargs: Any) -> Predictor:
        kwargs.setdefault("name", source)
        return TwoLoopController(source, **kwargs)

    return factory


def _adaptive(argument: str | None, *, estimator_kwargs: dict[str, Any] | None = None, **kwargs: Any) -> Predictor:
    import estimators

    if argument is None:  # parse() ensures the argument; say so to the type checker too
        raise ValueError("'adaptive' needs an estimator: 'adaptive:<estimator>'")
    # NAME, NAME+model (the estimator given the env's config as its model), +fit (the lack-of-fit
    # test): estimators.registry.parse_spec; ValueError names a bad spec
    config = kwargs.get("config")
    frame_skip = getattr(config, "frame_skip", 1)
    if estimators.registry.parse_spec(argument).model and frame_skip != 1:
        # a model-aware estimator puts the encoder through the gauge channel sample by sample
        raise ValueError(
            f"'adaptive:{argument}' needs one observation per sensor sample (frame_skip=1), "
            f"got frame_skip={frame_skip!r}"
        )
    estimator = estimators.from_spec(argument, config, **(estimator_kwargs or {}))
    kwargs.setdefault("name", f"adaptive:{argument}")
    return TwoLoopController("adaptive", estimator=estimator, **kwargs)


def _shaped(source: str) -> Factory:
    def factory(argument: str | None, *, params: TwoLoopParams | None = None, **kwargs: Any) -> Predictor:
        shaped = replace(params or TwoLoopParams(), shaping="zvd")
        if source == "adaptive":
            kwargs.setdefault("name", f"adaptive_zvd:{argument}")
            return _adaptive(argument, params=shaped, **kwargs)
        kwargs.setdefault("name", f"{source}_zvd")
        return TwoLoopController(source, params=shaped, **kwargs)

    return factory


for _source in ("open_loop", "fixed", "oracle"):
    register(_source, _two_loop(_source))
register("adaptive", _adaptive, takes_argument=True)
register("oracle_zvd", _shaped("oracle"), listed=False)
register("adaptive_zvd", _shaped("adaptive"), takes_argument=True)


def _rl(path: str | None, *, config: Any = None, **kwargs: Any) -> Predictor:
    """``rl:PATH``: a saved policy acts as trained; an env's ``config`` (the benchmarks pass one to
    every family) designs nothing for it and is not used."""
    from controllers.rl import from_spec

    return from_spec(path, **kwargs)


register("rl", _rl, takes_argument=True)


def _oracle_lqg(argument: str | None, **kwargs: Any) -> Predictor:
    """``oracle_lqg``: LQG on the env's own model at the true payload (:mod:`controllers.lqg`)."""
    from controllers.lqg import LQGController

    return LQGController(**kwargs)


register("oracle_lqg", _oracle_lqg, listed=False)
