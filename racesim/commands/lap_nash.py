"""`racesim lap nash`: the two-car lap game (Nash equilibrium), as JSON, a table or files.

Registered into the ``lap`` group by :func:`add_nash_parser` (called from
``racesim/commands/lap.py``). ``--gap`` is ``t_B - t_A`` at the line: -0.2 means B leads
by 0.2 s (DESIGN.md). A result that fails its verification is printed with status
"unverified" and the command exits with status 1.
"""

from __future__ import annotations

import argparse
import json
import math

from lapmodel.defaults import DEFAULT_TRACK, DEFAULT_VEHICLE
from lapmodel.errors import InputError
from lapmodel.files import check_out_dir
from lapmodel.versions import solver_versions
from racesim.commands.replay import rrd_path

NASH_LOGGERS = ("lapmodel.nash.game", "lapmodel.nash.kkt")
"""Where the game's solvers log their rounds (shown above the progress spinner)."""


def add_nash_parser(lap_subparsers: argparse._SubParsersAction) -> None:
    """Add ``nash`` to the subcommands of ``racesim lap``."""
    p = lap_subparsers.add_parser(
        "nash", help="two cars on one lap as a game: Nash equilibria, or the car ahead commits (stackelberg)",
        description="Solve the two-car lap game of de Vries et al. (eq. 1-5, Problem 1 per car) and "
                    "certify its answer: a pure Nash equilibrium verified by best responses (ibr, kkt), "
                    "a mixed one over lap plans (oracle), or the Stackelberg lap, the car ahead committed "
                    "and the car behind answering (stackelberg).")
    p.add_argument("--track", default=DEFAULT_TRACK, help=f"circuit name or path to its TOML (default {DEFAULT_TRACK})")
    p.add_argument("--vehicle", default=DEFAULT_VEHICLE, help=f"car name or path to its TOML (default {DEFAULT_VEHICLE})")
    p.add_argument("--ds", default="10", help="grid step along the track, m (default 10)")
    p.add_argument("--gap", required=True, help="t_B - t_A at the line, s; -0.2: B leads by 0.2 s")
    p.add_argument("--energy-a", required=True, help="car A's energy budget, fraction of capacity in (0, 1]")
    p.add_argument("--energy-b", required=True, help="car B's energy budget, fraction of capacity in (0, 1]")
    p.add_argument("--method", default="ibr", help="ibr (iterated best response), kkt (stacked KKT), oracle "
                                                "(a mixed equilibrium over lap plans, by double oracle) or "
                                                "stackelberg (the car ahead commits, the car behind answers; "
                                                "docs/nash.md)")
    p.add_argument("--no-slipstream", action="store_true",
                   help="switch the aerodynamic interaction off (collision avoidance stays)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a summary")
    p.add_argument("--out", default=None, help="directory for profiles_a/b.parquet and the two figures")
    p.add_argument("--rrd", default=None, metavar="FILE.rrd",
                   help="write a Rerun recording of the lap: both racing lines, speed, power and gap over s")
    p.add_argument("--verbose", action="store_true",
                   help="log every best-response round (objectives, change, verification) to stderr")
    p.set_defaults(func=run_nash)


def _number(text: str, field: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{field}: must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise InputError(f"{field}: must be finite, got {text!r}")
    return value


def _fraction(text: str, field: str) -> float:
    value = _number(text, field)
    if not 0.0 < value <= 1.0:
        raise InputError(f"{field}: must be a fraction of battery capacity in (0, 1], got {text}")
    return value


def run_nash(args: argparse.Namespace) -> int:
    """Solve, verify and report one two-car lap; exit 1 when the result is unverified."""
    gap = _number(args.gap, "--gap")
    energy_a = _fraction(args.energy_a, "--energy-a")
    energy_b = _fraction(args.energy_b, "--energy-b")
    if args.method not in ("ibr", "kkt", "oracle", "stackelberg"):
        raise InputError(f"--method: must be 'ibr', 'kkt', 'oracle' or 'stackelberg', got {args.method!r}")
    rrd = rrd_path(args.rrd, "--rrd") if args.rrd is not None else None  # checked before the long solve
    out_dir = check_out_dir(args.out) if args.out is not None else None
    if args.method == "stackelberg":
        from racesim.commands.lap_stackelberg import run_stackelberg

        return run_stackelberg(args, gap, energy_a, energy_b, rrd, out_dir)
    if args.method == "oracle":
        from racesim.commands.lap_oracle import run_oracle

        return run_oracle(args, gap, energy_a, energy_b, rrd)
    if getattr(args, "verbose", False):
        import logging

        logging.basicConfig(format="%(asctime)s %(message)s")
        logging.getLogger("lapmodel.nash.game").setLevel(logging.DEBUG)
    from lapmodel.nash.lap_game import solve_game  # lazy: casadi import is slow
    from racesim.commands.lap_inputs import resolve_track, resolve_vehicle
    from racesim.commands.progress import progress

    # Each round of the solver is printed as it ends (--verbose prints them with timestamps).
    rounds = () if args.verbose else NASH_LOGGERS
    with progress(f"two-car lap game ({args.method}): solving", quiet=args.json, loggers=rounds):
        track = resolve_track(args.track, args.ds)
        vehicle = resolve_vehicle(args.vehicle)
        sol = solve_game(track, vehicle, gap, energy_a, energy_b, method=args.method,
                         slipstream=not args.no_slipstream)
    summary = sol.summary()
    summary.update({"track": track.name, "vehicle": vehicle.name, "ds": track.ds,
                    "versions": solver_versions()})
    if out_dir is not None:
        from racesim.commands.nash_output import write_nash_outputs

        summary["outputs"] = [str(p) for p in write_nash_outputs(sol, track, vehicle, out_dir)]
    if rrd is not None and sol.status == "solved":  # an unverified point is no result to replay
        from racesim.replay.race_replay import lap_game_cars, record_lap_game

        summary["rrd"] = str(record_lap_game(track, lap_game_cars(sol), rrd))
    if args.json:
        print(json.dumps(summary))
    else:
        _print_summary(summary)
    return 0 if sol.status == "solved" else 1


def _print_summary(s: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{s['track']}: two-car lap ({s['method']}, slipstream "
                        f"{'on' if s['slipstream'] else 'off'})", show_header=False)
    table.add_row("status", f"{s['status']} ({s['iterations']} IPOPT iterations, {s['rounds']} rounds, "
                            f"{s['solve_time_s']:.1f} s + {s['verify_time_s']:.1f} s verification)")
    table.add_row("gap t_B - t_A", f"{s['gap_start_s']:+.3f} s -> {s['gap_end_s']:+.3f} s "
                                   f"(free air predicts {s['free_air_gap_end_s']:+.3f} s)")
    table.add_row("lap time A / B", f"{s['lap_time_s'][0]:.3f} / {s['lap_time_s'][1]:.3f} s (free air "
                                    f"{s['free_air_lap_time_s'][0]:.3f} / {s['free_air_lap_time_s'][1]:.3f})")
    table.add_row("energy A / B", f"{100 * s['energy_used'][0]:.2f} / {100 * s['energy_used'][1]:.2f} % "
                                  f"({s['energy_used_kwh'][0]:.3f} / {s['energy_used_kwh'][1]:.3f} kWh)")
    table.add_row("overtake", "yes" if s["overtake"] else "no")
    table.add_row("Nash gap", f"{s['nash_gap_s']:.2e} s   KKT residual {s['kkt_residual']:.2e}")
    for path in [*s.get("outputs", []), *([s["rrd"]] if "rrd" in s else [])]:
        table.add_row("wrote", path)
    Console().print(table)
