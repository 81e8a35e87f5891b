"""The follower's response: the car behind answers the leader's free-air lap (no Nash).

Where the cars meet on track the two-car lap game has no pure equilibrium under the sourced
wake (docs/nash.md: whichever car wins at the line, the other beats even its fastest lap in
the tow, :func:`solve_response`), so iterated best response cycles. A lap can still be given a
well-defined outcome by a Stackelberg-style reading of the rules of eq. 3: the car ahead keeps
its line, so it drives its own optimal lap, and the car behind makes the best of it. The follower solves its own problem
of the game (Problem 1 with eq. 1-5, slipstream and its collision ellipse) with the leader's
single-car lap fixed; the leader's outcome is that single-car lap. What this leaves out, and
the Nash game would not: the leader does not defend, and once passed it does not draft its
rival back. A dataset made this way says so in its build record (``method = "follower"``)
and its physics hash, so it is never mistaken for Nash rows.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from lapmodel.errors import InputError, SolveError
from lapmodel.lapsolution import LapSolution
from lapmodel.nash.check import BestResponder
from lapmodel.nash.game import NashSolver
from lapmodel.nash.lap_game import (
    GameParams,
    LapGame,
    LapGameSolution,
    _extend,
    _offset_start,
    _package,
    check_budgets,
    load_game_params,
    prepare_game,
)
from lapmodel.nash.types import BestResponse, GameSolution, NashOptions, PlayerPoint, Verification
from lapmodel.track.circuit import Track
from lapmodel.vehicle import VehicleParams


def solve_follower_response(track: Track, vehicle: VehicleParams, gap: float, leader_energy: float,
                            follower_energy: float, *, params: GameParams | None = None,
                            built: LapGame | None = None, options: NashOptions | None = None,
                            slipstream: bool = True) -> LapGameSolution:
    """One lap of a follower ``gap`` s behind a leader that drives its single-car lap.

    Car A of the game is the leader (starts at t = 0), car B the follower (t = ``gap``).

    Args:
        track: the circuit grid.
        vehicle: the car of both teams.
        gap: the follower's time behind the leader at the line, s (> 0).
        leader_energy, follower_energy: budgets, fractions of battery capacity in (0, 1].
        params: game constants (game.toml by default).
        built: a LapGame built earlier for this track and car.
        options: solver options (from ``params`` by default).

    Returns:
        A LapGameSolution with method "follower", status "solved"; its Nash gap is NaN (no
        equilibrium was sought) and its verification records the leader's infeasibility
        against the follower's line (the leader does not yield).

    Raises:
        InputError: a bad gap or budget.
        SolveError: a single-car lap or the follower's problem did not converge.
    """
    check_budgets((("leader_energy", leader_energy), ("follower_energy", follower_energy)))
    if isinstance(gap, bool) or not isinstance(gap, int | float) or not gap > 0.0:
        raise InputError(f"gap: the follower's gap must be > 0 s, got {gap!r}")
    params = params or load_game_params()
    lap, game, free = prepare_game(track, vehicle, float(gap), float(leader_energy),
                                   float(follower_energy), params, built, slipstream)
    n = lap.cars[0].n
    solver = NashSolver(game, options or params.nash_options())
    leader = _extend(free[0], n)
    start = PlayerPoint(_offset_start(lap.cars[1], free[1].w, lap.params.follower_offset_m),
                        None, None, float("nan"))
    t0 = time.perf_counter()
    br = solver.best_response(1, leader.x, start)
    elapsed = time.perf_counter() - t0
    if not br.success:
        raise SolveError("follower: the follower's best response did not converge", br.status, br.iterations)
    leader_point = PlayerPoint(leader.x, leader.lam_g, leader.lam_x,
                               solver.responders[0].objective(leader.x, br.point.x))
    check = Verification(kkt_residual=solver.responders[1].kkt_residual(br.point, leader.x),
                         nash_gap=float("nan"), restarts=(), verified=False, time_s=0.0,
                         infeasibility=solver.responders[0].infeasibility(leader.x, br.point.x))
    result = GameSolution("follower", (leader_point, br.point), "solved", br.iterations, 1, elapsed, check)
    return _package(lap, game, result, free, float(gap))


BEST_OF_STARTS = (("own_lap", 1.0), ("own_lap", -1.0), ("own_lap", 0.0), ("rival_line", 1.0), ("rival_line", -1.0))
"""Starts of a best-of answer: (whose single-car lap, lateral offset in units of game.toml's
``follower_offset_m``; + is left)."""


def _starts(lap: LapGame, free: tuple[LapSolution, LapSolution], y: int, fixed: int, offset_m: float) -> dict[str, PlayerPoint]:
    """The responder ``y``'s first guesses of :data:`BEST_OF_STARTS`, by name."""
    nan = float("nan")
    out = {}
    for whose, k in BEST_OF_STARTS:
        w = free[y].w if whose == "own_lap" else free[fixed].w
        name = f"{whose}{k * offset_m:+.1f}m"
        out[name] = PlayerPoint(_offset_start(lap.cars[y], w, k * offset_m) if k else w, None, None, nan)
    return out


def _best_of(responder: BestResponder, rival_x: np.ndarray, starts: dict[str, PlayerPoint]
             ) -> tuple[BestResponse, dict[str, float | None]]:
    """Solve from every start (warm where it carries multipliers, else cold); the best converged
    BestResponse (or the last failed one, with the iterations of all attempts) and each start's
    objective (None where it failed)."""
    scale = responder.player.objective_scale
    found: dict[str, float | None] = {}
    best: BestResponse | None = None
    last: BestResponse | None = None
    used = 0
    for name, start in starts.items():
        last = responder.solve(rival_x, start, warm=start.lam_g is not None, rho=0.0)
        used += last.iterations
        found[name] = last.point.f * scale if last.success else None
        if last.success and (best is None or last.point.f < best.point.f):
            best = last
    pick = best or last
    if pick is None:
        raise ValueError("follower response: no start to solve from")
    return dataclasses.replace(pick, iterations=used), found


def solve_response(track: Track, vehicle: VehicleParams, gap: float, energy_a: float, energy_b: float,
                   fixed: int, *, params: GameParams | None = None, built: LapGame | None = None,
                   options: NashOptions | None = None, slipstream: bool = True,
                   extra_starts: dict[str, PlayerPoint] | None = None,
                   ) -> tuple[LapGameSolution, dict[str, float | None]]:
    """Car ``fixed`` (0 = A, 1 = B) drives its single-car lap; the other car best-responds.

    The gap convention is the game's (``gap`` = t_B - t_A at the line, either sign). Unlike
    :func:`solve_follower_response` the responder may start ahead: this is the question
    "what can the rival do against this car's fastest lap", asked by
    ``experiments/nash_deviation.py``. The responder's problem is solved from the five starts
    of :data:`BEST_OF_STARTS` (its own single-car lap to either side and straight, the fixed
    car's line to either side: a start already in its tow), and from ``extra_starts`` (e.g. the
    answer at a neighbouring budget with its multipliers: a warm start), and the best converged
    answer is kept.

    Returns:
        The solution (method "response", status "solved", Nash gap NaN) and the responder's
        objective in seconds of lap-time equivalent (``w_pos * f``) for each start (None
        where that start failed), with the best under "best".

    Raises:
        InputError: a bad budget or ``fixed`` not 0 or 1.
        SolveError: a single-car lap failed, or no start of the responder converged.
    """
    check_budgets((("energy_a", energy_a), ("energy_b", energy_b)))
    if fixed not in (0, 1):
        raise InputError(f"fixed: must be 0 (car A) or 1 (car B), got {fixed!r}")
    params = params or load_game_params()
    lap, game, free = prepare_game(track, vehicle, float(gap), float(energy_a), float(energy_b),
                                   params, built, slipstream)
    y = 1 - fixed
    n = lap.cars[fixed].n
    solver = NashSolver(game, options or params.nash_options())
    responder = solver.responders[y]
    held = _extend(free[fixed], n)
    nan = float("nan")
    t0 = time.perf_counter()
    starts = {**_starts(lap, free, y, fixed, lap.params.follower_offset_m), **(extra_starts or {})}
    best, found = _best_of(responder, held.x, starts)
    elapsed = time.perf_counter() - t0
    if not best.success:
        raise SolveError(f"response: no start of car {'AB'[y]}'s best response converged", best.status,
                         best.iterations)
    found["best"] = best.point.f * responder.player.objective_scale
    held_point = PlayerPoint(held.x, held.lam_g, held.lam_x, solver.responders[fixed].objective(held.x, best.point.x))
    pts = (held_point, best.point) if fixed == 0 else (best.point, held_point)
    check = Verification(kkt_residual=responder.kkt_residual(best.point, held.x), nash_gap=nan, restarts=(),
                         verified=False, time_s=0.0,
                         infeasibility=solver.responders[fixed].infeasibility(held.x, best.point.x))
    result = GameSolution("response", pts, "solved", best.iterations, 1, elapsed, check)
    return _package(lap, game, result, free, float(gap)), found
