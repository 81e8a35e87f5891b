"""A trained policy against ζ and heuristics, beside its untrained self and random actions.

Races, on the same seeds and from both seats, (a) the trained policy, (b) a fresh
untrained learner built from the training file (same network, same seed; its mean action
is about zero: ζ's pit rule and a mid-range budget), and (c) uniform random actions
through the same codec, against each opponent, and prints wins and the mean finishing gap
T_opponent - T_candidate. It answers "does training improve on random play, and on the
network it started from?".

    python -m experiments.ppo_baselines --policy strategies/ppo/data/free-air-zandvoort.safetensors \
        --train scenarios/train.toml --opponents zeta constant draft --seeds 50
"""

from __future__ import annotations

import argparse
import json
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


from experiments.common import run


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", required=True, help="the trained policy (NAME.safetensors)")
    p.add_argument("--train", default="scenarios/train.toml", help="training file: race, network, seed")
    p.add_argument("--opponents", nargs="+", default=["zeta"], help="registered strategies to race")
    p.add_argument("--seeds", type=int, default=50, help="seeds (each raced from both seats)")
    args = p.parse_args(argv)

    import torch

    from lapmodel.errors import InputError
    from racesim.race import prepare
    from racesim.rl.config import load_train_config
    from racesim.rl.env import PoolRaceEnv, RaceParallelEnv
    from racesim.rl.pool import Member, evaluate
    from racesim.rl.train import learner_strategy, make_model
    from racesim.scenario import load_scenario
    from strategies.ppo.policy import PolicyStrategy, RandomActionStrategy, load_policy
    from strategies.registry import make_strategy

    torch.set_num_threads(1)
    try:
        cfg = load_train_config(args.train)
        setup = prepare(load_scenario(cfg.scenario_path))
        policy = load_policy(args.policy)
        PolicyStrategy(policy).reset(None, setup.info, None)  # the physics check, by name
        members = [Member(n, n) for n in args.opponents]
        for m in members:
            m.make()
    except InputError as exc:
        print(f"ppo_baselines: error: {exc}", file=sys.stderr)
        return 2
    env = PoolRaceEnv(RaceParallelEnv(setup, cfg.reward, policy.codec), lambda rng: ("zeta", make_strategy("zeta")))
    untrained = learner_strategy(make_model(cfg, env), policy.codec, setup.info.frontier.physics_hash)
    candidates = {"trained": lambda: PolicyStrategy(policy), "untrained": untrained,
                  "random": lambda: RandomActionStrategy(policy.codec)}
    seeds = list(range(1000, 1000 + args.seeds))
    out = {"policy": args.policy, "seeds": [seeds[0], seeds[-1]], "races_per_cell": 2 * len(seeds), "rows": []}
    for m in members:
        for name, make in candidates.items():
            r = evaluate(setup, make, m, seeds)
            out["rows"].append({"opponent": m.name, "candidate": name, "wins": r.learner_wins,
                                "races": r.races, "mean_gap_s": round(r.mean_gap_s, 1)})
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    run("ppo_baselines", main)
