"""A race's start-up with its seed's draws kept, against drawing them anew, in one run.

Advice and tournaments race the same seeds again and again (once per candidate, once per
pairing), and racesim.seeding keeps a seed's jitter and noise for the next race of it. This
times, on the reference case of benchmarks/advise.py (scenarios/state-example.toml, 20
laps left, the advice's noise), ``Race(...)`` alone and a whole race, for batches of races
whose seeds were raced before (kept draws) and for batches of new seeds (the baseline: every
race spawns and seeds its streams), alternating, best batch of each by CPU time.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/race_start.py [--races 100] [--repeats 15]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

from racesim.advise.rollouts import with_rollout_noise
from racesim.race import Race, make_strategies
from racesim.scenario import load_state_scenario
from racesim.setup_cache import prepare_cached

STATE = Path(__file__).resolve().parents[1] / "scenarios" / "state-example.toml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--races", type=int, default=100, help="races per timed batch")
    ap.add_argument("--repeats", type=int, default=15, help="timed batches of each kind (best is reported)")
    args = ap.parse_args()
    if args.races < 1 or args.repeats < 1:
        ap.error("--races and --repeats must be at least 1")

    scenario = with_rollout_noise(load_state_scenario(str(STATE), None, sys.stdin))[0]
    setup = prepare_cached(scenario)
    kept_seeds = range(args.races)
    for seed in kept_seeds:  # raced once: their draws are kept from here on
        Race(setup, make_strategies(scenario), seed).run()
    fresh = iter(range(10**6, 10**9))

    def batch(seeds: Callable[[], range | list[int]], run: bool) -> float:
        chosen = list(seeds())
        t0 = time.process_time()
        for seed in chosen:
            race = Race(setup, make_strategies(scenario), seed)
            if run:
                race.run()
        return (time.process_time() - t0) / len(chosen)

    def new_seeds() -> list[int]:
        return [next(fresh) for _ in range(args.races)]

    best = {k: float("inf") for k in ("start kept", "start new", "race kept", "race new")}
    for _ in range(args.repeats):
        best["start kept"] = min(best["start kept"], batch(lambda: kept_seeds, False))
        best["start new"] = min(best["start new"], batch(new_seeds, False))
        best["race kept"] = min(best["race kept"], batch(lambda: kept_seeds, True))
        best["race new"] = min(best["race new"], batch(new_seeds, True))
    print(f"case: {STATE.name}, 20 laps left; CPU time per race, best of {args.repeats} batches of {args.races}")
    for what in ("start", "race"):
        kept, new = best[f"{what} kept"], best[f"{what} new"]
        label = "Race(...) alone" if what == "start" else "a whole race"
        print(f"  {label:<16} seed raced before {1e6 * kept:8.1f} us   new seed {1e6 * new:8.1f} us   "
              f"ratio {new / kept:.2f}")


if __name__ == "__main__":
    main()
