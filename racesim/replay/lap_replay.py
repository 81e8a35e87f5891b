"""Rerun recording of a single-lap game (``racesim lap nash ... --rrd FILE``).

Both racing lines as static strips, both cars moving on the lap's clock, and speed, motor
power and the time gap over distance. Entity layout as in :mod:`racesim.replay.race_replay`:
``world/track/...``, ``world/lines/<car>``, ``world/cars/<car>``, ``metrics/{speed,power}/<car>``
and ``metrics/gap``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from lapmodel.track.circuit import Track
from racesim.replay.colours import car_colour
from racesim.replay.scene import (
    APPLICATION_ID,
    MAP_GREY,
    RACE_TIME,
    log_car_marker,
    log_track_map,
    save_atomically,
    screen,
    whole_range_series,
)

DISTANCE = "distance_m"


@dataclass(frozen=True, eq=False)
class LapGameCar:
    """One car's solved lap in a single-lap game, all arrays over the same increasing s (m)."""

    name: str
    s: np.ndarray
    t: np.ndarray
    """Time since the lap start (s)."""
    lateral: np.ndarray
    """Offset from the centreline (m, > 0 left)."""
    v: np.ndarray
    """Speed (m/s)."""
    power_kw: np.ndarray
    """Electric motor power (kW, < 0 regenerating)."""


def record_lap_game(track: Track, cars: Sequence[LapGameCar], out_rrd: str | Path | None = None,
                    recording: rr.RecordingStream | None = None, rate_hz: float = 20.0,
                    gap: np.ndarray | None = None) -> rr.RecordingStream | Path:
    """Record a single-lap game: both racing lines, moving cars, speed, power and gap over s.

    The gap is ``t_second - t_first`` at each s of the first car's grid (``t_B - t_A`` when
    the cars are given as A, B), unless given.

    Args:
        track: the circuit.
        cars: the players' solved laps (two for the paper's game).
        out_rrd: write the recording here (atomically) and return the path; else log into
            ``recording`` (or a new in-memory one) and return it.
        recording: a stream whose sink is already set (serve, spawn), when out_rrd is None.
        rate_hz: car positions per second of lap time.
        gap: the time gap (s) at each s of the first car's grid, if the game reports its own
            (e.g. as held at the measurement points); else computed from the cars' t.
    """
    if len(cars) == 0:
        raise ValueError("record_lap_game: no cars given")
    if gap is not None and np.shape(gap) != np.shape(cars[0].s):
        raise ValueError(f"record_lap_game: {np.size(gap)} gap values for "
                         f"{np.size(cars[0].s)} s values of car {cars[0].name}")

    t0 = min(float(car.t[0]) for car in cars)  # the leader may start before 0

    def log(rec: rr.RecordingStream) -> rr.RecordingStream:
        log_track_map(rec, track)
        for i, car in enumerate(cars):
            _log_lap_game_car(rec, track, car, car_colour(i), rate_hz, t0, cars[0])
        if len(cars) >= 2:
            shown = (np.interp(cars[0].s, cars[1].s, cars[1].t) - cars[0].t
                     if gap is None else np.asarray(gap, dtype=float))
            _send_distance_series(rec, "metrics/gap", f"t_{cars[1].name} - t_{cars[0].name}",
                                  MAP_GREY, cars[0].s, shown)
        rec.send_blueprint(_lap_game_blueprint())
        return rec

    if out_rrd is not None:
        return save_atomically(out_rrd, log)
    return log(recording or rr.RecordingStream(APPLICATION_ID))


def lap_game_cars(solution: Any, names: Sequence[str] = ("A", "B")) -> list[LapGameCar]:
    """The players of a solved lap game (``lapmodel.nash.lap_game.LapGameSolution``) for
    :func:`record_lap_game`: each ``LapSolution``'s s, t, y, v and motor power."""
    return [LapGameCar(name=name, s=sol.s, t=sol.t, lateral=sol.y, v=sol.v,
                       power_kw=np.asarray(sol.P_motor) / 1000.0)
            for name, sol in zip(names, solution.cars, strict=True)]


def _log_lap_game_car(rec: rr.RecordingStream, track: Track, car: LapGameCar,
                      colour: tuple[int, int, int], rate_hz: float, t0: float,
                      reference: LapGameCar) -> None:
    x, y = track.xy_at(car.s, car.lateral)
    line = np.column_stack([x, y])
    rec.log(f"world/lines/{car.name}", rr.LineStrips2D([screen(line)], colors=[colour],
                                                       radii=rr.Radius.ui_points(1.0)), static=True)
    t = np.arange(t0, float(car.t[-1]), 1.0 / rate_hz)
    s = np.interp(t, car.t, car.s)
    at = np.column_stack(track.xy_at(s, np.interp(s, car.s, car.lateral)))
    path = f"world/cars/{car.name}"
    log_car_marker(rec, path, car.name, colour)
    # Also on the distance timeline, at the first car's distance at that instant, so that
    # scrubbing distance shows where the other car is when the first one gets there.
    reference_m = np.round(np.interp(t, reference.t, reference.s)).astype(np.int64)
    rec.send_columns(path, indexes=[rr.TimeColumn(RACE_TIME, duration=t),
                                    rr.TimeColumn(DISTANCE, sequence=reference_m)],
                     columns=rr.Points2D.columns(positions=screen(at)))
    _send_distance_series(rec, f"metrics/speed/{car.name}", car.name, colour, car.s, 3.6 * car.v)
    _send_distance_series(rec, f"metrics/power/{car.name}", car.name, colour, car.s, car.power_kw)


def _send_distance_series(rec: rr.RecordingStream, path: str, name: str,
                          colour: tuple[int, int, int], s: np.ndarray, values: np.ndarray) -> None:
    rec.log(path, rr.SeriesLines(colors=[colour], names=[name]), static=True)
    # Sequence timelines are integers: distance in whole metres, duplicates dropped.
    metres, first = np.unique(np.round(np.asarray(s)).astype(np.int64), return_index=True)
    rec.send_columns(path, indexes=[rr.TimeColumn(DISTANCE, sequence=metres)],
                     columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)[first]))


def _lap_game_blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="world", name="Racing lines"),
            rrb.Vertical(whole_range_series("metrics/speed", "Speed (km/h)"),
                         whole_range_series("metrics/power", "Motor power (kW)"),
                         whole_range_series("metrics/gap", "Time gap (s)")),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=DISTANCE, state="collapsed"),
        collapse_panels=True,
    )
