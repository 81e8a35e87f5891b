"""A small synthetic closed track for the lap-model tests (no CSV, solves in a second)."""

from __future__ import annotations

import hashlib

import numpy as np

from lapmodel.track.circuit import PitLane, Track


def oval_track(ds: float = 20.0, straight: float = 400.0, radius: float = 60.0, half_width: float = 6.0,
               banking_deg: float = 8.0, hill_m: float = 4.0, name: str = "oval") -> Track:
    """A counter-clockwise stadium: straight, left semicircle (banked), straight, left
    semicircle (flat), with a smooth hill of ``hill_m`` over the lap. The pit road spans
    the lap start (``s_exit < s_entry``)."""
    arc = np.pi * radius
    length = 2 * straight + 2 * arc
    n = int(round(length / ds))
    s = np.linspace(0.0, length, n + 1)
    pos = np.mod(s, length)
    in_arc1 = (pos >= straight) & (pos < straight + arc)
    in_arc2 = pos >= 2 * straight + arc
    curvature = np.where(in_arc1 | in_arc2, 1.0 / radius, 0.0)
    banking = np.where(in_arc1, np.radians(banking_deg), 0.0)
    elevation = 0.5 * hill_m * (1.0 - np.cos(2.0 * np.pi * s / length))
    slope = np.arctan(np.gradient(elevation, s))
    heading = np.concatenate([[0.0], np.cumsum(0.5 * (curvature[1:] + curvature[:-1]) * np.diff(s))])
    x = np.concatenate([[0.0], np.cumsum(np.cos(heading[:-1]) * np.diff(s))])
    y = np.concatenate([[0.0], np.cumsum(np.sin(heading[:-1]) * np.diff(s))])
    width = np.full(n + 1, half_width)
    pit = PitLane(s_entry=length - 100.0, s_exit=150.0, limited_length_m=120.0, speed_limit_mps=60 / 3.6,
                  extra_loss_s=0.0, road_length_m=300.0, transit_speed_mps=25.0,
                  xy=np.column_stack([x[:3], y[:3] - 15.0]))
    digest = hashlib.sha256(repr((ds, straight, radius, half_width, banking_deg, hill_m, name)).encode()).hexdigest()
    return Track(name=name, ds=length / n, length=length, s=s, x=x, y=y, heading=heading, curvature=curvature,
                 width_left=width, width_right=width.copy(), banking=banking, slope=slope, elevation=elevation,
                 pit=pit, measurement_points=np.array([straight, 2 * straight + arc]), corners={},
                 source_hash=digest)
