"""The finishing margin's split into start, track and pits adds up to the real margin."""

from pathlib import Path

import pytest

from racesim.race import prepare, run_race
from racesim.scenario import load_scenario
from racesim.verdict import car_totals, explain

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"



def _race(seed: int):
    sc = load_scenario(SCENARIOS / "tournament.toml").with_seed(seed)
    setup = prepare(sc)
    log = run_race(setup)
    return setup, log


@pytest.mark.parametrize("seed", [1, 2])
def test_parts_add_up_to_each_car_race_time(seed):
    setup, log = _race(seed)
    rows = log.lap_table().to_pylist()
    for car in log.summary()["cars"]:
        t = car_totals(rows, car["name"], setup.info.frontier.pit_loss_s)
        assert t.race_time_s == pytest.approx(car["race_time_s"], abs=1e-6)
        assert t.stops == car["pit_stops"]


def test_explain_names_winner_and_margin():
    setup, log = _race(3)
    summary = log.summary()
    lines = explain(summary, log.lap_table().to_pylist(), setup.info.frontier.pit_loss_s)
    first, second = sorted(summary["cars"], key=lambda c: c["position"])[:2]
    margin = second["race_time_s"] - first["race_time_s"]
    assert lines[0].startswith(f"{first['name']} beat {second['name']} by {margin:.2f} s")
