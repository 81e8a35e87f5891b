"""A race from any moment: the mid-race state that a race can restart from.

A state says, for every car at one lap start, how many laps it has completed, its state of
charge, how many stops it has taken, how far it is behind the car ahead at the line, and
what it does from here: a registered strategy (default: the scenario's) or a fixed plan of
per-lap budgets and pit stops. The race restarts at that lap start as a rolling restart:
the cars cross the line in the state's order, each ``gap_s`` behind the car ahead (no
start jitter: the gaps are measured, not planned).

It is given as the ``[state]`` section of a scenario file or, for ``racesim advise -``, as
JSON on standard input (docs/advise.md)::

    [[state.cars]]            # in running order: the leader first
    name = "A"
    laps = 25                 # laps completed
    soc = 0.42
    pit_stops = 1
    [[state.cars]]
    name = "B"
    laps = 25
    soc = 0.38
    pit_stops = 1
    gap_s = 0.8               # behind A at the line
    plan = { budgets = [0.06], pit_laps = [31], charges = [0.35] }

Every field is checked; a bad one is an :class:`~lapmodel.errors.InputError` naming the
source, the field and the value.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from lapmodel.errors import InputError

_CAR_KEYS = ("name", "laps", "soc", "pit_stops", "gap_s", "strategy", "plan")
_PLAN_KEYS = ("budgets", "pit_laps", "charges")


@dataclass(frozen=True)
class FixedPlan:
    """A car's fixed plan from the state on.

    Attributes:
        budgets: the energy budget of each remaining lap, in order, or one budget for all
            of them (fractions of battery capacity).
        pit_laps: 1-based numbers of the laps that start with a stop, ascending.
        charges: SoC to add at each of those stops (fractions).
    """

    budgets: tuple[float, ...]
    pit_laps: tuple[int, ...] = ()
    charges: tuple[float, ...] = ()

    def budget(self, lap_index: int) -> float:
        """The budget of the ``lap_index``-th lap from the state (0: the lap starting now).

        >>> plan = FixedPlan((0.05, 0.07))
        >>> plan.budget(0), plan.budget(1), FixedPlan((0.06,)).budget(9)
        (0.05, 0.07, 0.06)
        """
        return self.budgets[min(lap_index, len(self.budgets) - 1)]

    def charge(self, lap_number: int) -> float:
        """SoC to add at the start of 1-based lap ``lap_number`` (0: no stop)."""
        for lap, charge in zip(self.pit_laps, self.charges, strict=True):
            if lap == lap_number:
                return charge
        return 0.0


@dataclass(frozen=True)
class CarState:
    """One car at the lap start the race restarts from.

    Attributes:
        name: the car (a ``[[cars]]`` name).
        laps: laps completed.
        soc: state of charge, fraction of capacity.
        pit_stops: stops taken so far.
        gap_s: seconds behind the car ahead in the running order at the line (0 for the leader).
        strategy: what it follows from here; None: the scenario's strategy.
        plan: a fixed plan instead of a strategy.
    """

    name: str
    laps: int
    soc: float
    pit_stops: int = 0
    gap_s: float = 0.0
    strategy: str | None = None
    plan: FixedPlan | None = None


@dataclass(frozen=True)
class Restart:
    """The state laid out per car in the scenario's starting order, as the race needs it.

    Attributes:
        laps, soc, pit_stops: per car.
        start_s: when each car crosses the line at the restart, seconds on the race clock.
        grid_behind: per car, the car behind it in the running order and its gap (None when last).
    """

    laps: tuple[int, ...]
    soc: tuple[float, ...]
    pit_stops: tuple[int, ...]
    start_s: tuple[float, ...]
    grid_behind: tuple[tuple[int, float] | None, ...]


@dataclass(frozen=True)
class RaceState:
    """Every car at one lap start, in running order (the leader first)."""

    cars: tuple[CarState, ...]

    def car(self, name: str) -> CarState:
        """The state of the car called ``name``.

        Raises:
            InputError: no such car.
        """
        for c in self.cars:
            if c.name == name:
                return c
        raise InputError(f"--car: unknown car {name!r}; the race has {', '.join(c.name for c in self.cars)}")

    def restart(self, names: Sequence[str]) -> Restart:
        """Lay the state out in the starting order ``names`` (the scenario's ``[[cars]]``)."""
        order = [names.index(c.name) for c in self.cars]
        n = len(names)
        laps, soc, stops, start = [0] * n, [0.0] * n, [0] * n, [0.0] * n
        behind: list[tuple[int, float] | None] = [None] * n
        t = 0.0
        for pos, (i, c) in enumerate(zip(order, self.cars, strict=True)):
            t += c.gap_s if pos > 0 else 0.0
            laps[i], soc[i], stops[i], start[i] = c.laps, c.soc, c.pit_stops, t
            if pos + 1 < len(order):
                behind[i] = (order[pos + 1], self.cars[pos + 1].gap_s)
        return Restart(tuple(laps), tuple(soc), tuple(stops), tuple(start), tuple(behind))


def parse_state(raw: Any, names: Sequence[str], race_laps: int, reserve: float,
                source: str) -> RaceState:
    """Validate a ``[state]`` table (parsed TOML or JSON) against the scenario's cars.

    Args:
        raw: the table: ``{"cars": [{...}, ...]}`` in running order.
        names: the scenario's car names; the state must list each exactly once.
        race_laps: the race length; a car must have laps left.
        reserve: the battery reserve; no car may start below it.
        source: the file (or ``<stdin>``) for messages.

    Raises:
        InputError: naming ``source`` and the field, e.g. ``x.toml: state.cars[1].soc: ...``.
    """
    if not isinstance(raw, Mapping):
        raise InputError(f"{source}: state: must be a table with cars = [...], got {raw!r}")
    for key in raw:
        if key != "cars":
            raise InputError(f"{source}: state.{key}: unknown key, expected cars")
    cars_raw = raw.get("cars")
    if not isinstance(cars_raw, list) or not all(isinstance(c, Mapping) for c in cars_raw):
        raise InputError(f"{source}: state.cars: must be an array of tables ([[state.cars]]), got {cars_raw!r}")
    cars = tuple(_car(c, f"{source}: state.cars[{i}]", names, race_laps, reserve, first=i == 0)
                 for i, c in enumerate(cars_raw))
    seen: list[str] = []
    for i, c in enumerate(cars):
        if c.name in seen:
            raise InputError(f"{source}: state.cars[{i}].name: duplicate car, got {c.name!r}")
        seen.append(c.name)
        if i > 0 and c.laps > cars[i - 1].laps:
            raise InputError(f"{source}: state.cars[{i}].laps: a car cannot have completed more laps "
                             f"than the car ahead of it ({cars[i - 1].laps}), got {c.laps}")
    missing = [n for n in names if n not in seen]
    if missing:
        raise InputError(f"{source}: state.cars: every car needs a state, missing {', '.join(missing)}")
    return RaceState(cars)


def _car(raw: Mapping[str, Any], where: str, names: Sequence[str], race_laps: int, reserve: float,
         first: bool) -> CarState:
    for key in raw:
        if key not in _CAR_KEYS:
            raise InputError(f"{where}.{key}: unknown key, expected one of {', '.join(_CAR_KEYS)}")
    name = raw.get("name")
    if not isinstance(name, str) or name not in names:
        raise InputError(f"{where}.name: unknown car {name!r}; the race has {', '.join(names)}")
    laps = _int(raw, "laps", where, None)
    if not 0 <= laps < race_laps:
        raise InputError(f"{where}.laps: laps completed must lie in [0, {race_laps - 1}] "
                         f"(race.laps = {race_laps}), got {laps}")
    soc = _number(raw, "soc", where, None)
    if not 0.0 <= soc <= 1.0:
        raise InputError(f"{where}.soc: must lie in [0, 1], got {soc!r}")
    if soc < reserve:
        raise InputError(f"{where}.soc: below the battery reserve ({reserve!r}), got {soc!r}")
    stops = _int(raw, "pit_stops", where, 0)
    if stops < 0:
        raise InputError(f"{where}.pit_stops: must be >= 0, got {stops}")
    gap = _number(raw, "gap_s", where, 0.0)
    if first and gap != 0.0:
        raise InputError(f"{where}.gap_s: the car in front has no car ahead, must be 0, got {gap!r}")
    if not first and not gap > 0.0:
        raise InputError(f"{where}.gap_s: a car behind another must be > 0 s behind it, got {gap!r}")
    strategy = raw.get("strategy")
    if strategy is not None:
        from strategies.registry import available, is_known

        if not isinstance(strategy, str) or not is_known(strategy):
            raise InputError(f"{where}.strategy: unknown strategy {strategy!r}; known: "
                             f"{', '.join(available())} or ppo:<path>")
    plan = raw.get("plan")
    if plan is not None:
        if strategy is not None:
            raise InputError(f"{where}.plan: give a strategy or a plan, not both, got strategy {strategy!r}")
        plan = _plan(plan, f"{where}.plan", laps, race_laps)
    return CarState(name, laps, soc, stops, gap, strategy, plan)


def _plan(raw: Any, where: str, laps: int, race_laps: int) -> FixedPlan:
    if not isinstance(raw, Mapping):
        raise InputError(f"{where}: must be a table {{budgets = [...], pit_laps = [...], charges = [...]}}, got {raw!r}")
    for key in raw:
        if key not in _PLAN_KEYS:
            raise InputError(f"{where}.{key}: unknown key, expected one of {', '.join(_PLAN_KEYS)}")
    left = race_laps - laps
    budgets = _numbers(raw.get("budgets"), f"{where}.budgets", non_empty=True)
    if len(budgets) not in (1, left):
        raise InputError(f"{where}.budgets: one budget, or one per remaining lap ({left}), got {len(budgets)}")
    for b in budgets:
        if not 0.0 < b <= 1.0:
            raise InputError(f"{where}.budgets: each must lie in (0, 1], got {b!r}")
    pit_laps = raw.get("pit_laps", [])
    if not isinstance(pit_laps, list) or not all(isinstance(p, int) and not isinstance(p, bool) for p in pit_laps):
        raise InputError(f"{where}.pit_laps: must be a list of lap numbers, got {pit_laps!r}")
    if any(not laps < p <= race_laps for p in pit_laps) or sorted(set(pit_laps)) != list(pit_laps):
        raise InputError(f"{where}.pit_laps: ascending lap numbers in [{laps + 1}, {race_laps}], got {pit_laps!r}")
    charges = _numbers(raw.get("charges", []), f"{where}.charges")
    if len(charges) != len(pit_laps):
        raise InputError(f"{where}.charges: one per pit lap ({len(pit_laps)}), got {len(charges)}")
    for c in charges:
        if not 0.0 < c <= 1.0:
            raise InputError(f"{where}.charges: each must lie in (0, 1], got {c!r}")
    return FixedPlan(tuple(budgets), tuple(pit_laps), tuple(charges))


def _int(raw: Mapping[str, Any], key: str, where: str, default: int | None) -> int:
    if key not in raw:
        if default is None:
            raise InputError(f"{where}.{key}: missing")
        return default
    v = raw[key]
    if isinstance(v, bool) or not isinstance(v, int):
        raise InputError(f"{where}.{key}: must be an integer, got {v!r}")
    return v


def _number(raw: Mapping[str, Any], key: str, where: str, default: float | None) -> float:
    if key not in raw:
        if default is None:
            raise InputError(f"{where}.{key}: missing")
        return default
    v = raw[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise InputError(f"{where}.{key}: must be a finite number, got {v!r}")
    return float(v)


def _numbers(v: Any, where: str, non_empty: bool = False) -> list[float]:
    ok = isinstance(v, list) and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
    if not ok or (non_empty and not v):
        raise InputError(f"{where}: must be a {'non-empty ' if non_empty else ''}list of numbers, got {v!r}")
    if not all(math.isfinite(x) for x in v):
        raise InputError(f"{where}: must be finite numbers, got {v!r}")
    return [float(x) for x in v]


# ---------------------------------------------------------------------- files and stdin
