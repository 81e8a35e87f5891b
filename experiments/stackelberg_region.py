"""The domain gate of the Stackelberg lap: the leader-follower game on the lap dataset's test design.

Takes the first ``--samples`` rows of the shipped follower-response dataset's independent test
design as ``experiments/oracle_region.py`` does (sorted by sample id, first repeat: gap
0.15-2.5 s, leader 3-9 %, follower within -4..+3 s a lap of it in free air). Car A is the car ahead (it starts at
t = 0 and commits), car B the follower (``gap`` behind). Each sample is solved with
``lapmodel.nash.lap_stackelberg.solve_lap_stackelberg`` at ``--ds``; its status, leader,
rounds, pool size, both certificate numbers, order change, times and each round's kind and CPU
are appended as one JSON line to ``--out``, and a sample already there is skipped, so an interrupted run resumes.

    python -m experiments.stackelberg_region --samples 30 --workers 2 --out experiments/results/stackelberg_region.jsonl
    python -m experiments.stackelberg_region --samples 30 --out experiments/results/stackelberg_region.jsonl --table

``--table`` prints the markdown table of the file, the share solved (with a 95 % Wilson
interval), the median CPU time and what a 400-sample dataset would cost at that rate.

``--set NAME=VALUE`` (repeatable) changes a field of :class:`lapmodel.ocp_config.OCPConfig` for
every solve (IPOPT's ``tol``, say), recorded in each row as ``ocp_settings``; a file holds
the rows of one setting (a run with another stops), so compare two settings in two files, run
side by side (one worker each) so that both see the same load:

    python -m experiments.stackelberg_region --samples 10 --out A.jsonl &
    python -m experiments.stackelberg_region --samples 10 --set tol=1e-6 --out B.jsonl
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import time
from collections.abc import Callable

from experiments.common import run

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def _solve(item: tuple[int, float, float, float], ds: float, settings: dict | None = None) -> dict:
    """One sample as a Stackelberg game; a failure is a row with its reason, never dropped."""
    from lapmodel.errors import RacesimError
    from lapmodel.nash.lap_stackelberg import solve_lap_stackelberg
    from lapmodel.ocp_config import OCPConfig
    from lapmodel.track.circuit import load_track
    from lapmodel.vehicle import load_vehicle

    sample_id, gap, e_l, e_f = item
    track, vehicle = load_track("zandvoort", ds), load_vehicle("inmotion")
    row: dict = {"sample_id": sample_id, "gap_s": gap, "leader_energy": e_l, "follower_energy": e_f, "ds": track.ds}
    if settings:
        row["ocp_settings"] = settings
    config = OCPConfig(**settings) if settings else None
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        s = solve_lap_stackelberg(track, vehicle, gap, e_l, e_f, config=config).summary()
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


def _settings(ap: argparse.ArgumentParser) -> Callable[[argparse.Namespace], dict]:
    """``--set NAME=VALUE``: OCPConfig fields for every solve."""
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="an OCPConfig field for every solve (repeatable), e.g. tol=1e-6")

    def settings(args: argparse.Namespace) -> dict:
        from lapmodel.errors import InputError
        from lapmodel.ocp_config import OCPConfig

        fields = {f.name: f for f in dataclasses.fields(OCPConfig)}
        out: dict = {}
        for item in args.set:
            name, sep, text = item.partition("=")
            if not sep or name not in fields:
                raise InputError(f"--set {item}: expected NAME=VALUE with NAME one of {', '.join(fields)}")
            try:
                value = json.loads(text)
            except json.JSONDecodeError as exc:
                raise InputError(f"--set {item}: the value is not a number") from exc
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise InputError(f"--set {item}: the value is not a number")
            out[name] = type(getattr(OCPConfig(), name))(value)
        return {"settings": out} if out else {}

    return settings


def main(argv: list[str] | None = None) -> int:
    from experiments.oracle_region import region_main

    return region_main(argv, __doc__ or "", _solve, _table, options=_settings)


if __name__ == "__main__":
    run("stackelberg_region", main)
