"""Prepared races kept on disk, so that a command does not prepare the same physics every run.

Preparing a race (:func:`racesim.race_setup.prepare`) loads the track, whose splines need
SciPy (half a second to import), reads the frontier and the lap model and builds ζ's table:
more than half a second before the first lap (benchmarks/cli_startup.py). None of it
depends on the seed, the cars' names and strategies, the noise or a mid-race state, so a
pit wall asking about a new state every lap, or a tournament started again, prepares the
same physics each time. :func:`prepare_cached` keeps it in the cache directory
(:func:`lapmodel.frontier.cache_dir`, under ``setups/``) as a pickle, named by a key that
hashes everything the preparation reads:

* the scenario's race (bar its seed), chargers and constants, and the cars' count and
  vehicles (the bytes of a car given as a TOML file);
* the circuit's TOML and CSV bytes, wherever they are (a shipped name, ``$RACESIM_TRACKS``
  or a path: :func:`lapmodel.track.lookup.track_files_digest`);
* every source file of the ``lapmodel``, ``racesim`` and ``strategies`` packages and every
  file of ``lapmodel``'s package data (tracks, vehicles, frontiers, the surrogate);
* the Python, NumPy and SciPy versions (what the pickle is made of, and the interpolation
  that made its tables).

A change of any of them is another key, so a kept file is never stale; one that cannot be
read, or holds another key, is discarded with a warning line, prepared again and replaced. Files are written whole or not at all, and only the
newest :data:`KEEP` are kept. The ``"nash"`` lap model is never kept (it holds a solver
and solves laps on demand, in its own cache). ``RACESIM_SETUP_CACHE=0`` turns this off.

The race from a kept setup is the race from a fresh one, to the byte (tests/test_setup_cache.py).

A race's recording (``racesim run --rrd``, ``racesim replay``) draws the circuit itself, and
its smoothed centreline needs SciPy too: :func:`load_track_kept` keeps tracks the same way,
under ``tracks/``, keyed by the same code digest, the track's name, its files' digest and its grid step; and
``racesim replay`` keeps the flying lap it solves (``laps/``, by track, car and budget).
:func:`kept` is the one rule behind all three.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib
import os
import pickle
import sys
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import numpy as np

from lapmodel.defaults import DEFAULT_TRACK
from lapmodel.digest import file_digest
from lapmodel.errors import InputError
from lapmodel.files import discard_cached, write_bytes
from lapmodel.frontier import cache_dir
from lapmodel.track.circuit import Track, load_track
from lapmodel.track.lookup import track_files_digest
from lapmodel.vehicle import is_vehicle_file

if TYPE_CHECKING:
    from racesim.race_setup import RaceSetup
    from racesim.scenario import Scenario

KEEP = 8
"""Kept files of each kind (the newest, by modification time); older ones are deleted when one is written."""
_PACKAGES = ("lapmodel", "racesim", "strategies")
_FORMAT = "racesim.setup/1"
_KEPT_FORMAT = "racesim.kept/2"
_TRACKS = "tracks"
T = TypeVar("T")


def enabled() -> bool:
    """False when ``RACESIM_SETUP_CACHE`` is ``0`` (or ``off``, ``false``, ``no``)."""
    return os.environ.get("RACESIM_SETUP_CACHE", "1").strip().lower() not in ("0", "off", "false", "no")


def kept_dir(kind: str) -> Path:
    """Where one kind of kept file lives: ``kind/`` in the frontier's cache directory."""
    return cache_dir() / kind


def setups_dir() -> Path:
    """Where prepared races are kept: ``setups/`` in the frontier's cache directory."""
    return kept_dir("setups")


def tracks_dir() -> Path:
    """Where loaded tracks are kept: ``tracks/`` in the frontier's cache directory."""
    return kept_dir(_TRACKS)


@functools.cache
def code_digest() -> str:
    """SHA-256 over the packages' source files and lapmodel's package data (names and bytes)."""
    h = hashlib.sha256(f"{_FORMAT} {sys.version} numpy {np.__version__} scipy {_version('scipy')}".encode())
    for name in _PACKAGES:
        root = Path(importlib.import_module(name).__file__ or "").parent
        files = sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)
        if name == "lapmodel":
            files += sorted(p for p in (root / "data").rglob("*") if p.is_file())
        for p in files:
            h.update(f"{p.relative_to(root.parent)} {file_digest(p)}\n".encode())
    return h.hexdigest()


def _version(dist: str) -> str:
    """An installed distribution's version, read from its metadata (the package is not imported)."""
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "absent"


def setup_key(scenario: Scenario) -> str:
    """The key of a scenario's prepared physics (see the module docstring)."""
    physics = (dataclasses.replace(scenario.race, seed=0), scenario.chargers, scenario.constants,
               tuple(c.vehicle for c in scenario.cars), _vehicle_files(scenario),
               track_files_digest(scenario.race.track))
    return hashlib.sha256(f"{code_digest()} {physics!r}".encode()).hexdigest()


def _vehicle_files(scenario: Scenario) -> tuple[tuple[str, str], ...]:
    """(absolute path, SHA-256) of each car given as a TOML file rather than a shipped name
    (the rule of :func:`lapmodel.vehicle.load_vehicle`).

    Raises:
        OSError: a file cannot be read (the preparation then reports it).
    """
    names = {scenario.race.vehicle, *(c.vehicle for c in scenario.cars if c.vehicle is not None)}
    files = sorted(Path(n).resolve() for n in names if is_vehicle_file(n))
    return tuple((str(p), file_digest(p)) for p in files)


def prepare_cached(scenario: Scenario) -> RaceSetup:
    """:func:`prepare` the scenario, or load the setup a run with the same physics kept.

    Raises:
        InputError: as :func:`prepare` (a kept setup exists only for a scenario that prepared).
    """
    from racesim.race_setup import RaceSetup, prepare  # lazy: a replay needs only tracks

    if not enabled() or scenario.race.lap_model in ("nash", "stackelberg"):  # their caches are on disk already
        return prepare(scenario)
    try:
        key = setup_key(scenario)
    except (OSError, InputError):  # a car's or the circuit's file cannot be read: the preparation says so
        return prepare(scenario)
    setup = _kept(setups_dir(), key, lambda: prepare(scenario), RaceSetup)
    return dataclasses.replace(setup, scenario=scenario)  # the seed, cars and noise of this one


def load_track_kept(name: str = DEFAULT_TRACK, ds: float = 5.0) -> Track:
    """:func:`lapmodel.track.circuit.load_track`, or the track a run with the same code kept.

    Raises:
        InputError: as :func:`load_track` (an unknown track, a bad ``ds``).
    """
    if not isinstance(name, str) or isinstance(ds, bool) or not isinstance(ds, int | float):
        return load_track(name, ds)
    digest = track_files_digest(name)  # an edited spec or CSV is another key
    return kept(_TRACKS, f"{name!r} {float(ds)!r} {digest}", lambda: load_track(name, ds), Track)


def kept(kind: str, inputs: str, build: Callable[[], T], of_type: type[T]) -> T:
    """What ``build()`` returns, kept under ``kind/`` in the cache directory for the next run
    with the same code (:func:`code_digest`) and ``inputs`` (everything else ``build`` reads,
    as text). ``build`` is called when nothing is kept, or when keeping is off; an exception
    from it is never kept.
    """
    if not enabled():
        return build()
    key = hashlib.sha256(f"{code_digest()} {kind} {inputs}".encode()).hexdigest()
    return _kept(kept_dir(kind), key, build, of_type)


def _kept(d: Path, key: str, build: Callable[[], T], kind: type[T]) -> T:
    """The object kept in ``d`` under ``key``, else ``build()``'s, kept there for the next run."""
    path = d / f"{key[:32]}.pickle"
    found = _load(path, key, kind)
    if found is not None:
        return found
    made = build()
    try:
        write_bytes(kept_bytes(key, made), path)
        _prune(d)
    except Exception:  # noqa: BLE001 (a read-only or full cache only costs the next run the work)
        pass
    return made


def kept_bytes(key: str, obj: object) -> bytes:
    """A kept file: one line with the format, the key and the SHA-256 of the pickle after it,
    so that an edited, truncated or swapped file is found before its pickle is read."""
    payload = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    return f"{_KEPT_FORMAT} {key} {hashlib.sha256(payload).hexdigest()}\n".encode() + payload


def _load(path: Path, key: str, kind: type[T]) -> T | None:
    """The object kept at ``path`` if it is whole, has this key and is a ``kind``, else None
    (a damaged or foreign file is discarded with a warning line, and made again)."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as exc:
        discard_cached(path, f"cannot read it ({exc.strerror or exc})")
        return None
    head, _, payload = data.partition(b"\n")
    fields = head.decode("ascii", errors="replace").split(" ")
    if len(fields) != 3 or fields[0] != _KEPT_FORMAT:
        discard_cached(path, "not a kept file")
        return None
    if fields[1] != key:
        discard_cached(path, "holds another key than its name says")
        return None
    if hashlib.sha256(payload).hexdigest() != fields[2]:
        discard_cached(path, "its content does not match its SHA-256 (edited or truncated)")
        return None
    try:
        found = pickle.loads(payload)
    except Exception:  # noqa: BLE001 (whatever an unreadable pickle raises, it is made again)
        discard_cached(path, "its pickle cannot be read")
        return None
    if not isinstance(found, kind):
        discard_cached(path, f"holds a {type(found).__name__}, not a {kind.__name__}")
        return None
    return found


def _prune(d: Path) -> None:
    """Delete all but the newest :data:`KEEP` files in ``d``."""
    files = sorted(d.glob("*.pickle"), key=lambda p: p.stat().st_mtime_ns, reverse=True)
    for old in files[KEEP:]:
        old.unlink(missing_ok=True)
