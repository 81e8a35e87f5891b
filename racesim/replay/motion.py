"""Where each car is at each instant of a simulated race, for the replay.

The race log gives only lap start and end times (and pit, queue and charge times). Inside a
lap a car follows a :class:`~racesim.replay.lap_profile.LapProfile` (the fraction of the lap time
spent reaching each s, and the racing line), scaled so the car crosses the line exactly when
the log says. A pit lap leaves the track at the pit entry, drives the pit road, stands at its
box while queueing and charging, and rejoins at the exit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lapmodel.track.circuit import Track
from racesim.replay.lap_profile import LapProfile
from racesim.replay.run_output import Laps

_BOX_SPACING_M = 12.0
# A cool-down lap takes this many flying-lap times.
_COOL_DOWN_SLOWER = 2.5


@dataclass(frozen=True, eq=False)
class CarTrack:
    """A car's sampled positions: times (s of race time) and plane coordinates (m)."""

    t: np.ndarray
    xy: np.ndarray


def sample_car(track: Track, profile: LapProfile, laps: Laps, rate_hz: float = 5.0,
               box_index: int = 0, race_span: tuple[float, float] | None = None,
               cool_down: bool = True,
               pit_windows: Sequence[tuple[float, float]] = ()) -> CarTrack:
    """Sample one car's position over its race at a fixed rate of race time.

    Before its first lap starts the car is on its rolling-start approach, behind the line by
    its gap; after its last lap (unless it retired) it circulates slowly until the race ends,
    so cars stay apart in the picture instead of piling up on the line.

    Args:
        track: the circuit (centreline, pit road polyline, pit entry and exit s).
        profile: fraction of the lap time over s for a flying lap.
        laps: this car's laps (one car, in lap order).
        rate_hz: samples per second of race time.
        box_index: which pit box it stops at along the pit road (its charger or team).
        race_span: (start, end) of the whole race in race time; this car's own laps if None.
        cool_down: keep moving after the last lap (False for a car that retired).
        pit_windows: (pit entry, pit exit) race times from the event log, if any.
    """
    if rate_hz <= 0:
        raise ValueError(f"rate_hz: must be > 0, got {rate_hz}")
    if laps.lap.size == 0:
        return CarTrack(t=np.zeros(0), xy=np.zeros((0, 2)))
    first, last = float(laps.t_start[0]), float(laps.t_end[-1])
    start, end = race_span or (first, last)
    end = end if cool_down else last
    t = _race_clock(min(start, first), max(end, last), rate_hz)
    xy = np.full((t.size, 2), np.nan)
    free = ~laps.pitted
    ref_lap_time = float(np.median(laps.lap_time[free] if free.any() else laps.lap_time))
    for k in range(laps.lap.size):
        inside = (t >= laps.t_start[k]) & (t <= laps.t_end[k])
        if inside.any():
            xy[inside] = _lap_xy(track, profile, laps, k, t[inside] - laps.t_start[k],
                                 ref_lap_time, box_index, pit_windows)
    before = t < first
    xy[before] = _on_line(track, profile, profile.s_at(1.0 + (t[before] - first) / ref_lap_time))
    after = t > last
    slow_frac = np.mod((t[after] - last) / (_COOL_DOWN_SLOWER * ref_lap_time), 1.0)
    xy[after] = _on_line(track, profile, profile.s_at(slow_frac))
    return CarTrack(t=t, xy=xy)


def _lap_xy(track: Track, profile: LapProfile, laps: Laps, k: int, tau: np.ndarray,
            ref_lap_time: float, box_index: int,
            pit_windows: Sequence[tuple[float, float]]) -> np.ndarray:
    """Positions during lap ``k`` at times tau after its start, flying or through the pits."""
    duration = laps.t_end[k] - laps.t_start[k]
    if not laps.pitted[k]:
        return _on_line(track, profile, profile.s_at(tau / max(duration, 1e-9)))
    stopped = laps.queue_time[k] + laps.charge_time[k]
    logged = next(((a - laps.t_start[k], b - laps.t_start[k]) for a, b in pit_windows
                   if laps.t_start[k] <= a <= b <= laps.t_end[k]), None)
    phases = pit_phases(track, profile, duration, stopped, ref_lap_time, logged)
    return _pit_lap_xy(track, profile, tau, phases, box_index)


def _race_clock(start: float, end: float, rate_hz: float) -> np.ndarray:
    """Sample times from start to end: a grid shared by every car, clipped to the ends."""
    step = 1.0 / rate_hz
    t = np.arange(np.floor(start * rate_hz) / rate_hz, end + 0.5 * step, step)
    return np.unique(np.clip(t, start, end))


@dataclass(frozen=True)
class PitPhases:
    """How a pit lap's time splits (s): on track to the pit entry, driving the pit road,
    standing at the box (queue and charge), and on track from the pit exit to the line."""

    before: float
    road: float
    stop: float
    after: float


def pit_phases(track: Track, profile: LapProfile, duration: float, stopped: float,
               ref_lap_time: float, entry_exit: tuple[float, float] | None = None) -> PitPhases:
    """Split a pit lap of ``duration`` seconds into its phases.

    Args:
        track: the circuit (pit entry and exit s, pit road drive time).
        profile: the flying lap's time profile.
        duration: the logged pit lap time (s).
        stopped: queue plus charge time (s).
        ref_lap_time: a flying lap's time for this car (s), to weigh the on-track parts.
        entry_exit: pit entry and exit times after the lap start, when the log has them;
            the phases then follow the log exactly.
    """
    if entry_exit is not None:
        entry, exit_ = entry_exit
        stop = min(stopped, max(exit_ - entry, 0.0))
        return PitPhases(before=max(entry, 0.0), road=max(exit_ - entry - stop, 0.0),
                         stop=stop, after=max(duration - exit_, 0.0))
    pit = track.pit
    before = ref_lap_time * float(profile.at(pit.s_entry))
    after = ref_lap_time * (1.0 - float(profile.at(pit.s_exit)))
    road = pit.drive_time_s()
    scale = max(duration - stopped, 1e-6) / (before + road + after)
    before, road, after = before * scale, road * scale, after * scale
    return PitPhases(before=before, road=road, stop=duration - before - road - after,
                     after=after)


def _pit_lap_xy(track: Track, profile: LapProfile, tau: np.ndarray, phases: PitPhases,
                box_index: int) -> np.ndarray:
    """Positions on a pit lap at times tau after its start."""
    pit = track.pit
    if not pit.s_entry < pit.s_exit:
        # A pit road across the line does not fit one lap; show the stop at the pit entry.
        return np.tile(np.column_stack(track.xy_at(pit.s_entry)), (tau.size, 1))
    before, road, stop, after = phases.before, phases.road, phases.stop, phases.after
    road_xy = np.asarray(pit.xy, dtype=float)
    road_s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(road_xy, axis=0).T))])
    box_s = np.clip(0.5 * road_s[-1] + box_index * _BOX_SPACING_M, 0.0, road_s[-1])
    box_time = road * box_s / road_s[-1]

    along = np.empty(tau.size)  # distance along the pit road while on it
    on_track_s = np.full(tau.size, np.nan)
    seg1 = tau < before
    on_track_s[seg1] = profile.s_at(float(profile.at(pit.s_entry)) * tau[seg1] / max(before, 1e-9))
    seg2 = (tau >= before) & (tau < before + box_time)
    along[seg2] = (tau[seg2] - before) / max(road, 1e-9) * road_s[-1]
    seg3 = (tau >= before + box_time) & (tau < before + box_time + stop)
    along[seg3] = box_s
    seg4 = (tau >= before + box_time + stop) & (tau < before + road + stop)
    along[seg4] = (tau[seg4] - before - stop) / max(road, 1e-9) * road_s[-1]
    seg5 = tau >= before + road + stop
    f_exit = float(profile.at(pit.s_exit))
    f = f_exit + (1.0 - f_exit) * (tau[seg5] - before - road - stop) / max(after, 1e-9)
    on_track_s[seg5] = profile.s_at(np.minimum(f, 1.0))

    out = np.empty((tau.size, 2))
    on_road = seg2 | seg3 | seg4
    out[on_road, 0] = np.interp(along[on_road], road_s, road_xy[:, 0])
    out[on_road, 1] = np.interp(along[on_road], road_s, road_xy[:, 1])
    on_track = ~on_road
    out[on_track] = _on_line(track, profile, on_track_s[on_track])
    return out


def _on_line(track: Track, profile: LapProfile, s: np.ndarray) -> np.ndarray:
    """Plane coordinates (m) of lap positions s on the profile's racing line, shape (k, 2)."""
    return np.column_stack(track.xy_at(s, profile.lateral_at(s)))
