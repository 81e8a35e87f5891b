"""The lap model: what one lap does to a leader and the car right behind it.

The race asks a :class:`LapModel` for every lap; implementations are the free-air model
(from the lap-time frontier), the neural surrogate of the Nash game, and the exact game.

Conventions (DESIGN.md): energies are fractions of battery capacity; ``gap`` is
``t_follower - t_leader`` at the line (> 0, the follower is behind); a follower's
``gap_change`` is the intended change of that gap over the lap (negative closes up, below
``-gap`` passes).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable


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
