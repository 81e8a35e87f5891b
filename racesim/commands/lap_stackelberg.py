"""`racesim lap nash --method stackelberg`: the car ahead commits to its lap, the car behind answers.

Prints the equilibrium and its certificate (a table, or one JSON object with ``--json``); with
``--out DIR`` writes ``stackelberg.json`` and two figures like the paper's figs. 4 and 5:

* ``stackelberg_profiles.png``: speed, motor power, the gap ``t_B - t_A`` and battery energy
  over s for the committed plan, the follower's answer, and the leader's single-car lap with
  the follower's answer to it (what the commitment changes);
* ``stackelberg_lines.png``: both racing lines through Turns 9-10 with the cars to scale.

A solve whose certificate fails prints what it reached and exits 1.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from lapmodel.files import write_via
from lapmodel.versions import solver_versions


def run_stackelberg(args: argparse.Namespace, gap: float, energy_a: float, energy_b: float,
                    rrd: Path | None, out_dir: Path | None) -> int:
    """Solve one lap case as a Stackelberg game and report it; 0 when certified, else 1."""
    import logging

    from rich.console import Console

    from lapmodel.nash.lap_stackelberg import solve_lap_stackelberg  # casadi import is slow
    from racesim.commands.lap_inputs import resolve_track, resolve_vehicle

    err = Console(stderr=True)
    if args.verbose:
        logging.basicConfig(format="%(asctime)s %(message)s")
        logging.getLogger("lapmodel.nash.lap_stackelberg").setLevel(logging.DEBUG)
    track = resolve_track(args.track, args.ds)
    vehicle = resolve_vehicle(args.vehicle)

    def progress(r: Any) -> None:
        if args.json and not args.verbose:
            return
        found = ", ".join(f"{o}: {v:.3f} s" for o, v in r.candidates) or "nothing new"
        err.print(f"round {r.round} ({r.kind}): best leader value {r.best_value:.3f} s, pool {r.pool_size}; "
                  f"{found}; {r.time_s:.0f} s")

    sol = solve_lap_stackelberg(track, vehicle, gap, energy_a, energy_b, slipstream=not args.no_slipstream,
                                progress=progress)
    summary = sol.summary()
    summary.update({"track": track.name, "vehicle": vehicle.name, "ds": track.ds, "versions": solver_versions()})
    if out_dir is not None:
        summary["outputs"] = [str(p) for p in write_stackelberg_outputs(sol, track, vehicle, out_dir, summary)]
    if rrd is not None and sol.status == "solved":  # an uncertified answer is no result to replay
        from racesim.replay.race_replay import record_lap_game

        summary["rrd"] = str(record_lap_game(track, equilibrium_cars(sol), rrd))
    if args.json:
        print(json.dumps(summary))
    else:
        _print_summary(summary)
    return 0 if sol.status == "solved" else 1


def equilibrium_cars(sol: Any) -> list[Any]:
    """The committed plan and the answer as cars of the lap recording."""
    from racesim.replay.race_replay import LapGameCar

    game, pair = sol.game, sol.pairing
    s = np.asarray(game.track.s, float)
    cars = []
    for car, plan in enumerate(sol.plans()):
        role = "leader" if car == game.leader else "follower"
        power = np.append(pair.cars[car].f_em * plan.v, pair.cars[car].f_em[0] * plan.v[0]) / 1e3
        cars.append(LapGameCar(name=f"{'AB'[car]}_{role}", s=s, t=plan.t, lateral=np.append(plan.y, plan.y[0]),
                               v=np.append(plan.v, plan.v[0]), power_kw=power))
    return cars


def _print_summary(s: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    leader, follower = s["leader"], "B" if s["leader"] == "A" else "A"
    table = Table(title=f"{s['track']}: two-car lap, Stackelberg ({leader} ahead commits, {follower} answers; "
                        f"slipstream {'on' if s['slipstream'] else 'off'})")
    for col in ("car", "role", "lap (s)", "free air (s)", "energy (%)", "budget (%)"):
        table.add_column(col)
    for k, car in enumerate("AB"):
        table.add_row(car, "leader" if car == leader else "follower", f"{s['lap_time_s'][k]:.3f}",
                      f"{s['free_air_lap_time_s'][k]:.3f}", f"{100 * s['energy_used'][k]:.2f}",
                      f"{100 * s['energy_budget'][k]:.2f}")
    console.print(table)
    console.print(f"status {s['status']}: gap {s['gap_start_s']:+.3f} s -> {s['gap_end_s']:+.3f} s "
                  f"({'the order changes' if s['order_change'] else 'no change of order'}); "
                  f"the leader commits to {s['commitment']!r}, worth {s['leader_value_s']:.3f} s "
                  f"(its single-car lap {s['leader_value_single_car_s']:.3f} s)")
    console.print(f"certificate: follower regret {s['follower_regret_s']:.4f} s, best fresh leader gain "
                  f"{s['leader_gain_best_s']:.4f} s (each must be <= 0.01), follower violation "
                  f"{s['follower_violation']:.1e}; the follower's best answer reached from "
                  f"{s['follower_answers_at_best']} of {s['follower_answers']} starts; "
                  f"{s['rounds']} rounds, pool {s['pool_size']}, {s['solve_time_s']:.0f} s")
    for path in [*s.get("outputs", []), *([s["rrd"]] if "rrd" in s else [])]:
        console.print(f"wrote {path}")


def write_stackelberg_outputs(sol: Any, track: Any, vehicle: Any, out_dir: Path, summary: dict) -> list[Path]:
    """Write ``stackelberg.json``, ``stackelberg_profiles.png`` and ``stackelberg_lines.png``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    return [write_via(out_dir / "stackelberg.json", lambda tmp: Path(tmp).write_text(json.dumps(summary, indent=1))),
            write_via(out_dir / "stackelberg_profiles.png",
                      lambda tmp: _profiles(sol, track).savefig(tmp, format="png", dpi=110)),
            write_via(out_dir / "stackelberg_lines.png",
                      lambda tmp: _lines(sol, track, vehicle).savefig(tmp, format="png", dpi=110))]


# Okabe-Ito: the committed pair solid, the single-car reference dashed
_COLOURS = ("#0072B2", "#D55E00")


def _single_pair(sol: Any) -> tuple[Any, Any, Any] | None:
    """(A's plan, B's plan, pairing) of the leader's single-car lap against its answer."""
    single = next(e for e in sol.solution.pool if e.origin == "single-car")
    if not single.ok:
        return None
    lead, follow = single.commitment, single.answer.answer
    a, b = (lead, follow) if sol.game.leader == 0 else (follow, lead)
    return a, b, sol.game.pairing(single.commitment, follow)


def _profiles(sol: Any, track: Any) -> Any:
    from matplotlib.figure import Figure

    game = sol.game
    s = np.asarray(track.s, float)[:-1]
    fig = Figure(figsize=(11, 11), layout="constrained")
    ax = fig.subplots(4, 1, sharex=True)
    a_plan, b_plan = sol.plans()
    rows: list[tuple[Any, Any, Any, str, str]] = [(a_plan, b_plan, sol.pairing, "-", "equilibrium")]
    ref = _single_pair(sol)
    if ref is not None and sol.solution.best.origin != "single-car":
        rows.append((*ref, "--", "leader's single-car lap"))
    for a, b, pair, style, what in rows:
        for car, plan in enumerate((a, b)):
            role = "leader" if car == game.leader else "follower"
            label = f"{'AB'[car]} ({role}), {what}"
            ax[0].plot(s, 3.6 * plan.v, style, color=_COLOURS[car], label=label)
            ax[1].plot(s, pair.cars[car].f_em * plan.v / 1e3, style, color=_COLOURS[car], lw=0.9)
            dtds = (1 - track.curvature[:-1] * plan.y) / (plan.v * np.cos(plan.psi))
            used = np.cumsum(game.pm.weights * pair.cars[car].p_batt * dtds) / game.vehicle.battery_capacity_j
            ax[3].plot(s, 100 * used, style, color=_COLOURS[car])
        ax[2].plot(track.s, b.t - a.t, style, color="k", label=f"{what}: gap at the line {pair.gap_end_s:+.2f} s")
    ax[2].axhline(0.0, color="grey", lw=0.6)
    ax[2].text(0.005, 0.04, "B ahead below 0", transform=ax[2].transAxes, fontsize="small", color="grey")
    for a_, label in zip(ax, ("speed (km/h)", "motor power (kW)", "gap t_B - t_A (s)", "battery energy used (%)"),
                         strict=True):
        a_.set_ylabel(label)
        a_.grid(alpha=0.3)
    fig.legend(*ax[0].get_legend_handles_labels(), loc="outside upper center", ncols=2, fontsize="small")
    ax[2].legend(fontsize="small", loc="upper right")
    ax[3].set_xlabel("s (m)")
    return fig


def _lines(sol: Any, track: Any, vehicle: Any) -> Any:
    from matplotlib.patches import Polygon

    from racesim.commands.nash_output import car_outline, track_window
    from racesim.commands.oracle_output import window_of

    s_lo, s_hi = window_of(track)
    fig, ax = track_window(track, s_lo, s_hi)
    plans = sol.plans()
    times = np.linspace(np.interp(s_lo, track.s, plans[0].t), np.interp(s_hi, track.s, plans[0].t), 6)
    keep = (track.s >= s_lo) & (track.s <= s_hi)
    for car, plan in enumerate(plans):
        y, psi = np.append(plan.y, plan.y[0]), np.append(plan.psi, plan.psi[0])
        x_, y_ = track.xy_at(track.s[keep], y[keep])
        role = "leader" if car == sol.game.leader else "follower"
        ax.plot(x_, y_, color=_COLOURS[car], lw=1.2, label=f"{'AB'[car]} ({role})")
        for t in times:
            s_at = float(np.interp(t, plan.t, track.s))
            if s_lo <= s_at <= s_hi:
                outline = car_outline(track, s_at, float(np.interp(s_at, track.s, y)),
                                      float(np.interp(s_at, track.s, psi)), vehicle.width)
                ax.add_patch(Polygon(outline, closed=True, facecolor=_COLOURS[car], alpha=0.6, edgecolor="k", lw=0.4))
    ax.set_aspect("equal")
    ax.legend(loc="best", fontsize="small")
    ax.set_title(f"Stackelberg lap, s = {s_lo:.0f}-{s_hi:.0f} m; cars at 6 equal times")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return fig
