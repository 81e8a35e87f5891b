"""The strategy interface: what a strategy engineer sees at a lap start and what it decides.

A strategy is any object with a ``name``, ``reset(car, race, rng)`` and ``decide(obs)``.
The race knows strategies only through this module. Built-in strategies register
themselves by name with :func:`register`; other packages add theirs through the Python
entry-point group ``racesim.strategies`` (``name = "package.module:Class"``). A spec of the
form ``"ppo:<path>"`` loads a trained policy from a file.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from lapmodel.errors import InputError

if TYPE_CHECKING:  # only for annotations: racesim imports strategies, not the other way
    from lapmodel.charger import ChargeCurve
    from lapmodel.frontier import Frontier
    from lapmodel.transition import LapModel


@dataclass(frozen=True)
class Observation:
    """The paper's O(k) at the start of lap ``lap``, plus what a multi-car race adds.

    Energies are fractions of battery capacity; gaps are seconds.
    """

    lap: int
    """Laps completed so far (0 at the start)."""
    laps_remaining: int
    energy: float
    """Own battery, fraction of capacity."""
    rel_position: float
    """Δp in [-1, 1]: -1 ahead of the nearest rival, +1 behind it."""
    gap_ahead: float | None
    """Seconds behind the car directly ahead at the line; None when leading."""
    gap_behind: float | None
    """Seconds the car directly behind trails; None when last."""
    ref_pit_threshold: float
    """ζ's pit threshold: pit at this lap start if energy is below it."""
    ref_charge: float
    """ζ's charge amount if pitting now (fraction of capacity added)."""
    ref_energy: float
    """ζ's energy budget for this lap."""
    ref_time_remaining: float
    """ζ's estimate of the time to finish from here, seconds."""
    pit_stops_delta: int
    """Own pit stops minus the nearest rival's."""
    rival_energy_estimate: float
    """The nearest rival's energy inferred from its pace and pit-stop durations, never the truth."""
    position: int = 1
    """Own position in the race, 1 = leading."""
    pit_stops: int = 0
    """Own pit stops so far."""


@dataclass(frozen=True)
class Decision:
    """What a strategy decides at a lap start.

    A leader (nobody within the interaction horizon ahead) gives ``energy``; a follower
    gives ``gap_target`` (intended change of its gap to the car ahead over the lap) or
    ``energy``. Pitting follows ζ's threshold and charge, shifted by the two deltas.
    """

    energy: float | None = None
    gap_target: float | None = None
    pit_threshold_delta: float = 0.0
    charge_delta: float = 0.0


@dataclass(frozen=True)
class CarInfo:
    """What a strategy knows about its own car."""

    name: str
    index: int
    """Starting position, 0-based."""
    vehicle: str
    capacity_kwh: float


@dataclass(frozen=True)
class RaceInfo:
    """What a strategy knows about the race it is in."""

    laps: int
    n_cars: int
    energy_bounds: tuple[float, float]
    """A leader's budget bounds [ΔE_min, ΔE_max] (fractions; 3–9 % in the paper)."""
    battery_reserve: float
    """A car whose battery would fall below this fraction retires."""
    pit_loss_s: float
    """Time lost driving through the pit lane, without the stop."""
    interaction_horizon_s: float
    """Gaps beyond this are free air."""
    frontier: Frontier
    charge_curve: ChargeCurve
    lap_model: LapModel


@runtime_checkable
class Strategy(Protocol):
    """A strategy engineer: decides each lap from what it observes."""

    name: str

    def reset(self, car: CarInfo, race: RaceInfo, rng: np.random.Generator) -> None:
        """Prepare for a new race; ``rng`` is this car's only source of randomness."""
        ...

    def decide(self, obs: Observation) -> Decision:
        """The decision for the lap that starts now."""
        ...


StrategyFactory = Callable[[], Strategy]
_REGISTRY: dict[str, StrategyFactory] = {}
ENTRY_POINT_GROUP = "racesim.strategies"


def register(name: str) -> Callable[[StrategyFactory], StrategyFactory]:
    """Class decorator: make a strategy available by ``name`` (e.g. in scenario files)."""

    def deco(factory: StrategyFactory) -> StrategyFactory:
        _REGISTRY[name] = factory
        return factory

    return deco


def _load_builtins() -> None:
    # Importing the modules runs their @register decorators.
    import strategies.heuristics  # noqa: F401
    import strategies.zeta  # noqa: F401


def available() -> list[str]:
    """Names of every strategy that can be made: built-ins, then entry points."""
    _load_builtins()
    names = set(_REGISTRY)
    names.update(ep.name for ep in entry_points(group=ENTRY_POINT_GROUP))
    return sorted(names)


def make_strategy(spec: str) -> Strategy:
    """A fresh strategy from its name (``"zeta"``), entry point, or ``"ppo:<path>"``.

    Raises:
        InputError: the name is not registered, or the policy file cannot be loaded.
    """
    if spec.startswith("ppo:"):
        from strategies.ppo.policy import load_policy_strategy

        return load_policy_strategy(spec[len("ppo:"):])
    _load_builtins()
    if spec in _REGISTRY:
        return _REGISTRY[spec]()
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == spec:
            return ep.load()()
    raise InputError(f"unknown strategy {spec!r}; known: {', '.join(available())} or ppo:<path>")


def is_known(spec: str) -> bool:
    """Whether :func:`make_strategy` would find ``spec`` (without loading policy files)."""
    return spec.startswith("ppo:") or spec in available()
