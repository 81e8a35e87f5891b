"""The settings of the Nash machinery and of the lap game, read from ``game.toml``.

:class:`SolverSettings` is the one set of the solver's settings and their defaults;
:class:`NashOptions` adds the generic machinery's, :class:`GameParams` the lap game's
constants. Nothing here needs CasADi, so a race can read the game's ``k_pos`` (the
sharpness of Δp, eq. 5, which the observation shares with the lap game) without loading
the solver.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from importlib import resources
from typing import Annotated, Any

from lapmodel.config import (
    Checked,
    build,
    interval,
    non_negative,
    one_of,
    open_fraction,
    parse_toml,
    positive,
    read_toml,
)
from lapmodel.errors import InputError


@dataclass(frozen=True)
class SolverSettings(Checked):
    """How best response runs and how an equilibrium is verified: the one set of these
    settings and their defaults. The lap game reads its values from ``game.toml``
    (:class:`lapmodel.nash.lap_game.GameParams`), which says why each.

    Attributes:
        max_rounds: best-response rounds before ``ibr`` gives up.
        damping: step toward each best response (1 = plain Gauss-Seidel).
        proximal: weight rho of ``0.5 rho |x_i - x_i_previous|^2`` added to each
            best response of ``ibr`` (0 = none); it keeps rounds on one branch of
            equilibria and vanishes at the fixed point. Checks never use it.
        multistart: every ``ibr`` best response also starts cold from x0; the better
            of the two answers is kept.
        max_iter: IPOPT iteration limit of one solve.
        stall_rounds: ``ibr`` runs the verification early once neither player's objective
            has moved by more than ``nash_tol_s`` for this many rounds (0: never), and stops
            with a verified equilibrium if it passes.
        nash_tol_s: largest Nash gap (objective_scale units: seconds of lap time in the
            racing game) a verified equilibrium may have.
        perturbation: standard deviation of the perturbed verification start (absolute).
    """

    max_rounds: Annotated[int, positive] = 30
    damping: Annotated[float, open_fraction] = 1.0
    proximal: Annotated[float, non_negative] = 0.0
    multistart: bool = True
    max_iter: Annotated[int, positive] = 1000
    stall_rounds: Annotated[int, non_negative] = 2
    nash_tol_s: Annotated[float, positive] = 0.01
    perturbation: Annotated[float, non_negative] = 0.02


def _taus(v: Any) -> str | None:
    return None if v and all(t > 0 for t in v) else "must be positive"


@dataclass(frozen=True)
class NashOptions(SolverSettings):
    """How the equilibrium is sought and checked: the :class:`SolverSettings` and those of
    the generic machinery.

    Attributes:
        tol: ``ibr`` stops when max |dx / x_scale| over both players is below this.
        max_failures: consecutive failed best responses of one player before ``ibr``
            gives up (a failed player keeps its point for that round).
        max_checks: at most this many early verifications (``stall_rounds``) per solve.
        kkt_selection: weight of the sum of both players' objectives (objective_scale
            units) as the stacked KKT NLP's objective, which chooses among equilibria
            (0: a pure feasibility problem, any relaxed equilibrium).
        feas_tol: largest violation of a player's own constraints a verified point may have.
        taus: Scholtes relaxations of the ``kkt`` homotopy, decreasing.
        ipopt_tol: IPOPT ``tol`` of every solve.
        seed: seed of the perturbed verification start.
        print_level: IPOPT print level (0 silent).
    """

    tol: Annotated[float, positive] = 1e-4
    max_failures: Annotated[int, positive] = 3
    kkt_selection: float = 0.0
    feas_tol: Annotated[float, positive] = 1e-6
    max_checks: Annotated[int, non_negative] = 4
    taus: Annotated[tuple[float, ...], _taus] = (1e-2, 1e-3, 1e-4)
    ipopt_tol: Annotated[float, positive] = 1e-8
    seed: int = 0
    print_level: int = 0


@dataclass(frozen=True)
class GameParams(SolverSettings):
    """Constants of the lap game and its solver's settings (``lapmodel/data/game.toml``,
    which says why each value)."""

    k_pos: Annotated[float, positive] = 10.0
    w_pos: Annotated[float, positive] = 10.0
    t_min_s: Annotated[float, positive] = 0.15
    y_min_m: Annotated[float, positive] = 2.5
    theta: Annotated[float, interval(0.0, 0.5, lo_open=True, hi_open=True)] = 0.2
    """theta >= 0.5 would shrink the leader's ellipse to nothing (1 - 2 theta <= 0)."""
    follower_offset_m: float = 0.8
    tol_speed_mps: Annotated[float, positive] = 0.05
    tol_lateral_m: Annotated[float, positive] = 0.02
    tol_heading_rad: Annotated[float, positive] = 0.005
    tol_time_s: Annotated[float, positive] = 0.002
    tol_energy: Annotated[float, positive] = 2e-5
    repulsion_s: Annotated[float, non_negative] = 0.0
    repulsion_width: Annotated[float, positive] = 0.5
    ellipse_order: Annotated[str, one_of("held", "instant", "max")] = "held"

    def nash_options(self, **overrides: Any) -> NashOptions:
        """Solver options for this game: its settings, and ``tol`` 1 in units of
        :func:`lapmodel.nash.lap_game.change_scale`."""
        settings = {f.name: getattr(self, f.name) for f in dataclasses.fields(SolverSettings)}
        return NashOptions(**{"tol": 1.0, **settings, **overrides})


def load_game_params(text: str | None = None) -> GameParams:
    """Read the game constants (the shipped ``game.toml`` unless ``text`` is given).

    The file's tables only group the keys for its readers; every key is one field.

    >>> load_game_params().theta
    0.2
    """
    source = "game.toml"
    if text is None:
        data = read_toml(resources.files("lapmodel") / "data" / "game.toml", source)
    else:
        data = parse_toml(text, source)
    flat: dict[str, Any] = {}
    for name, table in data.items():
        if not isinstance(table, dict):
            raise InputError(f"{source}: {name}: must be a table, got {table!r}")
        flat.update(table)
    return build(GameParams, flat, source)
