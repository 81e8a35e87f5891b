"""Lap plans: the pairing evaluation reproduces its solve; the lap game as an oracle game."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from lap_tracks import oval_track

from lapmodel.nash.follower import solve_response
from lapmodel.nash.lap_game import build_lap_game
from lapmodel.nash.lap_oracle import LapOracle
from lapmodel.nash.mixture import MixtureResponder
from lapmodel.nash.oracle import OracleOptions, double_oracle
from lapmodel.nash.plans import (
    ENERGY_PRICE,
    ENERGY_SLACK,
    FORCE_PRICE,
    FORCE_SLACK,
    PairingModel,
    plan_from_solution,
    split_forces,
)
from lapmodel.vehicle import load_vehicle

GAP, EA, EB = -0.3, 0.012, 0.011


@pytest.fixture(scope="module")
def case():
    track, vehicle = oval_track(ds=20.0), load_vehicle("inmotion")
    built = build_lap_game(track, vehicle)
    # B answers A's lap; starts that end locally infeasible stop at 300 iterations
    sol, _ = solve_response(track, vehicle, GAP, EA, EB, 0, built=built, options=built.params.nash_options(max_iter=300))
    pm = PairingModel(track, vehicle, built.params, True, GAP, (EA, EB), (500.0, 500.0))
    a = plan_from_solution(sol.free_air[0], 0, track, vehicle, "single-car")
    b = plan_from_solution(sol.cars[1], 1, track, vehicle, "response")
    return track, vehicle, built, sol, pm, a, b


def test_pairing_reproduces_the_solve(case) -> None:
    """B's answer paired with the plan it answered: its lap time, Delta p and energy."""
    _, _, built, sol, pm, a, b = case
    out = pm.evaluate(a, b).cars[1]
    solved = sol.cars[1]
    assert out.lap_time_s == pytest.approx(solved.lap_time_s, abs=1e-6)
    dp_solve = np.tanh(built.params.k_pos * (solved.t[-1] - sol.cars[0].t[-1]))
    assert out.delta_p_line == pytest.approx(dp_solve, abs=1e-6)
    assert out.energy_used <= solved.energy_used + 1e-6
    assert out.energy_used == pytest.approx(solved.energy_used, abs=1e-4)  # the split is the solve's, nearly
    assert out.violation < 1e-6 and out.delay_s < 1e-6
    # eq. 3 with B's own Delta p: the same bounded margin as the game's
    margin = sol.ellipse_margin[1]
    assert -out.intrusion == pytest.approx(min(0.0, float(np.min(margin / np.sqrt(1 + margin**2)))), abs=1e-6)


def test_single_car_plan_far_from_the_rival_is_its_free_lap(case) -> None:
    track, vehicle, _, sol, pm, a, b = case
    assert b.t[0] == pytest.approx(GAP) and a.t[0] == 0.0
    single_b = plan_from_solution(sol.free_air[1], 1, track, vehicle, "single-car", t0=GAP)
    assert single_b.t[0] == pytest.approx(GAP) and single_b.lap_time_s == pytest.approx(sol.free_air[1].lap_time_s)
    far = dataclasses.replace(b, t=b.t + 30.0)
    out = pm.car_outcome(a, far)
    assert out.lap_time_s == pytest.approx(sol.free_air[0].lap_time_s, abs=1e-5)
    assert out.energy_used <= sol.free_air[0].energy_used + 1e-6
    assert out.delta_p_line < -0.99 and out.intrusion == 0.0


def test_a_plan_driven_in_free_air_that_was_towed_overruns_and_pays(case) -> None:
    """B's answer without A's wake needs more energy: the overrun delays it by the price."""
    _, _, _, _, pm, a, b = case
    far_a = dataclasses.replace(a, t=a.t + 30.0)
    towed, alone = pm.car_outcome(b, a), pm.car_outcome(b, far_a)
    assert alone.energy_used > towed.energy_used
    tau = pm.weights * (1 - pm.track.curvature[:-1] * b.y) / (b.v * np.cos(b.psi))
    assert alone.delay_s == pytest.approx(ENERGY_PRICE * 500.0 * max(0.0, alone.overrun - ENERGY_SLACK) + FORCE_PRICE * np.sum(
        tau * np.maximum(alone.excess - FORCE_SLACK, 0).sum(axis=0)), rel=1e-9)
    assert alone.delay_s > 0
    # the delay's parts, as the Stackelberg rows keep them apart
    assert alone.excess_time_s == pytest.approx(np.sum(tau * np.maximum(alone.excess - FORCE_SLACK, 0).sum(axis=0)), rel=1e-9)
    assert alone.delay_s == pytest.approx(ENERGY_PRICE * 500.0 * max(0.0, alone.overrun - ENERGY_SLACK)
                                          + FORCE_PRICE * alone.excess_time_s, rel=1e-12)
    assert alone.lap_time_s == pytest.approx(b.lap_time_s + alone.delay_s, rel=1e-12)


def test_split_takes_the_least_battery_power() -> None:
    vp = load_vehicle("inmotion")
    v = np.full(4, 40.0)
    f_x = np.array([3000.0, -1000.0, -12000.0, -30000.0])
    fz = np.full(4, 8000.0)
    f_em, f_bf, f_br = split_forces(f_x, np.zeros(4), v, fz, fz, vp)
    assert f_em - f_bf - f_br == pytest.approx(f_x)
    assert f_em[0] == pytest.approx(3000.0) and f_em[1] == pytest.approx(-1000.0)  # all regenerated
    assert f_em[2] == pytest.approx(-vp.regen_force_max) and f_bf[2] + f_br[2] > 0  # regen limit, brakes do the rest
    assert np.all(f_bf >= 0) and np.all(f_br >= 0)


def test_mixture_nlp_with_one_rival_plan_is_the_response(case) -> None:
    """Against one plan the NLP is the responder's own problem made elastic: from the response
    it stays there (up to the smoothing term, worth about 20 ms of lap time)."""
    _, _, _, _, pm, a, b = case
    mr = MixtureResponder(pm, 1, 1)
    ans = mr.solve([a], np.array([1.0]), mr.start_from(b, [a]), "from the response", local=True)
    assert ans.success
    found, answered = pm.evaluate(a, ans.plan).cars[1], pm.evaluate(a, b).cars[1]
    assert found.cost_s == pytest.approx(answered.cost_s, abs=0.03)
    assert found.violation < 1e-4
    # the NLP's own objective is the evaluation's, plus the smoothing and energy terms
    assert ans.objective * pm.params.w_pos == pytest.approx(found.cost_s, abs=0.05)


def test_responders_of_other_lap_cases_share_their_solvers(case) -> None:
    """Another gap and other budgets on the same circuit and car: the same graph, so the same
    solver, and the same answer as a responder of that case built alone."""
    import lapmodel.nash.mixture as mixture

    track, vehicle, built, _, pm, a, b = case
    other = PairingModel(track, vehicle, built.params, True, GAP - 0.1, (EA, EB + 0.001), (480.0, 510.0))
    first = MixtureResponder(pm, 1, 1)
    first.solve([a], np.array([1.0]), first.start_from(b, [a]), "x", local=True)
    second = MixtureResponder(other, 1, 1)
    shared = second.solve([a], np.array([1.0]), second.start_from(b, [a]), "x", local=True)
    assert second._solver("local") is first._solver("local")
    mixture._SOLVERS.clear()   # the same case with solvers made afresh
    alone = MixtureResponder(other, 1, 1)
    fresh = alone.solve([a], np.array([1.0]), alone.start_from(b, [a]), "x", local=True)
    assert alone._solver("local") is not first._solver("local")
    assert np.array_equal(shared.x, fresh.x) and shared.iterations == fresh.iterations
    # no slipstream is another graph
    still = PairingModel(track, vehicle, built.params, False, GAP, (EA, EB), (500.0, 500.0))
    assert MixtureResponder(still, 1, 1)._solver("local") is not alone._solver("local")


@pytest.mark.slow
def test_lap_oracle_far_apart_is_pure_and_free_air(tmp_path) -> None:
    from lapmodel.nash.lap_oracle import LapOracleSolution
    from racesim.commands.oracle_output import write_oracle_outputs

    track, vehicle = oval_track(ds=20.0), load_vehicle("inmotion")
    orc = LapOracle(track, vehicle, -4.0, 0.012, 0.012)
    sol = double_oracle(orc, OracleOptions(tol=0.01))
    written = write_oracle_outputs(LapOracleSolution(orc, sol), track, vehicle, tmp_path)
    assert written and all(p.is_file() and p.stat().st_size > 0 for p in written)
    assert sol.pure and sol.exploitability <= 0.01
    assert [p.t[0] for p in orc.initial_plans()[1]] == pytest.approx([-4.0, -4.0])  # B starts at the gap
    (ka,), (kb,) = sol.support(0), sol.support(1)
    pair = orc.pairing(sol.plans[0][ka], sol.plans[1][kb])
    for car in (0, 1):
        assert pair.cars[car].lap_time_s == pytest.approx(orc.free[car].lap_time_s, abs=0.05)
    assert pair.gap_end_s == pytest.approx(-4.0, abs=0.05)


def test_cli_oracle_bad_input_exit_2(capsys) -> None:
    from racesim.cli import main

    assert main(["lap", "nash", "--method", "oracle", "--gap", "soon", "--energy-a", "0.05", "--energy-b", "0.05"]) == 2
    assert main(["lap", "nash", "--method", "oracle", "--gap", "-0.2", "--energy-a", "1.5", "--energy-b", "0.05"]) == 2
    assert main(["lap", "nash", "--method", "oracles", "--gap", "-0.2", "--energy-a", "0.05", "--energy-b", "0.05"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 3 and "Traceback" not in err and "oracle" in err


@pytest.mark.slow
def test_cli_far_apart_is_pure_and_free_air(capsys) -> None:
    """5 s apart at ds = 20 m: one plan each, both laps the single-car lap (109.409 s at 5 %)."""
    import json

    from racesim.cli import main

    code = main(["lap", "nash", "--track", "zandvoort", "--gap", "-5.0", "--energy-a", "0.05",
                 "--energy-b", "0.05", "--method", "oracle", "--ds", "20", "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert code == 0 and doc["status"] == "solved" and doc["pure"] and doc["equilibrium"] == "pure"
    (outcome,) = doc["outcomes"]
    for lap, free in zip(outcome["lap_time_s"], doc["free_air_lap_time_s"], strict=True):
        assert lap == pytest.approx(free, abs=0.05)
    assert doc["gap_end_s"] == pytest.approx(-5.0, abs=0.05) and doc["p_order_change"] == 0.0
