"""Lap time as a function of the energy budget, in free air (no other car near).

A :class:`Frontier` is a table of solved single-car laps (Problem 1 of the paper at a grid
of budgets), interpolated monotonically. Budgets above the flat-out energy give the flat-out
lap and use only the flat-out energy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import PchipInterpolator

from lapmodel.errors import InputError


@dataclass(frozen=True)
class Frontier:
    """Free-air lap time versus energy budget for one track, car and grid.

    Attributes:
        energies: budgets, fractions of battery capacity, strictly increasing.
        lap_times: solved lap times at those budgets, seconds (non-increasing).
        flat_out_energy: energy an unconstrained (flat-out) lap uses, fraction.
        flat_out_lap_time: lap time of that flat-out lap, seconds.
        pit_loss_s: extra time of a lap through the pit lane at its speed limit, without
            the stop itself (entry, limited stretch, exit), seconds.
        physics_hash: hash of the track, vehicle and grid that made it.
        meta: free-form provenance (track, vehicle, ds, solver, date).
    """

    energies: np.ndarray
    lap_times: np.ndarray
    flat_out_energy: float
    flat_out_lap_time: float
    pit_loss_s: float
    physics_hash: str
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        e = np.asarray(self.energies, dtype=float)
        t = np.asarray(self.lap_times, dtype=float)
        if e.ndim != 1 or e.shape != t.shape or e.size < 2:
            raise InputError(f"frontier: energies and lap_times must be 1-D of equal length >= 2, got {e.shape} and {t.shape}")
        if np.any(np.diff(e) <= 0):
            raise InputError("frontier: energies must be strictly increasing")
        object.__setattr__(self, "energies", e)
        object.__setattr__(self, "lap_times", t)
        object.__setattr__(self, "_interp", PchipInterpolator(e, t, extrapolate=False))
        object.__setattr__(self, "_dinterp", self._interp.derivative())

    @property
    def min_energy(self) -> float:
        """The smallest budget the table covers."""
        return float(self.energies[0])

    def energy_used(self, budget: float) -> float:
        """Energy a free-air lap with this budget uses: the budget, capped at flat out."""
        return min(float(budget), self.flat_out_energy)

    def lap_time(self, budget: float) -> float:
        """Free-air lap time at ``budget`` (clamped to the table below, flat out above)."""
        e = min(max(float(budget), self.min_energy), self.flat_out_energy)
        if e >= self.energies[-1]:
            return float(self.lap_times[-1])
        return float(self._interp(e))

    def lap_times_at(self, budgets: np.ndarray) -> np.ndarray:
        """Vectorised :meth:`lap_time`."""
        e = np.clip(np.asarray(budgets, dtype=float), self.min_energy, min(self.flat_out_energy, self.energies[-1]))
        return np.asarray(self._interp(e), dtype=float)

    def slope(self, budget: float) -> float:
        """d(lap time)/d(budget) in s per unit fraction (<= 0); 0 at and beyond flat out."""
        if budget >= self.flat_out_energy or budget >= self.energies[-1]:
            return 0.0
        e = max(float(budget), self.min_energy)
        return float(self._dinterp(e))

    def budget_for_time(self, lap_time: float) -> float:
        """The smallest budget whose free-air lap time is at most ``lap_time`` (inverse)."""
        if lap_time <= self.flat_out_lap_time:
            return self.flat_out_energy
        if lap_time >= self.lap_times[0]:
            return self.min_energy
        lo, hi = self.min_energy, min(self.flat_out_energy, float(self.energies[-1]))
        for _ in range(60):  # bisection on a monotone curve; 60 halvings reach 1e-18
            mid = 0.5 * (lo + hi)
            if self.lap_time(mid) > lap_time:
                lo = mid
            else:
                hi = mid
        return hi
