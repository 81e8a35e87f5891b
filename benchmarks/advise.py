"""advise speed: wall time and rollouts per second of `racesim advise` on the reference case.

The case: a two-car race with 20 laps left, up to 10 candidates and 200 rollouts
each — scenarios/state-example.toml (the paper's race at lap 26, B 0.6 s behind A), the
advice for B. The target is an answer in under 3 s on this 2-core machine.

Baseline, measured in the same run: one race from the same state with the cars' own
strategies, in this process, back to back (best batch). The ratio is advise's wall time
over (candidates x rollouts x that race time): 1.0 means advise costs exactly its races
run one after the other; below 1 is the speed-up of the workers; above 1 is overhead
(starting workers, sending the setup, the first observation). With W processes, this one
runs a share of the rollouts and W - 1 workers the rest.

Wall times are what a user waits for; on a machine shared with other jobs they include
the time spent waiting for a core, so the load average is printed beside them, and so is
the CPU time actually used (this process, and the worker processes once they have exited:
their start-up included). The baseline is timed both ways; the ratio uses wall time.

The command itself is then timed end to end, twice after an untimed run that keeps the
prepared race (racesim/setup_cache.py): on that kept setup, as a pit wall runs it, and with
``RACESIM_SETUP_CACHE=0``, preparing it afresh as a first run on a machine does.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/advise.py [--rollouts 200] [--workers 1 2]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

from racesim.advise.rollouts import advise
from racesim.parallel import ProcessPoolExecutor
from racesim.race import Race, make_strategies, prepare
from racesim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
STATE = ROOT / "scenarios" / "state-example.toml"
TARGET_S = 3.0


def _race_time(setup, races: int, repeats: int) -> tuple[float, float]:
    """Best wall and CPU time per race over ``repeats`` batches of ``races`` races."""
    wall = cpu = float("inf")
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        for seed in range(races):
            Race(setup, make_strategies(setup.scenario), seed).run()
        wall = min(wall, (time.perf_counter() - t0) / races)
        cpu = min(cpu, (time.process_time() - c0) / races)
    return wall, cpu


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rollouts", type=int, default=200, help="rollouts per candidate")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts to time")
    ap.add_argument("--car", default="B")
    ap.add_argument("--no-cli", action="store_true", help="skip the end-to-end command-line timing")
    args = ap.parse_args()

    scenario = load_scenario(STATE)
    t0 = time.perf_counter()
    setup = prepare(scenario)
    prepare_s = time.perf_counter() - t0
    state = scenario.state.car(args.car)
    print(f"case: {STATE.relative_to(ROOT)}, car {args.car}, {scenario.race.laps - state.laps} laps left, "
          f"{args.rollouts} rollouts per candidate")
    print(f"load average (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in os.getloadavg())} on "
          f"{os.cpu_count()} cores")
    print(f"prepare (frontier, ζ table), once: {prepare_s:.3f} s")
    race_s, race_cpu = _race_time(setup, races=50, repeats=3)
    print(f"baseline: one race from the state, in-process: {1e3 * race_s:.2f} ms wall, "
          f"{1e3 * race_cpu:.2f} ms CPU ({1 / race_s:.0f} races/s wall)")
    for w in args.workers:
        c0, k0 = time.process_time(), _children_cpu()
        a = advise(scenario, args.car, rollouts=args.rollouts, workers=w, setup=setup)
        cpu, workers_cpu = time.process_time() - c0, _children_cpu() - k0
        total = len(a.candidates) * a.rollouts
        ratio = a.wall_time_s / (total * race_s)
        verdict = "met" if a.wall_time_s < TARGET_S else "NOT met"
        print(f"advise, {w} process(es): {len(a.candidates)} candidates x {a.rollouts} = {total} rollouts in "
              f"{a.wall_time_s:.2f} s wall = {total / a.wall_time_s:.0f} rollouts/s; "
              f"ratio to the baseline {ratio:.2f}; CPU {cpu:.2f} s here + {workers_cpu:.2f} s in workers; "
              f"target < {TARGET_S:g} s wall {verdict}")
    w = max(args.workers)
    if w > 1:  # the pit wall keeps its workers from lap to lap: only the first call starts them
        with ProcessPoolExecutor(w - 1, inherit=True) as ex:  # and this process: w in all
            first = advise(scenario, args.car, rollouts=args.rollouts, setup=setup, executor=ex)
            again = advise(scenario, args.car, rollouts=args.rollouts, setup=setup, executor=ex)
        total = len(again.candidates) * again.rollouts
        print(f"advise, {w} processes, workers kept open: first call {first.wall_time_s:.2f} s, next call "
              f"{again.wall_time_s:.2f} s wall = {total / again.wall_time_s:.0f} rollouts/s; ratio to the "
              f"baseline {again.wall_time_s / (total * race_s):.2f}; target < {TARGET_S:g} s wall "
              f"{'met' if again.wall_time_s < TARGET_S else 'NOT met'}")
    if not args.no_cli:
        cmd = [sys.executable, "-m", "racesim.cli", "advise", str(STATE), "--car", args.car,
               "--rollouts", str(args.rollouts), "--workers", str(w), "--json"]
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        subprocess.run(cmd, check=True, capture_output=True, env=env)  # keeps the prepared race
        for how, extra in (("on the kept setup", {}), ("preparing afresh", {"RACESIM_SETUP_CACHE": "0"})):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True, env={**env, **extra})
            wall = time.perf_counter() - t0
            print(f"end to end, `racesim advise ... --workers {w}` {how} (imports, prepare, rollouts, "
                  f"output): {wall:.2f} s wall; target < {TARGET_S:g} s {'met' if wall < TARGET_S else 'NOT met'}")


if __name__ == "__main__":
    main()
