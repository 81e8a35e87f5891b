"""Scenario files: TOML -> validated, typed, frozen :class:`Scenario`.

A scenario is data, never code. Every key is checked against the record that holds it
(:mod:`lapmodel.config`), so an unknown key, a wrong type or a value out of range is one
clear line naming the file, the field and the value (:class:`~lapmodel.errors.InputError`,
exit status 2):

    scenarios/x.toml: race.laps: must be > 0, got -3

The schema and the bound of every number are documented in docs/scenarios.md. To add a
section, add a record with its checks in its annotations and a field of :class:`Scenario`;
the reader needs nothing else.
"""

from __future__ import annotations

import dataclasses
import json
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, TextIO

from lapmodel.charger import Charger
from lapmodel.config import (
    Checked,
    FieldError,
    at_most,
    build,
    distinct,
    fraction,
    interval,
    non_negative,
    not_empty,
    one_of,
    open_fraction,
    positive,
    read_toml,
)
from lapmodel.defaults import DEFAULT_VEHICLE
from lapmodel.errors import InputError
from racesim.state import RaceState, parse_state

MIN_CARS, MAX_CARS = 2, 20
LAP_MODELS = ("free", "surrogate", "follower", "nash", "stackelberg")
MAX_LAPS = 1000
"""A 24-hour race at Zandvoort is about 900 laps. Memory and set-up time grow with the laps
(ζ's table): 1000 laps of the paper's race take about 0.5 GB and half a minute."""
MAX_LAP_TIME_SIGMA_S = 5.0
"""A driver's lap-to-lap scatter is tenths of a second; 5 s already models an incident
every lap, and far beyond it a lap time could come out negative."""
MAX_GAP_S = 60.0
"""A start gap or its jitter beyond a minute is no longer a rolling start."""
MAX_RACES = 100_000
"""Races per pair of a tournament: 1e5 gives a win rate to ±0.3 % (95 %)."""


def _known_strategy(v: Any) -> str | None:
    from strategies.registry import available, is_known

    return None if is_known(v) else f"unknown strategy; known: {', '.join(available())} or ppo:<path>"


def _strategy_list(v: Any) -> str | None:
    if not v:
        return "must name at least one strategy"
    for s in v:
        problem = _known_strategy(s)
        if problem:
            return f"{s!r}: {problem}"
    return None


@dataclass(frozen=True)
class RaceSpec(Checked):
    """``[race]``: where, with what, how long, and the seed of all randomness."""

    track: Annotated[str, not_empty]
    laps: Annotated[int, positive, at_most(MAX_LAPS)]
    vehicle: str = DEFAULT_VEHICLE
    seed: Annotated[int, non_negative] = 0
    lap_model: Annotated[str, one_of(*LAP_MODELS)] = "free"
    """"free" (the frontier, no interaction), "surrogate", "follower", "nash" or "stackelberg"
    (racesim/lap_models.py)."""


@dataclass(frozen=True)
class NoiseSpec(Checked):
    """``[noise]``: absent means a deterministic race."""

    lap_time_sigma_s: Annotated[float, non_negative, at_most(MAX_LAP_TIME_SIGMA_S)] = 0.0
    """Standard deviation of a car's lap time around the lap model's, per car-lap."""
    start_gap_jitter_s: Annotated[float, non_negative, at_most(MAX_GAP_S)] = 0.0
    """Standard deviation of each start gap around the scenario's."""


@dataclass(frozen=True)
class ChargerSpec(Charger):
    """``[chargers]``: the pit lane's charger bank; every charger is the same
    :class:`~lapmodel.charger.Charger` (its fields, defaults and bounds; docs/sources.md
    section 3)."""

    count: Annotated[int, positive, at_most(MAX_CARS)] = 1
    """More chargers than cars are never used."""


@dataclass(frozen=True)
class ConstantsSpec(Checked):
    """``[constants]``: what the paper leaves open, each with the reason for its default."""

    interaction_horizon_s: Annotated[float, non_negative, at_most(MAX_GAP_S)] = 2.0
    """Closer than this at the line, a car races the car ahead; beyond it, free air.
    The slipstream has effectively vanished by 1-1.5 s (docs/sources.md section 4,
    l_d = 20 m) and the numerical cut-off there is a 2 s gap."""
    battery_reserve: Annotated[float, interval(0.0, 1.0, hi_open=True)] = 0.05
    """A car whose battery would end a lap below this retires. The usable SoC window
    starts at 5 % (docs/sources.md section 2, rated E)."""
    energy_min: Annotated[float, open_fraction] = 0.03
    """A leader's smallest budget per lap, ΔE_b,min = 3 % (de Vries et al., Sec. V-B)."""
    energy_max: Annotated[float, open_fraction] = 0.09
    """A leader's largest budget per lap, ΔE_b,max = 9 % (de Vries et al., Sec. V-B)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.energy_min > self.energy_max:
            raise FieldError("energy_min", f"must be <= energy_max ({self.energy_max!r})", self.energy_min)


@dataclass(frozen=True)
class CarSpec(Checked):
    """One ``[[cars]]`` entry, in starting order (the first car leads)."""

    name: Annotated[str, not_empty]
    strategy: Annotated[str, _known_strategy]
    soc: Annotated[float, fraction] = 1.0
    start_gap_s: Annotated[float, non_negative, at_most(MAX_GAP_S)] = 0.0
    """Seconds behind the car ahead as the rolling start crosses the line."""
    vehicle: str | None = None
    """None: the race's vehicle."""


@dataclass(frozen=True)
class TournamentSpec(Checked):
    """``[tournament]``: which strategies meet, and how often by default."""

    strategies: Annotated[tuple[str, ...], _strategy_list, distinct]
    races: Annotated[int, positive, at_most(MAX_RACES)] = 100


@dataclass(frozen=True)
class Scenario(Checked):
    """A whole validated scenario file."""

    race: RaceSpec
    cars: tuple[CarSpec, ...]
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    chargers: ChargerSpec = field(default_factory=ChargerSpec)
    constants: ConstantsSpec = field(default_factory=ConstantsSpec)
    tournament: TournamentSpec | None = None
    state: RaceState | None = None
    """A mid-race moment to restart from (racesim/state.py); None: the start."""
    source: str = "<dict>"
    """The file it came from, for messages."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if not MIN_CARS <= len(self.cars) <= MAX_CARS:
            raise FieldError("cars", f"a race needs {MIN_CARS} to {MAX_CARS} cars", len(self.cars))
        names = [c.name for c in self.cars]
        for i, n in enumerate(names):
            if n in names[:i]:
                raise FieldError(f"cars[{i}].name", "duplicate name", n)

    def with_seed(self, seed: int) -> Scenario:
        """The same scenario with another seed."""
        return dataclasses.replace(self, race=dataclasses.replace(self.race, seed=int(seed)))

    def with_strategies(self, strategies: tuple[str, ...]) -> Scenario:
        """The same scenario with the cars' strategies replaced, seat by seat."""
        cars = tuple(dataclasses.replace(c, strategy=s) for c, s in zip(self.cars, strategies, strict=True))
        return dataclasses.replace(self, cars=cars)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file.

    Paths in it (a circuit's or a car's TOML, a ``ppo:`` policy) resolve from the scenario
    file's directory, then from the installed packages (:func:`resolve_path`), as in a Cargo
    or Compose file: a scenario runs the same from any working directory.

    Raises:
        InputError: the file is missing, is not TOML, or any field is wrong.
    """
    p = Path(path)
    scenario = scenario_from_dict(read_toml(p, str(p), "scenario"), source=str(p))
    return _with_resolved_paths(scenario, p.parent)


_PACKAGE_ROOT = Path(__file__).resolve().parents[1]
"""Where the ``lapmodel``, ``racesim`` and ``strategies`` packages are installed (their data
is named from here: ``lapmodel/data/tracks/spa.toml``, ``strategies/ppo/data/NAME``)."""


def resolve_path(value: str, base: Path) -> str:
    """A scenario's value with any path in it made absolute.

    A circuit or car given by name, or a strategy by name, is returned as it is. A path
    (``x.toml``, ``dir/x``, ``ppo:dir/x``) is looked up relative to ``base`` (the scenario's
    directory), then to the installed packages; the first that exists is returned absolute.
    A path found in neither place resolves from ``base``, so its error names where it was
    looked for. A policy's path exists when its ``.json`` sidecar does; a shipped policy
    (``ppo:strategies/ppo/data/NAME``, not beside the scenario) stays as written, since its
    loader finds the package's copy from any directory and results name it by that text.
    """
    prefix = "ppo:" if value.startswith("ppo:") else ""
    path, _, option = value[len(prefix):].partition("?")
    is_path = bool(path) if prefix else (path.endswith(".toml") or "/" in path)
    if not is_path or Path(path).is_absolute():
        return value
    found = base.resolve() / path
    for root in (base.resolve(), _PACKAGE_ROOT):
        candidate = root / path
        stem = candidate.with_suffix("") if candidate.suffix in (".safetensors", ".json") else candidate
        if candidate.is_file() or (prefix and stem.with_suffix(".json").is_file()):
            if prefix and root == _PACKAGE_ROOT:
                return value  # a shipped policy: its loader finds it from anywhere, and its name stays short
            found = candidate
            break
    return f"{prefix}{found}{'?' + option if option else ''}"


def _with_resolved_paths(scenario: Scenario, base: Path) -> Scenario:
    """The scenario with its circuit, cars and policies resolved by :func:`resolve_path`."""
    race = scenario.race
    race = dataclasses.replace(race, track=resolve_path(race.track, base), vehicle=resolve_path(race.vehicle, base))
    cars = tuple(dataclasses.replace(c, strategy=resolve_path(c.strategy, base),
                                     vehicle=None if c.vehicle is None else resolve_path(c.vehicle, base))
                 for c in scenario.cars)
    tournament = scenario.tournament
    if tournament is not None:
        tournament = dataclasses.replace(tournament, strategies=tuple(resolve_path(v, base)
                                                                      for v in tournament.strategies))
    return dataclasses.replace(scenario, race=race, cars=cars, tournament=tournament)


def scenario_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a scenario given as nested dicts (the parsed TOML).

    Raises:
        InputError: naming ``source`` and the field, e.g. ``x.toml: cars[1].soc: ...``.
    """
    if not isinstance(data, Mapping):
        raise InputError(f"{source}: must be a table of sections, got {data!r}")
    table = {k: v for k, v in data.items() if k != "state"}
    scenario = build(Scenario, table, source, given={"source": source})
    if "state" in data:  # a race from a mid-race moment (racesim/state.py)
        state = parse_state(data["state"], [car.name for car in scenario.cars], scenario.race.laps,
                            scenario.constants.battery_reserve, source)
        scenario = dataclasses.replace(scenario, state=state)
    return scenario


def load_state_scenario(arg: str, scenario_path: str | None, stdin: TextIO) -> Scenario:
    """The scenario with a state that ``racesim advise STATE`` names.

    Args:
        arg: a scenario TOML with a ``[state]`` section, a ``.json`` state file, or ``-``
            (JSON on ``stdin``).
        scenario_path: the scenario of a JSON state (overrides its ``"scenario"``), or for
            a TOML ``arg`` None.
        stdin: where ``-`` reads from.

    JSON: ``{"scenario": "scenarios/zandvoort-45.toml", "state": {"cars": [...]}}``; the
    scenario path is relative to the working directory, and the state replaces any
    ``[state]`` the scenario has.

    Raises:
        InputError: an unreadable file, bad JSON, a missing scenario or state, a bad field.
    """
    if arg != "-" and not arg.endswith(".json"):
        if scenario_path is not None:
            raise InputError(f"--scenario: only for a JSON state, but {arg} is a scenario file")
        scenario = load_scenario(arg)
        if scenario.state is None:
            raise InputError(f"{arg}: state: missing section; advise needs a mid-race state ([[state.cars]])")
        return scenario
    source = "<stdin>" if arg == "-" else arg
    try:
        text = stdin.read() if arg == "-" else Path(arg).read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{source}: cannot read state: {exc.strerror or exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{source}: not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise InputError(f"{source}: must be a JSON object with \"state\" (and \"scenario\"), got {data!r}")
    for key in data:
        if key not in ("scenario", "state"):
            raise InputError(f"{source}: {key}: unknown key, expected scenario, state")
    path = scenario_path if scenario_path is not None else data.get("scenario")
    if not isinstance(path, str):
        raise InputError(f"{source}: scenario: missing; name the scenario file in the JSON or with --scenario")
    if "state" not in data:
        raise InputError(f"{source}: state: missing")
    scenario = load_scenario(path)
    c = scenario.constants
    state = parse_state(data["state"], [car.name for car in scenario.cars], scenario.race.laps,
                        c.battery_reserve, source)
    return dataclasses.replace(scenario, state=state)


def scenario_as_run(path: str | Path, seed: int) -> str:
    """The scenario file's text with the seed the race ran with, so the run can be repeated.

    The ``seed`` line of ``[race]`` changes (it is added if the file has none), and every
    path the scenario names is written absolute (:func:`resolve_path`), so the copy reruns
    from any directory; comments and layout stay as written.
    """
    text = Path(path).read_text(encoding="utf-8")
    lines = _absolute_paths(text, Path(path).parent).splitlines(keepends=True)
    table, start = None, None
    for i, line in enumerate(lines):
        header = re.match(r"\s*\[([^\[\]]+)\]\s*(#.*)?$", line)
        if header:
            table = header.group(1).strip()
            if table == "race":
                start = i
            continue
        if table == "race" and re.match(r"\s*seed\s*=", line):
            lines[i] = re.sub(r"(\s*seed\s*=\s*)[^#\n]*?(\s*(#.*)?)$", lambda m: f"{m.group(1)}{seed}{m.group(2)}",
                              line.rstrip("\n")) + "\n"
            return "".join(lines)
    if start is None:
        return "".join(lines) + f"\n[race]\nseed = {seed}\n"
    lines.insert(start + 1, f"seed = {seed}\n")
    return "".join(lines)


def _absolute_paths(text: str, base: Path) -> str:
    """``text`` with each quoted path value of ``[race]``, ``[[cars]]`` and ``[tournament]``
    replaced by its absolute form (TOML basic strings; a path with quotes stays as written)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return text  # the race ran from this file, so it parses; nothing to do otherwise
    values = [data.get("race", {}).get(k) for k in ("track", "vehicle")]
    for car in data.get("cars", []):
        values += [car.get("strategy"), car.get("vehicle")]
    values += list(data.get("tournament", {}).get("strategies", []))
    for value in {v for v in values if isinstance(v, str)}:
        absolute = resolve_path(value, base)
        if absolute != value and '"' not in value and "\\" not in absolute:
            text = text.replace(json.dumps(value), json.dumps(absolute))
    return text
