"""Solve times of the two-car lap game against the single-car lap on the same grid.

Compares, on one core, `ibr` at ds = 5 m and 10 m and `kkt` at ds = 10 m and 20 m with the
time of one cold single-car solve (Problem 1) on the same grid, measured in the same run.
Targets: ibr < 60 s at 10 m, < 120 s at 5 m; kkt < 600 s at 20 m.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/nash.py                 # the paper's case
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/nash.py --energy-a 0.05 --energy-b 0.05
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/nash.py --runs ibr:10 kkt:20

A run that fails (no convergence, or an unverified equilibrium) is printed as such with
its time; it is never counted as a solve.
"""

from __future__ import annotations

import argparse
import time

from lapmodel.errors import SolveError
from lapmodel.nash.lap_game import build_lap_game, solve_game
from lapmodel.ocp import LapOCP
from lapmodel.track.circuit import load_track
from lapmodel.vehicle import load_vehicle


def _single_car_time(track, vehicle, energy: float) -> float:
    ocp = LapOCP(track, vehicle)
    start = time.perf_counter()
    ocp.solve(energy)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gap", type=float, default=-0.2)
    parser.add_argument("--energy-a", type=float, default=0.053)
    parser.add_argument("--energy-b", type=float, default=0.048)
    parser.add_argument("--runs", nargs="+", default=["ibr:10", "ibr:5", "kkt:20", "kkt:10"],
                        help="method:ds pairs, in order")
    args = parser.parse_args()
    vehicle = load_vehicle("inmotion")
    print(f"case: gap {args.gap:+.2f} s, energy A {args.energy_a}, B {args.energy_b}")
    print(f"{'method':6} {'ds':>5} {'status':>11} {'solve s':>9} {'verify s':>9} {'single s':>9} "
          f"{'ratio':>7} {'gap_end':>8} {'nash_gap':>9} {'iters':>6}")
    for run in args.runs:
        method, ds = run.split(":")
        track = load_track("zandvoort", float(ds))
        single = _single_car_time(track, vehicle, args.energy_a)
        built = build_lap_game(track, vehicle)
        start = time.perf_counter()
        try:
            sol = solve_game(track, vehicle, args.gap, args.energy_a, args.energy_b,
                             method=method, built=built)
        except SolveError as exc:
            elapsed = time.perf_counter() - start
            print(f"{method:6} {float(ds):5.1f} {'FAILED':>11} {elapsed:9.1f} {'-':>9} {single:9.2f} "
                  f"{elapsed / single:7.0f}   ({exc.status}, {exc.iterations} it: {exc})")
            continue
        s = sol.summary()
        print(f"{method:6} {float(ds):5.1f} {s['status']:>11} {s['solve_time_s']:9.1f} "
              f"{s['verify_time_s']:9.1f} {single:9.2f} {s['solve_time_s'] / single:7.0f} "
              f"{s['gap_end_s']:+8.3f} {s['nash_gap_s']:9.2e} {s['iterations']:6d}")


if __name__ == "__main__":
    main()
