"""The race environments under the ecosystem's names: Gymnasium's registry and PettingZoo's factory.

``gymnasium.make("racesim/Race-v0")`` builds the single-agent :class:`~racesim.rl.env.PoolRaceEnv`
(the learner in a seat drawn per episode, the other car driven by an opponent from a pool),
and :func:`parallel_env` the two-agent PettingZoo :class:`~racesim.rl.env.RaceParallelEnv`,
whose agents are the scenario's car names. Both take the scenario and, for the pool env,
the opponent sampler as keyword arguments with defaults: the training race of
``scenarios/tournament.toml`` (the paper's race with noise, on the shipped surrogate) and a
pool of the built-in strategies, drawn uniformly.

``import racesim`` registers the id when Gymnasium is imported, before or after it, without
importing Gymnasium itself (the command line stays light); the ``gymnasium.envs`` entry point
in pyproject.toml names :func:`register_envs` for tools that load plugins.

>>> import gymnasium, racesim
>>> "racesim/Race-v0" in gymnasium.registry
True
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

    from racesim.rl.env import OpponentSampler, PoolRaceEnv, RaceParallelEnv
    from racesim.rl.reward import RewardConfig
    from racesim.scenario import Scenario
    from strategies.base import Strategy

ENV_ID = "racesim/Race-v0"
DEFAULT_OPPONENTS: tuple[str, ...] = ("zeta", "draft", "push-early", "early-pit", "constant")
"""The built-in strategies an opponent is drawn from (uniformly) unless a sampler is given."""

DEFAULT_RACE: Mapping[str, Any] = {
    "race": {"track": "zandvoort", "laps": 45, "seed": 2024, "lap_model": "surrogate"},
    "noise": {"lap_time_sigma_s": 0.15, "start_gap_jitter_s": 0.1},
    "chargers": {"count": 2, "power_kw": 322, "taper_soc": 0.80},
    "cars": [{"name": "A", "strategy": "zeta"}, {"name": "B", "strategy": "zeta", "start_gap_s": 0.5}],
}
"""The race of scenarios/tournament.toml (its comments give the sources), as data."""


def make_race_env(scenario: str | Path | Scenario | None = None, sampler: OpponentSampler | None = None,
                  reward: RewardConfig | None = None, render_mode: str | None = None) -> PoolRaceEnv:
    """The single-agent race environment (the entry point of ``racesim/Race-v0``).

    Args:
        scenario: a scenario file, a Scenario, or None for DEFAULT_RACE.
        sampler: draws ``(name, strategy)`` of the opponent per episode; None: one of
            DEFAULT_OPPONENTS, uniformly.
        reward: reward weights and discount (racesim.rl.reward; default RewardConfig()).
        render_mode: None or ``"ansi"`` (a line per car: laps, SoC, gap).
    """
    from racesim.rl.env import PoolRaceEnv  # noqa: PLC0415 (gymnasium, the race)

    return PoolRaceEnv(parallel_env(scenario, reward=reward, render_mode=render_mode),
                       sampler or uniform_opponents(), render_mode=render_mode)


def parallel_env(scenario: str | Path | Scenario | None = None, reward: RewardConfig | None = None,
                 render_mode: str | None = None) -> RaceParallelEnv:
    """The two-agent PettingZoo environment of ``scenario`` (agents: its car names).

    Args:
        scenario: a scenario file with two cars, a Scenario, or None for DEFAULT_RACE.
        reward: reward weights and discount (default RewardConfig()).
        render_mode: None or ``"ansi"``.
    """
    from racesim.race import prepare  # noqa: PLC0415
    from racesim.rl.env import RaceParallelEnv  # noqa: PLC0415
    from racesim.scenario import Scenario, load_scenario, scenario_from_dict  # noqa: PLC0415

    if scenario is None:
        scenario = scenario_from_dict(DEFAULT_RACE, "racesim.rl.gym_registration.DEFAULT_RACE")
    elif not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    return RaceParallelEnv(prepare(scenario), reward=reward, render_mode=render_mode)


def uniform_opponents(names: Sequence[str] = DEFAULT_OPPONENTS) -> OpponentSampler:
    """A sampler drawing one of ``names`` (registered strategies) uniformly per episode."""
    from strategies.registry import make_strategy  # noqa: PLC0415

    chosen = tuple(names)

    def draw(rng: np.random.Generator) -> tuple[str, Strategy]:
        name = chosen[int(rng.integers(len(chosen)))]
        return name, make_strategy(name)

    return draw


def register_envs() -> None:
    """Register ``racesim/Race-v0`` with Gymnasium (again is harmless)."""
    import gymnasium  # noqa: PLC0415

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="racesim.rl.gym_registration:make_race_env",
                           disable_env_checker=False)


class _WhenImported(importlib.abc.MetaPathFinder):
    """Runs :func:`register_envs` right after Gymnasium is first imported."""

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> Any:
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)  # find the real spec without finding ourselves
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.loader is not None:
            run = spec.loader.exec_module

            def exec_module(module: Any) -> None:
                run(module)
                register_envs()

            spec.loader.exec_module = exec_module  # type: ignore[method-assign]
        return spec


def register_when_gymnasium_loads() -> None:
    """Register now if Gymnasium is loaded, else as soon as it is (called by ``import racesim``)."""
    if "gymnasium" in sys.modules:
        register_envs()
    elif not any(isinstance(f, _WhenImported) for f in sys.meta_path):
        sys.meta_path.insert(0, _WhenImported())
