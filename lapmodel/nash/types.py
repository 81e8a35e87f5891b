"""The shared records of the Nash machinery: a game, its options, points, checks, solutions.

:mod:`lapmodel.nash.game` (the solvers), :mod:`lapmodel.nash.check` (best responses and
verification) and :mod:`lapmodel.nash.kkt` (the stacked KKT NLP) all speak these types and
import them from here, so none of the three imports another for its types.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from lapmodel.errors import InputError
from lapmodel.nash.params import NashOptions as NashOptions  # the options live with the settings


@dataclass(frozen=True, eq=False)
class Player:
    """One player's problem; ``f`` and ``g`` may use the rival's symbols and ``Game.p``.

    Attributes:
        name: label used in messages ("A", "B").
        x: own decision vector (SX column).
        f: objective (scalar SX).
        g: constraints (SX column, may be empty).
        lbx, ubx: bounds on ``x``.
        lbg, ubg: bounds on ``g`` (equal entries are equalities).
        x0: the player's start, e.g. its single-player solution.
        objective_scale: converts an objective difference into reporting units
            (seconds of lap time for the racing game: ``w_pos``).
        x_scale: change of each variable that counts as one unit in the ``ibr``
            convergence test (ones by default; very large for variables to ignore).
    """

    name: str
    x: ca.SX
    f: ca.SX
    g: ca.SX
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    x0: np.ndarray
    objective_scale: float = 1.0
    x_scale: np.ndarray | None = None

    def __post_init__(self) -> None:
        n, m = self.x.numel(), self.g.numel()
        for label, arr, size in (("lbx", self.lbx, n), ("ubx", self.ubx, n), ("x0", self.x0, n),
                                 ("lbg", self.lbg, m), ("ubg", self.ubg, m)):
            a = np.asarray(arr, dtype=float).ravel()
            if a.size != size:
                raise InputError(f"player {self.name}: {label}: expected {size} entries, got {a.size}")
            object.__setattr__(self, label, a)
        scale = np.ones(n) if self.x_scale is None else np.asarray(self.x_scale, float).ravel()
        if scale.size != n or np.any(scale <= 0):
            raise InputError(f"player {self.name}: x_scale: need {n} positive entries")
        object.__setattr__(self, "x_scale", scale)


@dataclass(frozen=True, eq=False)
class Game:
    """Two players, the numeric values of their shared parameters ``p``, and a homotopy."""

    players: tuple[Player, Player]
    p: ca.SX = field(default_factory=lambda: ca.SX(0, 1))
    p_value: np.ndarray = field(default_factory=lambda: np.zeros(0))
    homotopy: tuple[np.ndarray, ...] = ()
    """Parameter values of easier problems, in order toward ``p_value``: a best response
    that fails from every start is re-tried along them (e.g. a growing collision ellipse)."""

    def rival(self, i: int) -> Player:
        """The other player of player ``i``."""
        return self.players[1 - i]


@dataclass(frozen=True, eq=False)
class PlayerPoint:
    """One player's solution: variables, multipliers (CasADi signs) and objective."""

    x: np.ndarray
    lam_g: np.ndarray | None
    lam_x: np.ndarray | None
    f: float


@dataclass(frozen=True, eq=False)
class BestResponse:
    """The outcome of one best-response solve."""

    point: PlayerPoint
    success: bool
    status: str
    iterations: int
    partial: bool = False
    """Failed, but ``point`` answers an easier homotopy step of the same problem."""


@dataclass(frozen=True)
class Restart:
    """One verification re-solve of a player's own problem with the rival fixed."""

    player: str
    start: str
    success: bool
    status: str
    improvement: float
    """Objective at the equilibrium minus the re-solved one, times objective_scale."""


@dataclass(frozen=True)
class Verification:
    """What the checks found at a candidate equilibrium.

    Attributes:
        kkt_residual: max over players of the inf-norm of stationarity, primal
            infeasibility and complementarity, with the multipliers of a warm re-solve.
        nash_gap: largest improvement any successful restart found (>= 0), in the
            players' objective_scale units; NaN when a player had no successful restart.
        restarts: every restart, successful or not.
        verified: nash_gap <= nash_tol_s, every player had a successful restart and both
            points satisfy their own constraints (infeasibility <= feas_tol).
        time_s: wall time of the checks.
        infeasibility: max over players of the largest violation of its own constraints
            and bounds with the rival's point fixed.
    """

    kkt_residual: float
    nash_gap: float
    restarts: tuple[Restart, ...]
    verified: bool
    time_s: float
    infeasibility: float = 0.0


@dataclass(frozen=True, eq=False)
class GameSolution:
    """A verified (or visibly unverified) equilibrium of a :class:`Game`.

    Attributes:
        method: "ibr" or "kkt".
        points: each player's solution with its multipliers and objective.
        status: "solved" when verified (Nash gap <= ``nash_tol_s``), else "unverified".
        iterations: IPOPT iterations of the method (verification not included).
        rounds: best-response rounds (ibr) or homotopy steps (kkt).
        solve_time_s: wall time of the method.
        verification: KKT residual, Nash gap and the restarts that measured it.
        history: the largest scaled change after each round (ibr) or the tau of each step.
    """

    method: str
    points: tuple[PlayerPoint, PlayerPoint]
    status: str
    iterations: int
    rounds: int
    solve_time_s: float
    verification: Verification
    history: tuple[float, ...] = ()

    @property
    def x(self) -> tuple[np.ndarray, np.ndarray]:
        """Both players' decision vectors."""
        return self.points[0].x, self.points[1].x

    @property
    def nash_gap(self) -> float:
        """Largest improvement a player found alone (objective_scale units)."""
        return self.verification.nash_gap

    @property
    def kkt_residual(self) -> float:
        """Largest KKT violation of either player at the equilibrium."""
        return self.verification.kkt_residual
