"""A race's random numbers from its seed, drawn once per process for each seed.

A race's SeedSequence spawns, in this fixed order, one stream for the start jitter and then
two per car in starting order: its lap-time noise and its strategy's own generator.
Spawning and seeding cost about a fifth of a millisecond a race (numpy wraps each seeding in
an ``errstate``), as much as a dozen car-laps. Advice races every seed once per candidate and
a tournament once per pairing, so the draws of a seed — the jitter and the noise, plain
floats that the race only reads — are kept in a bounded cache, and a race of a seed seen
before makes only its strategies' generators afresh (a strategy may draw from or spawn its
generator, so no two races share one). The numbers are the same as drawing them anew.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

__all__ = ["RaceDraws", "race_draws", "strategy_generator"]

KEPT_SEEDS = 512
"""Seeds whose draws a process keeps (advice's default share is 200 at most; a 20-car race's
draws are some 30 kB, so the cache stays within a few tens of MB)."""


@dataclass(frozen=True)
class RaceDraws:
    """What a race draws from its seed before the start (read only).

    Attributes:
        jitter: per car, the standard-normal draw that jitters its start gap (zeros when the
            scenario has no jitter: the stream is then never drawn from).
        noise: per car, the lap-time noise added to each lap, indexed by laps completed.
        strategy_seeds: per car, the spawned seed of its strategy's generator.
    """

    jitter: tuple[float, ...]
    noise: tuple[tuple[float, ...], ...]
    strategy_seeds: tuple[np.random.SeedSequence, ...]


@functools.lru_cache(maxsize=KEPT_SEEDS)
def race_draws(seed: int, n_cars: int, laps: int, sigma_s: float, jittered: bool) -> RaceDraws:
    """The draws of a race with ``seed``: ``n_cars`` cars, noise over ``laps`` + 1 laps with
    standard deviation ``sigma_s`` (none when 0), and a start jitter if ``jittered``."""
    children = np.random.SeedSequence(seed).spawn(1 + 2 * n_cars)
    jitter = (tuple(np.random.Generator(np.random.PCG64(children[0])).normal(0.0, 1.0, n_cars).tolist())
              if jittered else (0.0,) * n_cars)
    silent = (0.0,) * (laps + 1)
    noise = tuple(tuple(np.random.Generator(np.random.PCG64(children[1 + 2 * i])).normal(0.0, sigma_s, laps + 1).tolist())
                  if sigma_s > 0 else silent for i in range(n_cars))
    return RaceDraws(jitter, noise, tuple(children[2 + 2 * i] for i in range(n_cars)))


def strategy_generator(seed: np.random.SeedSequence) -> np.random.Generator:
    """A fresh generator on a strategy's spawned seed (a copy of it: spawning from the
    generator counts children on its seed, and the kept one must stay as spawned)."""
    fresh = np.random.SeedSequence(seed.entropy, spawn_key=seed.spawn_key, pool_size=seed.pool_size)
    return np.random.Generator(np.random.PCG64(fresh))
