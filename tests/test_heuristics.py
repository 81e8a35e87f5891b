"""The race-craft heuristics: valid decisions from observations alone, and their ideas."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lapmodel.charger import ChargeCurve
from lapmodel.errors import InputError
from lapmodel.frontier import Frontier
from lapmodel.transition import FreeAirLapModel
from strategies.base import Observation, RaceInfo, Strategy
from strategies.heuristics import TABLE_POINTS, DraftStrategy, EarlyPitStrategy, interp
from strategies.registry import available, make_strategy
from strategies.zeta import ZetaTable

BOUNDS = (0.03, 0.09)
RESERVE = 0.05
HORIZON = 2.0
LAPS = 45
HEURISTICS = ("draft", "push-early", "early-pit", "constant")


def _race() -> RaceInfo:
    e = np.linspace(0.03, 0.12, 10)
    frontier = Frontier(e, 100.0 + 30.0 * ((0.12 - e) / 0.09) ** 2, 0.12, 100.0, 17.0, "synthetic")
    return RaceInfo(laps=LAPS, n_cars=2, energy_bounds=BOUNDS, battery_reserve=RESERVE,
                    pit_loss_s=17.0, interaction_horizon_s=HORIZON, frontier=frontier,
                    charge_curve=ChargeCurve(), lap_model=FreeAirLapModel(frontier))


RACE = _race()
ZETA = ZetaTable.for_race(RACE)


def observe(energy: float, laps_remaining: int, gap_ahead: float | None,
            pit_stops: int = 0) -> Observation:
    """An observation with ζ's true reference at that state, as the race would build it."""
    ref = ZETA.reference(energy, laps_remaining)
    return Observation(
        lap=LAPS - laps_remaining, laps_remaining=laps_remaining, energy=energy,
        rel_position=-1.0 if gap_ahead is None else 1.0, gap_ahead=gap_ahead, gap_behind=None,
        ref_pit_threshold=ref.pit_threshold, ref_charge=ref.charge, ref_energy=ref.energy,
        ref_time_remaining=ref.time_remaining, pit_stops_delta=0, rival_energy_estimate=0.5,
        position=1 if gap_ahead is None else 2, pit_stops=pit_stops)


def made(name: str, seed: int = 0, **kwargs):
    s = make_strategy(name) if not kwargs else type(make_strategy(name))(**kwargs)
    s.reset(None, RACE, np.random.default_rng(seed))
    return s


def assert_valid(decision, obs: Observation) -> None:
    assert decision.energy is not None or decision.gap_target is not None
    following = obs.gap_ahead is not None and obs.gap_ahead <= HORIZON
    if not following:
        assert decision.energy is not None  # a leader must give a budget
    for x in (decision.pit_threshold_delta, decision.charge_delta):
        assert math.isfinite(x) and -1.0 <= x <= 1.0
    if decision.gap_target is not None:
        assert math.isfinite(decision.gap_target)
    if decision.energy is not None:
        assert BOUNDS[0] <= decision.energy <= BOUNDS[1]
        pits = obs.energy < obs.ref_pit_threshold + decision.pit_threshold_delta
        charge = max(0.0, obs.ref_charge + decision.charge_delta) if pits else 0.0
        after = min(1.0, obs.energy + charge)
        if after - BOUNDS[0] >= RESERVE:  # some budget is safe: it must pick one
            assert after - decision.energy >= RESERVE - 1e-12


@pytest.mark.parametrize("name", HEURISTICS)
def test_decisions_are_valid_over_a_sweep(name):
    s = made(name)
    for laps_remaining in (1, 2, 5, 20, 44, 45):
        for energy in np.linspace(RESERVE, 1.0, 23):
            for gap in (None, 0.05, 0.5, 1.9, 5.0):
                for stops in (0, 1):
                    obs = observe(float(energy), laps_remaining, gap, stops)
                    assert_valid(s.decide(obs), obs)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(name=st.sampled_from(HEURISTICS), energy=st.floats(RESERVE, 1.0),
       laps_remaining=st.integers(1, LAPS), gap=st.one_of(st.none(), st.floats(0.0, 30.0)),
       stops=st.integers(0, 3))
def test_decisions_are_valid_for_any_observation(name, energy, laps_remaining, gap, stops):
    obs = observe(energy, laps_remaining, gap, stops)
    assert_valid(made(name).decide(obs), obs)


def test_registry_names_resolve_to_their_strategies():
    for name in HEURISTICS:
        s = make_strategy(name)
        assert s.name == name and isinstance(s, Strategy)
        assert name in available()
    with pytest.raises(InputError, match="unknown strategy"):
        make_strategy("no-such-strategy")


def test_draft_closes_a_large_gap_and_holds_a_small_one():
    s = made("draft")
    big = s.decide(observe(0.8, 30, 1.8)).gap_target
    assert big == pytest.approx(-0.5)  # closes at its largest step
    assert s.decide(observe(0.8, 30, 0.5)).gap_target == pytest.approx(0.0)
    assert s.decide(observe(0.8, 30, 0.3)).gap_target > 0  # too close: drops back a little
    gap = 1.9
    for laps in range(30, 20, -1):  # applied lap after lap the gap settles at the hold gap
        gap += s.decide(observe(0.8, laps, gap)).gap_target
    assert gap == pytest.approx(0.5, abs=1e-9)


def test_draft_attacks_in_the_last_laps_and_catches_up_out_of_the_tow():
    s = made("draft", attack_laps=3)
    obs = observe(0.5, 3, 0.5)
    assert s.decide(obs).gap_target < -obs.gap_ahead  # a pass
    assert s.decide(observe(0.5, 4, 0.5)).gap_target == pytest.approx(0.0)
    out = observe(0.8, 30, 5.0)
    assert s.decide(out).energy > out.ref_energy  # behind, beyond the tow: spends more


@pytest.mark.parametrize("laps", [30, 2])
def test_draft_never_asks_for_a_gap_the_battery_cannot_pay_for(laps):
    s = made("draft")
    for soc in np.linspace(0.06, 1.0, 60):
        obs = observe(float(soc), laps, 0.9)
        if obs.energy < obs.ref_pit_threshold:
            continue
        d = s.decide(obs)
        usable = obs.energy - RESERVE
        if d.gap_target is not None:  # the most it can cost: the car ahead at the top bound
            budget, _ = RACE.lap_model.follower_energy_for(0.9, BOUNDS[1], d.gap_target)
            assert budget <= usable
        else:
            assert d.energy <= usable
    assert s.decide(observe(1.0, laps, 0.9)).gap_target is not None  # a full battery can


def test_draft_drives_zetas_budget_on_a_pit_lap():
    obs = observe(0.06, 20, 0.5)
    assert obs.energy < obs.ref_pit_threshold  # ζ stops now
    d = made("draft").decide(obs)
    assert d.energy == obs.ref_energy and d.gap_target is None


def test_draft_attack_lap_comes_from_the_seeded_rng():
    laps = [made("draft", seed=seed, attack_laps=2, attack_jitter_laps=5)._attack_from
            for seed in range(20)]
    again = [made("draft", seed=seed, attack_laps=2, attack_jitter_laps=5)._attack_from
             for seed in range(20)]
    assert laps == again and len(set(laps)) > 1 and all(2 <= x <= 7 for x in laps)


def test_push_early_spends_the_top_budget_only_while_leading_early():
    s = made("push-early", push_laps=5)
    assert s.decide(observe(1.0, LAPS, None)).energy == BOUNDS[1]
    late = observe(0.7, 30, None)
    assert s.decide(late).energy == late.ref_energy
    following = observe(1.0, LAPS, 0.5)
    assert s.decide(following).energy == following.ref_energy


def test_early_pit_makes_the_one_stop_to_the_flag_as_soon_as_it_fits():
    s = made("early-pit")
    assert not s.wants_final_stop(observe(0.9, 40, None))  # 40 laps do not fit in 78.1 %
    fits = [n for n in range(1, LAPS)
            if (o := observe(0.3, n, None)).energy < n * o.ref_energy + RESERVE <= 0.781]
    assert fits
    obs = observe(0.3, max(fits), None)
    assert obs.energy >= obs.ref_pit_threshold  # ζ itself would not stop yet
    d = s.decide(obs)
    assert obs.energy < obs.ref_pit_threshold + d.pit_threshold_delta  # it pits
    assert obs.energy + obs.ref_charge + d.charge_delta == pytest.approx(0.781)  # below the knee
    after = observe(0.781 - obs.ref_energy, max(fits) - 1, None, pit_stops=1)
    assert not s.wants_final_stop(after)  # made: the flag is in reach now
    assert s.decide(after).pit_threshold_delta == 0.0


def test_early_pit_never_stops_when_the_flag_is_in_reach():
    s = made("early-pit")
    for n, soc in ((1, 0.1175), (5, 0.25), (12, 0.7165)):
        obs = observe(soc, n, None)
        assert soc >= n * BOUNDS[0] + RESERVE  # no stop is needed at the smallest budget
        d = s.decide(obs)
        assert not obs.energy < obs.ref_pit_threshold + d.pit_threshold_delta


def test_constant_pits_when_the_next_lap_would_break_the_reserve():
    s = made("constant", energy=0.06)
    d = s.decide(observe(0.2, 20, None))
    assert d.energy == 0.06
    obs = observe(0.1, 20, None)
    d = s.decide(obs)
    assert obs.energy < obs.ref_pit_threshold + d.pit_threshold_delta
    assert obs.energy + obs.ref_charge + d.charge_delta == pytest.approx(min(1.0, 20 * 0.06 + RESERVE))
    obs = observe(0.12, 20, None)
    assert not obs.energy < obs.ref_pit_threshold + s.decide(obs).pit_threshold_delta


def test_bad_parameters_are_input_errors():
    with pytest.raises(InputError, match="gap_hold"):
        DraftStrategy(gap_hold=-1.0)
    with pytest.raises(InputError, match="post_charge_soc"):
        EarlyPitStrategy(post_charge_soc=1.5)


def test_fixed_budgets_default_to_the_middle_of_the_race_bounds():
    # the scenario sets the bounds per circuit; a heuristic's fixed budget follows them
    middle = (BOUNDS[0] + BOUNDS[1]) / 2
    constant, early = made("constant"), made("early-pit")
    assert constant.energy == middle and early.threshold_delta == middle
    assert constant.decide(observe(0.9, 20, None)).energy == middle
    spa = dataclasses.replace(RACE, energy_bounds=(0.045, 0.135))
    for s in (constant, early):
        s.reset(None, spa, np.random.default_rng(0))
    assert constant.energy == pytest.approx(0.09) and early.threshold_delta == pytest.approx(0.09)
    assert made("constant", energy=0.05).energy == 0.05  # a budget given stays


def test_interp_of_one_number_is_numpys_to_the_bit():
    e, t = RACE.frontier.lap_times_on_grid(TABLE_POINTS)
    rng = np.random.default_rng(3)
    for xp, fp in ((e, -t), (-t, e)):
        lo, hi = float(xp[0]), float(xp[-1])
        xs = np.concatenate([xp, 0.5 * (xp[1:] + xp[:-1]), rng.uniform(lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo), 5000),
                             np.nextafter(xp, np.inf), np.nextafter(xp, -np.inf)])
        xl, fl = xp.tolist(), fp.tolist()
        got = np.array([interp(float(x), xl, fl) for x in xs])
        assert np.array_equal(got, np.interp(xs, xp, fp))  # every bit, ends and grid points included
    assert math.isnan(interp(math.nan, e.tolist(), t.tolist()))
