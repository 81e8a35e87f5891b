"""The race simulator on a synthetic frontier: laps, pairs, pits, retirements, observations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from racesim_fixtures import (
    Constant,
    Jittery,
    Raising,
    Returning,
    fixed_reference,
    scenario_dict,
    setup_for,
    synthetic_frontier,
)

from lapmodel.transition import FreeAirLapModel, LapModel
from racesim.race import MIN_FOLLOW_GAP_S, Race
from strategies.base import Decision


def _laps(log):
    return log.lap_table().to_pylist()


def _events(log, kind=None):
    return [e for e in log.event_table().to_pylist() if kind is None or e["kind"] == kind]


# ---------------------------------------------------------------------- the free-air model
def test_free_air_table_matches_the_frontier():
    f = synthetic_frontier()
    m = FreeAirLapModel(f)
    assert isinstance(m, LapModel)
    for e in np.linspace(0.03, 0.12, 97):
        t, used = m.free_lap(float(e))
        assert t == pytest.approx(f.lap_time(float(e)), abs=1e-6)
        assert used == pytest.approx(min(e, 0.12))
    assert m.free_lap(0.2) == (100.0, 0.12)       # beyond flat out: the flat-out lap
    assert m.free_lap(0.01) == m.free_lap(0.03)   # below the table: driven as its smallest


def test_follower_target_inverts_the_frontier_and_flags_clamps():
    f = synthetic_frontier()
    m = FreeAirLapModel(f)
    e, clamped = m.follower_energy_for(0.5, 0.06, -0.3)
    assert not clamped
    assert m.free_lap(e)[0] == pytest.approx(m.free_lap(0.06)[0] - 0.3, abs=1e-6)
    out = m.lap(0.5, 0.06, e)
    assert out.gap_after == pytest.approx(0.2, abs=1e-6)
    assert m.follower_energy_for(0.5, 0.12, -5.0) == (0.12, True)    # faster than flat out
    assert m.follower_energy_for(0.5, 0.03, 5.0) == (0.03, True)     # slower than the slowest
    assert m.lap(0.5, 0.06, 0.01).clamped


# ---------------------------------------------------------------------- a race
def test_free_air_race_keeps_energy_balance_and_order():
    setup = setup_for(scenario_dict(laps=12, chargers=2), fixed_reference())
    log = Race(setup, [Constant(0.07), Constant(0.07)]).run()
    rows = _laps(log)
    assert len(rows) == 24
    for r in rows:
        assert r["soc_start"] + r["energy_charged"] - r["energy_used"] == pytest.approx(r["soc_end"], abs=1e-12)
        assert 0.0 <= r["soc_end"] <= 1.0
    assert [c["name"] for c in log.cars] == ["C0", "C1"]
    assert log.summary()["winner"] == "C0"
    t0, t1 = (c["race_time_s"] for c in log.cars)
    assert t1 - t0 == pytest.approx(0.5)   # same pace, free air: the start gap holds


def test_follower_gap_target_is_followed_and_logged_as_interacting():
    setup = setup_for(scenario_dict(laps=6), fixed_reference(pit_threshold=0.0))
    log = Race(setup, [Constant(0.06), Constant(gap_target=-0.1)]).run()
    b = [r for r in _laps(log) if r["car"] == "C1"]
    gaps = [r["gap_ahead_s"] for r in b]
    # closes 0.1 s a lap; at 0.1 s the target lands on the leader's gearbox and is held at
    # the timing resolution; from 1 ms the same target passes (below -gap), so C1 leads lap 6
    assert gaps[:5] == pytest.approx([0.4, 0.3, 0.2, 0.1, MIN_FOLLOW_GAP_S], abs=1e-6)
    assert gaps[5] is None and b[5]["position"] == 1
    assert all(r["interacting"] and r["leader"] == "C0" for r in b)
    assert not any(r["clamped"] for r in b)


def test_a_faster_follower_passes_and_the_overtake_is_logged():
    setup = setup_for(scenario_dict(laps=4), fixed_reference(pit_threshold=0.0))
    log = Race(setup, [Constant(0.05), Constant(0.09)]).run()
    assert log.summary()["winner"] == "C1"
    passes = _events(log, "overtake")
    assert passes and passes[0]["car"] == "C1" and passes[0]["other_car"] == "C0"
    assert passes[0]["lap"] == 1
    last = [r for r in _laps(log) if r["lap"] == 4]
    assert {r["car"]: r["position"] for r in last} == {"C1": 1, "C0": 2}


def test_leader_budget_is_clipped_to_the_bounds():
    setup = setup_for(scenario_dict(laps=3), fixed_reference(pit_threshold=0.0))
    log = Race(setup, [Constant(0.5), Constant(0.01)]).run()
    rows = _laps(log)
    a = [r for r in rows if r["car"] == "C0"]
    assert all(r["budget"] == 0.09 and r["budget_clipped"] for r in a)
    assert all(r["decision_energy"] == 0.5 for r in a)


def test_charging_through_the_race_matches_the_curve():
    setup = setup_for(scenario_dict(laps=3, socs=[0.35, 1.0]), fixed_reference(pit_threshold=0.4, charge=0.5))
    log = Race(setup, [Constant(0.06), Constant(0.06)]).run()
    first = next(r for r in _laps(log) if r["car"] == "C0" and r["lap"] == 1)
    curve = setup.curves[0]
    assert first["pitted"] and first["energy_charged"] == pytest.approx(0.5)
    assert first["charge_time_s"] == pytest.approx(curve.time_to_charge(0.35, 0.85))
    expected = setup.info.lap_model.free_lap(0.06)[0] + 17.0 + first["charge_time_s"]
    assert first["lap_time_s"] == pytest.approx(expected)
    starts = _events(log, "charger_start")
    ends = _events(log, "charger_end")
    assert ends[0]["time_s"] - starts[0]["time_s"] == pytest.approx(first["charge_time_s"])


def test_one_charger_makes_the_second_car_queue_in_arrival_order():
    setup = setup_for(scenario_dict(laps=2, socs=[0.2, 0.2]), fixed_reference(pit_threshold=0.5, charge=0.3))
    log = Race(setup, [Constant(0.06), Constant(0.06)]).run()
    rows = {r["car"]: r for r in _laps(log) if r["lap"] == 1}
    assert rows["C0"]["queue_time_s"] == 0.0
    assert rows["C1"]["queue_time_s"] == pytest.approx(rows["C0"]["charge_time_s"] - 0.5)
    starts = _events(log, "charger_start")
    assert [e["car"] for e in starts[:2]] == ["C0", "C1"]
    assert {e["charger_id"] for e in starts} == {0}


def test_a_raising_strategy_retires_its_car_and_the_race_goes_on():
    setup = setup_for(scenario_dict(laps=6), fixed_reference())
    log = Race(setup, [Raising(when=3), Constant()]).run()
    by = {c["name"]: c for c in log.cars}
    assert by["C0"]["status"] == "retired" and "RuntimeError: boom" in by["C0"]["reason"]
    assert by["C0"]["laps"] == 3
    assert by["C1"]["status"] == "finished" and log.summary()["winner"] == "C1"
    retired = _events(log, "retired")
    assert retired[0]["car"] == "C0" and "boom" in retired[0]["detail"]


@pytest.mark.parametrize("bad", [Decision(energy=math.nan), Decision(energy=1.5), Decision(energy=0.0),
                                 Decision(), "fast", Decision(energy=0.05, charge_delta=math.inf)])
def test_invalid_decisions_retire_with_the_reason(bad):
    setup = setup_for(scenario_dict(laps=4), fixed_reference())
    log = Race(setup, [Constant(), Returning(bad)]).run()
    c1 = next(c for c in log.cars if c["name"] == "C1")
    assert c1["status"] == "retired" and c1["reason"].startswith("invalid decision")
    assert c1["laps"] == 2


def test_a_car_that_cannot_run_the_lap_retires_at_the_reserve():
    setup = setup_for(scenario_dict(laps=5, socs=[0.2, 1.0]), fixed_reference(pit_threshold=0.0))
    log = Race(setup, [Constant(0.06), Constant(0.06)]).run()
    c0 = next(c for c in log.cars if c["name"] == "C0")
    assert c0["status"] == "retired" and "reserve" in c0["reason"]
    assert c0["laps"] == 2 and c0["final_soc"] >= 0.05 - 1e-12


def test_same_seed_same_race_other_seed_other_race():
    d = scenario_dict(n_cars=3, laps=8, noise=(0.3, 0.2))
    setup = setup_for(d, fixed_reference())
    a = Race(setup, [Jittery(), Jittery(), Constant()], seed=5).run().lap_table()
    b = Race(setup, [Jittery(), Jittery(), Constant()], seed=5).run().lap_table()
    c = Race(setup, [Jittery(), Jittery(), Constant()], seed=6).run().lap_table()
    assert a.equals(b)
    assert not a.equals(c)


def test_zeta_against_zeta_keeps_the_starting_order_in_free_air():
    setup = setup_for(scenario_dict(laps=45))
    log = Race(setup, [_zeta(), _zeta()]).run()
    assert [c["name"] for c in log.cars] == ["C0", "C1"]
    assert all(c["status"] == "finished" for c in log.cars)


def _zeta():
    from strategies.registry import make_strategy

    return make_strategy("zeta")


# ---------------------------------------------------------------------- observations
def test_observation_never_reads_the_rivals_true_state():
    setup = setup_for(scenario_dict(laps=6, socs=[0.6, 0.6]), fixed_reference(pit_threshold=0.0))
    race = Race(setup, [Constant(0.06), Constant(0.07)])
    race.env.run(until=250.0)  # two laps in
    board = race.board
    before = board.observation(1, 2, race.cars[1].soc, 0.5, 0, 2)
    race.cars[0].soc = 0.99          # the rival's true battery changes, its timing does not
    race.cars[0].lap.used = 0.0
    after = board.observation(1, 2, race.cars[1].soc, 0.5, 0, 2)
    assert before == after


def test_the_board_fills_each_observation_field_with_its_own_value():
    # the board builds the record positionally: each value must land in its own field
    setup = setup_for(scenario_dict(laps=6, socs=[0.6, 0.55]), fixed_reference(pit_threshold=0.01, charge=0.37, energy=0.061))
    race = Race(setup, [Constant(0.06), Constant(0.07)])
    race.env.run(until=250.0)  # two laps in
    board = race.board
    board.pit_stops[1] = 2  # distinct values, so a swapped field shows
    obs = board.observation(1, 2, 0.4321, 0.5, 0, 2)
    ref = setup.reference(0.4321, 4)
    assert (obs.lap, obs.laps_remaining, obs.energy, obs.gap_ahead, obs.position, obs.pit_stops) == (2, 4, 0.4321, 0.5, 2, 2)
    assert (obs.ref_pit_threshold, obs.ref_charge, obs.ref_energy, obs.ref_time_remaining) == (
        ref.pit_threshold, ref.charge, ref.energy, ref.time_remaining)
    assert obs.pit_stops_delta == 2 and obs.rival_energy_estimate == board.estimate[0]
    assert obs.rel_position == math.tanh(setup.k_pos * 0.5) and obs.gap_behind is None


def test_rival_estimate_follows_pace_and_pit_durations():
    setup = setup_for(scenario_dict(laps=5, socs=[0.5, 0.8]), fixed_reference(pit_threshold=0.45, charge=0.3))
    strategies = [Constant(0.07), Constant(0.05)]
    log = Race(setup, strategies).run()
    rows = _laps(log)
    seen_at = {r["lap"]: r["end_s"] for r in rows if r["car"] == "C1"}
    # In free air without noise the inference is exact: C1 sees C0's energy at the end of
    # the last lap C0 had completed when C1 crossed the line.
    for obs in strategies[1].seen[1:]:
        done = [r for r in rows if r["car"] == "C0" and r["end_s"] <= seen_at[obs.lap]]
        assert obs.rival_energy_estimate == pytest.approx(done[-1]["soc_end"], abs=1e-6)
    assert any(o.pit_stops_delta == -1 for o in strategies[1].seen)


def test_ideal_charging_in_the_race_takes_the_sourced_3_48():
    d = scenario_dict(laps=2, socs=[0.10, 1.0])
    d["chargers"].update(efficiency=1.0, overhead_s=0.0)
    setup = setup_for(d, fixed_reference(pit_threshold=0.2, charge=0.7))
    log = Race(setup, [Constant(0.06), Constant(0.06)]).run()
    row = next(r for r in _laps(log) if r["car"] == "C0" and r["lap"] == 1)
    assert row["pitted"] and row["energy_charged"] == pytest.approx(0.7)
    assert row["charge_time_s"] == pytest.approx(228.0, abs=2.0)  # 10 -> 80 %: 3:48 (parameters §3)


def test_charger_bank_plugs_into_the_lowest_free_charger_first_come_first_served():
    import simpy

    from racesim.charging import ChargerBank

    env = simpy.Environment()
    bank = ChargerBank(env, 2)
    served = []

    def car(name, arrive, stay):
        yield env.timeout(arrive)
        with bank.request() as req:
            yield req
            served.append((name, env.now, req.charger_id))
            yield env.timeout(stay)

    for name, arrive, stay in [("a", 0, 10), ("b", 1, 3), ("c", 2, 5), ("d", 3, 1)]:
        env.process(car(name, arrive, stay))
    env.run()
    assert served == [("a", 0, 0), ("b", 1, 1), ("c", 4, 1), ("d", 9, 1)]


def test_a_car_following_zeta_takes_the_time_zeta_predicts():
    # free air (30 s apart) and a charger each: nothing but ζ's own plan decides the time
    setup = setup_for(scenario_dict(laps=45, chargers=2, gaps=[0.0, 30.0]))
    log = Race(setup, [_zeta(), _zeta()]).run()
    predicted = setup.reference(1.0, 45).time_remaining
    assert log.cars[0]["pit_stops"] >= 1
    assert log.cars[0]["race_time_s"] == pytest.approx(predicted, abs=0.5)


class _Slipstream:
    """A toy interacting lap model: the pair's leader gains 0.2 s, its follower 0.5 s."""

    def __init__(self, free: FreeAirLapModel) -> None:
        self.free = free

    def free_lap(self, energy):
        return self.free.free_lap(energy)

    def lap(self, gap, leader_energy, follower_energy):
        from lapmodel.transition import LapOutcome

        (t_l, u_l), (t_f, u_f) = self.free_lap(leader_energy), self.free_lap(follower_energy)
        t_l, t_f = t_l - 0.2, t_f - 0.5
        return LapOutcome((t_l, t_f), (u_l, u_f), gap + t_f - t_l, False)

    def follower_energy_for(self, gap, leader_energy, gap_change):
        return self.free.follower_energy_for(gap, leader_energy, gap_change)


def test_an_interacting_lap_model_moves_the_trains_head_and_resolves_front_to_back():
    import dataclasses

    setup = setup_for(scenario_dict(n_cars=3, laps=1, gaps=[0.0, 1.0, 1.0]), fixed_reference(pit_threshold=0.0))
    info = dataclasses.replace(setup.info, lap_model=_Slipstream(setup.info.lap_model))
    setup = dataclasses.replace(setup, info=info)
    log = Race(setup, [Constant(0.06), Constant(0.06), Constant(0.06)]).run()
    rows = {r["car"]: r for r in _laps(log)}
    free = setup.info.lap_model.free_lap(0.06)[0]
    assert not rows["C0"]["interacting"] and rows["C1"]["leader"] == "C0" and rows["C2"]["leader"] == "C1"
    # the head's crossing was moved by its pair (an interrupt), once: not again by C2
    assert rows["C0"]["lap_time_s"] == pytest.approx(free - 0.2)
    # C1 follows the head as the pair drove it: gap_after = 1.0 - 0.3 = 0.7
    assert rows["C1"]["end_s"] == pytest.approx(rows["C0"]["end_s"] + 0.7)
    # C2 is timed from the lap its pair assumed for C1 (C1's 0.2 s as a leader), not from
    # C1's crossing, which C1's own tow had moved: each follower gains its own 0.5 s, and
    # the gains do not add up along the train
    assert rows["C1"]["lap_time_s"] == pytest.approx(free - 0.5)
    assert rows["C2"]["lap_time_s"] == pytest.approx(free - 0.5)
    assert rows["C2"]["gap_ahead_s"] == pytest.approx(1.0)


def test_a_long_train_laps_no_faster_than_its_own_tow():
    import dataclasses

    n = 12
    setup = setup_for(scenario_dict(n_cars=n, laps=3, gaps=[0.0] + [0.5] * (n - 1)),
                      fixed_reference(pit_threshold=0.0))
    info = dataclasses.replace(setup.info, lap_model=_Slipstream(setup.info.lap_model))
    setup = dataclasses.replace(setup, info=info)
    log = Race(setup, [Constant(0.06) for _ in range(n)]).run()
    free = setup.info.lap_model.free_lap(0.06)[0]
    rows = _laps(log)
    assert len(rows) == 3 * n
    # the toy's follower gains 0.5 s on its free lap, whatever the cars ahead of its leader do
    assert min(r["lap_time_s"] for r in rows) == pytest.approx(free - 0.5)


def test_free_air_table_matches_the_shipped_frontier():
    from lapmodel.frontier import load_frontier

    f = load_frontier()
    m = FreeAirLapModel(f)
    top = min(f.flat_out_energy, float(f.energies[-1]))
    grid = np.linspace(f.min_energy, top, 401)
    err = max(abs(m.free_lap(float(e))[0] - f.lap_time(float(e))) for e in grid)
    assert err < 1e-6
