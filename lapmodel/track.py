"""A circuit as a closed spatial grid (to be completed: loader, smoothing, profiles).

INTERFACE CONTRACT (shared by the OCP, the game, the race and the replay):
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PitLane:
    """The pit lane, as spans of the lap's s coordinate (the lap starts before pit entry)."""

    s_entry: float
    """s where the pit road leaves the track (m, in [0, length))."""
    s_exit: float
    """s where it rejoins (m); may be < s_entry when it spans the lap start."""
    limited_length_m: float
    """Length of the speed-limited stretch (m)."""
    speed_limit_mps: float
    """Pit-lane speed limit (m/s); 60 km/h at Zandvoort in the paper."""
    extra_loss_s: float
    """Fixed extra time for entry and exit manoeuvres beyond the limited stretch (s)."""


@dataclass(frozen=True)
class Track:
    """A closed circuit sampled every ``ds`` metres along the centreline from the lap start.

    Arrays have ``n + 1`` entries at ``s = 0, ds, ..., length`` (the last equals the first
    point: the loop is closed), so periodic boundary conditions compare index 0 and n.
    """

    name: str
    ds: float
    length: float
    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    """Centreline heading (rad, unwrapped)."""
    curvature: np.ndarray
    """1/m, > 0 for a left turn (counter-clockwise)."""
    width_left: np.ndarray
    """Distance from the centreline to the left edge (m)."""
    width_right: np.ndarray
    banking: np.ndarray
    """Banking angle φ (rad), > 0 when the outside of a left turn is raised... see loader docs."""
    slope: np.ndarray
    """Slope angle θ (rad), > 0 uphill in the driving direction."""
    elevation: np.ndarray
    """Height above the lowest point (m)."""
    pit: PitLane
    measurement_points: np.ndarray
    """s_j (m) of the J position measurement points (ends of braking zones), increasing."""
    corners: dict
    """Named corners -> s (m) of their apex, for plots and docs."""
    source_hash: str
    """Hash of the CSV, TOML and ds that made this track (part of the physics hash)."""
