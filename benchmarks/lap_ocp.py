"""Build and solve time of the single-car lap OCP on Zandvoort, at ds = 5 m and 10 m.

Compares a warm-started re-solve at a new budget against the cold solve measured in the
same run (the baseline), and prints each time also as a ratio to a fixed numpy workload
timed in this run, so figures from different machines can be compared. Targets:
a ds = 5 m solve under 5 s on one core, a warm re-solve under 1 s.

Run:  OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/lap_ocp.py
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from lapmodel.ocp import LapOCP
from lapmodel.track.circuit import load_track
from lapmodel.vehicle import load_vehicle


def machine_baseline_s(repeats: int = 5) -> float:
    """Best-of time of a fixed dense workload (20 solves of a 400 x 400 system)."""
    rng = np.random.default_rng(0)
    a = rng.standard_normal((400, 400)) + 400 * np.eye(400)
    b = rng.standard_normal(400)
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(20):
            np.linalg.solve(a, b)
        best = min(best, time.perf_counter() - start)
    return best


def _timed(fn, *args, **kwargs):
    """(result, wall s, CPU s of this process): CPU time is what one core spends, and stays
    meaningful when other jobs share the machine."""
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - wall, time.process_time() - cpu


def bench(ds: float, baseline: float) -> dict[str, float]:
    """Build once, then: flat out (cold), 6 % (cold), 7 % warm-started from the 6 % lap."""
    track = load_track("zandvoort", ds)
    ocp, build, build_cpu = _timed(LapOCP, track, load_vehicle())
    flat, flat_w, flat_c = _timed(ocp.solve, 1.0)
    cold, cold_w, cold_c = _timed(ocp.solve, 0.06)
    warm, warm_w, warm_c = _timed(ocp.solve, 0.07, warm=cold)
    cold7, cold7_w, cold7_c = _timed(ocp.solve, 0.07)
    rows = {
        "build": (build, build_cpu), "flat_out_solve": (flat_w, flat_c), "cold_solve_6pct": (cold_w, cold_c),
        "warm_resolve_7pct": (warm_w, warm_c), "cold_solve_7pct": (cold7_w, cold7_c),
    }
    print(f"\nds = {ds:g} m ({track.n} intervals, {ocp.nlp.w.numel()} variables)")
    for key, (wall, cpu) in rows.items():
        print(f"  {key:<18} wall {wall:7.3f} s  cpu {cpu:7.3f} s  ({cpu / baseline:6.1f} x machine baseline)")
    print(f"  iterations: flat {flat.iterations}, cold 6 % {cold.iterations}, warm 7 % {warm.iterations}, "
          f"cold 7 % {cold7.iterations}")
    print(f"  warm / cold re-solve ratio at 7 % (cpu): {warm_c / cold7_c:.2f}")
    print(f"  lap times: flat {flat.lap_time_s:.3f} s ({100 * flat.energy_used:.2f} %), "
          f"6 % {cold.lap_time_s:.3f} s, 7 % warm {warm.lap_time_s:.4f} s vs cold {cold7.lap_time_s:.4f} s")
    return {"cold_cpu_s": cold_c, "warm_cpu_s": warm_c, "flat_lap_s": flat.lap_time_s, "lap6_s": cold.lap_time_s}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.parse_args()
    baseline = machine_baseline_s()
    print(f"machine baseline (20 dense 400x400 solves): {baseline * 1e3:.1f} ms")
    r10 = bench(10.0, baseline)
    r5 = bench(5.0, baseline)
    print("\ntargets:")
    print(f"  ds 5 cold solve < 5 s (cpu):     {r5['cold_cpu_s']:.2f} s -> {'met' if r5['cold_cpu_s'] < 5 else 'NOT met'}")
    print(f"  warm re-solve < 1 s (ds 5, cpu): {r5['warm_cpu_s']:.2f} s -> {'met' if r5['warm_cpu_s'] < 1 else 'NOT met'}")
    print(f"  ds 5 vs 10 lap time, flat out: {abs(r5['flat_lap_s'] - r10['flat_lap_s']):.3f} s, "
          f"6 %: {abs(r5['lap6_s'] - r10['lap6_s']):.3f} s (must be < 0.3)")


if __name__ == "__main__":
    main()
