"""Shared helpers of the race tests: a synthetic frontier, a fixed reference, test strategies."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lapmodel.frontier import Frontier
from racesim.race import prepare
from racesim.scenario import scenario_from_dict
from strategies.base import Decision, Observation


def synthetic_frontier() -> Frontier:
    """Convex lap time: 112 s at 3 % down to 100 s flat out at 12 %, pit loss 17 s."""
    e = np.linspace(0.03, 0.12, 19)
    return Frontier(e, 100.0 + 12.0 * ((0.12 - e) / 0.09) ** 2, 0.12, 100.0, 17.0, "synthetic")


@dataclass(frozen=True)
class FixedRef:
    """A stand-in for ζ's reference: the same advice everywhere."""

    energy: float = 0.06
    pit_threshold: float = 0.3
    charge: float = 0.5
    time_remaining: float = 0.0
    pit_now: bool = False


def fixed_reference(pit_threshold: float = 0.3, charge: float = 0.5, energy: float = 0.06):
    ref = FixedRef(energy, pit_threshold, charge)
    return lambda soc, laps_remaining: ref


class Constant:
    """Drives one budget; pits by the race's rule (deltas zero)."""

    name = "constant-test"

    def __init__(self, energy: float = 0.06, gap_target: float | None = None) -> None:
        self.energy, self.gap_target = energy, gap_target
        self.seen: list[Observation] = []

    def reset(self, car, race, rng) -> None:
        self.rng = rng

    def decide(self, obs: Observation) -> Decision:
        self.seen.append(obs)
        if self.gap_target is not None and obs.gap_ahead is not None:
            return Decision(gap_target=self.gap_target)
        return Decision(energy=self.energy)


class Jittery(Constant):
    """A stochastic policy: its budget and charge depend on the rng the race hands it."""

    name = "jittery-test"

    def decide(self, obs: Observation) -> Decision:
        e = float(self.rng.uniform(0.02, 0.11))
        if obs.gap_ahead is not None and self.rng.random() < 0.5:
            return Decision(gap_target=float(self.rng.uniform(-1.5, 1.0)),
                            charge_delta=float(self.rng.uniform(-0.2, 0.3)))
        return Decision(energy=e, pit_threshold_delta=float(self.rng.uniform(-0.1, 0.1)))


class Raising(Constant):
    """Raises on lap ``when``."""

    name = "raising-test"

    def __init__(self, when: int = 3) -> None:
        super().__init__()
        self.when = when

    def decide(self, obs: Observation) -> Decision:
        if obs.lap == self.when:
            raise RuntimeError("boom")
        return super().decide(obs)


class Returning(Constant):
    """Returns ``value`` as its decision on lap 2."""

    name = "returning-test"

    def __init__(self, value) -> None:
        super().__init__()
        self.value = value

    def decide(self, obs: Observation):
        return self.value if obs.lap == 2 else super().decide(obs)


def scenario_dict(n_cars: int = 2, laps: int = 10, chargers: int = 1, seed: int = 1,
                  gaps: list[float] | None = None, socs: list[float] | None = None,
                  noise: tuple[float, float] = (0.0, 0.0), **constants) -> dict:
    gaps = gaps or [0.0] + [0.5] * (n_cars - 1)
    socs = socs or [1.0] * n_cars
    d = {"race": {"track": "zandvoort", "laps": laps, "seed": seed},
         "chargers": {"count": chargers},
         "noise": {"lap_time_sigma_s": noise[0], "start_gap_jitter_s": noise[1]},
         "cars": [{"name": f"C{i}", "strategy": "zeta", "soc": socs[i], "start_gap_s": gaps[i]}
                  for i in range(n_cars)]}
    if constants:
        d["constants"] = constants
    return d


def setup_for(d: dict, reference=None):
    """A prepared race on the synthetic frontier (ζ's real table unless a reference is given)."""
    return prepare(scenario_from_dict(d), frontier=synthetic_frontier(), capacity_kwh=29.2,
                   reference=reference)
