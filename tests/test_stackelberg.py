"""The Stackelberg loop on toy games whose leader-follower answers are known in closed form."""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

from lapmodel.errors import InputError
from lapmodel.nash.nlp_stackelberg import NLPStackelberg
from lapmodel.nash.oracle import Candidate
from lapmodel.nash.stackelberg import StackelbergOptions, solve_stackelberg
from lapmodel.nash.types import Game, Player

NONE = ca.SX(0, 1)


def _game(x: ca.SX, fx: ca.SX, y: ca.SX, fy: ca.SX, bounds: tuple[float, float], x0: float, y0: float) -> Game:
    lo, hi = bounds
    a = Player("A", x, fx, NONE, [lo], [hi], [], [], [x0])
    b = Player("B", y, fy, NONE, [lo], [hi], [], [], [y0])
    return Game((a, b))


def cournot(a: float = 10.0, b: float = 1.0, c_l: float = 1.0, c_f: float = 3.0) -> Game:
    """Demand a - b (q_L + q_F), unit costs c_L (leader, player A) and c_F; profits maximised."""
    ql, qf = ca.SX.sym("ql"), ca.SX.sym("qf")
    price = a - b * (ql + qf)
    return _game(ql, -(price - c_l) * ql, qf, -(price - c_f) * qf, (0.0, 10.0), 4.5, 1.0)


def test_cournot_leader_quantity_is_found_by_the_refinement() -> None:
    # q_L = (a + c_F - 2 c_L) / 2b = 5.5, q_F = (a + 2 c_L - 3 c_F) / 4b = 0.75 (Nash: 3.667, 1.667;
    # the leader's monopoly quantity 4.5, its start)
    game = NLPStackelberg(cournot(), leader=0, follower_starts=[np.array([0.0]), np.array([5.0])])
    sol = solve_stackelberg(game)
    assert sol.status == "solved"
    assert float(sol.best.commitment[0]) == pytest.approx(5.5, abs=1e-3)
    assert float(sol.best.answer.answer[0]) == pytest.approx(0.75, abs=1e-3)
    assert sol.best.origin == "kkt refinement"
    assert sol.certificate.follower_regret_s <= 0.01 and sol.certificate.leader_gain_best_s <= 0.01
    assert len(sol.certificate.fresh_commitments) >= 3


def test_cournot_without_refinement_stops_short_of_the_leader_quantity() -> None:
    # robust commitments alone answer the follower's last quantities, never its reaction
    game = NLPStackelberg(cournot(), leader=0, follower_starts=[np.array([0.0])], refine=False)
    sol = solve_stackelberg(game, StackelbergOptions(max_rounds=3))
    assert abs(float(sol.best.commitment[0]) - 5.5) > 1e-2


def matching() -> Game:
    """x, y in [-1, 1]; A minimises (x - y)^2, B maximises it."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    return _game(x, (x - y) ** 2, y, -((x - y) ** 2), (-1.0, 1.0), 0.5, 0.2)


def test_matching_with_a_leading_commits_to_the_middle() -> None:
    starts = [np.array([-1.0]), np.array([1.0]), np.array([0.3])]
    sol = solve_stackelberg(NLPStackelberg(matching(), leader=0, follower_starts=starts))
    assert sol.status == "solved"
    assert float(sol.best.commitment[0]) == pytest.approx(0.0, abs=1e-4)
    assert sol.best.value == pytest.approx(1.0, abs=1e-4)
    # the refinement's false stationary point (y = x: the follower's maximum) was answered again
    # by the follower's multistart and never counted as a gain
    assert all(e.value >= 1.0 - 1e-4 for e in sol.pool)


def test_matching_with_b_leading_is_worth_nothing_to_b() -> None:
    starts = [np.array([-1.0]), np.array([1.0]), np.array([0.0])]
    sol = solve_stackelberg(NLPStackelberg(matching(), leader=1, follower_starts=starts))
    assert sol.status == "solved"
    assert sol.best.value == pytest.approx(0.0, abs=1e-6)


def two_optima() -> Game:
    """The follower minimises F = (y^2 - 1)^2 + 0.2 y on [-1, 1] (best at y = -1, a worse local
    minimum near 0.974); the leader minimises (x - y)^2."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    return _game(x, (x - y) ** 2, y, (y**2 - 1) ** 2 + 0.2 * y, (-1.0, 1.0), 0.0, 1.0)


def test_a_follower_with_two_local_optima() -> None:
    starts = [np.array([1.0]), np.array([-1.0]), np.array([0.0])]
    sol = solve_stackelberg(NLPStackelberg(two_optima(), leader=0, follower_starts=starts))
    assert sol.status == "solved"
    assert float(sol.best.commitment[0]) == pytest.approx(-1.0, abs=1e-4)
    assert sol.best.value == pytest.approx(0.0, abs=1e-6)


def test_one_warm_start_is_corrected_by_the_certificate() -> None:
    # from y = 1 alone the follower answers 0.974 and the leader would commit to x = 0.975,
    # whose true value is about 3.9; the certificate's fresh starts find y = -1
    sol = solve_stackelberg(NLPStackelberg(two_optima(), leader=0, follower_starts=[np.array([1.0])]),
                            StackelbergOptions(max_rounds=6))
    first = sol.pool[0]
    assert float(first.answers[0].answer[0]) == pytest.approx(0.9744, abs=1e-3)
    assert sol.status == "solved"
    assert float(sol.best.commitment[0]) == pytest.approx(-1.0, abs=1e-4)
    assert sol.best.value == pytest.approx(0.0, abs=1e-6)
    assert any(r.kind == "certificate" for r in sol.history[:-1])   # a certificate failed first


def tie(slope: float = 0.0) -> Game:
    """The follower minimises F = -y^2 + slope y (y = +1 and -1 tie at slope 0); the leader
    minimises L = x^2 + y."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    return _game(x, x**2 + y, y, -(y**2) + slope * y, (-1.0, 1.0), 0.5, 0.0)


def test_ties_go_against_the_leader() -> None:
    starts = [np.array([-1.0]), np.array([1.0])]
    sol = solve_stackelberg(NLPStackelberg(tie(), leader=0, follower_starts=starts))
    assert sol.status == "solved"
    assert float(sol.best.commitment[0]) == pytest.approx(0.0, abs=1e-4)
    assert sol.best.value == pytest.approx(1.0, abs=1e-6)             # y = +1 counts
    assert sol.best.value_optimistic == pytest.approx(-1.0, abs=1e-6)  # y = -1 in the leader's favour
    assert float(sol.best.answer.answer[0]) == pytest.approx(1.0, abs=1e-6)


def test_the_tie_window_is_a_setting() -> None:
    # with slope 0.001 the follower prefers y = -1 by 0.002: a tie within 0.01, not within 0.001
    starts = [np.array([-1.0]), np.array([1.0])]
    wide = solve_stackelberg(NLPStackelberg(tie(0.001), leader=0, follower_starts=starts))
    narrow = solve_stackelberg(NLPStackelberg(tie(0.001), leader=0, follower_starts=starts),
                               StackelbergOptions(tie_window=0.001))
    assert wide.best.value == pytest.approx(1.0, abs=1e-6)
    assert narrow.best.value == pytest.approx(-1.0, abs=1e-6)


class _NegativeYBreaksAConstraint(NLPStackelberg):
    """The tie game where an answer y < 0 breaks a constraint of the follower's by -y (a priced
    violation that still looks cheapest to the follower)."""

    def violation(self, commitment: object, answer: object) -> float:
        return max(0.0, -float(np.asarray(answer)[0]))


def test_an_answer_that_breaks_the_followers_constraints_does_not_count() -> None:
    # with slope 0.1 the follower prefers y = -1 (F = -1.1 against -0.9): the leader's value -1 at
    # x = 0; where y = -1 breaks a constraint, the feasible y = +1 counts and the value is +1
    starts = [np.array([-1.0]), np.array([1.0])]
    plain = solve_stackelberg(NLPStackelberg(tie(0.1), leader=0, follower_starts=starts))
    assert plain.best.value == pytest.approx(-1.0, abs=1e-6)
    sol = solve_stackelberg(_NegativeYBreaksAConstraint(tie(0.1), leader=0, follower_starts=starts))
    assert sol.status == "solved"
    assert float(sol.best.answer.answer[0]) == pytest.approx(1.0, abs=1e-6)
    assert sol.best.value == pytest.approx(1.0, abs=1e-6)
    assert sol.certificate.violation <= 1e-4
    assert any(a.violation > 0.5 for a in sol.best.answers)   # the cheaper answer was found, and set aside


def test_a_fresh_feasible_answer_replaces_one_that_breaks_the_constraints() -> None:
    # from y = -1 alone the first answer breaks the constraint; that certificate fails on its
    # violation, its fresh start y = +1 joins the pool, and the next certificate holds
    sol = solve_stackelberg(_NegativeYBreaksAConstraint(tie(0.1), leader=0, follower_starts=[np.array([-1.0])]),
                            StackelbergOptions(max_rounds=4))
    assert sol.pool[0].answers[0].violation > 0.5
    assert [r.kind for r in sol.history].count("certificate") == 2
    assert sol.status == "solved"
    assert float(sol.best.answer.answer[0]) == pytest.approx(1.0, abs=1e-6)
    assert sol.best.value == pytest.approx(1.0, abs=1e-6)
    one_round = solve_stackelberg(_NegativeYBreaksAConstraint(tie(0.1), leader=0,
                                                              follower_starts=[np.array([-1.0])]),
                                  StackelbergOptions(max_rounds=2))
    assert one_round.status == "unverified"   # its only certificate tested an infeasible answer


class _TwoFreshCommitments(NLPStackelberg):
    """The matching game where only two of each certificate's fresh commitments converge."""

    def leader_commitments(self, answers: list, incumbent: object, fresh: int) -> list[Candidate]:
        out = super().leader_commitments(answers, incumbent, fresh)
        if fresh == 0:
            return out
        return out[:2] + [dataclasses.replace(c, success=False, status="Maximum_Iterations_Exceeded") for c in out[2:]]


def test_a_gain_over_fewer_than_three_converged_commitments_certifies_nothing() -> None:
    starts = [np.array([-1.0]), np.array([1.0]), np.array([0.3])]
    sol = solve_stackelberg(_TwoFreshCommitments(matching(), leader=0, follower_starts=starts),
                            StackelbergOptions(max_rounds=2))
    assert sol.status == "unverified"
    assert math.isnan(sol.certificate.leader_gain_best_s)
    # the same game with all three converged is certified (test above)
    relaxed = solve_stackelberg(_TwoFreshCommitments(matching(), leader=0, follower_starts=starts),
                                StackelbergOptions(max_rounds=2, min_fresh_commitments=2))
    assert relaxed.status == "solved"


def test_bad_options_are_refused_by_name() -> None:
    with pytest.raises(InputError, match="tie_window"):
        StackelbergOptions(tie_window=-1.0)
    with pytest.raises(InputError, match="max_rounds"):
        StackelbergOptions(max_rounds=0)
    with pytest.raises(InputError, match="min_fresh_commitments"):
        StackelbergOptions(min_fresh_commitments=0)
    with pytest.raises(InputError, match="leader"):
        NLPStackelberg(tie(), leader=2, follower_starts=[np.array([0.0])])
