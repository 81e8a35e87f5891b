"""A race's draws from its seed: the same numbers as drawing them anew, kept per seed."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from racesim_fixtures import Constant, Jittery, scenario_dict, setup_for

from racesim.race import Race
from racesim.seeding import race_draws, strategy_generator


def _drawn_anew(seed: int, n: int, laps: int, sigma: float, jittered: bool):
    """The race's streams as spawned and drawn without the cache."""
    children = np.random.SeedSequence(seed).spawn(1 + 2 * n)
    jitter = (np.random.Generator(np.random.PCG64(children[0])).normal(0.0, 1.0, n).tolist()
              if jittered else [0.0] * n)
    noise = [np.random.Generator(np.random.PCG64(children[1 + 2 * i])).normal(0.0, sigma, laps + 1).tolist()
             if sigma > 0 else [0.0] * (laps + 1) for i in range(n)]
    strategy = [np.random.Generator(np.random.PCG64(children[2 + 2 * i])).random(5).tolist() for i in range(n)]
    return jitter, noise, strategy


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**63), n=st.integers(1, 6), laps=st.integers(1, 60),
       sigma=st.sampled_from([0.0, 0.15, 1.0]), jittered=st.booleans())
def test_kept_draws_are_the_numbers_drawn_anew(seed, n, laps, sigma, jittered):
    for _ in range(2):  # the second call reads the kept draws
        d = race_draws(seed, n, laps, sigma, jittered)
        jitter, noise, strategy = _drawn_anew(seed, n, laps, sigma, jittered)
        assert list(d.jitter) == jitter
        assert [list(x) for x in d.noise] == noise
        assert [strategy_generator(s).random(5).tolist() for s in d.strategy_seeds] == strategy


def test_a_strategy_spawning_from_its_generator_leaves_the_next_race_unchanged():
    d = race_draws(11, 2, 5, 0.1, False)
    first = strategy_generator(d.strategy_seeds[0])
    spawned = first.spawn(3)[0].random(3)
    again = strategy_generator(race_draws(11, 2, 5, 0.1, False).strategy_seeds[0])
    assert again.spawn(3)[0].random(3).tolist() == spawned.tolist()


def test_a_race_of_a_kept_seed_is_the_race_drawn_anew():
    setup = setup_for(scenario_dict(n_cars=3, laps=8, noise=(0.3, 0.2)))
    race_draws.cache_clear()
    fresh = Race(setup, [Jittery(), Jittery(), Constant()], seed=9).run()
    assert race_draws.cache_info().misses == 1
    kept = Race(setup, [Jittery(), Jittery(), Constant()], seed=9).run()
    assert race_draws.cache_info().hits == 1
    assert fresh.lap_table().equals(kept.lap_table())
    assert fresh.event_table().equals(kept.event_table())
