"""Hand-written race-craft strategies, from the paper's discussion of its learned policies.

Each is a registered :class:`~strategies.base.Strategy` whose parameters are constructor
keyword arguments with defaults. They decide from the :class:`Observation` alone (plus
what :class:`RaceInfo` says about the race: bounds, reserve, horizon, frontier), never
from another car's hidden state, and always return a valid
:class:`Decision`: a budget inside the race's leader bounds and never planned below the
reserve, finite targets and deltas.

Pitting works through ζ's rule (de Vries et al., eqs. 10-11: the race pits a car whose
energy is below ``ref_pit_threshold + pit_threshold_delta`` and charges ``ref_charge +
charge_delta``), so a heuristic that wants another stop expresses it as deltas from ζ's
reference.
"""

from __future__ import annotations

import bisect
import math
from typing import TYPE_CHECKING

import numpy as np

from lapmodel.errors import InputError
from strategies.base import Decision, Observation

if TYPE_CHECKING:
    from lapmodel.frontier import Frontier
    from strategies.base import CarInfo, RaceInfo

_FORCE = 1e-3  # margin that makes "energy < threshold + delta" hold (or fail) for sure
# Planned lap ends stay this far above the reserve, so float round-off never takes a car
# below it (where the race retires it); as in strategies.zeta.
_RESERVE_GUARD = 1e-9
TABLE_POINTS = 1025
"""Budgets of the heuristics' dense table of the frontier (racesim.race_setup.prepare builds it)."""
_BUDGET_MARGIN = 1e-3  # allowance for the frontier table against the race's lap model


def interp(x: float, xp: list[float], fp: list[float]) -> float:
    """``np.interp(x, xp, fp)`` of one number on lists (``xp`` ascending), to the bit: the same
    bracket (``xp[j] <= x < xp[j + 1]``) and the same arithmetic, at a fifth of numpy's cost
    for a single number (its per-call overhead is most of a heuristic's decision)."""
    if x != x:
        return x
    if x <= xp[0]:
        return fp[0]
    if x >= xp[-1]:
        return fp[-1]
    j = bisect.bisect_right(xp, x) - 1
    if x == xp[j]:
        return fp[j]
    return (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]) * (x - xp[j]) + fp[j]


_TABLES: dict[int, tuple[np.ndarray, list[float], list[float]]] = {}
"""The frontier's dense table as lists, by the id of its budget array (kept with it, so the id
stays its own): made once per frontier and process, not at every race's reset."""


def _frontier_table(frontier: Frontier) -> tuple[list[float], list[float]]:
    """(budgets ascending, minus lap times ascending) of :data:`TABLE_POINTS`."""
    energies, times = frontier.lap_times_on_grid(TABLE_POINTS)
    kept = _TABLES.get(id(energies))
    if kept is None or kept[0] is not energies:
        if len(_TABLES) >= 8:
            _TABLES.clear()
        kept = _TABLES[id(energies)] = (energies, energies.tolist(), (-times).tolist())
    return kept[1], kept[2]


class _RaceCraft:
    """What every heuristic shares: the race's limits and the safe-budget rule."""

    name = "heuristic"

    def reset(self, car: CarInfo, race: RaceInfo, rng: np.random.Generator) -> None:
        """Remember the race's limits; ``rng`` is the only source of randomness."""
        self._lo, self._hi = (float(b) for b in race.energy_bounds)
        self._reserve = float(race.battery_reserve)
        self._horizon = float(race.interaction_horizon_s)
        self._rng = rng
        # The frontier read both ways on a dense table: a spline and a bisection per
        # decision would cost more than the rest of the car-lap.
        self._e_table, self._neg_t_table = _frontier_table(race.frontier)
        self._t_hi = self._lap_time(self._hi)

    def _lap_time(self, budget: float) -> float:
        """Free-air lap time at ``budget`` (table of the frontier), seconds."""
        return -interp(float(budget), self._e_table, self._neg_t_table)

    def _budget_for_time(self, lap_time: float) -> float:
        """The free-air budget whose lap takes ``lap_time`` (clamped to the frontier)."""
        return interp(-float(lap_time), self._neg_t_table, self._e_table)

    def _following(self, obs: Observation) -> bool:
        """Whether the car ahead is close enough for the lap to be a pair's lap."""
        return obs.gap_ahead is not None and obs.gap_ahead <= self._horizon

    def _decision(self, obs: Observation, energy: float | None = None,
                  gap_target: float | None = None, pit_threshold_delta: float = 0.0,
                  charge_delta: float = 0.0) -> Decision:
        """A Decision with the budget made safe: inside the bounds, above the reserve."""
        if energy is not None:
            pits = obs.energy < obs.ref_pit_threshold + pit_threshold_delta
            charge = max(0.0, obs.ref_charge + charge_delta) if pits else 0.0
            usable = min(1.0, obs.energy + charge) - self._reserve - _RESERVE_GUARD
            energy = max(self._lo, min(float(energy), self._hi, usable))
        # positional, in the field order (energy, gap_target, pit_threshold_delta, charge_delta)
        return Decision(energy, gap_target, float(pit_threshold_delta), float(charge_delta))


def _check(name: str, field: str, value: float, ok: bool) -> None:
    if not (ok and math.isfinite(value)):
        raise InputError(f"strategy {name}: {field}: out of range, got {value!r}")


class DraftStrategy(_RaceCraft):
    """Sit in the slipstream at a fixed gap, then attack in the last laps.

    The paper's winning agent A saves energy "through sustained slipstreaming, while
    maintaining a time gap of approximately half a second" (Sec. V-B). As a follower within
    the interaction horizon this strategy steers the gap towards ``gap_hold``; in the last
    ``attack_laps`` laps it asks for a gap change below ``-gap`` (a pass by
    ``attack_margin_s``). A gap target is given only when the battery can pay for it
    whatever the car ahead does within the leader bounds; otherwise it drives ζ's budget
    (or, attacking, as much as that target could need and the battery holds). Behind but
    out of the tow it spends a little more than ζ to catch up; in front, and on a pit
    lap, it drives ζ's budget. Pitting follows ζ.

    Args:
        gap_hold: gap to hold behind the car ahead, seconds (0.5: the paper's agent A).
        max_close_s: largest gap change asked for in one lap while holding, seconds.
        attack_laps: laps from the end at which the attack starts.
        attack_margin_s: how far ahead the attack aims to cross the line, seconds.
        attack_jitter_laps: the attack starts up to this many laps earlier, drawn once per
            race from the rng (0: deterministic), so that rivals cannot learn the lap.
        catch_up_s: lap time to gain on ζ's pace per lap when out of the tow, seconds.
    """

    name = "draft"

    def __init__(self, gap_hold: float = 0.5, max_close_s: float = 0.5, attack_laps: int = 2,
                 attack_margin_s: float = 0.3, attack_jitter_laps: int = 0,
                 catch_up_s: float = 0.3) -> None:
        _check(self.name, "gap_hold", gap_hold, gap_hold >= 0)
        _check(self.name, "max_close_s", max_close_s, max_close_s > 0)
        _check(self.name, "attack_laps", attack_laps, attack_laps >= 0)
        _check(self.name, "attack_margin_s", attack_margin_s, attack_margin_s >= 0)
        _check(self.name, "attack_jitter_laps", attack_jitter_laps, attack_jitter_laps >= 0)
        _check(self.name, "catch_up_s", catch_up_s, catch_up_s >= 0)
        self.gap_hold = float(gap_hold)
        self.max_close_s = float(max_close_s)
        self.attack_laps = int(attack_laps)
        self.attack_margin_s = float(attack_margin_s)
        self.attack_jitter_laps = int(attack_jitter_laps)
        self.catch_up_s = float(catch_up_s)
        self._attack_from = self.attack_laps

    def reset(self, car: CarInfo, race: RaceInfo, rng: np.random.Generator) -> None:
        """Draw this race's attack lap."""
        super().reset(car, race, rng)
        jitter = int(rng.integers(0, self.attack_jitter_laps + 1)) if self.attack_jitter_laps else 0
        self._attack_from = self.attack_laps + jitter

    def gap_target(self, gap: float, laps_remaining: int) -> float:
        """The intended change of the gap over the lap, seconds (negative closes up)."""
        if laps_remaining <= self._attack_from:
            return -(gap + self.attack_margin_s)
        return min(self.max_close_s, max(-self.max_close_s, self.gap_hold - gap))

    def worst_budget(self, gap_target: float) -> float:
        """The most energy ``gap_target`` can cost this lap: in free air, behind a car ahead
        that drives the top of the leader bounds, plus a margin for table error. The tow
        only lowers it (the slipstream saves the follower energy, the paper's Sec. V-B)."""
        return self._budget_for_time(self._t_hi + gap_target) + _BUDGET_MARGIN

    def decide(self, obs: Observation) -> Decision:
        """Hold the tow, attack late, catch up when out of it, else ζ."""
        if obs.energy < obs.ref_pit_threshold:  # a pit lap is driven alone: ζ's budget
            return self._decision(obs, energy=obs.ref_energy)
        gap = obs.gap_ahead
        if gap is not None and self._following(obs):
            target = self.gap_target(gap, obs.laps_remaining)
            usable = obs.energy - self._reserve - _RESERVE_GUARD
            worst = self.worst_budget(target)
            if worst <= usable:
                return self._decision(obs, gap_target=target)
            # The race turns a target into whatever budget it needs, which could empty the
            # battery below the reserve (and retire the car): give a budget instead.
            attacking = obs.laps_remaining <= self._attack_from
            return self._decision(obs, energy=min(usable, worst) if attacking else obs.ref_energy)
        if obs.gap_ahead is not None:  # behind, out of the tow: close in on it
            faster = self._budget_for_time(self._lap_time(obs.ref_energy) - self.catch_up_s)
            return self._decision(obs, energy=max(faster, obs.ref_energy))
        return self._decision(obs, energy=obs.ref_energy)


class PushEarlyStrategy(_RaceCraft):
    """As leader, spend a large budget in the opening laps to deny the draft, then ζ.

    The paper's agent B pushes "aggressively ... during the opening laps": higher speeds
    cut what a follower saves in the slipstream, and a follower that drops back to save
    energy loses the tow altogether (Sec. V-B). As a follower, and after ``push_laps``,
    it drives ζ's budget; pitting follows ζ (which re-plans for the energy spent).

    Args:
        push_laps: how many opening laps to push.
        push_energy: budget while pushing, fraction of capacity (None: the race's upper
            leader bound).
    """

    name = "push-early"

    def __init__(self, push_laps: int = 5, push_energy: float | None = None) -> None:
        _check(self.name, "push_laps", push_laps, push_laps >= 0)
        if push_energy is not None:
            _check(self.name, "push_energy", push_energy, 0 < push_energy <= 1)
        self.push_laps = int(push_laps)
        self.push_energy = push_energy

    def decide(self, obs: Observation) -> Decision:
        """Push while leading in the opening laps, else ζ's budget."""
        if obs.lap < self.push_laps and not self._following(obs):
            push = self._hi if self.push_energy is None else self.push_energy
            return self._decision(obs, energy=max(push, obs.ref_energy))
        return self._decision(obs, energy=obs.ref_energy)


class EarlyPitStrategy(_RaceCraft):
    """Pit earlier than ζ, below the taper, to break the tow.

    The paper's agent B "enter[s] the pit lane as early as possible to break the
    slipstream": it waits until the rest of the race can be finished from a post-charge
    level of 78.1 %, below the 80 % taper knee, so its stop is short (Sec. V-B). Once a
    stop is inevitable (the energy left does not reach the flag even at the smallest
    budget), this strategy stops (a) at the first lap start where ``post_charge_soc``
    covers the laps left at ζ's current budget, charging exactly to ``post_charge_soc``;
    otherwise (b) as soon as the SoC is below ζ's threshold plus ``threshold_delta``, with
    ζ's charge at that (higher) SoC: ζ's target, so a smaller charge. Budgets follow ζ,
    which re-plans after every stop. When no stop is needed any more, it is ζ.

    Args:
        post_charge_soc: SoC to charge to at the one-stop-to-the-flag stop (0.781: the
            paper's agent B).
        threshold_delta: how much higher than ζ's threshold the other stops come, fraction
            of capacity; None: one lap of energy earlier, a lap at the middle of the race's
            leader bounds (0.06 in the paper's race, whose bounds are 3-9 %).
    """

    name = "early-pit"

    def __init__(self, post_charge_soc: float = 0.781, threshold_delta: float | None = None) -> None:
        _check(self.name, "post_charge_soc", post_charge_soc, 0 < post_charge_soc <= 1)
        if threshold_delta is not None:
            _check(self.name, "threshold_delta", threshold_delta, 0 <= threshold_delta < 1)
        self.post_charge_soc = float(post_charge_soc)
        self._threshold_delta = None if threshold_delta is None else float(threshold_delta)
        self.threshold_delta = 0.0 if threshold_delta is None else float(threshold_delta)

    def reset(self, car: CarInfo, race: RaceInfo, rng: np.random.Generator) -> None:
        """The race's limits, and the threshold's lead if it was left to them."""
        super().reset(car, race, rng)
        if self._threshold_delta is None:  # one lap at the middle of this circuit's bounds
            self.threshold_delta = (self._lo + self._hi) / 2

    def stop_inevitable(self, obs: Observation) -> bool:
        """Whether the energy left cannot reach the flag even at the smallest budget."""
        return obs.energy < obs.laps_remaining * self._lo + self._reserve

    def wants_final_stop(self, obs: Observation) -> bool:
        """Whether this lap start is the earliest one-stop-to-the-flag moment (rule a)."""
        needed = obs.laps_remaining * obs.ref_energy + self._reserve
        return (self.stop_inevitable(obs) and obs.energy < self.post_charge_soc
                and needed <= self.post_charge_soc)

    def decide(self, obs: Observation) -> Decision:
        """The one-stop-to-the-flag stop when it is due, else ζ with an earlier threshold."""
        if not self.stop_inevitable(obs):
            return self._decision(obs, energy=obs.ref_energy)
        if self.wants_final_stop(obs):
            pit_delta = max(self.threshold_delta, obs.energy - obs.ref_pit_threshold + _FORCE)
            charge_delta = (self.post_charge_soc - obs.energy) - obs.ref_charge
            return self._decision(obs, energy=obs.ref_energy, pit_threshold_delta=pit_delta,
                                  charge_delta=charge_delta)
        return self._decision(obs, energy=obs.ref_energy, pit_threshold_delta=self.threshold_delta)


class ConstantStrategy(_RaceCraft):
    """Drive one fixed budget every lap; pit when the next lap would break the reserve.

    The naive baseline a race engineer compares against: constant pace, a stop only
    when needed, and then enough charge to reach the flag at that pace (capped at full).

    Args:
        energy: the budget of every lap, fraction of capacity (clamped to the race's
            leader bounds); None: the middle of the race's leader bounds, which the scenario
            sets per circuit (0.06 in the paper's race, whose bounds are 3-9 %).
        margin: extra SoC kept above the reserve when deciding to stop and when charging.
    """

    name = "constant"

    def __init__(self, energy: float | None = None, margin: float = 0.0) -> None:
        if energy is not None:
            _check(self.name, "energy", energy, 0 < energy <= 1)
        _check(self.name, "margin", margin, 0 <= margin < 1)
        self._energy = None if energy is None else float(energy)
        self.energy = 0.0 if energy is None else float(energy)
        self.margin = float(margin)

    def reset(self, car: CarInfo, race: RaceInfo, rng: np.random.Generator) -> None:
        """The race's limits, and the budget if it was left to them."""
        super().reset(car, race, rng)
        if self._energy is None:
            self.energy = (self._lo + self._hi) / 2

    def decide(self, obs: Observation) -> Decision:
        """The fixed budget; pit and charge as the constant pace needs."""
        budget = max(self._lo, min(self.energy, self._hi))
        threshold = budget + self._reserve + self.margin + _RESERVE_GUARD
        want = min(1.0, obs.laps_remaining * budget + self._reserve + self.margin + _RESERVE_GUARD)
        charge = max(0.0, want - obs.energy)
        return self._decision(obs, energy=budget,
                              pit_threshold_delta=threshold - obs.ref_pit_threshold,
                              charge_delta=charge - obs.ref_charge)
