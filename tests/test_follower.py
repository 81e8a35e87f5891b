"""The follower's response to the leader's single-car lap (lapmodel/nash/follower.py)."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from lapmodel.errors import InputError
from lapmodel.nash.follower import solve_follower_response, solve_response
from lapmodel.nash.lap_game import build_lap_game


@functools.lru_cache(maxsize=2)
def _setup(ds: float = 50.0):
    from lapmodel.track.circuit import load_track
    from lapmodel.vehicle import load_vehicle

    track, vehicle = load_track("zandvoort", ds), load_vehicle("inmotion")
    return track, vehicle, build_lap_game(track, vehicle)


def test_far_behind_the_follower_drives_its_own_lap() -> None:
    track, vehicle, built = _setup()
    sol = solve_follower_response(track, vehicle, 3.0, 0.05, 0.05, built=built)
    assert sol.status == "solved" and sol.method == "follower"
    assert sol.lap_time_s[1] == pytest.approx(sol.free_air[1].lap_time_s, abs=0.05)
    assert sol.lap_time_s[0] == pytest.approx(sol.free_air[0].lap_time_s, abs=1e-9)
    assert sol.gap_end_s == pytest.approx(3.0, abs=0.05)
    assert np.isnan(sol.nash.nash_gap)  # no equilibrium was sought


def test_a_warm_start_from_a_smaller_budget_keeps_or_improves_the_answer() -> None:
    # the answer at 5 % is feasible at 5.2 % (only the energy bound moved): warm from it, with
    # its multipliers, the solver must not end worse than that start, and the start is reported
    track, vehicle, built = _setup()
    first, _ = solve_response(track, vehicle, -3.0, 0.05, 0.05, fixed=1, built=built)
    start = first.nash.points[0]
    sol, starts = solve_response(track, vehicle, -3.0, 0.052, 0.05, fixed=1, built=built,
                                 extra_starts={"previous_budget": start})
    assert starts["previous_budget"] is not None
    assert starts["previous_budget"] <= starts["own_lap+0.0m"] + 1e-3
    assert sol.lap_time_s[0] < first.lap_time_s[0]                 # more energy: a faster lap
    assert starts["best"] == min(v for k, v in starts.items() if k != "best" and v is not None)


@pytest.mark.slow
def test_close_behind_the_slipstream_helps_and_the_ellipse_holds() -> None:
    # on the dataset's 20 m grid (at 50 m the follower's best answer is a poorer local one)
    track, vehicle, built = _setup(20.0)
    sol = solve_follower_response(track, vehicle, 0.2, 0.048, 0.053, built=built)
    # gap_end = t_B - t_A at the line: the follower (B) passes and ends further ahead than
    # its free-air lap alone would put it
    assert sol.gap_end_s < 0.0
    assert sol.gap_end_s < sol.free_air_gap_end_s
    assert sol.gap_end_s == pytest.approx(0.2 + sol.lap_time_s[1] - sol.lap_time_s[0], abs=1e-9)
    assert min(sol.ellipse_margin[1]) >= -1e-6          # the follower keeps its own ellipse
    assert sol.cars[1].energy_used <= 0.053 + 1e-6


def test_bad_inputs() -> None:
    track, vehicle, built = _setup()
    with pytest.raises(InputError, match="gap"):
        solve_follower_response(track, vehicle, 0.0, 0.05, 0.05, built=built)
    with pytest.raises(InputError, match="follower_energy"):
        solve_follower_response(track, vehicle, 0.5, 0.05, 1.5, built=built)


def test_response_far_apart_is_each_cars_own_lap() -> None:
    # B 3 s ahead with the same budget: A's answer to B's single-car lap is its own lap
    track, vehicle, built = _setup()
    sol, starts = solve_response(track, vehicle, -3.0, 0.05, 0.05, fixed=1, built=built)
    assert sol.method == "response" and sol.status == "solved"
    assert sol.lap_time_s[0] == pytest.approx(sol.free_air[0].lap_time_s, abs=0.05)
    assert sol.lap_time_s[1] == pytest.approx(sol.free_air[1].lap_time_s, abs=1e-9)
    assert starts["best"] == min(v for k, v in starts.items() if k != "best" and v is not None)


@pytest.mark.slow
def test_the_car_behind_beats_the_faster_cars_fastest_lap_in_its_tow() -> None:
    # docs/nash.md: the paper's case, B (4.8 %) 0.2 s ahead answers A's (5.3 %) single-car
    # lap; with the sourced wake B lets A by, tows and crosses the line first
    track, vehicle, built = _setup(20.0)
    sol, _ = solve_response(track, vehicle, -0.2, 0.053, 0.048, fixed=0, built=built)
    assert sol.gap_end_s < 0.0                              # B ahead at the line
    assert sol.lap_time_s[1] < sol.free_air[0].lap_time_s   # B's lap beats A's fastest
    assert min(sol.ellipse_margin[1]) >= -1e-6
    assert sol.cars[1].energy_used <= 0.048 + 1e-6


def test_response_bad_inputs() -> None:
    track, vehicle, built = _setup()
    with pytest.raises(InputError, match="fixed"):
        solve_response(track, vehicle, -0.2, 0.05, 0.05, fixed=2, built=built)
    with pytest.raises(InputError, match="energy_b"):
        solve_response(track, vehicle, -0.2, 0.05, 0.0, fixed=0, built=built)
