"""Race throughput: races per second and microseconds per car-lap of the paper's race.

The two-car, 45-lap race of scenarios/zandvoort-45.toml with ζ strategies on the free-air
lap model, run through the same code as `racesim run` (racesim.race.Race, including the
in-memory log and, in the second figure, its pyarrow tables; no file writes, no plots).

Baseline, measured in the same run: a bare SimPy loop with the same number of processes
and timeouts per race (one per car-lap, plus the pit-stop waits), doing nothing else. The
ratio says what the race logic costs on top of SimPy's own event handling. Times are the
process's CPU time (one core), best of several batches.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/race_throughput.py [--races 200]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import simpy

from racesim.race import Race, make_strategies, prepare
from racesim.scenario import load_scenario

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "zandvoort-45.toml"


def _bare(n_cars: int, timeouts_per_car: int) -> None:
    env = simpy.Environment()

    def car(env):
        for _ in range(timeouts_per_car):
            yield env.timeout(100.0)

    for _ in range(n_cars):
        env.process(car(env))
    env.run()


def _best_of(fn, repeats: int, races: int) -> float:
    """Best CPU time of this process per race over ``repeats`` batches of ``races``.

    CPU time, not wall time: on a machine shared with other jobs the wall clock also counts
    the time this process waited for a core. The best batch is the least disturbed.
    """
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        for i in range(races):
            fn(i)
        best = min(best, (time.process_time() - t0) / races)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--races", type=int, default=100, help="races per timed batch")
    ap.add_argument("--repeats", type=int, default=5, help="timed batches (best is reported)")
    args = ap.parse_args()

    scenario = load_scenario(SCENARIO)
    setup = prepare(scenario)
    log = Race(setup, make_strategies(scenario)).run()  # warm-up, and the event count
    car_laps = len(log.laps["car"])
    pit_waits = sum(1 for k in log.events["kind"] if k == "charger_start")
    n = len(scenario.cars)
    per_car = (car_laps + 2 * pit_waits) // n + 1  # lap timeouts, charge and pit-lane waits, start

    t_race = _best_of(lambda i: Race(setup, make_strategies(scenario), seed=i).run(), args.repeats, args.races)

    def with_tables(i):
        out = Race(setup, make_strategies(scenario), seed=i).run()
        out.lap_table()
        out.event_table()

    t_tables = _best_of(with_tables, args.repeats, args.races)
    t_bare = _best_of(lambda i: _bare(n, per_car), args.repeats, args.races)
    us = 1e6 / car_laps
    print(f"race: {SCENARIO.name}, {n} cars x {scenario.race.laps} laps = {car_laps} car-laps, "
          f"{pit_waits} pit stops, zeta on the free-air model")
    print(f"racesim race (in-memory log):   {1 / t_race:8.1f} races/s  {t_race * us:6.2f} us/car-lap")
    print(f"  + pyarrow tables of the log:  {1 / t_tables:8.1f} races/s  {t_tables * us:6.2f} us/car-lap")
    print(f"bare SimPy, same timeouts:      {1 / t_bare:8.1f} races/s  {t_bare * us:6.2f} us/car-lap")
    print(f"ratio race / bare SimPy: {t_race / t_bare:.2f}   (target: <= 20 us/car-lap)")


if __name__ == "__main__":
    main()
