"""Can the car that starts first beat `draft`? A scripted lift on the first laps.

The `draft` heuristic wins every race it starts second (docs/rl.md): it holds 0.5 s in the
tow and attacks at the end. This script asks whether that is unbeatable from the front or
only unbeaten. The first car runs `draft` too, except that on its first ``--lift-laps``
laps, while it leads, it drives ``--energy`` (the race's lowest budget by default): a
follower that asks to hold its gap behind a car that slow is clamped at the lowest budget
too, and in the tow it is faster, so it passes; the lifter then tows it and attacks late.

    python -m experiments.draft_lift --races 200
    python -m experiments.draft_lift --races 200 --energy 0.04
    python -m experiments.draft_lift --races 200 --rival ppo:strategies/ppo/data/surrogate-zandvoort.safetensors

Prints one JSON line per setting: wins of the lifting first starter out of ``--races``
(seeds 0 .. races-1 of the scenario's noise), and the median finishing gap (rival minus lifter).
"""

from __future__ import annotations

import argparse
import json

from experiments.common import run


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="scenarios/paper-eval.toml")
    ap.add_argument("--races", type=int, default=200)
    ap.add_argument("--rival", default="draft", help="the second starter's strategy (any registered name "
                    "or ppo:PATH)")
    ap.add_argument("--lift-laps", type=int, default=1, help="laps from the start on which to lift")
    ap.add_argument("--energy", type=float, default=None,
                    help="budget of a lifted lap, fraction (default: the race's lowest)")
    args = ap.parse_args(argv)
    if args.races < 1 or args.lift_laps < 0 or (args.energy is not None and not 0 < args.energy <= 1):
        ap.error("--races must be >= 1, --lift-laps >= 0 and --energy in (0, 1]")

    import numpy as np

    from racesim.race import Race, prepare
    from racesim.scenario import load_scenario
    from strategies.heuristics import DraftStrategy
    from strategies.registry import make_strategy

    class LiftThenDraft(DraftStrategy):
        """`draft`, but leading on one of the first laps it drives ``energy`` (a lift)."""

        name = "lift-then-draft"

        def __init__(self, laps: int, energy: float | None) -> None:
            super().__init__()
            self.laps, self.energy = laps, energy

        def decide(self, obs):
            if obs.gap_ahead is None and obs.lap < self.laps:
                return self._decision(obs, energy=self.energy if self.energy is not None else self._lo)
            return super().decide(obs)

    setup = prepare(load_scenario(args.scenario))
    wins, gaps = 0, []
    for seed in range(args.races):
        log = Race(setup, [LiftThenDraft(args.lift_laps, args.energy), make_strategy(args.rival)], seed).run()
        me = next(c for c in log.cars if c["name"] == "A")   # the first starter, lifting
        rival = next(c for c in log.cars if c is not me)
        wins += me["status"] == "finished" and me["position"] == 1
        if me["race_time_s"] is not None and rival["race_time_s"] is not None:
            gaps.append(rival["race_time_s"] - me["race_time_s"])
    print(json.dumps({"scenario": args.scenario, "rival": args.rival, "lift_laps": args.lift_laps, "energy": args.energy,
                      "races": args.races, "first_starter_lifts_and_wins": wins,
                      "win_rate": wins / args.races,
                      "median_gap_s": float(np.median(gaps)) if gaps else None}))
    return 0


if __name__ == "__main__":
    run("draft_lift", main)
