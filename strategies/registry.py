"""Strategies by name: the built-ins, the ``racesim.strategies`` entry points, ``ppo:<path>``.

Scenario files and the command line name strategies; this module turns a name into a fresh
strategy. The built-ins are listed here as ``module:class`` and imported only when made,
so the strategy modules depend on :mod:`strategies.base` alone. Another package offers its
strategies through the ``racesim.strategies`` entry-point group; a strategy written in the
same process can be added with :func:`register`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from importlib.metadata import EntryPoint, entry_points

from lapmodel.errors import InputError
from strategies.base import Strategy

StrategyFactory = Callable[[], Strategy]
ENTRY_POINT_GROUP = "racesim.strategies"

BUILTINS: dict[str, str] = {
    "zeta": "strategies.zeta:ZetaStrategy",
    "draft": "strategies.heuristics:DraftStrategy",
    "push-early": "strategies.heuristics:PushEarlyStrategy",
    "early-pit": "strategies.heuristics:EarlyPitStrategy",
    "constant": "strategies.heuristics:ConstantStrategy",
}
_REGISTRY: dict[str, StrategyFactory] = {}


def register(name: str) -> Callable[[StrategyFactory], StrategyFactory]:
    """Class decorator: make a strategy available by ``name`` in this process."""

    def deco(factory: StrategyFactory) -> StrategyFactory:
        _REGISTRY[name] = factory
        return factory

    return deco


def _builtin(name: str) -> StrategyFactory:
    module, _, attr = BUILTINS[name].partition(":")
    return getattr(importlib.import_module(module), attr)


def available() -> list[str]:
    """Names of every strategy that can be made: built-ins, registered ones, entry points."""
    names = set(BUILTINS) | set(_REGISTRY)
    names.update(ep.name for ep in entry_points(group=ENTRY_POINT_GROUP))
    return sorted(names)


def make_strategy(spec: str) -> Strategy:
    """A fresh strategy from its name (``"zeta"``), entry point, or ``"ppo:<path>"``.

    Raises:
        InputError: the name is not known, or the policy file cannot be loaded.
    """
    if spec.startswith("ppo:"):
        from strategies.ppo.policy import load_policy_strategy

        return load_policy_strategy(spec[len("ppo:"):])
    if spec in _REGISTRY:
        return _REGISTRY[spec]()
    if spec in BUILTINS:
        return _builtin(spec)()
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == spec:
            return _from_entry_point(ep)
    raise InputError(f"unknown strategy {spec!r}; known: {', '.join(available())} or ppo:<path>")


def _from_entry_point(ep: EntryPoint) -> Strategy:
    """Import and build an entry point's strategy; a broken plug-in is the user's input error.

    Raises:
        InputError: the entry point cannot be imported, or its factory raised.
    """
    try:
        factory = ep.load()
    except BaseException as exc:  # a plug-in's import may fail in any way, SystemExit included
        if isinstance(exc, KeyboardInterrupt):
            raise
        raise InputError(f"strategy {ep.name!r}: entry point {ep.value!r} cannot be imported "
                         f"({type(exc).__name__}: {exc})") from None
    try:
        return factory()
    except BaseException as exc:
        if isinstance(exc, KeyboardInterrupt):
            raise
        raise InputError(f"strategy {ep.name!r}: entry point {ep.value!r} cannot be built "
                         f"({type(exc).__name__}: {exc})") from None


def short_names(specs: Sequence[str]) -> list[str]:
    """How tables and plots show strategy names: ``ppo:<path>`` as ``ppo:<file stem>``, the name
    the policy's strategy reports in a race's classification; the full name wherever two would
    read alike.

    >>> short_names(["ppo:strategies/ppo/data/surrogate-zandvoort.safetensors", "zeta", "ppo:out/a/policy?sample"])
    ['ppo:surrogate-zandvoort', 'zeta', 'ppo:policy?sample']
    >>> short_names(["ppo:run1/policy", "ppo:run2/policy.safetensors"])
    ['ppo:run1/policy', 'ppo:run2/policy.safetensors']
    """
    from strategies.ppo.policy import policy_name

    def short(spec: str) -> str:
        if not spec.startswith("ppo:"):
            return spec
        path, sep, option = spec[len("ppo:"):].partition("?")
        return policy_name(path) + sep + option

    labels = [short(s) for s in specs]
    return [lab if labels.count(lab) == 1 else spec for spec, lab in zip(specs, labels, strict=True)]


def is_known(spec: str) -> bool:
    """Whether :func:`make_strategy` would find ``spec`` (without loading policy files)."""
    return spec.startswith("ppo:") or spec in available()
