"""The strategy interface: what a strategy engineer sees at a lap start and what it decides.

A strategy is any object with a ``name``, ``reset(car, race, rng)`` and ``decide(obs)``.
The race knows strategies only through this module. Built-in strategies register
themselves by name with :func:`register`; other packages add theirs through the Python
entry-point group ``racesim.strategies`` (``name = "package.module:Class"``). A spec of the
form ``"ppo:<path>"`` loads a trained policy from a file.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, TypeVar, runtime_checkable

import numpy as np

if TYPE_CHECKING:  # only for annotations: racesim imports strategies, not the other way
    from lapmodel.charger import ChargeCurve
    from lapmodel.frontier import Frontier
    from lapmodel.transition import LapModel


T = TypeVar("T")


def one_update_init(cls: type[T]) -> type[T]:
    """Give a frozen dataclass an ``__init__`` that sets every field in one dict update.

    The generated ``__init__`` of a frozen dataclass calls ``object.__setattr__`` once per
    field; the race makes an :class:`Observation` and a :class:`Decision` at every car-lap,
    and one update is about twice as fast (``benchmarks/records.py`` prints the ratio). The
    signature, defaults included, is derived from the dataclass's own fields, so each field
    is written once, in the class body.
    """
    params, names, namespace = [], [], {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        if not f.init:
            continue
        names.append(f.name)
        if f.default is dataclasses.MISSING:
            params.append(f.name)
        else:
            namespace[f"_default_{f.name}"] = f.default
            params.append(f"{f.name}=_default_{f.name}")
    fields = ", ".join(f"{n}={n}" for n in names)
    exec(f"def __init__(self, {', '.join(params)}):\n    self.__dict__.update({fields})\n", namespace)  # noqa: S102
    init = namespace["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__module__ = cls.__module__
    cls.__init__ = init  # type: ignore[method-assign]
    return cls


def its_own_copy(cls: type[T]) -> type[T]:
    """Make ``copy.copy`` and ``copy.deepcopy`` of a frozen record of scalars return the record.

    Nothing in it can change, so a copy would only cost: Stable-Baselines3's ``DummyVecEnv``
    deep-copies every step's infos, and the race environment's carry the observation (copied
    field by field, about 6 % of the time SB3 spent collecting a rollout:
    ``benchmarks/train_envs.py``, 227 against 214 µs a decision).
    """
    def same(self: T, memo: dict | None = None) -> T:
        return self

    cls.__copy__ = same  # type: ignore[attr-defined]
    cls.__deepcopy__ = same  # type: ignore[attr-defined]
    return cls


@its_own_copy
@one_update_init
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


@its_own_copy
@one_update_init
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


@runtime_checkable
class BatchStrategy(Strategy, Protocol):
    """A strategy that can also decide many cars' lap starts in one call (optional).

    Races run side by side (racesim.batch) ask strategies of one ``batch_key`` together:
    ``decide_batch`` is called on any one of them with every open observation of that key,
    so strategies of one key must decide any observation alike (e.g. the deterministic
    strategies of one loaded policy). A strategy without these methods, or whose key is
    None, is asked row by row with ``decide``. Each decision must be the one ``decide``
    would give for its observation, whatever the batch (the race gives the same bytes alone
    or in a batch).

    A strategy whose decisions also depend on its own state (a sampling policy draws from its
    car's rng) may offer ``decide_batch_of(strategies, observations)`` instead, called with each
    observation's own strategy, all of one key.
    """

    def batch_key(self) -> Hashable | None:
        """Strategies with equal keys (and of one type) decide together; None: row by row."""
        ...

    def decide_batch(self, observations: Sequence[Observation]) -> Sequence[Decision]:
        """One decision per observation, in order."""
        ...
