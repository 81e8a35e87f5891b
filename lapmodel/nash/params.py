"""The settings of the lap game: its constants and its solver's, read from ``game.toml``.

Nothing here needs CasADi, so a race can read the game's ``k_pos`` (the sharpness of Δp,
eq. 5, which the observation shares with the lap game) without loading the solver.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from importlib import resources
from typing import TYPE_CHECKING, Annotated, Any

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

if TYPE_CHECKING:
    from lapmodel.nash.types import NashOptions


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
        from lapmodel.nash.types import NashOptions  # noqa: PLC0415 (the solver needs CasADi)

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
