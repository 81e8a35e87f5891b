"""The domain gate of the Stackelberg lap: the leader-follower game on the lap dataset's test design.

Takes the first ``--samples`` rows of the shipped lap dataset's independent test design as
``experiments/oracle_region.py`` does (sorted by sample id, first repeat: gap 0.15-2.5 s, leader
3-9 %, follower within -4..+3 s a lap of it in free air). Car A is the car ahead (it starts at
t = 0 and commits), car B the follower (``gap`` behind). Each sample is solved with
``lapmodel.nash.lap_stackelberg.solve_lap_stackelberg`` at ``--ds``; its status, leader,
rounds, pool size, both certificate numbers, order change, times and each round's kind and CPU
are appended as one JSON line to ``--out``, and a sample already there is skipped, so an interrupted run resumes.

    python -m experiments.stackelberg_region --samples 30 --workers 2 --out experiments/results/stackelberg_region.jsonl
    python -m experiments.stackelberg_region --samples 30 --out experiments/results/stackelberg_region.jsonl --table

``--table`` prints the markdown table of the file, the share solved (with a 95 % Wilson
interval), the median CPU time and what a 400-sample dataset would cost at that rate.
"""

from __future__ import annotations

import os
import statistics
import time

from experiments.common import run

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def _solve(item: tuple[int, float, float, float], ds: float) -> dict:
    """One sample as a Stackelberg game; a failure is a row with its reason, never dropped."""
    from lapmodel.errors import RacesimError
    from lapmodel.nash.lap_stackelberg import solve_lap_stackelberg
    from lapmodel.track.circuit import load_track
    from lapmodel.vehicle import load_vehicle

    sample_id, gap, e_l, e_f = item
    track, vehicle = load_track("zandvoort", ds), load_vehicle("inmotion")
    row: dict = {"sample_id": sample_id, "gap_s": gap, "leader_energy": e_l, "follower_energy": e_f, "ds": track.ds}
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        s = solve_lap_stackelberg(track, vehicle, gap, e_l, e_f).summary()
        row.update({k: s[k] for k in ("status", "leader", "rounds", "pool_size", "follower_regret_s",
                                      "leader_gain_best_s", "order_change", "gap_end_s", "lap_time_s",
                                      "energy_used", "leader_value_s", "leader_value_single_car_s",
                                      "follower_violation", "commitment")})
        # where the time went: each round's kind, CPU and best leader value
        row["history"] = [{"kind": h["kind"], "cpu_s": h["cpu_s"], "best_value_s": h["best_value_s"]}
                          for h in s["history"]]
    except RacesimError as exc:
        row.update({"status": "failed", "error": str(exc)[:200]})
    row["time_s"] = time.perf_counter() - t0
    row["cpu_s"] = time.process_time() - c0
    return row


def _table(rows: list[dict]) -> str:
    from experiments.nash_region import wilson

    lines = ["| sample | gap (s) | leader / follower (%) | status | leader | commitment | rounds | pool | "
             "regret (s) | gain (s) | order change | gap_end (s) | CPU (s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: r["sample_id"]):

        def f(key: str, fmt: str, r: dict = r) -> str:
            return format(r[key], fmt) if isinstance(r.get(key), int | float) and not isinstance(r.get(key), bool) \
                else "-"

        lines.append(f"| {r['sample_id']} | {r['gap_s']:.3f} | {100 * r['leader_energy']:.2f} / "
                     f"{100 * r['follower_energy']:.2f} | {r['status']} | {r.get('leader', '-')} | "
                     f"{r.get('commitment', '-')} | {r.get('rounds', '-')} | {r.get('pool_size', '-')} | "
                     f"{f('follower_regret_s', '.4f')} | {f('leader_gain_best_s', '.4f')} | "
                     f"{r.get('order_change', '-')} | {f('gap_end_s', '+.3f')} | {r['cpu_s']:.0f} |")
    solved = sum(r["status"] == "solved" for r in rows)
    lo, hi = wilson(solved, len(rows))
    cpu = [r["cpu_s"] for r in rows]
    median = statistics.median(cpu) if cpu else float("nan")
    lines += ["", f"solved {solved} of {len(rows)} (share {solved / max(len(rows), 1):.3f}, 95 % interval "
                  f"{lo:.3f}-{hi:.3f}); order changes in {sum(bool(r.get('order_change')) for r in rows)}",
              f"CPU per sample: median {median:.0f} s, mean {statistics.fmean(cpu) if cpu else float('nan'):.0f} s; "
              f"400 samples at the mean: {400 * (statistics.fmean(cpu) if cpu else 0) / 3600:.1f} core-hours"]
    by_kind: dict[str, float] = {}
    for r in rows:
        for h in r.get("history", []):
            by_kind[h["kind"]] = by_kind.get(h["kind"], 0.0) + h["cpu_s"]
    if by_kind:  # rows solved before the history was kept have none
        total = sum(by_kind.values())
        with_history = sum(1 for r in rows if r.get("history"))
        lines.append(f"CPU by round kind over the {with_history} rows that keep it: " + ", ".join(
            f"{kind} {t:.0f} s ({100 * t / total:.0f} %)" for kind, t in sorted(by_kind.items())))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from experiments.oracle_region import region_main

    return region_main(argv, __doc__ or "", _solve, _table)


if __name__ == "__main__":
    run("stackelberg_region", main)
