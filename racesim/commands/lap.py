"""`racesim lap ...`: one lap of one car (solve, frontier); the two-car game adds `nash`.

Each subcommand is registered by its own small function, so adding one is one more
``_register_<name>(sub)`` call in :func:`register`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from lapmodel.files import check_out_dir, write_via
from racesim.commands.lap_inputs import (
    add_common_arguments,
    parse_fraction,
    resolve_track,
    resolve_vehicle,
)

# The track (scipy) and the solver stack load in the subcommands, so that `racesim --help`
# and the other command groups do not pay for them.
if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from lapmodel.lapsolution import LapSolution
    from lapmodel.track.circuit import Track
    from lapmodel.vehicle import VehicleParams


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``lap`` group and its subcommands to the top-level parser."""
    lap = subparsers.add_parser("lap", help="one lap: a car's minimum-time lap, the frontier, two cars' game",
                                description="Solve single-car laps (Problem 1 of the paper) in free air "
                                            "(solve, frontier), or two cars on one lap as a game (nash).")
    sub = lap.add_subparsers(dest="lap_command", metavar="SUBCOMMAND", required=True)
    _register_solve(sub)
    _register_frontier(sub)
    from racesim.commands.lap_nash import add_nash_parser  # the two-car game

    add_nash_parser(sub)




def _register_solve(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("solve", help="minimum lap time for an energy budget",
                       description="Minimum-time flying lap with at most --energy of the battery.")
    add_common_arguments(p)
    p.add_argument("--energy", required=True,
                   help="energy budget, fraction of battery capacity in (0, 1]; 1.0 is flat out")
    p.add_argument("--out", default=None, help="directory for profiles.parquet and lap.png")
    p.set_defaults(func=run_solve)


def _register_frontier(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("frontier", help="lap time versus energy budget (cached)",
                       description="Free-air lap time versus energy budget, from the cache or solved.")
    add_common_arguments(p)
    p.set_defaults(func=run_frontier)








def run_solve(args: argparse.Namespace) -> int:
    """`racesim lap solve`: one cold solve, printed as JSON or a summary."""
    from lapmodel.ocp import LapOCP  # casadi is slow to import; only solving needs it
    from racesim.commands.progress import progress

    budget = parse_fraction(args.energy, "--energy")
    out_dir = check_out_dir(args.out) if args.out is not None else None
    with progress("loading the track", quiet=args.json) as bar:
        track = resolve_track(args.track, args.ds)
        vehicle = resolve_vehicle(args.vehicle)
        bar.stage(f"solving the minimum-time lap at {100 * budget:.1f} % of the battery")
        sol = LapOCP(track, vehicle).solve(budget)
    summary = solution_summary(sol, track, vehicle)
    if out_dir is not None:
        summary["outputs"] = [str(p) for p in write_outputs(sol, track, out_dir)]
    if args.json:
        print(json.dumps(summary))
    else:
        _print_summary(summary)
    return 0


def solution_summary(sol: LapSolution, track: Track, vehicle: VehicleParams) -> dict:
    """The figures of a solved lap as a JSON-able dict (keys documented in docs/lap.md)."""
    import numpy as np

    from lapmodel.vehicle import G
    from lapmodel.versions import solver_versions

    return {
        "status": sol.status, "track": track.name, "vehicle": vehicle.name, "ds": track.ds,
        "lap_time_s": sol.lap_time_s, "energy_used": sol.energy_used, "energy_used_kwh": sol.energy_used_kwh,
        "energy_budget": sol.energy_budget, "battery_capacity_kwh": sol.battery_capacity_kwh,
        "iterations": sol.iterations, "solve_time_s": sol.solve_time_s, "v_max_mps": sol.v_max_mps,
        "v_min_mps": float(sol.v.min()), "ipopt_status": sol.ipopt_status,
        "energy_breakdown_kwh": sol.energy_breakdown_kwh(),
        "decel_max_g": float(-np.min(np.gradient(sol.v, sol.t)) / G),
        "lateral_max_g": float(np.max(np.abs(sol.F_lat)) / (vehicle.mass * G)),
        "versions": solver_versions(),
    }


def _fixed(x: float, digits: int) -> str:
    """``x`` with ``digits`` decimals, and no sign on a value that rounds to zero.

    >>> _fixed(-0.001, 2), _fixed(-1.234, 2)
    ('0.00', '-1.23')
    """
    text = f"{x:.{digits}f}"
    return text.lstrip("-") if float(text) == 0.0 else text


def _print_summary(summary: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{summary['track']} / {summary['vehicle']}: minimum-time lap", show_header=False)
    table.add_row("status", f"{summary['status']} ({summary['ipopt_status']}, {summary['iterations']} iterations, "
                            f"{summary['solve_time_s']:.2f} s)")
    table.add_row("lap time", f"{summary['lap_time_s']:.3f} s")
    table.add_row("energy used", f"{100 * summary['energy_used']:.2f} % = {summary['energy_used_kwh']:.3f} kWh "
                                 f"(budget {100 * summary['energy_budget']:.2f} %)")
    # short rows: a narrow terminal folds a long one at a space, between a figure and its unit
    table.add_row("speed", f"{3.6 * summary['v_min_mps']:.0f} to {3.6 * summary['v_max_mps']:.0f} km/h")
    table.add_row("braking, lateral", f"up to {summary['decel_max_g']:.2f} g, {summary['lateral_max_g']:.2f} g")
    for k, v in summary["energy_breakdown_kwh"].items():
        table.add_row(f"{k.replace('_', ' ')} (kWh)", _fixed(v, 2))
    table.add_row("grid", f"ds = {summary['ds']:.3f} m")
    for path in summary.get("outputs", []):
        table.add_row("wrote", path)
    Console().print(table)


def write_outputs(sol: LapSolution, track: Track, out_dir: Path) -> list[Path]:
    """Write ``profiles.parquet`` and ``lap.png`` into ``out_dir``, each atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from lapmodel.lapsolution import PROFILE_UNITS

    out_dir.mkdir(parents=True, exist_ok=True)
    profiles = sol.profiles()
    schema = pa.schema([pa.field(k, pa.float64(), metadata={"unit": PROFILE_UNITS[k]}) for k in profiles],
                       metadata={"lap_time_s": repr(sol.lap_time_s), "energy_used": repr(sol.energy_used),
                                 "energy_budget": repr(sol.energy_budget), "track": track.name})
    table = pa.table({k: pa.array(v, pa.float64()) for k, v in profiles.items()}, schema=schema)
    parquet = write_via(out_dir / "profiles.parquet", lambda tmp: pq.write_table(table, tmp))
    png = write_via(out_dir / "lap.png", lambda tmp: _plot(sol, track).savefig(tmp, format="png", dpi=110))
    return [parquet, png]




def _plot(sol: LapSolution, track: Track) -> Figure:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 8), layout="constrained")
    grid = fig.add_gridspec(3, 2, width_ratios=(3, 2))
    ax_v, ax_p, ax_e = (fig.add_subplot(grid[i, 0]) for i in range(3))
    ax_v.plot(sol.s, 3.6 * sol.v)
    ax_v.set_ylabel("speed (km/h)")
    ax_p.plot(sol.s, sol.P_motor / 1e3, label="motor (< 0 regen)")
    ax_p.plot(sol.s, -sol.P_brake / 1e3, label="friction brakes")
    ax_p.set_ylabel("power (kW)")
    ax_p.legend(loc="lower right", fontsize="small")
    ax_e.plot(sol.s, sol.energy * sol.battery_capacity_kwh)
    ax_e.set_ylabel("battery energy used (kWh)")
    ax_e.set_xlabel("s (m)")
    for ax in (ax_v, ax_p, ax_e):
        ax.grid(alpha=0.3)
    ax_map = fig.add_subplot(grid[:, 1])
    left, right = track.edges()
    ax_map.plot(left[:, 0], left[:, 1], "k-", lw=0.7)
    ax_map.plot(right[:, 0], right[:, 1], "k-", lw=0.7)
    x, y = track.xy_at(sol.s, sol.y)
    line = ax_map.scatter(x, y, c=3.6 * sol.v, s=4, cmap="viridis")
    fig.colorbar(line, ax=ax_map, label="speed (km/h)", shrink=0.6)
    ax_map.set_aspect("equal")
    ax_map.set_axis_off()
    fig.suptitle(f"{track.name}: lap {sol.lap_time_s:.2f} s, energy {100 * sol.energy_used:.2f} % "
                 f"({sol.energy_used_kwh:.2f} kWh) of budget {100 * sol.energy_budget:.1f} %")
    return fig


def run_frontier(args: argparse.Namespace) -> int:
    """`racesim lap frontier`: the cached (or freshly solved) free-air frontier."""
    from lapmodel.frontier import load_frontier

    track = resolve_track(args.track, args.ds)
    vehicle = resolve_vehicle(args.vehicle)
    frontier = load_frontier(track, vehicle, float(args.ds))
    points = [{"energy": float(e), "lap_time_s": float(t)} for e, t in zip(frontier.energies, frontier.lap_times,
                                                                            strict=True)]
    doc = {"track": track.name, "vehicle": vehicle.name, "ds": track.ds, "points": points,
           "flat_out_energy": frontier.flat_out_energy, "flat_out_lap_time_s": frontier.flat_out_lap_time,
           "pit_loss_s": frontier.pit_loss_s, "physics_hash": frontier.physics_hash}
    if args.json:
        print(json.dumps(doc))
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{track.name} / {vehicle.name}: free-air frontier (ds {track.ds:.2f} m)")
    table.add_column("budget (%)", justify="right")
    table.add_column("kWh", justify="right")
    table.add_column("lap time (s)", justify="right")
    for pt in points:
        table.add_row(f"{100 * pt['energy']:.2f}", f"{pt['energy'] * vehicle.battery_capacity_kwh:.2f}",
                      f"{pt['lap_time_s']:.3f}")
    console = Console()
    console.print(table)
    console.print(f"flat out: {frontier.flat_out_lap_time:.3f} s at {100 * frontier.flat_out_energy:.2f} %; "
                  f"pit-lane loss {frontier.pit_loss_s:.2f} s")
    return 0
