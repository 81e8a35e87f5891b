"""Invariants of every race, over random scenarios (hypothesis): 2-20 cars, 1-4 chargers."""

from __future__ import annotations

from collections import defaultdict

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from racesim_fixtures import Constant, Jittery, fixed_reference, scenario_dict, setup_for

from racesim.race import Race

TOL = 1e-12


@st.composite
def races(draw):
    n = draw(st.integers(2, 20))
    d = scenario_dict(
        n_cars=n,
        laps=draw(st.integers(1, 10)),
        chargers=draw(st.integers(1, 4)),
        seed=draw(st.integers(0, 2**32 - 1)),
        gaps=[0.0] + draw(st.lists(st.floats(0.0, 3.0), min_size=n - 1, max_size=n - 1)),
        socs=draw(st.lists(st.floats(0.1, 1.0), min_size=n, max_size=n)),
        noise=(draw(st.floats(0.0, 0.5)), draw(st.floats(0.0, 0.3))),
    )
    ref = fixed_reference(pit_threshold=draw(st.floats(0.0, 0.6)), charge=draw(st.floats(0.0, 0.9)))
    kinds = draw(st.lists(st.sampled_from(["budget", "follow", "jitter"]), min_size=n, max_size=n))
    budgets = draw(st.lists(st.floats(0.02, 0.12), min_size=n, max_size=n))
    targets = draw(st.lists(st.floats(-2.0, 1.0), min_size=n, max_size=n))
    strategies = [Jittery() if k == "jitter" else
                  Constant(b, gap_target=t if k == "follow" else None)
                  for k, b, t in zip(kinds, budgets, targets, strict=True)]
    return d, ref, strategies


def _check_invariants(log, laps_total):
    laps = log.lap_table().to_pylist()
    events = log.event_table().to_pylist()
    per_car = defaultdict(list)
    for r in laps:
        per_car[r["car"]].append(r)
        # energy balance of every lap, SoC within [0, 1]
        assert abs(r["soc_start"] + r["energy_charged"] - r["energy_used"] - r["soc_end"]) <= TOL
        assert -TOL <= r["soc_end"] <= 1.0 + TOL and 0.0 <= r["soc_start"] <= 1.0
        assert r["soc_start"] + r["energy_charged"] <= 1.0 + TOL
        assert r["energy_used"] >= 0.0 and r["energy_charged"] >= 0.0
    for rows in per_car.values():
        # lap start times increase and each lap starts where the previous ended
        assert [r["lap"] for r in rows] == list(range(1, len(rows) + 1))
        for a, b in zip(rows, rows[1:], strict=False):
            assert b["start_s"] > a["start_s"] and b["start_s"] == a["end_s"]
    # a charger never serves two cars at once ...
    busy = defaultdict(list)
    start = {}
    for e in events:
        if e["kind"] == "charger_start":
            start[(e["car"], e["lap"])] = e
        elif e["kind"] == "charger_end":
            s = start[(e["car"], e["lap"])]
            assert s["charger_id"] == e["charger_id"]
            busy[e["charger_id"]].append((s["time_s"], e["time_s"]))
    for intervals in busy.values():
        intervals.sort()
        for (_, end), (nxt, _) in zip(intervals, intervals[1:], strict=False):
            assert nxt >= end
    # ... and serves them in arrival order
    arrivals = [(e["car"], e["lap"]) for e in events if e["kind"] == "pit_entry"]
    served = [(e["car"], e["lap"]) for e in events if e["kind"] == "charger_start"]
    assert served == arrivals[:len(served)]
    # final positions follow total race times; the retired come after every finisher
    cars = log.cars
    assert [c["position"] for c in cars] == list(range(1, len(cars) + 1))
    finished = [c for c in cars if c["status"] == "finished"]
    assert cars[:len(finished)] == finished
    times = [c["race_time_s"] for c in finished]
    assert times == sorted(times)
    for c in finished:
        assert c["laps"] == laps_total and c["race_time_s"] == per_car[c["name"]][-1]["end_s"]
    for c in cars:
        rows = per_car[c["name"]]
        assert abs(sum(r["energy_charged"] for r in rows) - c["energy_charged"]) <= 1e-9
        assert c["pit_stops"] == sum(r["pitted"] for r in rows)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(races())
def test_every_race_keeps_the_invariants(case):
    d, ref, strategies = case
    setup = setup_for(d, ref)
    log = Race(setup, strategies).run()
    _check_invariants(log, d["race"]["laps"])


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(races())
def test_the_same_seed_replays_the_same_race(case):
    d, ref, strategies = case
    setup = setup_for(d, ref)
    first = Race(setup, strategies).run()
    again = Race(setup, _fresh(strategies)).run()
    assert first.lap_table().equals(again.lap_table())
    assert first.event_table().equals(again.event_table())


def _fresh(strategies):
    out = []
    for s in strategies:
        if isinstance(s, Jittery):
            out.append(Jittery())
        else:
            out.append(Constant(s.energy, s.gap_target))
    return out
