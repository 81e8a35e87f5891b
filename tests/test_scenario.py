"""Scenario files: the shipped ones load; every malformed one is one line and exit status 2."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import pytest
from racesim_fixtures import scenario_dict

from lapmodel.errors import InputError
from racesim.cli import main
from racesim.scenario import load_scenario, scenario_from_dict

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


@pytest.mark.parametrize("name", ["zandvoort-45.toml", "four-cars.toml", "tournament.toml"])
def test_shipped_scenarios_load(name):
    s = load_scenario(SCENARIOS / name)
    assert s.race.track == "zandvoort" and 2 <= len(s.cars) <= 20


def test_the_papers_race():
    s = load_scenario(SCENARIOS / "zandvoort-45.toml")
    assert s.race.laps == 45 and [c.soc for c in s.cars] == [1.0, 1.0]
    assert [c.start_gap_s for c in s.cars] == [0.0, 0.5]
    assert (s.chargers.count, s.chargers.power_kw, s.chargers.taper_soc) == (2, 322.0, 0.80)
    assert (s.constants.energy_min, s.constants.energy_max) == (0.03, 0.09)
    assert s.noise.lap_time_sigma_s == 0.0


def test_defaults_and_types():
    s = scenario_from_dict(scenario_dict())
    assert s.race.vehicle == "inmotion" and s.race.lap_model == "free"
    assert s.constants.interaction_horizon_s == 2.0 and s.constants.battery_reserve == 0.05
    assert isinstance(s.cars[0].soc, float)
    assert s.with_seed(9).race.seed == 9


def _bad(mutate):
    d = copy.deepcopy(scenario_dict())
    mutate(d)
    return d


BAD = {
    "unknown key": (lambda d: d["race"].update(lapz=3), "race.lapz: unknown key"),
    "unknown section": (lambda d: d.update(weather={}), "weather: unknown section"),
    "unknown strategy": (lambda d: d["cars"][1].update(strategy="warp"), "cars[1].strategy: unknown strategy"),
    "laps zero": (lambda d: d["race"].update(laps=0), "race.laps: must be > 0, got 0"),
    "laps negative": (lambda d: d["race"].update(laps=-3), "race.laps: must be > 0, got -3"),
    "laps float": (lambda d: d["race"].update(laps=4.5), "race.laps: must be an integer, got 4.5"),
    "soc high": (lambda d: d["cars"][0].update(soc=1.2), "cars[0].soc: must lie in [0, 1], got 1.2"),
    "soc low": (lambda d: d["cars"][0].update(soc=-0.1), "cars[0].soc: must lie in [0, 1], got -0.1"),
    "soc text": (lambda d: d["cars"][0].update(soc="full"), "cars[0].soc: must be a number, got 'full'"),
    "zero chargers": (lambda d: d["chargers"].update(count=0), "chargers.count: must be > 0, got 0"),
    "one car": (lambda d: d.update(cars=d["cars"][:1]), "cars: a race needs 2 to 20 cars, got 1"),
    "21 cars": (lambda d: d.update(cars=[dict(d["cars"][0], name=f"X{i}") for i in range(21)]),
                "cars: a race needs 2 to 20 cars, got 21"),
    "duplicate name": (lambda d: d["cars"][1].update(name="C0"), "cars[1].name: duplicate name"),
    "missing strategy": (lambda d: d["cars"][1].pop("strategy"), "cars[1].strategy: missing"),
    "bad lap model": (lambda d: d["race"].update(lap_model="magic"), "race.lap_model: must be one of"),
    "bounds": (lambda d: d.update(constants={"energy_min": 0.09, "energy_max": 0.03}), "constants.energy_min"),
    "negative gap": (lambda d: d["cars"][1].update(start_gap_s=-1.0), "cars[1].start_gap_s: must be >= 0"),
    "no race": (lambda d: d.pop("race"), "race: missing section"),
    "laps huge": (lambda d: d["race"].update(laps=10000), "race.laps: must be <= 1000, got 10000"),
    "laps near 2^63": (lambda d: d["race"].update(laps=2**63 - 1), f"race.laps: must be <= 1000, got {2**63 - 1}"),
    "sigma huge": (lambda d: d.update(noise={"lap_time_sigma_s": 1e6}),
                   "noise.lap_time_sigma_s: must be <= 5, got 1000000.0"),
    "sigma nan": (lambda d: d.update(noise={"lap_time_sigma_s": float("nan")}),
                  "noise.lap_time_sigma_s: must be finite, got nan"),
    "chargers huge": (lambda d: d["chargers"].update(count=10**12), "chargers.count: must be <= 20"),
    "tournament twice": (lambda d: d.update(tournament={"strategies": ["zeta", "draft", "zeta"]}),
                         "tournament.strategies: must not name 'zeta' twice, got ['zeta', 'draft', 'zeta']"),
    "tournament races": (lambda d: d.update(tournament={"strategies": ["zeta"], "races": 10**9}),
                         "tournament.races: must be <= 100000"),
    "section not a table": (lambda d: d.update(noise=3), "noise: must be a table, got 3"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scenarios_name_file_field_and_value(case):
    mutate, message = BAD[case]
    with pytest.raises(InputError) as err:
        scenario_from_dict(_bad(mutate), source="x.toml")
    assert str(err.value).startswith("x.toml: ")
    assert message in str(err.value)


def _write(tmp_path, text):
    p = tmp_path / "bad.toml"
    p.write_text(text, encoding="utf-8")
    return p


GOOD = (SCENARIOS / "zandvoort-45.toml").read_text(encoding="utf-8")


@pytest.mark.parametrize("text,field", [
    ("[race\ntrack = 1", "not valid TOML"),
    (GOOD.replace("laps = 45", "laps = -2"), "race.laps: must be > 0, got -2"),
    (GOOD.replace("laps = 45", "laps = 45\nlapz = 3"), "race.lapz: unknown key"),
    (re.sub(r'(?m)^strategy = "[^"]*"', 'strategy = "nope"', GOOD, count=1), "cars[0].strategy: unknown strategy"),
    (GOOD.replace("soc = 1.0", "soc = 1.5", 1), "cars[0].soc: must lie in [0, 1], got 1.5"),
    (GOOD.replace("count = 2 ", "count = 0 "), "chargers.count: must be > 0, got 0"),
])
def test_cli_gives_one_line_and_exit_status_2(tmp_path, capsys, text, field):
    path = _write(tmp_path, text)
    code = main(["run", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert str(path) in err and field in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("data", [bytes(range(256)), b"\xff\xfe[race]\n", "laps = 45".encode("utf-16")])
def test_a_binary_file_is_one_line(tmp_path, capsys, data):
    path = tmp_path / "binary.toml"
    path.write_bytes(data)
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"{path}: not valid TOML" in err


def test_cli_missing_file_and_every_lap_model_parses(tmp_path, capsys):
    assert main(["run", str(tmp_path / "none.toml"), "--out", str(tmp_path)]) == 2
    assert "cannot read scenario" in capsys.readouterr().err
    for kind in ("free", "surrogate", "nash"):  # all three are available
        path = _write(tmp_path, re.sub(r'lap_model = "\w+"', f'lap_model = "{kind}"', GOOD))
        assert load_scenario(path).race.lap_model == kind
