"""The last-stint rule on a trained policy, without retraining it: stops, splashes, gaps.

The rule (``Codec.finish_cap``, strategies/ppo/spaces.py) is switched on in the policy's
codec for the cars marked ``+rule``. Races ``scenarios/zandvoort-45.toml`` (its seed and
``--seeds - 1`` more) in each pairing of the policy with and without the rule, and with ζ,
in both seats, and prints per pairing: A's wins, the mean finishing gap A - B, the stops per
car and the splashes (stops charging under 20 %).

    python -m experiments.endgame.cap --policy strategies/ppo/data/surrogate-zandvoort.safetensors
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from collections.abc import Callable, Sequence

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from experiments.common import run
from experiments.endgame.splash import SCENARIO, stops

PAIRINGS = (("policy", "policy"), ("policy+rule", "policy+rule"), ("policy+rule", "policy"),
            ("policy", "policy+rule"), ("policy+rule", "zeta"), ("zeta", "policy+rule"))
SPLASH = 0.2


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", required=True, help="the policy (NAME.safetensors)")
    p.add_argument("--seeds", type=int, default=20, help="races per pairing")
    args = p.parse_args(argv)

    from lapmodel.errors import InputError
    from racesim.batch import run_races
    from racesim.race import prepare
    from racesim.scenario import load_scenario
    from strategies.base import Strategy
    from strategies.ppo.policy import PolicyStrategy, load_policy
    from strategies.zeta import ZetaStrategy

    if args.seeds < 1:
        raise InputError(f"--seeds: must be >= 1, got {args.seeds}")
    sc = load_scenario(SCENARIO)
    setup = prepare(sc)
    plain = load_policy(args.policy)
    ruled = dataclasses.replace(plain, codec=dataclasses.replace(plain.codec, finish_cap=True))
    makers: dict[str, Callable[[], Strategy]] = {
        "policy": lambda: PolicyStrategy(plain), "policy+rule": lambda: PolicyStrategy(ruled), "zeta": ZetaStrategy}
    seeds = [sc.race.seed + i for i in range(args.seeds)]
    a_name, b_name = (c.name for c in sc.cars)
    for a, b in PAIRINGS:
        logs = run_races([(setup, [makers[a](), makers[b]()], s) for s in seeds])
        gaps, n_stops, splashes = [], {a_name: [], b_name: []}, {a_name: 0, b_name: 0}
        for log in logs:
            t = {r.name: r.race_time_s for r in log.results}
            gaps.append(t[a_name] - t[b_name])
            rows = stops(log.lap_table().to_pylist(), sc.race.laps)
            for car in (a_name, b_name):
                mine = [s for s in rows if s["car"] == car]
                n_stops[car].append(len(mine))
                splashes[car] += sum(s["charged"] < SPLASH for s in mine)
        st = ", ".join(f"{car} {min(v)}-{max(v)}" for car, v in n_stops.items())
        print(f"A {a:>11} vs B {b:>11}: A wins {sum(g < 0 for g in gaps):2d}/{len(gaps)}, mean A - B "
              f"{sum(gaps) / len(gaps):+7.2f} s; stops {st}; splashes A {splashes[a_name]}, B {splashes[b_name]}")
    return 0


if __name__ == "__main__":
    run("cap", main)
    sys.exit(0)
