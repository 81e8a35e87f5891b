"""What a strategy engineer sees at a lap start: the paper's observation O(k).

The pit wall sees the timing screen, not the other cars' batteries. :class:`TimingBoard`
holds only what is public — line crossings, lap times, pit stops and how long each car sat
in the queue and at the charger — and infers every car's energy from it: a lap time
inverted through the free-air frontier gives the energy that lap used, and a stop's
duration at the charger inverted through the charge curve gives what it charged. The race
passes a car's own state of charge in when it asks for that car's observation; a rival's
true state never enters (tests/test_race.py checks it).

O(k) = [E_b(k), Δp(k), t_gap(k), Ê_pit(k), Ê_charge(k), N_laps - k, Δn_pits(k), Ê_opp(k)]
(de Vries et al., Sec. IV "Observations"), plus ζ's budget and remaining time, and, for
more than two cars, the gaps ahead and behind and the position.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from lapmodel.charger import ChargeCurve
from lapmodel.frontier import Frontier
from strategies.base import Observation, RaceInfo


class Reference(Protocol):
    """ζ's reference at a lap start (strategies.zeta.ZetaRef has these fields, read-only)."""

    @property
    def energy(self) -> float: ...

    @property
    def pit_threshold(self) -> float: ...

    @property
    def charge(self) -> float: ...

    @property
    def time_remaining(self) -> float: ...

    @property
    def pit_now(self) -> bool: ...


ReferenceFn = Callable[[float, int], Reference]
"""(soc, laps remaining) -> ζ's reference."""


def zeta_reference(race: RaceInfo) -> ReferenceFn:
    """ζ's table for this race (built once per physics and race, cached by strategies.zeta)."""
    from strategies.zeta import ZetaTable

    return ZetaTable.for_race(race).reference


class FrontierInverse:
    """Energy a free-air lap used, from its lap time: the frontier read backwards.

    Tabulated once on a dense grid; lap times faster than flat out map to the flat-out
    energy, slower than the table's slowest lap to its smallest energy.
    """

    def __init__(self, frontier: Frontier, resolution: int = 2049) -> None:
        energies, times = frontier.lap_times_on_grid(resolution)
        self._energies = energies.tolist()
        self._neg_times = (-times).tolist()  # ascending, for bisect
        self._flat_out = frontier.flat_out_energy

    def __getstate__(self) -> dict:
        # to worker processes as arrays (bytes), back to the same lists on arrival
        return {**self.__dict__, "_energies": np.asarray(self._energies), "_neg_times": np.asarray(self._neg_times)}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state, _energies=state["_energies"].tolist(), _neg_times=state["_neg_times"].tolist())

    def energy_used(self, lap_time: float) -> float:
        """The budget whose free-air lap takes ``lap_time`` (its energy used)."""
        neg, e = self._neg_times, self._energies
        x = -lap_time
        if x <= neg[0]:
            return e[0]
        if x >= neg[-1]:
            return self._flat_out
        j = bisect.bisect_left(neg, x)
        w = (x - neg[j - 1]) / (neg[j] - neg[j - 1])
        return e[j - 1] + w * (e[j] - e[j - 1])


class TimingBoard:
    """The public timing of one race, and the energies inferred from it.

    Args:
        n_cars: cars in the race, indexed in starting order.
        laps: race length.
        start_laps: laps each car has completed when the board opens (0 at a start).
        start_socs: each car's SoC when the board opens. At a start the grid is public
            (teams announce full batteries); a mid-race start must supply its own prior.
        inverse: the frontier read backwards.
        curves: each car's charge curve (its battery capacity is public).
        pit_loss_s: the pit-lane time loss, public.
        reference: ζ's reference function.
        k_pos: sharpness of Δp = tanh(k_pos t_gap) (eq. 5), 1/s.
        grid_behind: per car, the car behind it on the starting grid and the planned gap
            (public before the start; None when last).
    """

    def __init__(self, n_cars: int, laps: int, start_laps: Sequence[int], start_socs: Sequence[float],
                 inverse: FrontierInverse, curves: Sequence[ChargeCurve], pit_loss_s: float,
                 reference: ReferenceFn, k_pos: float,
                 grid_behind: Sequence[tuple[int, float] | None]) -> None:
        self.laps = laps
        self.crossings: list[list[int]] = [[] for _ in range(laps + 1)]
        """Per completed lap count: car indices in the order they crossed the line."""
        self.times: list[dict[int, float]] = [{} for _ in range(n_cars)]
        """Per car: lap count -> the time it crossed the line having completed that many."""
        self.pit_stops = [0] * n_cars
        self.estimate = [float(s) for s in start_socs]
        """Each car's energy as the pit wall infers it, fraction of capacity."""
        self.out = [False] * n_cars
        """Retired (no longer classified ahead of anyone)."""
        self.last_gap = [math.nan] * n_cars
        """Each car's gap to the car ahead at its latest crossing (nan when leading)."""
        self._inverse = inverse
        self._curves = curves
        self._pit_loss = pit_loss_s
        self._reference = reference
        self._k_pos = k_pos
        self._start_laps = list(start_laps)
        self._grid_behind = list(grid_behind)

    # ------------------------------------------------------------------ recording
    def cross(self, car: int, laps_done: int, now: float) -> tuple[int, float | None, int | None]:
        """Record a line crossing; returns (position, gap to the car ahead, that car)."""
        order = self.crossings[laps_done]
        self.times[car][laps_done] = now
        ahead, position = None, 1
        for other in order:
            if not self.out[other]:
                position += 1
                ahead = other
        order.append(car)
        gap = None if ahead is None else now - self.times[ahead][laps_done]
        self.last_gap[car] = math.nan if gap is None else gap
        return position, gap, ahead

    def lap_done(self, car: int, lap_time: float, queue_s: float, stationary_s: float,
                 pitted: bool) -> None:
        """Update the car's inferred energy from a lap just completed (public data only)."""
        est = min(max(self.estimate[car], 0.0), 1.0)
        drive = lap_time
        if pitted:
            self.pit_stops[car] += 1
            after = self._curves[car].soc_after(est, stationary_s)
            drive -= self._pit_loss + queue_s + stationary_s
            est = after
        self.estimate[car] = est - self._inverse.energy_used(drive)

    # ------------------------------------------------------------------ observing
    def observation(self, car: int, laps_done: int, soc: float, gap_ahead: float | None,
                    ahead: int | None, position: int) -> Observation:
        """O(k) for ``car`` at its lap start; ``soc`` is its own (true) battery.

        The gap behind is the one the car behind had at its latest crossing (the current
        one is not known until it crosses); the nearest rival is whichever of the two
        neighbours is closer in time.
        """
        behind, gap_behind = self._behind(car, laps_done)
        if gap_ahead is not None and (gap_behind is None or gap_ahead <= gap_behind):
            rival, signed = ahead, gap_ahead          # t_ego - t_rival > 0: behind it
        elif gap_behind is not None:
            rival, signed = behind, -gap_behind
        else:
            rival, signed = None, 0.0
        remaining = self.laps - laps_done
        ref = self._reference(soc, remaining)
        stops = self.pit_stops
        # positional, in the field order (tests/test_race.py checks each field): fourteen keywords
        # cost as much again as the record itself, at every car-lap
        return Observation(
            laps_done,                                 # lap
            remaining,                                 # laps_remaining
            soc,                                       # energy
            math.tanh(self._k_pos * signed),           # rel_position (eq. 5: -1 ahead, +1 behind)
            gap_ahead,
            gap_behind,
            ref.pit_threshold,                         # ref_pit_threshold
            ref.charge,                                # ref_charge
            ref.energy,                                # ref_energy
            ref.time_remaining,                        # ref_time_remaining
            stops[car] - (stops[rival] if rival is not None else 0),         # pit_stops_delta
            self.estimate[rival] if rival is not None else math.nan,         # rival_energy_estimate
            position,
            stops[car],                                # pit_stops
        )

    def _behind(self, car: int, laps_done: int) -> tuple[int | None, float | None]:
        """The car right behind in the race now, and its gap as last seen.

        It is the first car of the previous line's order that has not crossed this line
        yet (or, if all have, of the line before, and so on). Its gap is the one it had behind us at the previous line; when it was ahead
        of us then (we passed it since, e.g. while it charged) its gap is not known until
        it crosses, and is shown as 0.
        """
        if laps_done == self._start_laps[car]:  # at the start: the grid behind has not crossed
            grid = self._grid_behind[car]
            return (None, None) if grid is None else grid
        here, out = self.times, self.out
        for o in range(len(out)):
            if o != car and not out[o] and laps_done not in here[o]:
                break
        else:
            return None, None  # last on the road: nobody behind to look for
        k = laps_done - 1
        while k >= self._start_laps[car]:  # the previous line, else a lap down, and so on
            for other in self.crossings[k]:
                if other != car and not out[other] and k + 1 not in here[other]:
                    return other, max(0.0, here[other][k] - here[car][k])
            k -= 1
        return None, None
