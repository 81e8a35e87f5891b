"""Is a Stackelberg solve's commitment beaten by the one its neighbour found?

At nearly the same inputs the lap's Stackelberg solve certifies two kinds of commitment: the
leader's single-car lap (the follower passes it in the tow, and the leader is held up behind
it) or a defending lap, robust to the follower's answers, that leaves the follower less to gain.
The certificate is local: the leader's gain is checked against fresh candidates near its
single-car lap. This script solves the lap at ``--source-gap``, takes the leader's committed
plan, and solves the lap at ``--gap`` with that plan added to the leader's initial pool (its
clock moved to this lap's start; the dynamics do not depend on absolute time). It prints both
solves' commitments and each pool plan's leader value at ``--gap``: if the neighbour's plan
is worth more to the leader than what the solve at ``--gap`` certifies on its own, the solve
at ``--gap`` alone is not the leader's best commitment.

    python -m experiments.neighbour_commitment --source-gap 0.441 --gap 0.456 \
        --out experiments/results/neighbour_commitment/from_0.441_to_0.456.json   # ~13 min CPU
    python -m experiments.neighbour_commitment --table experiments/results/neighbour_commitment
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from experiments.common import run
from lapmodel.errors import InputError


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--source-gap", type=float, default=0.441, help="the lap whose commitment is taken, s")
    ap.add_argument("--gap", type=float, default=0.456, help="the lap it is offered to, s")
    ap.add_argument("--energy-leader", type=float, default=0.06)
    ap.add_argument("--energy-follower", type=float, default=0.06)
    ap.add_argument("--ds", type=float, default=20.0)
    ap.add_argument("--out", default=None, help="also write the JSON here")
    ap.add_argument("--table", default=None, metavar="DIR",
                    help="solve nothing: print a table of the JSON files written into DIR")
    args = ap.parse_args(argv)
    if args.table is not None:
        return _table(Path(args.table))
    if args.source_gap < 0 or args.gap < 0:
        raise InputError("--gap, --source-gap: must be >= 0 (A's lead at the line: car A commits)")

    from lapmodel.nash.lap_game import load_game_params
    from lapmodel.nash.lap_stackelberg import solve_lap_stackelberg
    from lapmodel.track.circuit import load_track
    from lapmodel.vehicle import load_vehicle

    track, vehicle = load_track("zandvoort", args.ds), load_vehicle("inmotion")
    params = load_game_params()
    e_a, e_b = args.energy_leader, args.energy_follower  # A leads at a positive gap
    source = solve_lap_stackelberg(track, vehicle, args.source_gap, e_a, e_b, params=params)
    offered = source.solution.best.commitment

    alone = solve_lap_stackelberg(track, vehicle, args.gap, e_a, e_b, params=params)
    joined = solve_lap_stackelberg(track, vehicle, args.gap, e_a, e_b, params=params,
                                   extra_commitments={"neighbour's commitment": offered})

    def brief(s: dict[str, Any]) -> dict[str, Any]:
        return {k: s[k] for k in ("status", "commitment", "leader_value_s", "leader_value_single_car_s",
                                  "leader_gain_best_s", "follower_regret_s", "gap_start_s", "gap_end_s",
                                  "lap_time_s", "pool_size", "rounds", "loop_cpu_time_s")} | {
            "pool": [{k: p[k] for k in ("origin", "leader_value_s")} for p in s["pool"]]}

    out = {"source": brief(source.summary()), "alone": brief(alone.summary()),
           "with_neighbour": brief(joined.summary())}
    out["neighbour_gain_s"] = out["alone"]["leader_value_s"] - out["with_neighbour"]["leader_value_s"]
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        from lapmodel.files import write_via

        write_via(Path(args.out), lambda tmp: Path(tmp).write_text(text + "\n"))
    return 0


def _table(folder: Path) -> int:
    """One row per pair: the leader's values (its ``cost_s``) and the raw gap changes."""
    files = sorted(folder.glob("*.json"))
    if not files:
        raise InputError(f"--table: {folder}: no results (*.json) there")
    print("| from → to (s) | commitment at the source | at the target alone | leader's value alone (s) "
          "| the neighbour's plan there (s) | with it | gap change alone → with it (s) | CPU of the three solves (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for f in files:
        try:
            d = json.loads(f.read_text())
            src, alone, joined = d["source"], d["alone"], d["with_neighbour"]
            offered = next(p["leader_value_s"] for p in joined["pool"] if p["origin"] == "neighbour's commitment")
        except (ValueError, KeyError, StopIteration) as exc:
            raise InputError(f"{f}: not a result of this script ({type(exc).__name__}: {exc})") from None
        kind = "single-car" if src["commitment"] == "single-car" else "robust"
        chosen = "the neighbour's plan" if joined["commitment"] == "neighbour's commitment" else joined["commitment"]
        print(f"| {src['gap_start_s']:.3f} → {alone['gap_start_s']:.3f} | {kind}, {src['leader_value_s']:.3f} "
              f"| {alone['commitment']} | {alone['leader_value_s']:.3f} | {offered:.3f} | {chosen}, {joined['status']} "
              f"| {alone['gap_end_s'] - alone['gap_start_s']:+.3f} → {joined['gap_end_s'] - joined['gap_start_s']:+.3f} "
              f"| {src['loop_cpu_time_s']:.0f} + {alone['loop_cpu_time_s']:.0f} + {joined['loop_cpu_time_s']:.0f} |")
    return 0


if __name__ == "__main__":
    run("neighbour_commitment", main)
