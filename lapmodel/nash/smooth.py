"""Small continuous games for the double oracle: smooth costs of two vectors in boxes.

Each player's best response to a rival mixture is one IPOPT NLP, ``min_x sum_j q_j
f_i(x, x_rival_j)`` over its box, built once per support size and re-solved from several
starts: its plans in the current mixture (most probable first), its starting plans and, for
the certificate, random points of its box. Used by the tests, where equilibria are known in
closed form, and as the smallest example of :class:`lapmodel.nash.oracle.OracleGame`.

>>> import casadi as ca
>>> g = SmoothGame(lambda x, y: ca.sumsqr(x - y), lambda y, x: -ca.sumsqr(x - y),
...                ([-1.0], [1.0]), ([-1.0], [1.0]), ([0.5],), ([0.2],))
>>> g.pairing_costs(np.array([0.5]), np.array([-1.0]))
(2.25, -2.25)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np

from lapmodel.interrupts import raise_if_interrupted
from lapmodel.nash.oracle import Candidate

Cost = Callable[[ca.SX, ca.SX], ca.SX]
"""f(own, rival) -> scalar cost (minimised)."""


class SmoothGame:
    """Two players with box constraints and smooth costs (see the module docstring).

    Args:
        cost_a: player 0's cost f_0(x_0, x_1).
        cost_b: player 1's cost f_1(x_1, x_0) (its own vector first).
        box_a, box_b: (lower, upper) bounds of each player's vector.
        starts_a, starts_b: each player's starting plans.
        seed: of the certificate's random starts.
    """

    def __init__(self, cost_a: Cost, cost_b: Cost, box_a: tuple[Sequence[float], Sequence[float]],
                 box_b: tuple[Sequence[float], Sequence[float]], starts_a: Sequence[Sequence[float]],
                 starts_b: Sequence[Sequence[float]], seed: int = 0) -> None:
        self.costs = (cost_a, cost_b)
        self.boxes = tuple((np.asarray(lo, float), np.asarray(hi, float)) for lo, hi in (box_a, box_b))
        self.starts = ([np.asarray(s, float) for s in starts_a], [np.asarray(s, float) for s in starts_b])
        self.dims = (self.boxes[0][0].size, self.boxes[1][0].size)
        own, rival = (ca.SX.sym("a", self.dims[0]), ca.SX.sym("b", self.dims[1]))
        self._eval = (ca.Function("fa", [own, rival], [cost_a(own, rival)]),
                      ca.Function("fb", [rival, own], [cost_b(rival, own)]))
        self._solvers: dict[tuple[int, int], ca.Function] = {}
        self._rng = np.random.default_rng(seed)

    def initial_plans(self) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """The starting plans."""
        return list(self.starts[0]), list(self.starts[1])

    def pairing_costs(self, a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
        """Both costs when player 0 plays ``a`` and player 1 plays ``b``."""
        return float(self._eval[0](a, b)), float(self._eval[1](b, a))

    def same(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Plans within 1e-6 of each other."""
        return bool(np.allclose(a, b, atol=1e-6, rtol=0.0))

    def _solver(self, i: int, size: int) -> ca.Function:
        if (i, size) not in self._solvers:
            x = ca.SX.sym("x", self.dims[i])
            rivals = [ca.SX.sym(f"r{j}", self.dims[1 - i]) for j in range(size)]
            q = ca.SX.sym("q", size)
            f = sum(q[j] * self.costs[i](x, rivals[j]) for j in range(size))
            nlp = {"x": x, "p": ca.vertcat(q, *rivals), "f": f}
            opts: dict[str, Any] = {"ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-10}, "print_time": False}
            self._solvers[(i, size)] = ca.nlpsol(f"smooth_br{i}_{size}", "ipopt", nlp, opts)
        return self._solvers[(i, size)]

    def best_responses(self, player: int, rivals: list[np.ndarray], probs: np.ndarray,
                       own: list[np.ndarray], own_probs: np.ndarray, thorough: bool) -> list[Candidate]:
        """Local answers from the mixture's own plans, the starting plans and (``thorough``)
        two random points of the box."""
        lo, hi = self.boxes[player]
        starts = [(f"support {k}", p) for k, p in enumerate(own)]
        starts += [(f"start {k}", p) for k, p in enumerate(self.starts[player])]
        if thorough:
            starts += [(f"random {k}", self._rng.uniform(lo, hi)) for k in range(2)]
        solver = self._solver(player, len(rivals))
        p = np.concatenate([probs, *rivals])
        out = []
        for label, x0 in starts:
            sol = solver(x0=np.clip(x0, lo, hi), p=p, lbx=lo, ubx=hi)
            raise_if_interrupted()  # CasADi turned a Ctrl-C or SIGTERM into a failed solve
            stats = solver.stats()
            out.append(Candidate(np.asarray(sol["x"]).ravel(), label, bool(stats["success"]),
                                 str(stats["return_status"])))
        return out
