"""Is a 3 s gap far apart? The car ahead can wait for the tow.

At ``--gap -3.0`` with equal budgets the two single-car laps look like the obvious Nash
equilibrium: the car behind cannot reach the car ahead (its answer to the leader's fastest lap
is its own fastest lap from every start of ``lapmodel.nash.follower.solve_response``). The car
AHEAD, however, can: it slows on the main straight, lets the rival by, sits in its tow through
the middle of the lap and passes back before the line. Under the sourced wake the tow is worth
up to about 4.4 s a lap (docs/nash.md), so a 3 s wait can pay.

This script replays the first four rounds of ``racesim lap nash --method ibr`` (the same calls
as ``NashSolver.solve_ibr``: the car behind from its offset start, each best response warm from
the last answer and cold from the car's single-car lap), in which a cold start of the leader
finds that lap (in which round depends on the machine: the rival's line to the last digit
decides which local optimum a cold start reaches, and CPUs round differently), then scores it against the follower's exact single-car lap and polishes it with a warm
re-solve there. It prints the leader's gain over its own single-car lap (seconds of lap-time
equivalent, ``w_pos * f``) and how the lap is driven. ``--gap`` values whose wait exceeds the
tow's worth (-5 s) find nothing: a local search, so "nothing" is not a proof.

    python -m experiments.leader_wait                 # the -3 s case, about 15 s
    python -m experiments.leader_wait --gap -5.0
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from experiments.common import run


def leader_wait(gap: float, energy: float, ds: float, rounds: int = 4) -> dict[str, Any]:
    """The leader's best answer found in the first ``rounds`` ibr rounds, scored against the
    follower's single-car lap (keys: ``gain_s``, ``lap_time_s``, ``gap_end_s``, ...)."""
    import numpy as np

    from lapmodel.nash import lap_game as lg
    from lapmodel.nash.game import NashSolver
    from lapmodel.nash.types import PlayerPoint
    from lapmodel.track.circuit import load_track
    from lapmodel.vehicle import load_vehicle

    track, vehicle = load_track("zandvoort", ds), load_vehicle("inmotion")
    params = lg.load_game_params()
    lap, game, free = lg.prepare_game(track, vehicle, gap, energy, energy, params, None, True)
    n = lap.cars[0].n
    solver = NashSolver(game, params.nash_options())
    behind = 0 if gap < 0 else 1
    lead = 1 - behind
    pts = [lg._extend(f, n) for f in free]
    pts[behind] = PlayerPoint(lg._offset_start(lap.cars[behind], free[behind].w, params.follower_offset_m),
                              None, None, float("nan"))
    best: PlayerPoint | None = None
    for _ in range(rounds):
        for i in (0, 1):
            br = solver.best_response(i, pts[1 - i].x, pts[i])
            # the round's update as solve_ibr writes it, to the last bit: which local optimum
            # a cold start reaches depends on the rival's line to the last digit
            x_new = pts[i].x + solver.options.damping * (br.point.x - pts[i].x)
            pts[i] = PlayerPoint(x_new, br.point.lam_g, br.point.lam_x, br.point.f)
            if i == lead and br.success and (best is None or br.point.f < best.f):
                best = br.point
    responder, scale = solver.responders[lead], params.w_pos
    held = free[behind].w  # the follower's exact single-car lap
    single = responder.objective(free[lead].w, held) * scale
    if best is None:
        return {"gap_s": gap, "found": False}
    polished = responder.solve(held, best, warm=True)
    point = polished.point if polished.success else best
    w = (point.x, held) if lead == 0 else (held, point.x)
    pv = game.p_value
    drag = [np.asarray(v).ravel() for v in lap.factors(w[0], w[1], pv)][2 * lead]
    cars = [lg.solution_from_vector(car, wi, car.p_value(pv[2 * k], pv[2 * k + 1], np.ones(n), np.ones(n)),
                                    status="x", iterations=0, solve_time_s=0.0)
            for k, (car, wi) in enumerate(zip(lap.cars, w, strict=True))]
    t_gap = cars[lead].t[:n] - cars[behind].t[:n]   # > 0 where the leader is behind
    behind_s = track.s[:n][t_gap > 0]
    return {
        "gap_s": gap, "energy": energy, "ds": ds, "found": True,
        "polish": polished.status,
        "single_car_objective_s": single,
        "wait_objective_s": responder.objective(point.x, held) * scale,
        "gain_s": single - responder.objective(point.x, held) * scale,
        "infeasibility": responder.infeasibility(point.x, held),
        "lap_time_s": {"leader": cars[lead].lap_time_s, "leader_single_car": free[lead].lap_time_s,
                       "follower": cars[behind].lap_time_s},
        "gap_end_s": float(cars[1].t[-1] - cars[0].t[-1]),
        "leader_behind_from_m": float(behind_s.min()) if behind_s.size else None,
        "leader_behind_to_m": float(behind_s.max()) if behind_s.size else None,
        "leader_min_drag_factor": float(drag.min()),
        "leader_mean_drag_factor": float(drag.mean()),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.leader_wait", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--gap", type=float, default=-3.0, help="t_B - t_A at the line, s (default -3.0)")
    parser.add_argument("--energy", type=float, default=0.05, help="both budgets (default 0.05)")
    parser.add_argument("--ds", type=float, default=20.0, help="grid step, m (default 20)")
    args = parser.parse_args(argv)
    print(json.dumps(leader_wait(args.gap, args.energy, args.ds), indent=1))
    return 0


if __name__ == "__main__":
    run("leader_wait", main)
