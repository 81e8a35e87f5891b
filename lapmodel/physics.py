"""The physics hash: what a cached or shipped artifact was computed with.

An artifact (frontier, dataset, surrogate) stores the hash of the physics that made it; a
loader recomputes it from the current track, vehicle, grid and code, and never reuses an
artifact whose hash differs (DESIGN.md, reliability rules).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any

import numpy as np

from lapmodel.track.circuit import Track
from lapmodel.vehicle import VehicleParams

LAP_CODE_VERSION = "lap-ocp-2"
"""Version of the lap model's equations and transcription; bump it whenever a change to
lapmodel/vehicle.py or lapmodel/ocp.py changes a solved lap, so old caches are rebuilt."""


_GEOMETRY_FIELDS = ("s", "curvature", "width_left", "width_right", "banking", "slope")


def track_fingerprint(track: Track) -> str:
    """sha256 of the grid the lap problem sees (s, curvature, widths, banking, slope).

    ``track.source_hash`` covers the track's files and ds but not the code that smooths
    them; hashing the arrays too means a change in that code also rebuilds caches. Values
    are rounded to 9 decimals so last-bit differences between machines do not count.
    """
    digest = hashlib.sha256()
    for name in _GEOMETRY_FIELDS:
        digest.update(name.encode())
        digest.update(np.ascontiguousarray(np.round(np.asarray(getattr(track, name), dtype=float), 9)).tobytes())
    return digest.hexdigest()


def vehicle_fingerprint(vehicle: VehicleParams, *, with_interaction: bool = True) -> dict[str, Any]:
    """The vehicle's parameters as a JSON-able dict.

    Args:
        vehicle: the car.
        with_interaction: keep the ``[aero_interaction]`` table; a free-air artifact leaves
            it out, since the slipstream does not change a lap with no other car near.
    """
    params = vehicle.as_dict()
    if not with_interaction:
        params.pop("aero_interaction", None)
    return params


def physics_hash(track: Track, vehicle: VehicleParams, ds: float, *, free_air: bool = True,
                 extra: dict[str, Any] | None = None) -> str:
    """sha256 over the track (source hash and grid), the vehicle parameters, ds and the code version.

    Args:
        track: the track (its ``source_hash`` and :func:`track_fingerprint`).
        vehicle: the car.
        ds: grid step, m.
        free_air: leave the slipstream parameters out (see :func:`vehicle_fingerprint`).
        extra: further settings that change the result (e.g. the OCP configuration).

    Returns:
        64 hex digits.
    """
    payload = {
        "code": LAP_CODE_VERSION,
        "track": track.source_hash,
        "grid": track_fingerprint(track),
        "vehicle": vehicle_fingerprint(vehicle, with_interaction=not free_air),
        "ds": float(ds),
        "extra": _jsonable(extra or {}),
    }
    blob = json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()


def _jsonable(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _jsonable(dataclasses.asdict(value))
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value
