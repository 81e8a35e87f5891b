"""The domain gate of the mixed lap game: the double oracle on the lap dataset's test design.

Takes the first ``--samples`` rows of the shipped follower-response dataset's independent test
design (:data:`GATE_DESIGN`), as ``experiments/nash_region.py`` takes them (sorted by sample id,
first repeat: gap 0.15-2.5 s, leader 3-9 %, follower within -4..+3 s a lap of it in free air).
Car A is the leader (starts at t = 0), car B the follower (``gap`` behind). Each sample is solved with
``lapmodel.nash.lap_oracle.solve_lap_oracle`` at ``--ds`` and its status, rounds, support
sizes, exploitability and times are appended as one JSON line to ``--out``; a sample already
in that file is skipped, so an interrupted run resumes where it stopped (a row of the same
sample at other inputs, from another dataset's design, stops the run).

    python -m experiments.oracle_region --samples 30 --workers 2 --out experiments/results/oracle_region.jsonl
    python -m experiments.oracle_region --samples 30 --out experiments/results/oracle_region.jsonl --table

``--table`` prints the markdown table of the file and the share solved (with a 95 % Wilson
interval) instead of solving.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

from experiments.common import read_rows, run

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

GATE_DESIGN = "follower"
"""The shipped dataset whose test design the domain gates take by default (``--dataset``
another): the follower responses', sampled over the race's domain. The gates' results in
``experiments/results`` are of its first samples; the Stackelberg dataset's design is wider."""


def _solve(item: tuple[int, float, float, float], ds: float) -> dict:
    """One sample by double oracle; a failure is a row with its reason, never dropped."""
    from lapmodel.errors import RacesimError
    from lapmodel.nash.lap_game import build_lap_game
    from lapmodel.nash.lap_oracle import solve_lap_oracle
    from lapmodel.nash.oracle import OracleError
    from lapmodel.track.circuit import load_track
    from lapmodel.vehicle import load_vehicle

    sample_id, gap, e_l, e_f = item
    track, vehicle = load_track("zandvoort", ds), load_vehicle("inmotion")
    row: dict = {"sample_id": sample_id, "gap_s": gap, "leader_energy": e_l, "follower_energy": e_f, "ds": track.ds}
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        sol = solve_lap_oracle(track, vehicle, gap, e_l, e_f, built=build_lap_game(track, vehicle))
        s = sol.summary()
        row.update({k: s[k] for k in ("status", "equilibrium", "rounds", "exploitability_s", "gap_end_s",
                                      "p_order_change", "max_violation", "set_sizes")})
        row["support_sizes"] = [sum(1 for p in s["support"] if p["car"] == c) for c in "AB"]
    except OracleError as exc:
        row.update({"status": "not converged", "rounds": len(exc.history), "exploitability_s": exc.exploitability,
                    "error": str(exc)[:200]})
    except RacesimError as exc:
        row.update({"status": "failed", "error": str(exc)[:200]})
    row["time_s"] = time.perf_counter() - t0
    row["cpu_s"] = time.process_time() - c0
    return row


def _items(dataset: str | None, samples: int) -> list[tuple[int, float, float, float]]:
    from lapmodel.errors import InputError
    from lapmodel.surrogate.dataset import TEST_ID_OFFSET
    from lapmodel.surrogate.store import read_rows
    from racesim.commands.lapmodel import dataset_path

    path = dataset_path(dataset, method=GATE_DESIGN)
    table, _ = read_rows(path)
    cols = table.to_pydict()
    seen: dict[int, tuple[int, float, float, float]] = {}
    for sid, rep, g, el, ef in zip(cols["sample_id"], cols["repeat"], cols["gap_s"], cols["leader_energy"],
                                   cols["follower_energy"], strict=True):
        if sid >= TEST_ID_OFFSET and rep == 0:
            seen[sid] = (int(sid), float(g), float(el), float(ef))
    items = [seen[k] for k in sorted(seen)][:samples]
    if not items:
        raise InputError(f"{path}: no test-design rows")
    return items


def _table(rows: list[dict]) -> str:
    from experiments.nash_region import wilson

    lines = ["| sample | gap (s) | leader / follower (%) | status | equilibrium | rounds | support A/B | "
             "exploitability (s) | E[gap_end] (s) | P(order change) | wall (s) | CPU (s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: r["sample_id"]):
        sup = "/".join(str(k) for k in r.get("support_sizes", [])) or "-"

        def f(key: str, fmt: str, r: dict = r) -> str:
            return format(r[key], fmt) if isinstance(r.get(key), int | float) else "-"

        lines.append(f"| {r['sample_id']} | {r['gap_s']:.3f} | {100 * r['leader_energy']:.2f} / "
                     f"{100 * r['follower_energy']:.2f} | {r['status']} | {r.get('equilibrium', '-')} | "
                     f"{r.get('rounds', '-')} | {sup} | {f('exploitability_s', '.4f')} | {f('gap_end_s', '+.3f')} | "
                     f"{f('p_order_change', '.3f')} | {r['time_s']:.0f} | {r['cpu_s']:.0f} |")
    solved = sum(r["status"] == "solved" for r in rows)
    lo, hi = wilson(solved, len(rows))
    lines.append("")
    lines.append(f"solved {solved} of {len(rows)} (share {solved / max(len(rows), 1):.3f}, 95 % interval "
                 f"{lo:.3f}-{hi:.3f}); median wall time {sorted(r['time_s'] for r in rows)[len(rows) // 2]:.0f} s")
    cpu = sum(r["cpu_s"] for r in rows)
    capped = sum(r["cpu_s"] for r in rows if r["status"] != "solved")
    lines.append(f"CPU {cpu / 3600:.1f} h in all, {100 * capped / max(cpu, 1e-9):.0f} % of it in the samples not solved")
    return "\n".join(lines)


def region_main(argv: list[str] | None, description: str, solve: Callable[..., dict],
                table: Callable[[list[dict]], str],
                options: Callable[[argparse.ArgumentParser], Callable[[argparse.Namespace], dict]] | None = None
                ) -> int:
    """The command line of a domain gate: solve the first test-design samples (``solve(item,
    ds=..., **more)`` gives a sample's row) into a resumable JSON-lines file, or print its
    ``table``. ``options`` adds a gate's own arguments to the parser and returns what turns them
    into ``more``."""
    ap = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    more_of = options(ap) if options is not None else None
    ap.add_argument("--dataset", default=None,
                    help="dataset Parquet file of the test design (default: the shipped follower-response one)")
    ap.add_argument("--samples", type=int, default=30, help="first test-design samples to solve")
    ap.add_argument("--ds", type=float, default=20.0, help="grid step, m")
    ap.add_argument("--out", required=True, help="JSON-lines file of the rows (appended; resumes)")
    ap.add_argument("--table", action="store_true", help="print the table of --out instead of solving")
    ap.add_argument("--workers", type=int, default=1, help="samples solved at once, one process each")
    args = ap.parse_args(argv)
    from lapmodel.errors import InputError

    more = more_of(args) if more_of is not None else {}
    if args.samples < 1:
        raise InputError(f"--samples: must be >= 1, got {args.samples}")
    out = Path(args.out)
    done: dict[int, dict] = {row["sample_id"]: row for row in read_rows(out)}
    items = _items(args.dataset, args.samples)
    settings = more.get("settings") or {}
    for sample_id, *inputs in items:
        row = done.get(sample_id)
        if row is not None and [row["gap_s"], row["leader_energy"], row["follower_energy"]] != inputs:
            raise InputError(f"{out}: sample_id {sample_id}: solved at other inputs than this design's (another "
                             f"dataset's); give another --out, or the --dataset of that file")
        if row is not None and (row.get("ocp_settings") or {}) != settings:
            raise InputError(f"{out}: sample_id {sample_id}: solved with ocp_settings {row.get('ocp_settings') or {}}, "
                             f"not {settings}; give another --out, or the same --set")
    if args.table:
        print(table([done[i[0]] for i in items if i[0] in done]))
        return 0
    from racesim.parallel import make_executor

    out.parent.mkdir(parents=True, exist_ok=True)
    todo = [item for item in items if item[0] not in done]
    with make_executor(args.workers) as ex:
        for row in ex.map(functools.partial(solve, ds=args.ds, **more), todo):
            with out.open("a", encoding="utf-8") as fh:  # one whole line per sample: a crash loses none
                fh.write(json.dumps(row) + "\n")
            print(json.dumps(row), file=sys.stderr, flush=True)
    return 0




def main(argv: list[str] | None = None) -> int:
    return region_main(argv, __doc__ or "", _solve, _table)


if __name__ == "__main__":
    run("oracle_region", main)
