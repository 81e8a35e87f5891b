"""Splash stops of a policy in the paper's race: the stops that only buy the last laps.

Races ``scenarios/zandvoort-45.toml`` with ``--policy`` in both cars, or in car A against
``--rival zeta`` (the file's seed, then ``--seeds - 1`` more), and lists every pit stop: lap, state of charge before it, charge
taken, laps left to drive from it (the lap of the stop included). A stop is a **splash** when it charges less than ``--splash``
of capacity (the shipped policy's fourth stops took 9 % and 12 %). It answers "does the
policy leave itself enough for the last laps?" (docs/rl.md, the end game). For the stop
before each splash it also asks ζ (strategies.zeta) what it would plan from the state the
stop left: how many more stops, at what pace.

    python -m experiments.endgame.splash --policy strategies/ppo/data/surrogate-zandvoort.safetensors
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from collections.abc import Sequence

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from experiments.common import run

SCENARIO = "scenarios/zandvoort-45.toml"


def stops(table: list[dict], laps: int) -> list[dict]:
    """The pit stops of a race's lap rows, in the order they happened."""
    out = [{"car": r["car"], "lap": r["lap"], "soc_before": round(r["soc_start"], 4),
            "charged": round(r["energy_charged"], 4), "laps_left": laps - r["lap"] + 1}
           for r in table if r["pitted"]]
    return sorted(out, key=lambda s: (s["lap"], s["car"]))


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", required=True, help="the policy in both cars (NAME.safetensors)")
    p.add_argument("--rival", choices=("self", "zeta"), default="self",
                   help="car B's strategy: the same policy (the paper's race) or zeta")
    p.add_argument("--seeds", type=int, default=20, help="races: the scenario's seed and the ones after it")
    p.add_argument("--splash", type=float, default=0.2, help="a stop charging less than this is a splash")
    p.add_argument("--json", action="store_true", help="print every race's stops as JSON")
    args = p.parse_args(argv)

    from lapmodel.errors import InputError
    from racesim.batch import run_races
    from racesim.race import make_strategies, prepare
    from racesim.scenario import load_scenario
    from strategies.zeta import ZetaTable

    if args.seeds < 1:
        raise InputError(f"--seeds: must be >= 1, got {args.seeds}")
    if not 0.0 < args.splash <= 1.0:
        raise InputError(f"--splash: must lie in (0, 1], got {args.splash}")
    sc = load_scenario(SCENARIO)
    strategies = [f"ppo:{os.path.abspath(args.policy)}"] * 2
    if args.rival == "zeta":
        strategies[1] = "zeta"
    cars = tuple(dataclasses.replace(c, strategy=s) for c, s in zip(sc.cars, strategies, strict=True))
    sc = dataclasses.replace(sc, cars=cars)
    setup = prepare(sc)
    zeta = ZetaTable.for_race(setup.info)
    seeds = [sc.race.seed + i for i in range(args.seeds)]
    logs = run_races([(setup, make_strategies(sc), s) for s in seeds])
    races = []
    for seed, log in zip(seeds, logs, strict=True):
        rows = stops(log.lap_table().to_pylist(), sc.race.laps)
        finish = {r.name: r.race_time_s for r in log.results}
        splashes = [s for s in rows if s["charged"] < args.splash]
        before = []  # the car's stop before each splash, and ζ's plan from the state it left
        for sp in splashes:
            prior = [s for s in rows if s["car"] == sp["car"] and s["lap"] < sp["lap"]]
            if prior:
                last = prior[-1]
                plan = zeta.plan(min(1.0, last["soc_before"] + last["charged"]), last["laps_left"])
                before.append({**last, "zeta_stops_after": len(plan.pit_laps),
                               "zeta_pace": round(sum(plan.budgets) / len(plan.budgets), 4)})
        races.append({"seed": seed, "stops": rows, "finish_s": finish, "splashes": splashes, "before_splash": before})
    if args.json:
        print(json.dumps(races, indent=1))
    n_splash = sum(len(r["splashes"]) for r in races)
    n_stops = [len([s for s in r["stops"] if s["car"] == c.name]) for r in races for c in sc.cars]
    print(f"{args.policy}: {len(races)} races, stops per car {min(n_stops)}-{max(n_stops)} "
          f"(mean {sum(n_stops) / len(n_stops):.2f}); splashes (< {args.splash:.0%}) {n_splash}, "
          f"in {sum(bool(r['splashes']) for r in races)} races")
    before = [b for r in races for b in r["before_splash"]]
    if before:
        again = sum(b["zeta_stops_after"] > 0 for b in before)
        paces = [b["zeta_pace"] for b in before]
        print(f"from the state each splash's previous stop left, zeta plans another stop in {again} of "
              f"{len(before)} cases, and {min(paces):.2%}-{max(paces):.2%} a lap")
    first = races[0]
    print(f"seed {first['seed']}: " + "; ".join(f"{s['car']} lap {s['lap']} +{s['charged']:.1%} "
                                                 f"({s['laps_left']} to go)" for s in first["stops"]))
    return 0


if __name__ == "__main__":
    run("splash", main)
    sys.exit(0)
