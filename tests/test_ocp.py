"""The single-car lap OCP on a coarse synthetic oval (fast), and on Zandvoort (slow)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from lap_tracks import oval_track

from lapmodel.errors import InputError, SolveError
from lapmodel.ocp import LapOCP, OCPConfig, build_car_nlp, solution_from_vector
from lapmodel.vehicle import load_vehicle


@pytest.fixture(scope="module")
def oval():
    return oval_track(ds=20.0)


@pytest.fixture(scope="module")
def ocp(oval):
    return LapOCP(oval, load_vehicle())


@pytest.fixture(scope="module")
def flat(ocp):
    return ocp.solve(1.0)


def test_flat_out_lap_respects_every_limit(oval, flat):
    vp = load_vehicle()
    assert flat.status == "solved" and flat.ipopt_status == "Solve_Succeeded"
    assert flat.s.shape == flat.v.shape == flat.t.shape == (len(oval.s),)
    half = 0.5 * vp.width
    assert np.all(flat.y <= oval.width_left - half + 1e-6)
    assert np.all(flat.y >= -(oval.width_right - half) - 1e-6)
    assert flat.grip_front.max() <= 1 + 1e-6 and flat.grip_rear.max() <= 1 + 1e-6
    assert flat.grip_rear.max() > 0.99  # a minimum-time lap uses the grip somewhere
    assert np.all(flat.P_motor <= vp.motor_power_max * (1 + 1e-6))
    assert np.all(flat.F_brake_f >= -1e-6) and np.all(flat.F_brake_r >= -1e-6)
    assert flat.energy_used < 1.0 and flat.energy[0] == 0.0


def test_lap_is_periodic_and_time_integrates_the_speed(oval, flat):
    assert flat.v[0] == flat.v[-1] and flat.y[0] == flat.y[-1] and flat.psi[0] == flat.psi[-1]
    dtds = (1 - oval.curvature * flat.y) / (flat.v * np.cos(flat.psi))
    t = np.concatenate([[0.0], np.cumsum(0.5 * (dtds[1:] + dtds[:-1]) * np.diff(flat.s))])
    np.testing.assert_allclose(flat.t, t, atol=1e-6)
    assert flat.lap_time_s == pytest.approx(t[-1])


def test_binding_budget_is_used_and_slower(ocp, flat):
    half = ocp.solve(0.5 * flat.energy_used)
    assert half.energy_used == pytest.approx(0.5 * flat.energy_used, rel=1e-5)
    assert half.lap_time_s > flat.lap_time_s + 0.1


def test_warm_start_reaches_the_cold_optimum(ocp, flat):
    budget = 0.7 * flat.energy_used
    cold = ocp.solve(budget)
    warm = ocp.solve(budget, warm=flat)
    assert warm.lap_time_s == pytest.approx(cold.lap_time_s, abs=1e-3)


def test_same_inputs_same_solution_bit_for_bit(oval):
    a = LapOCP(oval, load_vehicle()).solve(0.04)
    b = LapOCP(oval, load_vehicle()).solve(0.04)
    assert np.array_equal(a.w, b.w) and a.lap_time_s == b.lap_time_s


@pytest.mark.parametrize("budget", [0.0, -0.1, 1.5, float("nan")])
def test_bad_budget_is_input_error(ocp, budget):
    with pytest.raises(InputError, match="energy budget"):
        ocp.solve(budget)


def test_non_converged_solve_raises_with_status(oval):
    starved = LapOCP(oval, load_vehicle(), OCPConfig(max_iter=3))
    with pytest.raises(SolveError) as info:
        starved.solve(0.04)
    assert info.value.status == "Maximum_Iterations_Exceeded"
    assert info.value.iterations == 3


def test_sample_wraps_and_accumulates_time(flat):
    length = flat.s[-1]
    _, v = flat.sample("v", [0.0, length, length + 10.0])
    assert v[0] == pytest.approx(v[1]) and v[2] == pytest.approx(flat.sample("v", 10.0)[1][0])
    _, t = flat.sample("t", [length + 10.0])
    assert t[0] == pytest.approx(flat.lap_time_s + flat.sample("t", 10.0)[1][0])
    with pytest.raises(InputError, match="unknown profile"):
        flat.sample("warp", 1.0)


def _solve_nlp(nlp, p):
    solver = ca.nlpsol("t", "ipopt", {"x": nlp.w, "p": nlp.p, "f": nlp.objective, "g": nlp.g},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"})
    res = solver(x0=nlp.w0, p=p, lbx=nlp.lbw, ubx=nlp.ubw, lbg=nlp.lbg, ubg=nlp.ubg)
    assert solver.stats()["return_status"] == "Solve_Succeeded"
    return solution_from_vector(nlp, np.asarray(res["x"]).ravel(), p)


def test_builder_hooks_for_the_game(oval, flat):
    nlp = build_car_nlp(oval, load_vehicle(), prefix="A_")
    assert nlp.drag_factor.shape == (nlp.n, 1) and nlp.down_factor.shape == (nlp.n, 1)
    assert nlp.t.shape == (nlp.n + 1, 1) and "A_" in str(nlp.w[0])
    # t0 shifts the clock, not the lap
    shifted = _solve_nlp(nlp, nlp.p_value(1.0, t0=5.0))
    assert shifted.t[0] == pytest.approx(5.0)
    assert shifted.lap_time_s == pytest.approx(flat.lap_time_s, abs=1e-4)
    # a slipstream (drag factor < 1) on every node makes the same car faster
    towed = _solve_nlp(nlp, nlp.p_value(1.0, drag=0.6))
    assert towed.lap_time_s < flat.lap_time_s - 0.05
    # the factors are plain symbols the game can substitute
    lap_fn = ca.Function("lap", [nlp.w, nlp.p], [nlp.lap_time])
    assert float(lap_fn(flat.w, nlp.p_value(1.0))) == pytest.approx(flat.lap_time_s)
    assert ca.depends_on(nlp.g, nlp.drag_factor) and ca.depends_on(nlp.g, nlp.down_factor)


@pytest.mark.slow
def test_zandvoort_physical_sense_and_grid_independence():
    from lapmodel.track.circuit import load_track

    vp = load_vehicle()
    coarse = LapOCP(load_track("zandvoort", 10.0), vp)
    fine = LapOCP(load_track("zandvoort", 5.0), vp)
    flat10, flat5 = coarse.solve(1.0), fine.solve(1.0)
    assert 90.0 < flat10.lap_time_s < 125.0
    assert 0.09 < flat10.energy_used < 0.30
    assert abs(flat10.lap_time_s - flat5.lap_time_s) < 0.3
    five = coarse.solve(0.05)
    assert five.energy_used == pytest.approx(0.05, rel=1e-5)
    assert five.lap_time_s > flat10.lap_time_s + 1.0
    assert abs(fine.solve(0.05).lap_time_s - five.lap_time_s) < 0.3


def test_energy_balance_over_a_periodic_lap(flat):
    parts = flat.energy_breakdown_kwh()
    net_motor = parts["motor_drive"] - parts["regenerated"]
    sinks = parts["drag"] + parts["rolling"] + parts["friction_brakes"]
    # kinetic energy returns to its start value, potential too (closed loop): work = sinks
    assert net_motor == pytest.approx(sinks, rel=0.02)
    assert parts["battery"] == pytest.approx(net_motor + parts["losses"], rel=0.01)
    assert parts["losses"] > 0 and parts["drag"] > 0 and parts["friction_brakes"] > 0


def test_solve_takes_fixed_factors_and_start_clock(ocp, flat):
    towed = ocp.solve(1.0, t0=2.0, drag=np.full(ocp.nlp.n, 0.6))
    assert towed.t[0] == pytest.approx(2.0)
    assert towed.lap_time_s < flat.lap_time_s - 0.05


def test_warm_start_that_stalls_is_retried(ocp):
    # On this oval the adaptive barrier stalls when warm-started from 1 % at 1.5 %; the
    # monotone retry must still give the cold optimum.
    warm = ocp.solve(0.015, warm=ocp.solve(0.01))
    assert warm.lap_time_s == pytest.approx(ocp.solve(0.015).lap_time_s, abs=1e-3)
