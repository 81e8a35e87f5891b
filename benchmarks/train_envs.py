"""PPO training on one race against several side by side: where the time of a decision goes.

Builds the run of ``racesim train scenarios/train.toml`` (its race, reward, actions, pool and
network), once with ``n_envs = 1, n_steps = 2048`` (the baseline), once with ``--n-envs N``
races in the VecEnv and ``n_steps = 2048 / N`` (the same rollout size) in this process, and
once with those N races stepped in ``--workers W`` processes (racesim.rl.vec_env.ProcessVecEnv,
as ``racesim train --workers W`` runs; the same races, so the same training), and times SB3's
``PPO.learn`` for ``--timesteps`` decisions of each in the same run: the rollout collection
(SB3's ``collect_rollouts``: its policy and the races) and the updates (``train``), each in µs
per decision, wall clock, one torch thread. No evaluation rounds and no files: this is the
learning loop alone.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/train_envs.py [--n-envs 8] [--workers 2] [--timesteps 8192]
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import torch

from racesim.race import prepare
from racesim.rl.config import load_train_config
from racesim.rl.pool import OpponentPool
from racesim.rl.train import make_env, make_model
from racesim.scenario import load_scenario
from strategies.ppo.spaces import Codec

TRAIN = Path(__file__).resolve().parents[1] / "scenarios" / "train.toml"


def measure(cfg, setup, codec, timesteps: int, workers: int = 1) -> tuple[float, float]:
    """(collection s, update s) of ``timesteps`` decisions."""
    pool = OpponentPool.initial(cfg.pool.floor, cfg.pool.strategies or None)
    env = make_env(cfg, setup, codec, pool, workers)
    try:
        return _measure(make_model(cfg, env), timesteps)
    finally:
        env.close()


def _measure(model, timesteps: int) -> tuple[float, float]:
    spent = {"collect": 0.0, "train": 0.0}
    for name, attr in (("collect", "collect_rollouts"), ("train", "train")):
        inner = getattr(model, attr)

        def timed(*args, _inner=inner, _name=name, **kwargs):
            t0 = time.perf_counter()
            try:
                return _inner(*args, **kwargs)
            finally:
                spent[_name] += time.perf_counter() - t0

        setattr(model, attr, timed)
    model.learn(total_timesteps=timesteps)
    return spent["collect"], spent["train"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-envs", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--timesteps", type=int, default=8192)
    args = ap.parse_args()
    if args.n_envs < 1 or 2048 % args.n_envs or args.timesteps < 2048 or args.workers < 1:
        ap.error("--n-envs must divide 2048, --timesteps be >= 2048 and --workers >= 1")
    torch.set_num_threads(1)
    base = load_train_config(TRAIN)
    setup = prepare(load_scenario(base.scenario_path))
    a = base.actions
    codec = Codec.for_race(setup.info, gap_change_s=a.gap_change_s,
                           pit_threshold_delta=a.pit_threshold_delta, charge_delta=a.charge_delta,
                           pace=base.observations.pace, finish_cap=a.finish_cap)
    print(f"{TRAIN.name}: {args.timesteps} decisions each, wall clock, one torch thread")
    rows = []
    for n, workers in ((1, 1), (args.n_envs, 1), (args.n_envs, args.workers)):
        cfg = dataclasses.replace(base, ppo=dataclasses.replace(base.ppo, n_envs=n, n_steps=2048 // n))
        collect, update = measure(cfg, setup, codec, args.timesteps, workers)
        rows.append((collect, update))
        per = 1e6 / args.timesteps
        print(f"n_envs {n:3d} x n_steps {2048 // n:4d}, {workers} process(es): collection {collect * per:7.1f} us, "
              f"updates {update * per:6.1f} us per decision; total {collect + update:6.1f} s")
    (c1, u1), (cn, un), (cw, uw) = rows
    print(f"ratio n_envs 1 / n_envs {args.n_envs}: collection {c1 / cn:.2f}, total {(c1 + u1) / (cn + un):.2f}")
    print(f"ratio n_envs {args.n_envs} in 1 process / in {args.workers}: collection {cn / cw:.2f}, "
          f"total {(cn + un) / (cw + uw):.2f}")


if __name__ == "__main__":
    main()
