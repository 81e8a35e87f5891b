"""Races from a mid-race state: the [state] section, its JSON form, its checks, the restart."""

from __future__ import annotations

import copy
import io
import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from racesim_fixtures import synthetic_frontier

from lapmodel.errors import InputError
from racesim.fixed_plans import ForcedFirstLap, LapChoice, PlanStrategy
from racesim.race import Race, make_strategies, prepare
from racesim.scenario import load_state_scenario, scenario_from_dict
from strategies.base import Observation


def _data(state_cars: list[dict], laps: int = 10, sigma: float = 0.0) -> dict:
    return {
        "race": {"track": "zandvoort", "laps": laps, "seed": 4},
        "noise": {"lap_time_sigma_s": sigma},
        "chargers": {"count": 2},
        "cars": [{"name": "A", "strategy": "zeta"}, {"name": "B", "strategy": "zeta", "start_gap_s": 0.5}],
        "state": {"cars": state_cars},
    }


STATE = [{"name": "B", "laps": 6, "soc": 0.40, "pit_stops": 1},
         {"name": "A", "laps": 6, "soc": 0.30, "pit_stops": 2, "gap_s": 1.5}]


def _setup(data: dict):
    return prepare(scenario_from_dict(data, "t.toml"), frontier=synthetic_frontier(), capacity_kwh=29.2)


def test_state_parses_in_running_order_and_lays_out_the_restart():
    sc = scenario_from_dict(_data(STATE), "t.toml")
    assert [c.name for c in sc.state.cars] == ["B", "A"]
    r = sc.state.restart(["A", "B"])  # the scenario's starting order
    assert r.laps == (6, 6) and r.soc == (0.30, 0.40) and r.pit_stops == (2, 1)
    assert r.start_s == (1.5, 0.0)
    assert r.grid_behind == (None, (0, 1.5))


def test_race_restarts_from_the_state():
    setup = _setup(_data(STATE))
    log = Race(setup, make_strategies(setup.scenario), seed=1).run()
    laps = log.lap_table().to_pylist()
    first = {r["car"]: r for r in laps if r["lap"] == 7}
    assert first["A"]["soc_start"] == 0.30 and first["B"]["soc_start"] == 0.40
    assert first["A"]["start_s"] == 1.5 and first["B"]["start_s"] == 0.0
    assert min(r["lap"] for r in laps) == 7 and max(r["lap"] for r in laps) == 10
    cars = {c["name"]: c for c in log.cars}
    assert all(c["status"] == "finished" and c["laps"] == 10 for c in cars.values())
    assert cars["A"]["pit_stops"] >= 2 and cars["B"]["pit_stops"] >= 1  # counted on from the state


def test_race_from_a_state_is_reproducible():
    setup = _setup(_data(STATE, sigma=0.2))
    a = Race(setup, make_strategies(setup.scenario), seed=9).run().lap_table()
    b = Race(setup, make_strategies(setup.scenario), seed=9).run().lap_table()
    c = Race(setup, make_strategies(setup.scenario), seed=10).run().lap_table()
    assert a.equals(b) and not a.equals(c)


def test_plan_is_driven_lap_by_lap():
    cars = copy.deepcopy(STATE)
    cars[1]["plan"] = {"budgets": [0.05, 0.06, 0.07, 0.05], "pit_laps": [8], "charges": [0.25]}
    setup = _setup(_data(cars))
    strategies = make_strategies(setup.scenario)
    assert isinstance(strategies[0], PlanStrategy)
    laps = [r for r in Race(setup, strategies, seed=1).run().lap_table().to_pylist() if r["car"] == "A"]
    assert [r["budget"] for r in laps] == pytest.approx([0.05, 0.06, 0.07, 0.05])
    assert [r["pitted"] for r in laps] == [False, True, False, False]
    assert laps[1]["energy_charged"] == pytest.approx(0.25)


def test_forced_first_lap_then_the_strategy():
    setup = _setup(_data(STATE))
    base = [r for r in Race(setup, make_strategies(setup.scenario), 1).run().lap_table().to_pylist()
            if r["car"] == "A"]
    strategies = make_strategies(setup.scenario)
    strategies[0] = ForcedFirstLap(strategies[0], LapChoice(0.08, None, True, 0.33))
    forced = [r for r in Race(setup, strategies, 1).run().lap_table().to_pylist() if r["car"] == "A"]
    assert forced[0]["pitted"] and forced[0]["energy_charged"] == pytest.approx(0.33)
    assert forced[0]["budget"] == pytest.approx(0.08)
    assert base[0]["budget"] != pytest.approx(0.08)
    assert forced[1]["pit_threshold_delta"] == 0.0  # ζ's own decisions from the second lap on


@pytest.mark.parametrize("change, field, words", [
    ({"soc": 1.2}, "state.cars[0].soc", "must lie in [0, 1], got 1.2"),
    ({"soc": -0.1}, "state.cars[0].soc", "got -0.1"),
    ({"soc": 0.02}, "state.cars[0].soc", "below the battery reserve (0.05), got 0.02"),
    ({"laps": 10}, "state.cars[0].laps", "got 10"),
    ({"laps": 11}, "state.cars[0].laps", "got 11"),
    ({"pit_stops": -1}, "state.cars[0].pit_stops", "must be >= 0, got -1"),
    ({"name": "Z"}, "state.cars[0].name", "unknown car 'Z'"),
    ({"gap_s": 0.4}, "state.cars[0].gap_s", "must be 0, got 0.4"),
    ({"laps": "six"}, "state.cars[0].laps", "must be an integer, got 'six'"),
    ({"strategy": "nope"}, "state.cars[0].strategy", "unknown strategy 'nope'"),
    ({"colour": "red"}, "state.cars[0].colour", "unknown key"),
    ({"plan": {"budgets": [0.05, 0.06]}}, "state.cars[0].plan.budgets", "one per remaining lap (4), got 2"),
    ({"plan": {"budgets": [0.05], "pit_laps": [5], "charges": [0.2]}}, "state.cars[0].plan.pit_laps",
     "in [7, 10], got [5]"),
    ({"plan": {"budgets": [0.05], "pit_laps": [8]}}, "state.cars[0].plan.charges", "one per pit lap (1), got 0"),
])
def test_bad_state_is_one_clear_line(change, field, words):
    cars = copy.deepcopy(STATE)
    cars[0].update(change)
    with pytest.raises(InputError) as err:
        scenario_from_dict(_data(cars), "t.toml")
    msg = str(err.value)
    assert msg.startswith(f"t.toml: {field}:") and words in msg and "\n" not in msg


@pytest.mark.parametrize("cars, field, words", [
    ([STATE[0]], "state.cars", "missing A"),
    ([STATE[0], STATE[0]], "state.cars[1].gap_s", "must be > 0 s behind it"),
    ([STATE[0], {**STATE[0], "gap_s": 1.0}], "state.cars[1].name", "duplicate car, got 'B'"),
    ([STATE[0], {**STATE[1], "laps": 7}], "state.cars[1].laps", "more laps than the car ahead of it (6), got 7"),
])
def test_bad_state_across_cars(cars, field, words):
    with pytest.raises(InputError) as err:
        scenario_from_dict(_data(cars), "t.toml")
    assert str(err.value).startswith(f"t.toml: {field}:") and words in str(err.value)


def test_json_state_on_stdin_names_its_scenario(tmp_path):
    path = tmp_path / "race.toml"
    path.write_text('[race]\ntrack = "zandvoort"\nlaps = 10\n[[cars]]\nname = "A"\nstrategy = "zeta"\n'
                    '[[cars]]\nname = "B"\nstrategy = "draft"\nstart_gap_s = 0.5\n', encoding="utf-8")
    text = json.dumps({"scenario": str(path), "state": {"cars": STATE}})
    sc = load_state_scenario("-", None, io.StringIO(text))
    assert sc.state.car("A").pit_stops == 2 and sc.source == str(path)
    other = tmp_path / "other.toml"
    other.write_text(path.read_text().replace("laps = 10", "laps = 12"), encoding="utf-8")
    sc2 = load_state_scenario("-", str(other), io.StringIO(text))  # --scenario wins
    assert sc2.race.laps == 12


@pytest.mark.parametrize("text, words", [
    ("{not json", "<stdin>: not valid JSON"),
    ('{"state": {"cars": []}}', "<stdin>: scenario: missing"),
    ('[1, 2]', "<stdin>: must be a JSON object"),
    ('{"scenario": "x.toml", "state": {}, "extra": 1}', "<stdin>: extra: unknown key"),
])
def test_bad_json_state(text, words):
    with pytest.raises(InputError) as err:
        load_state_scenario("-", None, io.StringIO(text))
    assert str(err.value).startswith(words)


@settings(max_examples=200, deadline=None)
@given(soc=st.floats(0.05, 1.0), threshold=st.floats(0.0, 1.0), ref_charge=st.floats(0.0, 1.0),
       pit=st.booleans(), charge=st.floats(0.01, 1.0), energy=st.floats(0.03, 0.09))
def test_a_forced_choice_is_what_the_race_rule_does(soc, threshold, ref_charge, pit, charge, energy):
    obs = Observation(3, 7, soc, -1.0, None, None, threshold, ref_charge, 0.07, 700.0, 0, 0.3)
    charge = min(charge, 1.0 - soc)
    wanted = LapChoice(energy, None, pit and charge > 0.0, charge if pit and charge > 0.0 else 0.0)
    got = LapChoice.of(obs, wanted.decision(obs))
    assert got.pit == wanted.pit and got.energy == wanted.energy
    assert got.charge == pytest.approx(wanted.charge, abs=1e-12)
