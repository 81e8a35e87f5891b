"""Can the car that loses at the line always turn the lap round? A test for pure equilibria.

A pure Nash equilibrium of the lap game (docs/nash.md) is a pair of laps in which neither car
gains by changing its own. Ask, for each car X in turn: X drives its fastest lap for its budget
(its single-car lap, with no regard for the rival) and the rival Y answers with its best
response to that fixed lap (the game's own problem for Y: slipstream, eq. 3 with its own
Delta p, Problem 1's objective). If Y finishes ahead even of X's fastest lap, then X has no lap
that wins against every answer of Y; a slower or less direct lap of X only gives Y an easier
tow (the car behind spends less to hold a slower car and keeps more for the pass). When this
holds for both cars, every pair of laps has a car that loses at the line and can turn the lap
round by a unilateral change worth about ``2 w_pos`` (two units of Delta p): the lap has no
pure equilibrium, and iterated best response must cycle, as it does (docs/nash.md).

Y's best response is tried from three starts and the best answer is kept: its own single-car
lap laterally offset (as ``lapmodel.nash.follower``), the same cold, and X's line offset (a start
already in X's tow). These are local solves: a "no" (Y does not pass) is not a proof that Y
cannot, a "yes" is a lap that IPOPT solved and that the script checks against eq. 3.

    python -m experiments.nash_deviation --gap -0.2 --energy-a 0.053 --energy-b 0.048
    python -m experiments.nash_deviation --gap -0.2 --energy-a 0.053 --energy-b 0.048 --aero k_drag=0.2
"""

from __future__ import annotations

import json
import sys
import time

from experiments.common import (  # the same case arguments as nash_sweep
    case_parser,
    case_physics,
    run,
)


def main(argv: list[str] | None = None) -> int:
    args = case_parser(__doc__).parse_args(argv)

    import numpy as np

    from lapmodel.errors import InputError, SolveError
    from lapmodel.nash.follower import solve_response
    from lapmodel.nash.lap_game import build_lap_game
    from lapmodel.track.circuit import load_track

    game_over, aero_over, params, vehicle = case_physics(args)
    track = load_track("zandvoort", ds=args.ds)
    built = build_lap_game(track, vehicle, params, True)
    names = ("A", "B")
    rows = []
    for fixed in (0, 1):
        t0 = time.perf_counter()
        try:
            sol, starts = solve_response(track, vehicle, args.gap, args.energy_a, args.energy_b, fixed,
                                         params=params, built=built)
        except InputError as exc:
            print(f"nash_deviation: {exc}", file=sys.stderr)
            return 2
        except SolveError as exc:
            print(f"nash_deviation: solve failed: {exc} (status {exc.status})", file=sys.stderr)
            return 1
        y = 1 - fixed
        gap_end = sol.gap_end_s
        responder_ahead = bool(gap_end > 0) if y == 0 else bool(gap_end < 0)
        s = sol.summary()
        rows.append({
            "fixed": names[fixed], "responder": names[y], "gap_start_s": args.gap,
            "gap_end_s": round(gap_end, 4), "free_air_gap_end_s": round(sol.free_air_gap_end_s, 4),
            "responder_ahead_at_line": responder_ahead,
            "lap_time_s": [round(t, 3) for t in s["lap_time_s"]],
            "free_air_lap_time_s": [round(t, 3) for t in s["free_air_lap_time_s"]],
            "energy_used": [round(e, 5) for e in s["energy_used"]],
            "responder_objective_s": round(starts["best"], 3),
            "objective_by_start_s": {k: (None if v is None else round(v, 3)) for k, v in starts.items()
                                     if k != "best"},
            "responder_min_margin": round(float(np.min(sol.ellipse_margin[y])), 4),
            "fixed_min_margin": round(float(np.min(sol.ellipse_margin[fixed])), 4),
            "wall_s": round(time.perf_counter() - t0, 1),
            "aero": aero_over, "game": game_over, "ds": args.ds,
        })
        print(json.dumps(rows[-1]), flush=True)
    both = all(r["responder_ahead_at_line"] for r in rows)
    print(json.dumps({"each_loser_turns_the_lap_round": both,
                      "reading": ("no pure equilibrium: whichever car wins, the other has a winning "
                                  "unilateral answer even to the winner's fastest lap")
                      if both else "a car has a lap that its rival's best responses found do not beat"}))
    return 0


if __name__ == "__main__":
    run("nash_deviation", main)
