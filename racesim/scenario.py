"""Scenario files: TOML -> validated, typed, frozen :class:`Scenario`.

A scenario is data, never code. Every key is checked against the dataclass that holds it,
so an unknown key, a wrong type or a value out of range is one clear line naming the
file, the field and the value (:class:`~lapmodel.errors.InputError`, exit status 2):

    scenarios/x.toml: race.laps: must be > 0, got -3

The schema is documented in docs/scenarios.md. To add a section (e.g. the mid-race
``[state]`` of the advise command), add a frozen dataclass, its checks and one entry in
``_SECTIONS``; the parser needs nothing else.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from lapmodel.errors import InputError
from racesim.state import RaceState, parse_state


@dataclass(frozen=True)
class RaceSpec:
    """``[race]``: where, with what, how long, and the seed of all randomness."""

    track: str
    laps: int
    vehicle: str = "inmotion"
    seed: int = 0
    lap_model: str = "free"
    """"free" (the frontier, no interaction), "surrogate" or "nash" (racesim/lap_models.py)."""


@dataclass(frozen=True)
class NoiseSpec:
    """``[noise]``: absent means a deterministic race."""

    lap_time_sigma_s: float = 0.0
    """Standard deviation of a car's lap time around the lap model's, per car-lap."""
    start_gap_jitter_s: float = 0.0
    """Standard deviation of each start gap around the scenario's."""


@dataclass(frozen=True)
class ChargerSpec:
    """``[chargers]``: the pit lane's charger bank and its curve (physical-parameters.md section 3)."""

    count: int = 1
    power_kw: float = 322.0  # InMotion peak charging power (ecmweb.com, autoweek.nl), S
    taper_soc: float = 0.80  # InMotion data flat to 80 % SoC, S/D
    p_min_frac: float = 0.10  # floor of the taper, E: keeps the time to 100 % finite
    efficiency: float = 0.95  # charger output to cell, E: typical DC fast charging
    overhead_s: float = 10.0  # plug-in and ramp-up per stop, E: 3:48 predicted vs 3:56 measured


@dataclass(frozen=True)
class ConstantsSpec:
    """``[constants]``: what the paper leaves open, each with the reason for its default."""

    interaction_horizon_s: float = 2.0
    """Closer than this at the line, a car races the car ahead; beyond it, free air.
    The slipstream has effectively vanished by 1-1.5 s (physical-parameters.md section 4,
    l_d = 20 m) and the numerical cut-off there is a 2 s gap."""
    battery_reserve: float = 0.05
    """A car whose battery would end a lap below this retires. The usable SoC window
    starts at 5 % (physical-parameters.md section 2, rated E)."""
    energy_min: float = 0.03
    """A leader's smallest budget per lap, ΔE_b,min = 3 % (de Vries et al., Sec. V-B)."""
    energy_max: float = 0.09
    """A leader's largest budget per lap, ΔE_b,max = 9 % (de Vries et al., Sec. V-B)."""
    k_pos: float = 10.0
    """Sharpness of Δp = tanh(k_pos t_gap) in the observation (eq. 5), 1/s. The paper gives
    no value; 10 /s makes |Δp| > 0.99 beyond a quarter second, i.e. two car lengths."""


@dataclass(frozen=True)
class CarSpec:
    """One ``[[cars]]`` entry, in starting order (the first car leads)."""

    name: str
    strategy: str
    soc: float = 1.0
    start_gap_s: float = 0.0
    """Seconds behind the car ahead as the rolling start crosses the line."""
    vehicle: str | None = None
    """None: the race's vehicle."""


@dataclass(frozen=True)
class TournamentSpec:
    """``[tournament]``: which strategies meet, and how often by default."""

    strategies: tuple[str, ...]
    races: int = 100


@dataclass(frozen=True)
class Scenario:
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

    def with_seed(self, seed: int) -> Scenario:
        """The same scenario with another seed."""
        return dataclasses.replace(self, race=dataclasses.replace(self.race, seed=int(seed)))

    def with_strategies(self, strategies: tuple[str, ...]) -> Scenario:
        """The same scenario with the cars' strategies replaced, seat by seat."""
        cars = tuple(dataclasses.replace(c, strategy=s) for c, s in zip(self.cars, strategies, strict=True))
        return dataclasses.replace(self, cars=cars)


MIN_CARS, MAX_CARS = 2, 20
LAP_MODELS = ("free", "surrogate", "nash")

Check = Callable[[Any], str | None]
"""A value check: None if fine, else the problem (``"must be > 0"``)."""


def _positive(v: Any) -> str | None:
    return None if v > 0 else "must be > 0"


def _non_negative(v: Any) -> str | None:
    return None if v >= 0 else "must be >= 0"


def _fraction(v: Any) -> str | None:
    return None if 0.0 <= v <= 1.0 else "must lie in [0, 1]"


def _open_fraction(v: Any) -> str | None:
    return None if 0.0 < v <= 1.0 else "must lie in (0, 1]"


def _reserve(v: Any) -> str | None:
    return None if 0.0 <= v < 1.0 else "must lie in [0, 1)"


def _name(v: Any) -> str | None:
    return None if v.strip() else "must not be empty"


def _lap_model(v: Any) -> str | None:
    return None if v in LAP_MODELS else f"must be one of {', '.join(LAP_MODELS)}"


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


# Per section: the dataclass and the checks of its fields.
_SECTIONS: dict[str, tuple[type, dict[str, Check]]] = {
    "race": (RaceSpec, {"track": _name, "laps": _positive, "seed": _non_negative, "lap_model": _lap_model}),
    "noise": (NoiseSpec, {"lap_time_sigma_s": _non_negative, "start_gap_jitter_s": _non_negative}),
    "chargers": (ChargerSpec, {"count": _positive, "power_kw": _positive, "taper_soc": _open_fraction,
                               "p_min_frac": _open_fraction, "efficiency": _open_fraction,
                               "overhead_s": _non_negative}),
    "constants": (ConstantsSpec, {"interaction_horizon_s": _non_negative, "battery_reserve": _reserve,
                                  "energy_min": _open_fraction, "energy_max": _open_fraction,
                                  "k_pos": _positive}),
    "tournament": (TournamentSpec, {"strategies": _strategy_list, "races": _positive}),
}
_CAR_CHECKS: dict[str, Check] = {"name": _name, "strategy": _known_strategy, "soc": _fraction,
                                 "start_gap_s": _non_negative}
_REQUIRED_SECTIONS = ("race",)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file.

    Raises:
        InputError: the file is missing, is not TOML, or any field is wrong.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{p}: cannot read scenario: {exc.strerror or exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{p}: not valid TOML: {exc}") from None
    return scenario_from_dict(data, source=str(p))


def scenario_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a scenario given as nested dicts (the parsed TOML).

    Raises:
        InputError: naming ``source`` and the field, e.g. ``x.toml: cars[1].soc: ...``.
    """
    known = set(_SECTIONS) | {"cars", "state"}
    for key in data:
        if key not in known:
            raise InputError(f"{source}: {key}: unknown section, expected one of {', '.join(sorted(known))}")
    for key in _REQUIRED_SECTIONS:
        if key not in data:
            raise InputError(f"{source}: {key}: missing section")
    parts = {name: _section(data, name, cls, checks, source)
             for name, (cls, checks) in _SECTIONS.items() if name in data}
    cars = _cars(data.get("cars"), source)
    c = parts.get("constants")
    if c is not None and c.energy_min > c.energy_max:
        raise InputError(f"{source}: constants.energy_min: must be <= energy_max ({c.energy_max!r}), "
                         f"got {c.energy_min!r}")
    if "state" in data:  # a race from a mid-race moment (racesim/state.py)
        parts["state"] = parse_state(data["state"], [car.name for car in cars], parts["race"].laps,
                                     (c or ConstantsSpec()).battery_reserve, source)
    return Scenario(cars=cars, source=source, **parts)


def _section(data: Mapping[str, Any], name: str, cls: type, checks: dict[str, Check], source: str) -> Any:
    table = data[name]
    if not isinstance(table, Mapping):
        raise InputError(f"{source}: {name}: must be a table, got {table!r}")
    return _build(cls, table, checks, name, source)


def _cars(raw: Any, source: str) -> tuple[CarSpec, ...]:
    if not isinstance(raw, list) or not all(isinstance(c, Mapping) for c in raw):
        raise InputError(f"{source}: cars: must be an array of tables ([[cars]]), got {raw!r}")
    if not MIN_CARS <= len(raw) <= MAX_CARS:
        raise InputError(f"{source}: cars: a race needs {MIN_CARS} to {MAX_CARS} cars, got {len(raw)}")
    cars = tuple(_build(CarSpec, c, _CAR_CHECKS, f"cars[{i}]", source) for i, c in enumerate(raw))
    names = [c.name for c in cars]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise InputError(f"{source}: cars[{i}].name: duplicate name, got {n!r}")
    return cars


def _build(cls: type, table: Mapping[str, Any], checks: dict[str, Check], where: str, source: str) -> Any:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in table:
        if key not in fields:
            raise InputError(f"{source}: {where}.{key}: unknown key, expected one of {', '.join(fields)}")
    values = {}
    for name, f in fields.items():
        if name not in table:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise InputError(f"{source}: {where}.{name}: missing")
            continue
        value = _coerce(table[name], str(f.type), f"{source}: {where}.{name}")
        problem = checks.get(name, lambda v: None)(value)
        if problem:
            raise InputError(f"{source}: {where}.{name}: {problem}, got {table[name]!r}")
        values[name] = value
    return cls(**values)


def _coerce(value: Any, annotation: str, where: str) -> Any:
    """Check the TOML value against the field's annotation (a string, as annotations are lazy)."""
    kind = annotation.replace(" | None", "")
    ok = {
        "int": isinstance(value, int) and not isinstance(value, bool),
        "float": isinstance(value, int | float) and not isinstance(value, bool),
        "str": isinstance(value, str),
        "tuple[str, ...]": isinstance(value, list) and all(isinstance(v, str) for v in value),
    }.get(kind)
    if ok is None:
        raise TypeError(f"scenario field type {annotation!r} has no parser")  # a bug, not user input
    if not ok:
        raise InputError(f"{where}: must be {_KIND_WORDS[kind]}, got {value!r}")
    if kind == "float":
        value = float(value)
        if not math.isfinite(value):
            raise InputError(f"{where}: must be finite, got {value!r}")
    if kind == "tuple[str, ...]":
        value = tuple(value)
    return value


_KIND_WORDS = {"int": "an integer", "float": "a number", "str": "a string",
               "tuple[str, ...]": "a list of strings"}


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

    Only the ``seed`` line of ``[race]`` changes (it is added if the file has none); comments
    and layout stay as written.
    """
    lines = Path(path).read_text(encoding="utf-8").splitlines(keepends=True)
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
