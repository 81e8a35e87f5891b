"""Where a Stackelberg lap's CPU goes: its IPOPT solves counted by car, support size and mode.

Re-solves chosen samples of the domain gate (their inputs from
experiments/results/stackelberg_region.jsonl, as ``stackelberg_region.py`` solves them) and
prints, per sample, the status, rounds, leader value and CPU beside the gate's, each round's
kind and CPU, and every NLP solve grouped by (car, support size, mode: cold, local or warm)
with its count, iterations and seconds. ``--tol`` changes IPOPT's tolerance of every solve
(the OCP settings' ``tol``), to see what a looser one saves and whether the path changes.

    OMP_NUM_THREADS=1 python -m experiments.stackelberg_solve_counts 1000002 1000009 [--tol 1e-8]
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import time
from collections.abc import Sequence
from pathlib import Path

from experiments.common import run

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

GATE = Path(__file__).resolve().parent / "results" / "stackelberg_region.jsonl"


def _counted(sample: dict, tol: float | None) -> dict:
    """One sample solved with every NLP solve counted."""
    from lapmodel.nash import mixture
    from lapmodel.nash.lap_game import load_game_params
    from lapmodel.nash.lap_stackelberg import LapStackelberg, LapStackelbergSolution
    from lapmodel.nash.stackelberg import StackelbergOptions, solve_stackelberg
    from lapmodel.ocp_config import OCPConfig
    from lapmodel.track.circuit import load_track
    from lapmodel.vehicle import load_vehicle

    counts: dict[tuple[str, int, str], list[float]] = collections.defaultdict(lambda: [0, 0, 0.0])
    solve = mixture.MixtureResponder.solve

    def counting(self, rivals, probs, x0, label, lam=None, local=False):
        ans = solve(self, rivals, probs, x0, label, lam, local)
        c = counts["AB"[self.car], self.size, "warm" if lam is not None else "local" if local else "cold"]
        c[0] += 1
        c[1] += ans.iterations
        c[2] += ans.time_s
        return ans

    mixture.MixtureResponder.solve = counting  # type: ignore[method-assign]
    try:
        track, vehicle = load_track("zandvoort", sample["ds"]), load_vehicle("inmotion")
        params = load_game_params()
        c0 = time.process_time()
        config = OCPConfig() if tol is None else OCPConfig(tol=tol)
        game = LapStackelberg(track, vehicle, sample["gap_s"], sample["leader_energy"], sample["follower_energy"],
                              params, True, config=config)
        options = StackelbergOptions(tol=params.nash_tol_s, tie_window=params.nash_tol_s)
        s = LapStackelbergSolution(game, solve_stackelberg(game, options)).summary()
        cpu = time.process_time() - c0
    finally:
        mixture.MixtureResponder.solve = solve  # type: ignore[method-assign]
    return {"sample_id": sample["sample_id"], "status": s["status"], "rounds": s["rounds"],
            "leader_value_s": s["leader_value_s"], "cpu_s": cpu,
            "gate": {k: sample.get(k) for k in ("status", "rounds", "leader_value_s", "cpu_s")},
            "history": [(h["kind"], round(h["cpu_s"], 1)) for h in s["history"]],
            "solves": {f"{car}{size} {mode}": {"n": int(n), "iterations": int(it), "s": round(t, 1)}
                       for (car, size, mode), (n, it, t) in sorted(counts.items())}}


def main(argv: Sequence[str] | None = None) -> int:
    from lapmodel.errors import InputError

    ap = argparse.ArgumentParser(prog="python -m experiments.stackelberg_solve_counts",
                                 description=(__doc__ or "").splitlines()[0])
    ap.add_argument("samples", type=int, nargs="+", help="gate sample ids (1000000-1000029)")
    ap.add_argument("--tol", type=float, default=None, help="IPOPT tolerance of every solve (default: the OCP's)")
    args = ap.parse_args(argv)
    if args.tol is not None and not 0 < args.tol < 1:
        raise InputError(f"--tol: must be in (0, 1), got {args.tol!r}")
    rows = {r["sample_id"]: r for r in map(json.loads, GATE.read_text(encoding="utf-8").splitlines())}
    missing = [i for i in args.samples if i not in rows]
    if missing:
        raise InputError(f"samples: not in {GATE.name}: {missing}")
    for i in args.samples:
        print(json.dumps(_counted(rows[i], args.tol)), flush=True)
    return 0


if __name__ == "__main__":
    run("stackelberg_solve_counts", main)
