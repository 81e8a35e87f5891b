"""Double oracle: restricted bimatrix games, toy continuous games with known equilibria."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from lapmodel.nash.oracle import OracleError, OracleOptions, double_oracle, restricted_equilibrium
from lapmodel.nash.smooth import SmoothGame


def _regret(ca_, cb_, x, y):
    return max(x @ ca_ @ y - np.min(ca_ @ y), x @ cb_ @ y - np.min(x @ cb_))


def test_matching_pennies_is_mixed() -> None:
    ca_ = np.array([[1.0, -1.0], [-1.0, 1.0]])
    x, y, kind = restricted_equilibrium(ca_, -ca_)
    assert kind == "mixed"
    assert x == pytest.approx([0.5, 0.5]) and y == pytest.approx([0.5, 0.5])


def test_pure_equilibrium_comes_first() -> None:
    # prisoner's dilemma in costs: (defect, defect) is the only equilibrium
    ca_ = np.array([[1.0, 3.0], [0.0, 2.0]])
    x, y, kind = restricted_equilibrium(ca_, ca_.T)
    assert kind == "pure" and x == pytest.approx([0, 1]) and y == pytest.approx([0, 1])


def test_degenerate_tied_penalties() -> None:
    """Two of A's plans tie against everything (the same penalty); the game is degenerate."""
    ca_ = np.array([[1.0, -1.0], [1.0, -1.0], [-1.0, 1.0]])
    cb_ = -ca_
    x, y, kind = restricted_equilibrium(ca_, cb_)
    assert kind == "mixed"
    assert x.sum() == pytest.approx(1.0, abs=1e-12) and y.sum() == pytest.approx(1.0, abs=1e-12)
    assert _regret(ca_, cb_, x, y) < 1e-9
    assert x[0] + x[1] == pytest.approx(0.5) and y == pytest.approx([0.5, 0.5])


def test_all_tied_keeps_the_previous_support() -> None:
    """Every cell an equilibrium: the selection keeps the plans of the previous round."""
    flat = np.zeros((3, 3))
    prev = (np.array([0.0, 1.0]), np.array([0.0, 0.0, 1.0]))
    x, y, kind = restricted_equilibrium(flat, flat, prev)
    assert kind == "pure" and x == pytest.approx([0, 1, 0]) and y == pytest.approx([0, 0, 1])


def test_degenerate_lemke_howson_with_ties_in_both() -> None:
    """Rock-paper-scissors with a duplicated column for B and tied rows: still an equilibrium."""
    rps = np.array([[0.0, 1.0, -1.0], [-1.0, 0.0, 1.0], [1.0, -1.0, 0.0]])
    ca_ = np.hstack([rps, rps[:, :1]])
    x, y, _ = restricted_equilibrium(ca_, -ca_)
    assert _regret(ca_, -ca_, x, y) < 1e-9
    assert x == pytest.approx([1 / 3] * 3, abs=1e-9)


def test_only_mixed_equilibrium_of_a_continuous_game() -> None:
    """x, y in [-1, 1]; A minimises (x - y)^2, B maximises it: x = 0, y = +-1 at 1/2 each.

    B's local best response to a pure x finds one end of its box only (the cost is concave
    for B), so the answer needs both ends in B's set: the loop and its multistart must get there.
    """
    game = SmoothGame(lambda x, y: ca.sumsqr(x - y), lambda y, x: -ca.sumsqr(x - y),
                      ([-1.0], [1.0]), ([-1.0], [1.0]), ([0.5],), ([0.2],))
    sol = double_oracle(game, OracleOptions(tol=1e-3))
    assert sol.exploitability <= 1e-3
    xa = sum(p * plan[0] for p, plan in zip(sol.probs[0], sol.plans[0], strict=True))
    assert abs(xa) < 0.05
    b_support = sol.support(1)
    ends = sorted(float(sol.plans[1][k][0]) for k in b_support)
    assert len(b_support) == 2 and ends == pytest.approx([-1.0, 1.0], abs=1e-6)
    assert sol.probs[1][b_support] == pytest.approx([0.5, 0.5], abs=0.05)
    assert sol.values[0] == pytest.approx(1.0, abs=0.01) and sol.values[1] == pytest.approx(-1.0, abs=0.01)
    assert not sol.pure


def test_pure_equilibrium_game_stops_with_one_plan_each() -> None:
    """A: min (x - 0.5)^2 (dominant x = 0.5); B: min (y + x)^2 + 0.1 y^2 -> y = -x / 1.1."""
    game = SmoothGame(lambda x, y: ca.sumsqr(x - 0.5) + 0.0 * ca.sumsqr(y),
                      lambda y, x: ca.sumsqr(y + x) + 0.1 * ca.sumsqr(y),
                      ([-1.0], [1.0]), ([-1.0], [1.0]), ([0.0],), ([0.3],))
    sol = double_oracle(game, OracleOptions(tol=1e-8))
    assert sol.pure and sol.kind == "pure"
    (ka,), (kb,) = sol.support(0), sol.support(1)
    assert sol.plans[0][ka][0] == pytest.approx(0.5, abs=1e-6)
    assert sol.plans[1][kb][0] == pytest.approx(-0.5 / 1.1, abs=1e-6)


def test_caps_raise_with_the_exploitability() -> None:
    game = SmoothGame(lambda x, y: ca.sumsqr(x - y), lambda y, x: -ca.sumsqr(x - y),
                      ([-1.0], [1.0]), ([-1.0], [1.0]), ([0.5],), ([0.2],))
    with pytest.raises(OracleError, match="exploitability reached") as info:
        double_oracle(game, OracleOptions(tol=1e-6, max_rounds=2))
    assert info.value.exploitability > 1e-6 and len(info.value.history) == 2
    last = info.value.last  # the last restricted game, for diagnosis
    assert last is not None and last.rounds == 2
    for player in (0, 1):
        assert len(last.plans[player]) == last.probs[player].size == last.costs[0].shape[player]
        assert last.probs[player].sum() == pytest.approx(1.0, abs=1e-12)


def test_cli_past_a_cap_exits_1_with_the_rounds_and_no_equilibrium(monkeypatch, capsys) -> None:
    import json

    import lapmodel.nash.lap_oracle as lap_oracle
    from racesim.cli import main

    game = SmoothGame(lambda x, y: ca.sumsqr(x - y), lambda y, x: -ca.sumsqr(x - y),
                      ([-1.0], [1.0]), ([-1.0], [1.0]), ([0.5],), ([0.2],))

    def capped(*args, progress=None, **kwargs):
        return double_oracle(game, OracleOptions(tol=1e-6, max_rounds=2), progress)

    monkeypatch.setattr(lap_oracle, "solve_lap_oracle", capped)
    args = ["lap", "nash", "--method", "oracle", "--ds", "20", "--gap", "-0.2", "--energy-a", "0.05",
            "--energy-b", "0.05", "--json"]
    assert main(args) == 1
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert doc["status"] == "not_converged" and doc["rounds"] == 2 and len(doc["history"]) == 2
    assert doc["exploitability_s"] > 1e-6 and "support" not in doc and "outcomes" not in doc
    assert err.count("\n") == 1 and "exploitability reached" in err and "Traceback" not in err


@pytest.mark.parametrize("size", [12, 20])
def test_restricted_equilibrium_of_lap_like_games(size) -> None:
    """Position swings of +-10 s on lap times, with delays in a third of the pairings: the
    payoffs the lap game's rounds produce (Lemke-Howson paths there must end)."""
    rng = np.random.default_rng(size)
    cost_a = (100 + 10 * np.tanh(10 * rng.normal(0, 0.3, (size, size)))
              + 15 * rng.normal(0, 1, (size, size)) * (rng.random((size, size)) < 0.3))
    cost_b = 200 - cost_a + rng.normal(0, 0.5, (size, size))
    x, y, kind = restricted_equilibrium(cost_a, cost_b)
    assert kind == "mixed" and x.sum() == pytest.approx(1.0, abs=1e-12) and y.sum() == pytest.approx(1.0, abs=1e-12)
    assert _regret(cost_a, cost_b, x, y) < 1e-6


@pytest.mark.parametrize("shape", [(6, 3), (3, 6), (7, 5), (9, 9)])
def test_restricted_equilibrium_of_random_games(shape) -> None:
    """Non-square and larger games."""
    rng = np.random.default_rng(sum(shape))
    ca_, cb_ = rng.normal(size=shape), rng.normal(size=shape)
    x, y, _ = restricted_equilibrium(ca_, cb_)
    assert x.sum() == pytest.approx(1.0, abs=1e-12) and y.sum() == pytest.approx(1.0, abs=1e-12)
    assert min(x.min(), y.min()) >= 0 and _regret(ca_, cb_, x, y) < 1e-8
