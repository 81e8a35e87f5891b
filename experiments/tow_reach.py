"""How far back can the car behind reach the tow? The follower's best answer to a leader's
single-car lap, gap by gap.

The race gives a car the car ahead's tow only if it crosses the line within
``interaction_horizon_s`` (2 s) of it; beyond, its lap is free air. The wake itself has gone by
1.75 s (its smooth cut-off), but a lap is long: a follower can spend energy early, close up and
ride the wake for the rest of the lap. This script measures how far that reaches. At each gap
the leader (car A, ahead by ``gap``) drives its single-car lap, and the follower answers with
the Stackelberg lap's follower problem (``lapmodel.nash.lap_stackelberg``: Problem 1 against the
plan held fixed, eq. 3 its own) from its recorded starts and ``--fresh`` sets of fresh ones.
Only answers within the follower's limits (largest violation <= 1e-4) count. A row gives the
best answer's lap time against the follower's single-car lap, how close it came to the leader
and where, the start that found it and how many of the answers reach it (within 0.01 s): a
gain well above zero beyond the race's horizon means the horizon cuts off laps where the tow
still pays. A local search: "no gain" is what these starts find, not a proof, and a gain found
by one answer of fourteen is one a slightly different problem may miss.

    python -m experiments.tow_reach --gaps 1,2,3,3.5,4,5 --workers 2 \\
        --out experiments/results/tow_reach.jsonl          # ~10-30 s CPU a gap
    python -m experiments.tow_reach --table experiments/results/tow_reach.jsonl
    python -m experiments.tow_reach --races-of scenarios/paper-eval.toml --seeds 50   # ~3 s

``--races-of`` solves nothing: it races every pairing of a tournament scenario ``--seeds`` times
(its strategies, seats in the file's order) and counts the car-laps that start beyond the race's
horizon but within the reach measured here, by the car's budget.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from experiments.common import read_rows, run
from lapmodel.errors import InputError

AGREE_S = 0.01
"""Answers within this of the best (the follower's cost, s) count as finding it: the
Stackelberg lap's tie window."""

TOW_GAP_S = 0.5
"""A follower this close (time gap) rides the wake: drag factor 0.87 at 50 m/s (docs/nash.md)."""


def reach_row(gap: float, energy_leader: float, energy_follower: float, ds: float, fresh: int) -> dict[str, Any]:
    """The follower's best answer found to the leader's single-car lap at ``gap`` (A ahead)."""
    import numpy as np

    from lapmodel.nash.lap_stackelberg import LapStackelberg
    from lapmodel.nash.stackelberg import StackelbergOptions
    from lapmodel.track.circuit import load_track
    from lapmodel.vehicle import load_vehicle

    cpu0, wall0 = time.process_time(), time.perf_counter()
    track, vehicle = load_track("zandvoort", ds), load_vehicle("inmotion")
    game = LapStackelberg(track, vehicle, gap, energy_leader, energy_follower)
    lead, follow = game.leader, game.follower
    plan = game.single[lead]
    tol = StackelbergOptions().violation_tol  # the certificate's gate on the follower's largest violation
    cands = [c for k in range(fresh + 1) for c in game.follower_answers(plan, k)]
    scored = []
    for c in cands:
        if c.success and game.violation(plan, c.plan) <= tol:
            scored.append((game.costs(plan, c.plan)[1], c))
    row: dict[str, Any] = {
        "gap_s": gap, "energy_leader": energy_leader, "energy_follower": energy_follower, "ds": ds,
        "fresh": fresh, "starts": len(cands), "answers": len(scored),
        "free_air_lap_s": float(game.free[follow].lap_time_s),
    }
    if not scored:
        return row | {"status": "no answer within the limits", "cpu_s": time.process_time() - cpu0}
    best_cost, best = min(scored, key=lambda sc: sc[0])
    # how many starts reach the best answer: one of fourteen is a fragile find (docs/nash.md)
    found_by = sum(cost - best_cost <= AGREE_S for cost, _ in scored)
    pair = game.pairing(plan, best.plan)
    out = pair.cars[follow]
    behind = best.plan.t - plan.t          # > 0 while the follower is behind
    closest = int(np.argmin(behind))
    close = np.flatnonzero(behind[:-1] < TOW_GAP_S)   # where it first rides the wake
    return row | {
        "status": "solved", "start": best.start, "found_by": found_by,
        "lap_time_s": float(out.lap_time_s), "gain_s": float(game.free[follow].lap_time_s - out.lap_time_s),
        "energy_used": float(out.energy_used), "passes": bool(out.delta_p_line < 0.0),
        "closest_gap_s": float(behind[closest]), "closest_at_m": float(track.s[closest]),
        "in_tow_from_m": float(track.s[close[0]]) if close.size else None,
        "min_drag_factor": float(np.min(out.drag)),
        "cpu_s": time.process_time() - cpu0, "wall_s": time.perf_counter() - wall0,
    }


def _job(args: tuple[float, float, float, float, int]) -> dict[str, Any]:
    return reach_row(*args)


def _key(r: dict[str, Any]) -> tuple[float, float, float, float, int]:
    return (r["gap_s"], r["energy_leader"], r["energy_follower"], r["ds"], r["fresh"])


def _found_by(r: dict[str, Any]) -> str:
    """``"k of n"``: the answers within the limits that reach the best (a row without the count: —)."""
    return "—" if "found_by" not in r else f"{r['found_by']} of {r['answers']}"


def _metres(s: float | None) -> str:
    return "—" if s is None else f"{s:.0f}"


def table(rows: list[dict[str, Any]]) -> str:
    """The rows as a markdown table, by budgets then gap."""
    head = ("| gap (s) | budgets L / F | status | follower's lap (s) | free air (s) | gain (s) | passes "
            "| in the tow from (m) | closest (s) | min drag factor | start | found by | CPU (s) |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in sorted(rows, key=lambda r: (r["energy_leader"], r["energy_follower"], r["gap_s"])):
        budgets = f"{r['energy_leader']:.3f} / {r['energy_follower']:.3f}"
        if r["status"] != "solved":
            lines.append(f"| {r['gap_s']:.2f} | {budgets} | {r['status']} | | {r['free_air_lap_s']:.3f} "
                         f"| | | | | | | | {r['cpu_s']:.0f} |")
            continue
        lines.append(f"| {r['gap_s']:.2f} | {budgets} | solved | {r['lap_time_s']:.3f} | {r['free_air_lap_s']:.3f} "
                     f"| {r['gain_s']:+.3f} | {'yes' if r['passes'] else 'no'} "
                     f"| {_metres(r['in_tow_from_m'])} "
                     f"| {r['closest_gap_s']:+.2f} | {r['min_drag_factor']:.2f} "
                     f"| {r['start']} | {_found_by(r)} | {r['cpu_s']:.0f} |")
    return "\n".join(lines)


def race_share(scenario_path: str, seeds: int) -> str:
    """How many car-laps of a tournament scenario's races start 2-3.5 s behind the car ahead
    (beyond the 2 s horizon, within the 5 % reach), in all and on small budgets."""
    import numpy as np

    from racesim.batch import run_races
    from racesim.scenario import load_scenario
    from racesim.setup_cache import prepare_cached
    from strategies.registry import make_strategy

    scenario = load_scenario(scenario_path)
    if scenario.tournament is None:
        raise InputError(f"{scenario_path}: [tournament]: --races-of needs a tournament scenario")
    setup = prepare_cached(scenario)
    horizon = scenario.constants.interaction_horizon_s
    names = scenario.tournament.strategies
    gaps, budgets = [], []
    for i, a in enumerate(names):
        for b in names[i:]:
            for log in run_races([(setup, [make_strategy(a), make_strategy(b)], k) for k in range(seeds)]):
                laps = log.laps
                keep = [j for j, p in enumerate(laps["pitted"]) if not p and laps["gap_ahead_s"][j] is not None]
                gaps += [laps["gap_ahead_s"][j] for j in keep]
                budgets += [laps["budget"][j] for j in keep]
    g, e = np.asarray(gaps), np.asarray(budgets)
    total = len(gaps)
    band = (g > horizon) & (g <= 3.5)
    lines = [f"{scenario_path}: {len(names) * (len(names) + 1) // 2} pairings x {seeds} seeds; "
             f"{total} car-laps on track with a car ahead"]
    for cap in (1.0, 0.06, 0.055):
        n = int(np.sum(band & (e <= cap)))
        what = "any budget" if cap >= 1.0 else f"budget <= {100 * cap:.1f} %"
        lines.append(f"  {horizon:g}-3.5 s behind, {what}: {n} ({100 * n / max(total, 1):.2f} %)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gaps", default="2,2.5,3,3.5,4,5", help="comma-separated gaps at the line, s (> 0: A ahead)")
    ap.add_argument("--energy-leader", type=float, default=0.05, help="the car ahead's budget, fraction of capacity")
    ap.add_argument("--energy-follower", type=float, default=0.05, help="the car behind's budget")
    ap.add_argument("--ds", type=float, default=20.0, help="grid step, m")
    ap.add_argument("--fresh", type=int, default=3, help="sets of fresh follower starts beside the recorded ones")
    ap.add_argument("--workers", type=int, default=1, help="gaps solved at once, one process each")
    ap.add_argument("--out", default=None, help="JSONL of rows (appended; rows already there are not solved again)")
    ap.add_argument("--table", default=None, metavar="FILE", help="solve nothing: print FILE's rows as a table")
    ap.add_argument("--races-of", default=None, metavar="SCENARIO",
                    help="solve nothing: count a tournament scenario's car-laps beyond the horizon, within the reach")
    ap.add_argument("--seeds", type=int, default=50, help="races per pairing for --races-of")
    args = ap.parse_args(argv)
    if args.races_of is not None:
        if args.seeds < 1:
            raise InputError(f"--seeds: must be >= 1, got {args.seeds}")
        print(race_share(args.races_of, args.seeds))
        return 0
    if args.table is not None:
        path = Path(args.table)
        if not path.exists():
            raise InputError(f"--table: {path}: no such file")
        print(table(read_rows(path)))
        return 0
    try:
        gaps = [float(g) for g in args.gaps.split(",")]
    except ValueError:
        raise InputError(f"--gaps: expected comma-separated numbers, got {args.gaps!r}") from None
    if any(g <= 0.0 for g in gaps):
        raise InputError("--gaps: each gap must be > 0 (A ahead and committing)")
    if args.fresh < 0 or args.workers < 1:
        raise InputError("--fresh must be >= 0 and --workers >= 1")
    out = Path(args.out) if args.out else None
    if out:
        out.parent.mkdir(parents=True, exist_ok=True)
    have = {_key(r) for r in read_rows(out)} if out else set()
    jobs = [(g, args.energy_leader, args.energy_follower, args.ds, args.fresh) for g in gaps]
    jobs = [j for j in jobs if j not in have]

    from racesim.parallel import make_executor

    rows = []
    with make_executor(args.workers) as ex:
        for row in ex.as_completed(_job, jobs):
            rows.append(row)
            print(json.dumps(row), flush=True)
            if out:
                with out.open("a") as f:  # one whole line a row: an interrupt loses at most the running ones
                    f.write(json.dumps(row) + "\n")
    print(table(rows + (read_rows(out) if out and not rows else [])) if rows else "nothing to solve")
    return 0


if __name__ == "__main__":
    run("experiments.tow_reach", main)
