"""What the race replay and the lap-game replay share: the static circuit map, the 2D
coordinate convention, car markers, and writing a recording atomically.

Rerun's 2D views put y downwards, so y is negated once, in :func:`screen`, to keep north up.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from lapmodel.files import write_via
from lapmodel.track.circuit import Track

APPLICATION_ID = "racesim"
RACE_TIME = "race_time"
MAP_GREY = (150, 150, 150)
_PIT_GREY = (110, 110, 110)
_MARKER_POINTS = 9.0  # car marker radius in screen points, visible at any zoom


def log_track_map(rec: rr.RecordingStream, track: Track) -> None:
    """Log the circuit as static geometry under ``world/track``."""
    left, right = track.edges()
    centre = np.column_stack([track.x, track.y])
    rec.log("world/track/centreline", rr.LineStrips2D([screen(centre)], colors=[MAP_GREY],
                                                        radii=rr.Radius.ui_points(0.5)), static=True)
    for name, edge in (("left_edge", left), ("right_edge", right)):
        rec.log(f"world/track/{name}", rr.LineStrips2D([screen(edge)], colors=[MAP_GREY],
                                                         radii=rr.Radius.ui_points(1.5)), static=True)
    rec.log("world/track/pit_lane", rr.LineStrips2D([screen(np.asarray(track.pit.xy))],
                                                     colors=[_PIT_GREY],
                                                     radii=rr.Radius.ui_points(1.5)), static=True)
    mp = np.asarray(track.measurement_points, dtype=float)
    mx, my = track.xy_at(mp)
    rec.log("world/track/measurement_points",
            rr.Points2D(screen(np.column_stack([mx, my])), colors=[MAP_GREY],
                        radii=rr.Radius.ui_points(3.0),
                        labels=[f"s={v:.0f} m" for v in mp], show_labels=False), static=True)
    if track.corners:
        names = list(track.corners)
        cx, cy = track.xy_at(np.array([track.corners[k] for k in names], dtype=float))
        rec.log("world/track/corners", rr.Points2D(screen(np.column_stack([cx, cy])),
                                                    radii=rr.Radius.ui_points(0.1), labels=names,
                                                    colors=[MAP_GREY]), static=True)


def log_car_marker(rec: rr.RecordingStream, path: str, name: str,
                   colour: tuple[int, int, int]) -> None:
    """A car's static look (colour, size, label); its positions are logged over time."""
    rec.log(path, rr.Points2D.from_fields(colors=[colour], radii=rr.Radius.ui_points(_MARKER_POINTS),
                                          labels=[name], show_labels=True), static=True)


def screen(xy: np.ndarray) -> np.ndarray:
    """Plane coordinates (m, y north) to Rerun's 2D convention (y down)."""
    xy = np.asarray(xy, dtype=float)
    return np.column_stack([xy[:, 0], -xy[:, 1]])


def save_atomically(out_rrd: str | Path,
                     log: Callable[[rr.RecordingStream], object]) -> Path:
    """Log into a new recording saved to a temporary file, then rename it to ``out_rrd``."""
    def record(tmp: str) -> None:
        rec = rr.RecordingStream(APPLICATION_ID)
        rec.save(tmp)
        log(rec)
        rec.flush()
        rec.disconnect()

    return write_via(out_rrd, record)


def whole_range_series(origin: str, name: str) -> rrb.TimeSeriesView:
    """A time-series view of the whole timeline, not only a window around the time cursor."""
    whole = rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                          end=rrb.TimeRangeBoundary.infinite())
    return rrb.TimeSeriesView(origin=origin, name=name, axis_x=rrb.TimeAxis(view_range=whole))


def rerun_binary() -> Path:
    """The viewer binary bundled with rerun-sdk (what ``.venv/bin/rerun`` runs)."""
    import rerun_cli

    return Path(rerun_cli.__file__).with_name("rerun")
