"""Where in the dataset's domain can a pure Nash equilibrium of the lap exist?

``experiments/nash_deviation.py`` asks one lap case whether each car, driving its fastest lap,
can be beaten by its rival's best response; if both can, the case has no pure equilibrium
(docs/nash.md). This script asks the same of the first ``--samples`` rows of a lap dataset's
independent test design (a uniform random draw over the sampling design: gap 0.15-2.5 s,
leader 3-9 %, follower within -4..+3 s a lap of it in free air), so the share it prints is an
estimate of how much of the domain the race asks about has no pure equilibrium: where a Nash
dataset cannot have rows.

For each sample: (1) the leader drives its single-car lap and the follower answers
(``lapmodel.nash.follower.solve_response``, best of five starts): does the follower cross first?
(2) the follower drives its single-car lap and the leader answers: does the leader cross
first? Both yes: "no pure equilibrium" (each car that loses at the line can turn the lap round
against even the winner's fastest lap). These are local solves: a "no" is not proof that no
such answer exists, so the share is a lower bound.

    python -m experiments.nash_region --samples 40 --workers 2

One JSON line per sample, then the counts with a 95 % Wilson interval of the share, also
among the samples within 1 s and among those where the cars interact (the follower passes,
or its answer ends more than 0.05 s from its free-air lap).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

from experiments.common import run

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

MAX_ITER = 300
"""The shipped build's IPOPT limit."""
INTERACTS_S = 0.05
"""A sample "interacts" when the follower passes or its answer ends this far from free air."""


def _ask(item: tuple[int, float, float, float]) -> dict:
    """Both questions at one sample (the game's gap = the follower's gap: A leads, B follows)."""
    from lapmodel.errors import RacesimError
    from lapmodel.nash.follower import solve_response
    from lapmodel.surrogate.dataset import built_game

    sample_id, gap, e_l, e_f = item
    track, vehicle, built = built_game("zandvoort", "inmotion", 20.0)
    options = built.params.nash_options(max_iter=MAX_ITER)
    row: dict = {"sample_id": sample_id, "gap_s": gap, "leader_energy": e_l, "follower_energy": e_f}
    t0 = time.perf_counter()
    for fixed, key in ((0, "follower_beats_leader_fastest"), (1, "leader_beats_follower_fastest")):
        try:
            sol, _ = solve_response(track, vehicle, gap, e_l, e_f, fixed, built=built, options=options)
        except RacesimError as exc:
            row[key] = None
            row[key + "_error"] = str(exc)[:160]
            continue
        # gap_end = t_B - t_A at the next line: < 0 means B (the follower) crossed first
        row[key] = bool(sol.gap_end_s < 0) if fixed == 0 else bool(sol.gap_end_s > 0)
        row[key + "_gap_end_s"] = sol.gap_end_s
        if fixed == 0:
            row["free_air_gap_end_s"] = sol.free_air_gap_end_s
    asked = (row["follower_beats_leader_fastest"], row["leader_beats_follower_fastest"])
    row["no_pure_equilibrium"] = None if None in asked else all(asked)
    row["time_s"] = time.perf_counter() - t0
    return row


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a share k/n."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (centre - half, centre + half)


def _rounded(row: dict) -> dict:
    """``row`` with its floats to 4 decimals, for printing."""
    return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", default=None,
                    help="dataset Parquet file of the test design (default: the shipped follower-response one)")
    ap.add_argument("--samples", type=int, default=40, help="first test-design samples to ask")
    ap.add_argument("--workers", type=int, default=2, help="parallel samples")
    args = ap.parse_args(argv)
    if args.samples < 1 or args.workers < 1:
        print("nash_region: --samples and --workers must be >= 1", file=sys.stderr)
        return 2

    from experiments.oracle_region import GATE_DESIGN
    from lapmodel.errors import RacesimError
    from lapmodel.surrogate.dataset import TEST_ID_OFFSET
    from lapmodel.surrogate.store import read_rows
    from racesim.commands.lapmodel import dataset_path
    from racesim.parallel import make_executor

    path = dataset_path(args.dataset, method=GATE_DESIGN)
    try:
        table, _ = read_rows(path)
    except RacesimError as exc:
        print(f"nash_region: {exc}", file=sys.stderr)
        return 2
    cols = table.to_pydict()
    seen: dict[int, tuple] = {}
    for sid, rep, g, el, ef in zip(cols["sample_id"], cols["repeat"], cols["gap_s"], cols["leader_energy"],
                                   cols["follower_energy"], strict=True):
        if sid >= TEST_ID_OFFSET and rep == 0:
            seen[sid] = (sid, g, el, ef)
    items = [seen[k] for k in sorted(seen)][:args.samples]
    if not items:
        print(f"nash_region: {path}: no test-design rows", file=sys.stderr)
        return 2
    rows = []
    with make_executor(args.workers) as ex:
        for row in ex.map(_ask, items):
            rows.append(row)
            print(json.dumps(_rounded(row)), flush=True)
    asked = [r for r in rows if r["no_pure_equilibrium"] is not None]
    k = sum(r["no_pure_equilibrium"] for r in asked)
    lo, hi = wilson(k, len(asked))
    close = [r for r in asked if r["gap_s"] <= 1.0]
    # a lap the rival changes: the follower's answer is not its free-air lap (beyond solver noise)
    interacting = [r for r in asked if r["follower_beats_leader_fastest"]
                   or abs(r["follower_beats_leader_fastest_gap_end_s"] - r["free_air_gap_end_s"]) > INTERACTS_S]
    print(json.dumps({
        "samples": len(rows), "answered": len(asked), "no_pure_equilibrium": k,
        "share": round(k / len(asked), 3) if asked else None, "share_ci95": [round(lo, 3), round(hi, 3)],
        "follower_beats_leader_fastest": sum(bool(r["follower_beats_leader_fastest"]) for r in rows),
        "leader_beats_follower_fastest": sum(bool(r["leader_beats_follower_fastest"]) for r in rows),
        "within_1s": len(close), "no_pure_equilibrium_within_1s": sum(r["no_pure_equilibrium"] for r in close),
        "interacting": len(interacting),
        "no_pure_equilibrium_interacting": sum(r["no_pure_equilibrium"] for r in interacting),
        "dataset": path.name,
    }))
    return 0


if __name__ == "__main__":
    run("nash_region", main)
