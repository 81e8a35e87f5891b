"""The lap model: what one lap does to a leader and the car right behind it.

The race asks a :class:`LapModel` for every lap; implementations are the free-air model
(from the lap-time frontier), the neural surrogate of the Nash game, and the exact game.

Conventions (DESIGN.md): energies are fractions of battery capacity; ``gap`` is
``t_follower - t_leader`` at the line (> 0, the follower is behind); a follower's
``gap_change`` is the intended change of that gap over the lap (negative closes up, below
``-gap`` passes).
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from lapmodel.frontier import Frontier


@dataclass(frozen=True)
class LapOutcome:
    """What one lap did to a leader and the car right behind it."""

    lap_time: tuple[float, float]
    """(leader, follower), seconds."""
    energy_used: tuple[float, float]
    """(leader, follower), fraction of battery capacity."""
    gap_after: float
    """t_follower - t_leader at the next line; < 0: the follower passed."""
    clamped: bool = False
    """An input lay outside the model's domain and was clamped."""


@runtime_checkable
class LapModel(Protocol):
    """What the race needs from a model of one lap."""

    def lap(self, gap: float, leader_energy: float, follower_energy: float) -> LapOutcome:
        """The lap of a leader and the follower ``gap`` seconds behind it."""
        ...

    def follower_energy_for(self, gap: float, leader_energy: float, gap_change: float) -> tuple[float, bool]:
        """The follower's energy budget that achieves ``gap_change``, and whether it clamped."""
        ...

    def free_lap(self, energy: float) -> tuple[float, float]:
        """(lap time s, energy used) of a lap in free air with budget ``energy``."""
        ...


class FreeAirLapModel:
    """Both cars drive free-air laps: the frontier alone, no slipstream, no contact.

    ``gap_after = gap + t_follower - t_leader``, so a follower passes (``gap_after < 0``)
    only by being faster by more than its gap. The frontier is tabulated once on a dense
    uniform grid and interpolated linearly, because the race asks for a lap at every
    car-lap and a spline evaluation costs more than the rest of the car-lap together; the
    table's error against ``Frontier.lap_time`` is below 1e-6 s for the shipped frontier
    (checked in tests/test_race.py).

    Budgets below the frontier's smallest energy are driven as that energy (a lap cannot
    use less than the slowest solved lap) and flagged as clamped.

    Args:
        frontier: the free-air lap-time frontier of the track and car.
        resolution: grid points of the dense table.
    """

    def __init__(self, frontier: Frontier, resolution: int = 4097) -> None:
        self.frontier = frontier
        self._e_min = frontier.min_energy
        self._e_top = min(frontier.flat_out_energy, float(frontier.energies[-1]))
        self._flat_out = frontier.flat_out_energy
        grid = np.linspace(self._e_min, self._e_top, resolution)
        self._step = (self._e_top - self._e_min) / (resolution - 1)
        self._inv_step = 1.0 / self._step if self._step > 0 else 0.0
        self._times = [frontier.lap_time(float(e)) for e in grid]
        self._energies = grid.tolist()
        self._t_slowest = self._times[0]
        self._t_fastest = self._times[-1]
        # bisect needs ascending keys: lap times fall with energy, so search their negatives
        self._neg_times = [-t for t in self._times]

    def _lap_time(self, e: float) -> float:
        if e >= self._e_top:
            return self._t_fastest
        x = (e - self._e_min) * self._inv_step
        i = int(x)
        w = x - i
        times = self._times
        return times[i] + (times[i + 1] - times[i]) * w if w > 0.0 else times[i]

    def free_lap(self, energy: float) -> tuple[float, float]:
        """(lap time s, energy used) of a free-air lap with budget ``energy``."""
        e = energy if energy > self._e_min else self._e_min
        return self._lap_time(e), (e if e < self._flat_out else self._flat_out)

    def lap(self, gap: float, leader_energy: float, follower_energy: float) -> LapOutcome:
        """Two free-air laps; ``gap_after = gap + t_follower - t_leader``."""
        t_l, u_l = self.free_lap(leader_energy)
        t_f, u_f = self.free_lap(follower_energy)
        clamped = leader_energy < self._e_min or follower_energy < self._e_min
        return LapOutcome((t_l, t_f), (u_l, u_f), gap + t_f - t_l, clamped)

    def follower_energy_for(self, gap: float, leader_energy: float, gap_change: float) -> tuple[float, bool]:
        """The budget whose free-air lap is ``gap_change`` slower than the leader's.

        Clamped to [frontier.min_energy, flat_out_energy] when the target is out of reach.
        """
        target = self._lap_time(max(leader_energy, self._e_min)) + gap_change
        if target <= self._t_fastest:
            return self._flat_out, target < self._t_fastest
        if target >= self._t_slowest:
            return self._e_min, target > self._t_slowest
        neg = self._neg_times
        j = bisect.bisect_left(neg, -target)  # first grid point at least as fast as target
        t_hi, t_lo = self._times[j - 1], self._times[j]   # t_hi > target >= t_lo
        w = (t_hi - target) / (t_hi - t_lo)
        return self._energies[j - 1] + w * self._step, False
