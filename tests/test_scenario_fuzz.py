"""Fuzzing the scenario and state loaders: random and mutated scenario files (from the shipped
ones) go through `racesim run` and the state loader; the outcome is a race or one line with
exit status 2, never a traceback.

Examples are derandomised (the same ones every run) and few, so the test is repeatable and
runs in the default suite in well under a minute.
"""

from __future__ import annotations

import copy
import io
import json
import math
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lapmodel.errors import InputError
from racesim.cli import main
from racesim.scenario import load_state_scenario

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = {p.name: tomllib.loads(p.read_text(encoding="utf-8"))
           for p in sorted((ROOT / "scenarios").glob("*.toml"))
           if "[tournament]" not in p.read_text(encoding="utf-8") and p.name != "train.toml"}
MAX_LAPS = 60
"""Longer races are cut to this: a race is milliseconds, but the fuzz runs many."""
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(doc: dict[str, Any]) -> str:
    """A small TOML writer: top-level tables and arrays of tables, values inline."""
    lines = [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in doc.items()
             if not isinstance(v, dict) and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))]
    for key, value in doc.items():
        if isinstance(value, dict):
            lines.append(f"[{json.dumps(key)}]")
            lines += [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in value.items()]
        elif isinstance(value, list) and value and all(isinstance(x, dict) for x in value):
            for item in value:
                lines.append(f"[[{json.dumps(key)}]]")
                lines += [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in item.items()]
    return "\n".join(lines) + "\n"


scalars = st.one_of(
    st.integers(min_value=-3, max_value=50), st.sampled_from([0, -1, 2**31, 2**63 - 1, -(2**63)]),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, -0.0, 1e-300, 1e300, 0.5, 1.5]),
    st.booleans(), st.text(max_size=12), st.sampled_from(["zeta", "draft", "free", "surrogate", "ppo:x", ""]),
)
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                        st.dictionaries(st.text(max_size=6), inner, max_size=3)),
                      max_leaves=6)


def _paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path to a value in a nested dict/list document."""
    out = [prefix] if prefix else []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, (*prefix, i))
    return out


def _set(doc: Any, path: tuple, value: Any, delete: bool) -> None:
    node = doc
    for step in path[:-1]:
        node = node[step]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value


@st.composite
def mutated_scenarios(draw) -> dict[str, Any]:
    """A shipped scenario with a few values replaced, removed or added."""
    doc = copy.deepcopy(SHIPPED[draw(st.sampled_from(sorted(SHIPPED)))])
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        action = draw(st.sampled_from(["replace", "delete", "add"]))
        if action == "add" or not paths:
            table = draw(st.sampled_from([k for k, v in doc.items() if isinstance(v, dict)] or [None]))
            target = doc if table is None else doc[table]
            target[draw(st.text(min_size=1, max_size=8))] = draw(values)
            continue
        path = draw(st.sampled_from(paths))
        _set(doc, path, draw(values), delete=action == "delete")
    return doc


def _bounded(doc: dict[str, Any]) -> dict[str, Any]:
    """Keep each race short and off the exact game (its solves take minutes)."""
    race = doc.get("race")
    if isinstance(race, dict):
        if isinstance(race.get("laps"), int) and not isinstance(race["laps"], bool) and race["laps"] > MAX_LAPS:
            race["laps"] = 3
        if race.get("lap_model") == "nash":
            race["lap_model"] = "free"
    return doc


def _one_line_or_race(argv: list[str], capsys) -> None:
    rc = main(argv)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    if rc != 0:
        assert rc == 2, err
        assert err.startswith("racesim: error: ") and err.count("\n") == 1, err


@SETTINGS
@given(doc=mutated_scenarios())
def test_a_mutated_scenario_runs_or_is_one_line_and_exit_2(doc, tmp_path_factory, capsys):
    d = tmp_path_factory.mktemp("fuzz")
    path = d / "s.toml"
    try:
        path.write_text(to_toml(_bounded(doc)), encoding="utf-8")
    except TypeError:  # a value TOML cannot hold (None); not a scenario file
        return
    _one_line_or_race(["run", str(path), "--out", str(d / "out"), "--json"], capsys)


@SETTINGS
@given(data=st.one_of(st.text(max_size=200).map(str.encode), st.binary(max_size=200)))
def test_random_text_as_a_scenario_is_one_line_and_exit_2(data, tmp_path_factory, capsys):
    d = tmp_path_factory.mktemp("fuzz")
    path = d / "s.toml"
    path.write_bytes(data)
    _one_line_or_race(["run", str(path), "--out", str(d / "out"), "--json"], capsys)


STATE = SHIPPED["state-example.toml"]["state"]


@SETTINGS
@given(state=st.builds(lambda s: s, st.just(STATE)).flatmap(
    lambda s: st.tuples(st.just(s), st.lists(st.tuples(st.sampled_from(_paths(s)), values,
                                                       st.booleans()), min_size=1, max_size=3))))
def test_a_mutated_json_state_loads_or_is_an_input_error(state, tmp_path_factory):
    base, edits = state
    doc = copy.deepcopy(base)
    for path, value, delete in edits:
        try:
            _set(doc, path, value, delete)
        except (KeyError, IndexError, TypeError):
            continue  # an earlier edit removed the way there
    d = tmp_path_factory.mktemp("fuzz")
    f = d / "state.json"
    f.write_text(json.dumps({"scenario": str(ROOT / "scenarios/state-example.toml"), "state": doc}))
    try:
        load_state_scenario(str(f), None, io.StringIO())
    except InputError as exc:
        assert "\n" not in str(exc)


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_the_toml_writer_round_trips_the_shipped_scenarios(name):
    assert tomllib.loads(to_toml(SHIPPED[name])) == SHIPPED[name]
