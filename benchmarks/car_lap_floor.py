"""What a car-lap costs in its parts alone: the race's own calls, each timed by itself.

A car-lap of ζ on free air (scenarios/zandvoort-45.toml with both cars ``zeta`` on the
``free`` lap model, as the first row of benchmarks/race_throughput.py) makes, whatever the
code around them, these calls of the one simulator: SimPy's timeout and the process's
resumption, the line crossing on the timing board, the energy the pit wall infers from the
lap, the observation with ζ's reference in it, the strategy's decision, the free-air lap and the lap's
record in the log. Each is timed here alone, in a tight loop on the values of a real race,
and their sum is printed beside the whole race's car-lap measured in the same run: the sum
is what the car-lap would cost if everything else the race does (choosing who races whom,
the pit rule, the energy balance, looking for overtakes, the generators' control flow) cost
nothing. A per-car-lap target below the sum cannot be met by trimming that rest; it needs
the parts themselves made cheaper or fewer.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/car_lap_floor.py [--repeats 7]
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Callable
from pathlib import Path

import simpy

from racesim.log import RaceLog
from racesim.observe import TimingBoard
from racesim.race import Race, make_strategies, prepare
from racesim.results import LapRecord
from racesim.scenario import load_scenario
from strategies.zeta import ZetaStrategy

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "zandvoort-45.toml"
LOOPS = 20_000


def _best_us(fn: Callable[[int], object], loops: int, repeats: int) -> float:
    """Best CPU µs per call of ``fn(i)`` over ``repeats`` loops of ``loops`` calls."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        for i in range(loops):
            fn(i)
        best = min(best, (time.process_time() - t0) / loops)
    return 1e6 * best


def _simpy_us(loops: int, repeats: int) -> float:
    """One timeout and one resumption of a process, per car-lap (bare SimPy)."""
    def one_batch() -> float:
        env = simpy.Environment()

        def car(env: simpy.Environment):
            for _ in range(loops):
                yield env.timeout(100.0)

        env.process(car(env))
        t0 = time.process_time()
        env.run()
        return (time.process_time() - t0) / loops

    return 1e6 * min(one_batch() for _ in range(repeats))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7, help="timed loops of each part (best is reported)")
    ap.add_argument("--races", type=int, default=30, help="races of the whole-race baseline per batch")
    args = ap.parse_args()
    if args.races < 1 or args.repeats < 1:
        ap.error("--races and --repeats must be at least 1")

    shipped = load_scenario(SCENARIO)
    scenario = dataclasses.replace(
        shipped, cars=tuple(dataclasses.replace(c, strategy="zeta") for c in shipped.cars),
        race=dataclasses.replace(shipped.race, lap_model="free"))
    setup = prepare(scenario)
    log = Race(setup, make_strategies(scenario)).run()
    laps = log.laps
    rows = log.lap_rows
    n_rows = len(rows)
    socs = laps["soc_start"]
    lap_times = laps["lap_time_s"]
    budgets = laps["budget"]
    remaining = [scenario.race.laps - k + 1 for k in laps["lap"]]
    model, reference = setup.info.lap_model, setup.reference
    zeta = ZetaStrategy()
    obs = [None] * n_rows
    def fresh_board() -> TimingBoard:
        return TimingBoard(2, scenario.race.laps, [0, 0], [1.0, 1.0], setup.inverse, setup.curves,
                           setup.info.pit_loss_s, reference, setup.k_pos, [(1, 0.5), None])

    board = fresh_board()
    for i in range(n_rows):  # observations of the real race's lap starts, for the decision's loop
        obs[i] = board.observation(i % 2, 0, socs[i], None, None, 1 + i % 2)

    def crossing(i: int) -> None:  # a fresh board for every race's worth of crossings
        nonlocal board
        k = i % (2 * scenario.race.laps)
        if k == 0:
            board = fresh_board()
        board.cross(k % 2, k // 2 + 1, 100.0 * k)

    race_log = RaceLog(["A", "B"], setup.capacities_kwh)

    def record(i: int) -> None:
        r = rows[i % n_rows]
        if i % n_rows == 0:
            race_log.lap_rows.clear()
        race_log.lap(LapRecord(*r))

    parts: list[tuple[str, Callable[[int], object]]] = [
        ("the line crossing (TimingBoard.cross)", crossing),
        ("the energy inferred from the lap (TimingBoard.lap_done)",
         lambda i: board.lap_done(i % 2, lap_times[i % n_rows], 0.0, 0.0, False)),
        ("the observation, zeta's reference in it (TimingBoard.observation)",
         lambda i: board.observation(i % 2, 0, socs[i % n_rows], None, None, 1)),
        ("the decision (ZetaStrategy.decide)", lambda i: zeta.decide(obs[i % n_rows])),
        ("a free-air lap (FreeAirLapModel.free_lap)", lambda i: model.free_lap(budgets[i % n_rows])),
        ("the lap's record (LapRecord, RaceLog.lap)", record),
    ]
    print(f"race: {SCENARIO.name}, zeta in both cars on free air; CPU time, best of {args.repeats}")
    simpy_us = _simpy_us(LOOPS, args.repeats)
    print(f"  {'a timeout and a resumption (bare SimPy)':<58} {simpy_us:7.2f} us")
    total = simpy_us
    for what, fn in parts:
        us = _best_us(fn, LOOPS, args.repeats)
        total += us
        print(f"  {what:<58} {us:7.2f} us")
        if what.startswith("the observation"):
            ref = _best_us(lambda i: reference(socs[i % n_rows], remaining[i % n_rows]), LOOPS, args.repeats)
            print(f"    {'of which the reference (ZetaTable.reference)':<56} {ref:7.2f} us")
    print(f"  {'sum: the parts alone':<58} {total:7.2f} us per car-lap")

    best = float("inf")
    car_laps = len(rows)
    for batch in range(args.repeats):
        t0 = time.process_time()
        for i in range(args.races):
            Race(setup, make_strategies(scenario), seed=batch * args.races + i).run()
        best = min(best, (time.process_time() - t0) / args.races)
    whole = 1e6 * best / car_laps
    print(f"  {'the whole race, per car-lap (as race_throughput.py)':<58} {whole:7.2f} us")
    print(f"the parts are {total / whole:.0%} of the car-lap; the rest, {whole - total:.2f} us, is the race's own glue")


if __name__ == "__main__":
    main()
