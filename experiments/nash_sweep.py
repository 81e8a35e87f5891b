"""Solve one two-car lap under changed game or slipstream constants, one JSON line per run.

The experiments of docs/nash.md ("what was tried") come from this script: each run is the
same call as ``racesim lap nash`` (``lapmodel.nash.lap_game.solve_game``) with some constants of
``lapmodel/data/game.toml`` (``--game KEY=VALUE``) or of the car's ``[aero_interaction]``
table (``--aero KEY=VALUE``) replaced, so a finding can be re-run without editing the
shipped files. With ``--verbose`` every best-response round is logged to stderr.

    python -m experiments.nash_sweep --gap -0.2 --energy-a 0.053 --energy-b 0.048 --ds 20 \\
        --aero k_drag=0.2 --game damping=0.5
"""

from __future__ import annotations

import json
import logging
import time

from experiments.common import case_parser, case_physics, run


def main(argv: list[str] | None = None) -> int:
    ap = case_parser(__doc__)
    ap.add_argument("--method", default="ibr", choices=("ibr", "kkt"))
    ap.add_argument("--no-slipstream", action="store_true")
    ap.add_argument("--verbose", action="store_true", help="log every best-response round")
    args = ap.parse_args(argv)

    from lapmodel.errors import RacesimError
    from lapmodel.nash.lap_game import solve_game

    if args.verbose:
        logging.basicConfig(format="%(asctime)s %(message)s")
        logging.getLogger("lapmodel.nash.game").setLevel(logging.DEBUG)
    game_over, aero_over, params, vehicle = case_physics(args)
    record: dict[str, object] = {"gap": args.gap, "energy_a": args.energy_a, "energy_b": args.energy_b,
                                 "ds": args.ds, "method": args.method, "slipstream": not args.no_slipstream,
                                 "game": game_over, "aero": aero_over}
    start = time.perf_counter()
    try:
        sol = solve_game("zandvoort", vehicle, args.gap, args.energy_a, args.energy_b,
                         method=args.method, ds=args.ds, slipstream=not args.no_slipstream, params=params)
    except RacesimError as exc:
        record.update({"status": "failed", "message": str(exc)})
    else:
        s = sol.summary()
        record.update({k: s[k] for k in ("status", "gap_end_s", "free_air_gap_end_s", "lap_time_s",
                                         "energy_used", "nash_gap_s", "kkt_residual", "infeasibility",
                                         "overtake", "rounds", "iterations")})
    record["wall_s"] = round(time.perf_counter() - start, 1)
    print(json.dumps(record), flush=True)
    return 0 if record["status"] == "solved" else 1


if __name__ == "__main__":
    run("nash_sweep", main)
