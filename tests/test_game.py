"""Nash machinery on toy games whose equilibria are known in closed form."""

from __future__ import annotations

import re

import casadi as ca
import numpy as np
import pytest

from lapmodel.errors import InputError, SolveError
from lapmodel.nash.game import NashSolver
from lapmodel.nash.types import Game, NashOptions, Player

# the Scholtes homotopy down to 1e-6, for equilibria exact to ~1e-6
FINE = NashOptions(taus=(1e-2, 1e-3, 1e-4, 1e-5, 1e-6))


def cournot(capacity_a: float = 2.0) -> Game:
    """Cournot duopoly, price 10 - qA - qB, unit cost 1; A's output capped by a constraint.

    Unconstrained equilibrium q = 3 each; with cap K < 3 on A: qA = K, qB = (9 - K) / 2.
    """
    qa, qb = ca.SX.sym("qa"), ca.SX.sym("qb")
    price = 10.0 - qa - qb
    a = Player("A", qa, -(price - 1.0) * qa, qa, [0.0], [np.inf], [-np.inf], [capacity_a], [1.0])
    b = Player("B", qb, -(price - 1.0) * qb, ca.SX(0, 1), [0.0], [np.inf], [], [], [1.0])
    return Game((a, b))


def pursuit() -> Game:
    """Both want to sit at 0 in 2-D; only A must keep its first coordinate 1 behind B's.

    A carries the constraint (like the car behind in eq. 3), so the unique equilibrium is
    B at (0, 0) and A at (-1, 0) -- unless A is also pulled sideways by a coupled term.
    """
    xa, xb = ca.SX.sym("xa", 2), ca.SX.sym("xb", 2)
    fa = ca.sumsqr(xa) + 0.5 * xa[1] * xb[1]
    fb = ca.sumsqr(xb - ca.vertcat(0.0, 1.0)) + 0.1 * ca.dot(xb, xa)
    ga = xb[0] - xa[0]  # >= 1: A stays a unit behind
    a = Player("A", xa, fa, ga, [-5, -5], [5, 5], [1.0], [np.inf], [0.3, 0.2])
    b = Player("B", xb, fb, ca.SX(0, 1), [-5, -5], [5, 5], [], [], [0.1, -0.4])
    return Game((a, b))


def pursuit_equilibrium() -> np.ndarray:
    """Closed form of :func:`pursuit`: linear in (xa, xb) with A's constraint active.

    B: 2(xb - (0,1)) + 0.1 xa = 0;  A: xa0 = xb0 - 1, 2 xa1 + 0.5 xb1 = 0.
    """
    m = np.array([[1, 0, -1, 0],          # xa0 - xb0 = -1
                  [0, 2, 0, 0.5],         # 2 xa1 + 0.5 xb1 = 0
                  [0.1, 0, 2, 0],         # 2 xb0 + 0.1 xa0 = 0
                  [0, 0.1, 0, 2]])        # 2 xb1 - 2 + 0.1 xa1 = 0
    return np.linalg.solve(m, np.array([-1.0, 0.0, 0.0, 2.0]))


@pytest.mark.parametrize("method", ["ibr", "kkt"])
def test_cournot_with_capacity(method: str) -> None:
    sol = NashSolver(cournot(2.0), FINE).solve(method)
    assert sol.status == "solved"
    assert sol.x[0][0] == pytest.approx(2.0, abs=1e-4)
    assert sol.x[1][0] == pytest.approx(3.5, abs=1e-4)
    assert sol.nash_gap < 1e-5  # Scholtes tau = 1e-6 leaves x off by about tau
    assert sol.kkt_residual < 1e-4
    # A's capacity constraint is active with multiplier dProfit/dq = 9 - 2K - qB = 1.5
    assert sol.points[0].lam_g[0] == pytest.approx(1.5, abs=1e-3)


@pytest.mark.parametrize("method", ["ibr", "kkt", "proximal"])
def test_cournot_free(method: str) -> None:
    opts = NashOptions(proximal=1.0, tol=1e-7, max_rounds=200, stall_rounds=0) if method == "proximal" else None
    sol = NashSolver(cournot(10.0), opts).solve("ibr" if method == "proximal" else method)
    assert (sol.x[0][0], sol.x[1][0]) == pytest.approx((3.0, 3.0), abs=1e-4)


@pytest.mark.parametrize("method", ["ibr", "kkt"])
def test_pursuit_coupled_constraint(method: str) -> None:
    sol = NashSolver(pursuit(), FINE).solve(method)
    assert np.concatenate(sol.x) == pytest.approx(pursuit_equilibrium(), abs=1e-4)
    assert sol.verification.verified
    assert all(r.success for r in sol.verification.restarts)


def test_nash_gap_detects_a_non_equilibrium() -> None:
    """A point that is not an equilibrium must show a large gap and fail verification."""
    from lapmodel.nash.check import verify
    from lapmodel.nash.types import PlayerPoint

    game = cournot(10.0)
    solver = NashSolver(game)
    pts = (PlayerPoint(np.array([1.0]), None, None, 0.0), PlayerPoint(np.array([3.0]), None, None, 0.0))
    check = verify(game, solver.responders, pts, solver.options)
    # A's best answer to qB = 3 is 3, profit 9 vs 5 at qA = 1: improvement 4
    assert check.nash_gap == pytest.approx(4.0, abs=1e-5)
    assert not check.verified


def test_ibr_that_cannot_converge_raises() -> None:
    """Matching pennies on a box has no pure equilibrium reachable by best response."""
    xa, xb = ca.SX.sym("xa"), ca.SX.sym("xb")
    a = Player("A", xa, xa * xb + 0.01 * xa**2, ca.SX(0, 1), [-1], [1], [], [], [0.5])
    b = Player("B", xb, -xa * xb + 0.01 * xb**2, ca.SX(0, 1), [-1], [1], [], [], [0.5])
    with pytest.raises(SolveError) as err:
        NashSolver(Game((a, b)), NashOptions(max_rounds=8)).solve("ibr")
    assert err.value.status == "max_rounds"
    # the message says how much each player lost to the rival's next answer: x flips between
    # -1 and 1, so each answer turns the other's -1 into +1 (a loss of 2), the mark of a
    # cycle rather than a slow drift
    jumps = re.search(r"largest loss a rival's answer caused: A ([0-9.e+-]+), B ([0-9.e+-]+)", str(err.value))
    assert jumps and min(float(jumps[1]), float(jumps[2])) > 1.0


def test_kkt_finds_the_equilibrium_best_response_cycles_around() -> None:
    xa, xb = ca.SX.sym("xa"), ca.SX.sym("xb")
    a = Player("A", xa, xa * xb + 0.01 * xa**2, ca.SX(0, 1), [-1], [1], [], [], [0.5])
    b = Player("B", xb, -xa * xb + 0.01 * xb**2, ca.SX(0, 1), [-1], [1], [], [], [0.5])
    sol = NashSolver(Game((a, b))).solve("kkt")
    assert (sol.x[0][0], sol.x[1][0]) == pytest.approx((0.0, 0.0), abs=1e-4)
    assert sol.status == "solved"


def test_bad_inputs() -> None:
    with pytest.raises(InputError, match="method"):
        NashSolver(cournot()).solve("newton")
    with pytest.raises(InputError, match="damping"):
        NashOptions(damping=0.0)
    with pytest.raises(InputError, match="x0"):
        Player("A", ca.SX.sym("x", 2), ca.SX(0.0), ca.SX(0, 1), [0, 0], [1, 1], [], [], [0.0])


def test_verification_rejects_a_point_that_breaks_its_constraints() -> None:
    """A sitting on B's spot would beat any feasible answer, but it breaks its constraint."""
    from lapmodel.nash.check import verify
    from lapmodel.nash.types import PlayerPoint

    game = pursuit()
    solver = NashSolver(game)
    eq = pursuit_equilibrium()
    pts = (PlayerPoint(np.array([eq[2], eq[1]]), None, None, 0.0),  # A level with B: g = 0 < 1
           PlayerPoint(eq[2:], None, None, 0.0))
    check = verify(game, solver.responders, pts, solver.options)
    assert check.infeasibility == pytest.approx(1.0, abs=1e-9)
    assert check.nash_gap <= solver.options.nash_tol_s  # no feasible answer is better...
    assert not check.verified                          # ...yet it is no equilibrium


def test_ibr_stops_early_once_the_objectives_stall_and_the_point_verifies() -> None:
    """With a node tolerance no damped iteration reaches, the stall check ends the solve."""
    opts = NashOptions(damping=0.5, tol=1e-14, max_rounds=40, stall_rounds=2)
    sol = NashSolver(cournot(10.0), opts).solve("ibr")
    assert sol.status == "solved" and sol.rounds < 40
    assert (sol.x[0][0], sol.x[1][0]) == pytest.approx((3.0, 3.0), abs=0.05)
    assert sol.nash_gap <= opts.nash_tol_s and sol.verification.infeasibility <= opts.feas_tol
    with pytest.raises(SolveError):  # without the stall check the same solve runs out of rounds
        NashSolver(cournot(10.0), NashOptions(damping=0.5, tol=1e-14, max_rounds=40,
                                              stall_rounds=0)).solve("ibr")
