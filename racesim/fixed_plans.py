"""Strategies that drive decisions fixed in advance: a state's plan, a forced first lap.

Both speak the race's one pit rule (pit if the SoC is below ``ref_pit_threshold +
pit_threshold_delta``, charge ``ref_charge + charge_delta``): a fixed "pit now, charge c" is
the delta that puts the threshold just above the car's SoC and the charge delta that
turns ζ's charge into ``c``; "stay out" puts the threshold just below it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from strategies.base import CarInfo, Decision, Observation, RaceInfo, Strategy
from strategies.registry import make_strategy

if TYPE_CHECKING:
    from racesim.scenario import Scenario
    from racesim.state import FixedPlan

FORCE = 1e-3
"""Margin that makes the pit rule hold (or fail) for sure; SoCs differ by far more than
float round-off, and the rule compares the car's own SoC with itself plus this."""


@dataclass(frozen=True)
class LapChoice:
    """One lap's decision in absolute terms: what to drive, whether to stop, what to charge.

    Attributes:
        energy: the budget (fraction of capacity), or None to give ``gap_target``.
        gap_target: as a follower, the intended change of the gap to the car ahead, seconds.
        pit: stop at this lap start.
        charge: SoC to add when stopping (fraction; ignored when not).
    """

    energy: float | None = None
    gap_target: float | None = None
    pit: bool = False
    charge: float = 0.0

    def decision(self, obs: Observation) -> Decision:
        """The :class:`Decision` that makes the race do exactly this at ``obs``.

        >>> from strategies.base import Observation
        >>> obs = Observation(3, 7, 0.30, -1.0, None, None, 0.25, 0.40, 0.07, 700.0, 0, 0.3)
        >>> d = LapChoice(0.08, None, True, 0.5).decision(obs)
        >>> LapChoice.of(obs, d) == LapChoice(0.08, None, True, 0.5)   # the race's rule gives it back
        True
        """
        if self.pit:
            threshold_delta = obs.energy - obs.ref_pit_threshold + FORCE
            charge_delta = self.charge - obs.ref_charge
        else:
            threshold_delta = obs.energy - obs.ref_pit_threshold - FORCE
            charge_delta = 0.0
        return Decision(energy=self.energy, gap_target=self.gap_target,
                        pit_threshold_delta=float(threshold_delta), charge_delta=float(charge_delta))

    @staticmethod
    def of(obs: Observation, d: Decision) -> LapChoice:
        """What the race will do with decision ``d`` at ``obs`` (the rule of racesim.race)."""
        charge = min(max(obs.ref_charge + d.charge_delta, 0.0), 1.0 - obs.energy)
        pit = obs.energy < obs.ref_pit_threshold + d.pit_threshold_delta and charge > 0.0
        return LapChoice(d.energy, None if d.energy is not None else d.gap_target, pit,
                         charge if pit else 0.0)


class PlanStrategy:
    """Drive a state's fixed plan: its budget each lap, its stops and charges.

    Args:
        plan: the plan.
        first_lap: laps completed at the state (the plan's first lap is ``first_lap + 1``).
    """

    name = "plan"

    def __init__(self, plan: FixedPlan, first_lap: int) -> None:
        self.plan, self.first_lap = plan, first_lap

    def reset(self, car: CarInfo, race: RaceInfo, rng: np.random.Generator) -> None:
        """Nothing to prepare: the plan is fixed."""

    def decide(self, obs: Observation) -> Decision:
        """This lap's budget, and a stop if the plan has one on this lap."""
        charge = self.plan.charge(obs.lap + 1)
        choice = LapChoice(self.plan.budget(obs.lap - self.first_lap), None, charge > 0.0, charge)
        return choice.decision(obs)


class ForcedFirstLap:
    """Drive ``choice`` on the first lap, then ``inner``.

    ``inner`` still sees and decides the first lap (its decision is discarded), so its own
    state and random draws are those of a race in which it decided every lap: rollouts of
    different choices share their random numbers.
    """

    def __init__(self, inner: Strategy, choice: LapChoice) -> None:
        self.inner, self.choice = inner, choice
        self.name = getattr(inner, "name", type(inner).__name__)
        self._first = True

    def reset(self, car: CarInfo, race: RaceInfo, rng: np.random.Generator) -> None:
        """Reset ``inner``; the next decision is the forced one."""
        self.inner.reset(car, race, rng)
        self._first = True

    def decide(self, obs: Observation) -> Decision:
        """The forced decision once, then whatever ``inner`` decides."""
        d = self.inner.decide(obs)
        if self._first:
            self._first = False
            return self.choice.decision(obs)
        return d


class FirstLook:
    """Follow ``inner`` and remember the first observation and decision (the pit wall's view now)."""

    def __init__(self, inner: Strategy) -> None:
        self.inner = inner
        self.name = getattr(inner, "name", type(inner).__name__)
        self.obs: Observation | None = None
        self.decision: Decision | None = None

    def reset(self, car: CarInfo, race: RaceInfo, rng: np.random.Generator) -> None:
        """Reset ``inner``."""
        self.inner.reset(car, race, rng)

    def decide(self, obs: Observation) -> Decision:
        """``inner``'s decision, recorded the first time."""
        d = self.inner.decide(obs)
        if self.obs is None:
            self.obs, self.decision = obs, d
        return d


def state_strategies(scenario: Scenario) -> list[Strategy]:
    """Fresh strategies for a race from ``scenario.state``: its plans, its strategies, else the file's."""
    state = scenario.state
    out: list[Strategy] = []
    for spec in scenario.cars:
        cs = state.car(spec.name) if state is not None else None
        if cs is not None and cs.plan is not None:
            out.append(PlanStrategy(cs.plan, cs.laps))
        else:
            out.append(make_strategy(cs.strategy if cs is not None and cs.strategy else spec.strategy))
    return out
