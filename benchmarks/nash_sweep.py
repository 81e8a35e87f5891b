"""Solve one two-car lap under changed game or slipstream constants, one JSON line per run.

The experiments of docs/nash.md ("what was tried") come from this script: each run is the
same call as ``racesim lap nash`` (``lapmodel.nash.lap_game.solve_game``) with some constants of
``lapmodel/data/game.toml`` (``--game KEY=VALUE``) or of the car's ``[aero_interaction]``
table (``--aero KEY=VALUE``) replaced, so a finding can be re-run without editing the
shipped files. With ``--verbose`` every best-response round is logged to stderr.

    python benchmarks/nash_sweep.py --gap -0.2 --energy-a 0.053 --energy-b 0.048 --ds 20 \\
        --aero k_drag=0.2 --game damping=0.5
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _pairs(items: list[str], where: str) -> dict[str, str]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            sys.exit(f"{where}: expected KEY=VALUE, got {item!r}")
        out[key] = value
    return out


def _typed(template: object, values: dict[str, str], where: str) -> dict[str, object]:
    """Convert strings to the types of the dataclass fields of ``template``."""
    kinds = {f.name: type(getattr(template, f.name)) for f in dataclasses.fields(template)}
    out: dict[str, object] = {}
    for key, text in values.items():
        if key not in kinds:
            sys.exit(f"{where}: {key}: unknown (known: {sorted(kinds)})")
        kind = kinds[key]
        if kind is bool:
            out[key] = text.lower() in ("1", "true", "yes")
        else:
            try:
                out[key] = kind(text)
            except ValueError:
                sys.exit(f"{where}: {key}: not a {kind.__name__}: {text!r}")
    return out


def case_parser(description: str | None) -> argparse.ArgumentParser:
    """The arguments of one lap case: the gap, both budgets, ds and the replaced constants."""
    ap = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gap", type=float, required=True, help="t_B - t_A at the line, s")
    ap.add_argument("--energy-a", type=float, required=True, help="car A's budget, fraction")
    ap.add_argument("--energy-b", type=float, required=True, help="car B's budget, fraction")
    ap.add_argument("--ds", type=float, default=20.0, help="grid step, m (default 20)")
    ap.add_argument("--game", action="append", default=[], metavar="KEY=VALUE",
                    help="replace a game.toml constant (repeatable)")
    ap.add_argument("--aero", action="append", default=[], metavar="KEY=VALUE",
                    help="replace an [aero_interaction] constant of the car (repeatable)")
    return ap


def case_physics(args: argparse.Namespace):
    """(game overrides, aero overrides, GameParams, vehicle) with ``--game``/``--aero`` applied."""
    from lapmodel.aero import InteractionParams
    from lapmodel.nash.lap_game import GameParams, load_game_params
    from lapmodel.vehicle import load_vehicle

    game_over = _typed(GameParams(), _pairs(args.game, "--game"), "--game")
    aero_over = _typed(InteractionParams(), _pairs(args.aero, "--aero"), "--aero")
    params = dataclasses.replace(load_game_params(), **game_over)
    vehicle = load_vehicle("inmotion")
    vehicle = dataclasses.replace(vehicle, aero_interaction={**vehicle.aero_interaction, **aero_over})
    return game_over, aero_over, params, vehicle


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
    raise SystemExit(main())
