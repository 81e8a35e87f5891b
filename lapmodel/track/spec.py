"""The files that describe a circuit, read and validated: its TOML into typed, frozen
records, and its centreline CSV into arrays.

A circuit is a racetrack-database centreline CSV plus a small TOML beside it (see
``lapmodel/data/tracks/zandvoort.toml`` and ``docs/track.md``). Every error names the TOML
file and the dotted field, e.g. ``zandvoort.toml: pit.s_entry: missing``, so a user adding a
circuit can fix it without reading code. Positions along the lap (``s``) are checked against
the lap length later, by :func:`lapmodel.track.circuit.load_track_file`, once the geometry is known.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lapmodel.errors import InputError

DIRECTIONS = ("left", "right")


@dataclass(frozen=True)
class BankedCorner:
    """One banked stretch: full angle between ``s_from`` and ``s_to``, smooth ramps outside.

    Attributes:
        corner: corner id it belongs to (for docs), e.g. ``"T3"``.
        s_from: lap s where the full angle starts (m).
        s_to: lap s where it ends (m), > s_from.
        ramp_m: length of each ramp in and out (m).
        angle_deg: signed angle (deg), > 0 helps a left turn (see ``Track.banking``).
    """

    corner: str
    s_from: float
    s_to: float
    ramp_m: float
    angle_deg: float


@dataclass(frozen=True)
class CornerSpec:
    """A named corner: id (``"T1"``), name, lap s of its apex (m) and direction."""

    id: str
    name: str
    s: float
    direction: str


@dataclass(frozen=True)
class PitSpec:
    """The pit lane's numbers as written in the TOML (units converted to SI)."""

    s_entry: float
    s_exit: float
    limited_length_m: float
    speed_limit_mps: float
    road_length_m: float
    transit_speed_mps: float
    extra_loss_s: float
    lateral_offset_m: float
    ramp_m: float


@dataclass(frozen=True)
class TrackSpec:
    """Everything the TOML says about a circuit.

    Attributes:
        name: display name.
        toml_path: the TOML file itself (its bytes enter the track's hash).
        csv_path: the centreline CSV beside it.
        source: where the centreline comes from.
        licence: licence of the centreline data.
        reference_length_m: published lap length (m); the loaded loop must be within 2 %.
        smoothing_sigma_m: expected scatter of the CSV points (m); sets the spline smoothing.
        lap_start_xy: point (CSV coordinates, m) nearest to which the lap starts.
        banking: banked stretches.
        elevation_s: lap s of the elevation knots (m), increasing, first 0.
        elevation_h: heights at those knots (m); a periodic spline passes through them.
        pit: the pit lane.
        measurement_points: s_j of the position measurement points (m), paper eq. (5).
        corners: named corners in lap order.
    """

    name: str
    toml_path: Path
    csv_path: Path
    source: str
    licence: str
    reference_length_m: float
    smoothing_sigma_m: float
    lap_start_xy: tuple[float, float]
    banking: tuple[BankedCorner, ...]
    elevation_s: tuple[float, ...]
    elevation_h: tuple[float, ...]
    pit: PitSpec
    measurement_points: tuple[float, ...]
    corners: tuple[CornerSpec, ...]


class _Fields:
    """Reads typed fields out of nested TOML tables, naming file and field on failure."""

    def __init__(self, file_name: str) -> None:
        self.file_name = file_name

    def fail(self, field: str, problem: str) -> InputError:
        return InputError(f"{self.file_name}: {field}: {problem}")

    def get(self, table: dict[str, Any], field: str) -> Any:
        key = field.rsplit(".", 1)[-1]
        if key not in table:
            raise self.fail(field, "missing")
        return table[key]

    def table(self, table: dict[str, Any], field: str) -> dict[str, Any]:
        value = self.get(table, field)
        if not isinstance(value, dict):
            raise self.fail(field, f"must be a table, got {value!r}")
        return value

    def string(self, table: dict[str, Any], field: str) -> str:
        value = self.get(table, field)
        if not isinstance(value, str) or not value:
            raise self.fail(field, f"must be a non-empty string, got {value!r}")
        return value

    def number(self, table: dict[str, Any], field: str, *, positive: bool = False,
               nonnegative: bool = False) -> float:
        value = self.get(table, field)
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise self.fail(field, f"must be a finite number, got {value!r}")
        if positive and value <= 0:
            raise self.fail(field, f"must be > 0, got {value!r}")
        if nonnegative and value < 0:
            raise self.fail(field, f"must be >= 0, got {value!r}")
        return float(value)

    def numbers(self, table: dict[str, Any], field: str, *, min_len: int = 1) -> tuple[float, ...]:
        value = self.get(table, field)
        if not isinstance(value, list) or len(value) < min_len:
            raise self.fail(field, f"must be a list of at least {min_len} numbers, got {value!r}")
        for item in value:
            if isinstance(item, bool) or not isinstance(item, int | float) or not math.isfinite(item):
                raise self.fail(field, f"must hold finite numbers only, got {item!r}")
        return tuple(float(v) for v in value)

    def increasing(self, values: tuple[float, ...], field: str) -> tuple[float, ...]:
        if any(b <= a for a, b in zip(values, values[1:], strict=False)):
            raise self.fail(field, f"must be strictly increasing, got {list(values)!r}")
        return values

    def rows(self, table: dict[str, Any], field: str) -> list[dict[str, Any]]:
        value = self.get(table, field)
        if not isinstance(value, list) or not value or not all(isinstance(r, dict) for r in value):
            raise self.fail(field, f"must be a non-empty array of tables ([[{field}]]), got {value!r}")
        return value


def read_track_spec(toml_path: Path) -> TrackSpec:
    """Read and validate a circuit's TOML.

    Args:
        toml_path: path of ``<name>.toml``; its ``track.csv`` is resolved beside it.

    Returns:
        The validated :class:`TrackSpec`.

    Raises:
        InputError: the file is missing or malformed, or a field is missing or bad; the
            message names the file and the field.
    """
    f = _Fields(toml_path.name)
    try:
        raw = tomllib.loads(toml_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{toml_path}: file not found") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{toml_path.name}: not valid TOML: {exc}") from None

    track = f.table(raw, "track")
    csv_path = toml_path.parent / f.string(track, "track.csv")
    if not csv_path.is_file():
        raise f.fail("track.csv", f"file not found: {csv_path}")
    start = f.numbers(f.table(raw, "lap_start"), "lap_start.xy_m", min_len=2)
    if len(start) != 2:
        raise f.fail("lap_start.xy_m", f"must be [x, y], got {list(start)!r}")
    elevation = f.table(raw, "elevation")
    elev_s = f.increasing(f.numbers(elevation, "elevation.s_m", min_len=3), "elevation.s_m")
    elev_h = f.numbers(elevation, "elevation.h_m", min_len=3)
    if len(elev_h) != len(elev_s):
        raise f.fail("elevation.h_m", f"must have as many entries as elevation.s_m ({len(elev_s)}), got {len(elev_h)}")
    if elev_s[0] != 0.0:
        raise f.fail("elevation.s_m", f"must start at 0 (the lap start), got {elev_s[0]!r}")
    points = f.table(raw, "measurement_points")
    return TrackSpec(
        name=f.string(track, "track.name"),
        toml_path=toml_path,
        csv_path=csv_path,
        source=f.string(track, "track.source"),
        licence=f.string(track, "track.licence"),
        reference_length_m=f.number(track, "track.reference_length_m", positive=True),
        smoothing_sigma_m=f.number(f.table(raw, "smoothing"), "smoothing.sigma_m", nonnegative=True),
        lap_start_xy=(start[0], start[1]),
        banking=tuple(_banked(f, row, i) for i, row in enumerate(f.rows(raw, "banking"))),
        elevation_s=elev_s,
        elevation_h=elev_h,
        pit=_pit(f, f.table(raw, "pit")),
        measurement_points=f.increasing(f.numbers(points, "measurement_points.s_m"), "measurement_points.s_m"),
        corners=tuple(_corner(f, row, i) for i, row in enumerate(f.rows(raw, "corner"))),
    )


def _banked(f: _Fields, row: dict[str, Any], i: int) -> BankedCorner:
    at = f"banking[{i}]"
    bank = BankedCorner(
        corner=f.string(row, f"{at}.corner"),
        s_from=f.number(row, f"{at}.s_from_m", nonnegative=True),
        s_to=f.number(row, f"{at}.s_to_m", positive=True),
        ramp_m=f.number(row, f"{at}.ramp_m", positive=True),
        angle_deg=f.number(row, f"{at}.angle_deg"),
    )
    if bank.s_to <= bank.s_from:
        raise f.fail(f"{at}.s_to_m", f"must be > s_from_m ({bank.s_from}), got {bank.s_to}")
    if abs(bank.angle_deg) >= 45.0:
        raise f.fail(f"{at}.angle_deg", f"must be within (-45, 45) deg, got {bank.angle_deg}")
    return bank


def _corner(f: _Fields, row: dict[str, Any], i: int) -> CornerSpec:
    at = f"corner[{i}]"
    direction = f.string(row, f"{at}.direction")
    if direction not in DIRECTIONS:
        raise f.fail(f"{at}.direction", f"must be one of {DIRECTIONS}, got {direction!r}")
    return CornerSpec(id=f.string(row, f"{at}.id"), name=f.string(row, f"{at}.name"),
                      s=f.number(row, f"{at}.s_m", nonnegative=True), direction=direction)


def _pit(f: _Fields, pit: dict[str, Any]) -> PitSpec:
    kph = 1.0 / 3.6
    spec = PitSpec(
        s_entry=f.number(pit, "pit.s_entry", nonnegative=True),
        s_exit=f.number(pit, "pit.s_exit", nonnegative=True),
        limited_length_m=f.number(pit, "pit.limited_length_m", positive=True),
        speed_limit_mps=f.number(pit, "pit.speed_limit_kph", positive=True) * kph,
        road_length_m=f.number(pit, "pit.road_length_m", positive=True),
        transit_speed_mps=f.number(pit, "pit.transit_speed_kph", positive=True) * kph,
        extra_loss_s=f.number(pit, "pit.extra_loss_s", nonnegative=True),
        lateral_offset_m=f.number(pit, "pit.lateral_offset_m", positive=True),
        ramp_m=f.number(pit, "pit.ramp_m", positive=True),
    )
    if spec.limited_length_m > spec.road_length_m:
        raise f.fail("pit.limited_length_m",
                     f"must not exceed pit.road_length_m ({spec.road_length_m}), got {spec.limited_length_m}")
    return spec


def read_centreline(csv_path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a racetrack-database CSV: ``x_m, y_m, w_tr_right_m, w_tr_left_m`` rows.

    Returns:
        Points (k, 2), right widths and left widths (m); a repeated closing point is dropped.

    Raises:
        InputError: the file cannot be read or holds too few, non-finite or bad rows.
    """
    try:
        data = np.loadtxt(csv_path, delimiter=",", comments="#", ndmin=2)
    except (OSError, ValueError) as exc:
        raise InputError(f"{csv_path.name}: cannot read centreline CSV: {exc}") from None
    if data.shape[1] != 4 or data.shape[0] < 20:
        raise InputError(f"{csv_path.name}: need >= 20 rows of x_m, y_m, w_tr_right_m, "
                         f"w_tr_left_m, got shape {data.shape}")
    if not np.all(np.isfinite(data)) or np.any(data[:, 2:] <= 0):
        raise InputError(f"{csv_path.name}: widths must be > 0 and all values finite")
    # Repeated points (zero-length steps) would break the spline's parametrisation.
    keep = np.append(True, np.hypot(*np.diff(data[:, :2], axis=0).T) > 1e-6)
    data = data[keep]
    if np.allclose(data[0, :2], data[-1, :2]):
        data = data[:-1]
    return data[:, :2], data[:, 2], data[:, 3]


def in_lap(spec: TrackSpec, field: str, value: float, length: float) -> None:
    """Raise if a lap position from the TOML lies outside ``[0, length)``.

    Raises:
        InputError: naming the TOML file, the field and the value.
    """
    if not 0.0 <= value < length:
        raise InputError(f"{spec.toml_path.name}: {field}: must lie in [0, {length:.1f}) m "
                         f"(the lap), got {value}")
