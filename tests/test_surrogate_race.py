"""Race level: the 10-lap comparison race run with the exact lap model and with the follower surrogate.

Slow (every interacting lap of the "nash" run is a Nash solve, minutes each; results are
cached on disk, so a second run is quick). A lap whose game does not solve takes the
surrogate's lap, flagged and counted, and the test reports how many did.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from racesim.lap_models import make_lap_model
from racesim.race import prepare, run_race
from racesim.scenario import load_scenario

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "nash-vs-surrogate-10.toml"


def _finish_gap(log) -> float:
    s = log.summary()
    times = {c["name"]: c["race_time_s"] for c in s["cars"]}
    return times["B"] - times["A"]


def _with_model(setup, model):
    return dataclasses.replace(setup, info=dataclasses.replace(setup.info, lap_model=model))


@pytest.mark.slow
def test_nash_and_surrogate_races_finish_within_0_3_s():
    from lapmodel.errors import ArtifactError

    sc = load_scenario(SCENARIO)
    try:
        sur_setup = prepare(sc)
    except ArtifactError as exc:  # not reached yet: see docs/surrogate.md, "Status here"
        pytest.skip(f"no usable shipped surrogate: {exc}")
    nash_sc = dataclasses.replace(sc, race=dataclasses.replace(sc.race, lap_model="nash"))
    nash = make_lap_model(nash_sc, sur_setup.info.frontier, nash_fallback=True)
    sur_log = run_race(sur_setup)
    nash_log = run_race(_with_model(sur_setup, nash))
    interacting = sum(1 for v in nash_log.laps["interacting"] if v)
    print(f"nash: {nash.solves} solves, {nash.hits} cache hits, {nash.failures} failed laps; "
          f"{interacting} interacting car-laps; finish gap nash {_finish_gap(nash_log):.3f} s, "
          f"surrogate {_finish_gap(sur_log):.3f} s")
    assert interacting >= 8
    assert abs(_finish_gap(nash_log) - _finish_gap(sur_log)) <= 0.3


def test_every_follower_of_a_train_drives_its_own_pairs_lap():
    """However long the train, a follower's lap is the one its pair with the car ahead gives
    it (slower only where the pair keeps it behind a leader that was slower than assumed):
    the tow gains of the cars ahead do not add up."""
    from racesim.scenario import CarSpec

    shipped = load_scenario(SCENARIO.parent / "zandvoort-45.toml")
    cars = tuple(CarSpec(name=f"C{i:02d}", strategy="zeta", start_gap_s=0.0 if i == 0 else 0.5) for i in range(12))
    scenario = dataclasses.replace(
        shipped, cars=cars, chargers=dataclasses.replace(shipped.chargers, count=6),
        noise=dataclasses.replace(shipped.noise, lap_time_sigma_s=0.0, start_gap_jitter_s=0.0),
        race=dataclasses.replace(shipped.race, laps=10, lap_model="surrogate"))
    setup = prepare(scenario)
    laps = run_race(setup).lap_dicts()
    row = {(r["car"], r["lap"]): r for r in laps}
    checked = 0
    for r in laps:
        if not r["interacting"]:
            continue
        lead = row[(r["leader"], r["lap"])]
        pair = setup.info.lap_model.lap(r["start_s"] - lead["start_s"], lead["budget"], r["budget"])
        assert r["lap_time_s"] >= pair.lap_time[1] - 1e-9, (r["car"], r["lap"])
        checked += 1
    assert checked >= 50
