"""Writing and reading the lap-transition dataset: resumable chunks, atomic merge, checks.

A build writes its rows in chunks to ``<out>.parts/chunk_<n>.parquet`` (each to a temporary
file, then renamed), so a build killed at any moment leaves only whole chunks. Run again with
the same arguments, it reads the ids already done (in ``out`` and in the parts), solves only
the rest, and merges everything into ``out`` (again via a temporary file) sorted by
``(sample_id, repeat)``, one row per solve. The physics hash and the build settings are in
the Parquet schema metadata; a resume with other physics or settings is refused.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from lapmodel.digest import DIGEST_KEY, rows_digest
from lapmodel.digest import check_value as check_digest_value
from lapmodel.errors import ArtifactError
from lapmodel.files import write_parquet
from lapmodel.surrogate.dataset import (
    METHODS,
    OPTIONAL_COLUMNS,
    SCHEMA_NAME,
    SolveFn,
    Task,
    schema_for,
)

MapFn = Callable[[SolveFn, Sequence[Task]], Any]
"""``executor.map``: applies the solve to tasks, results in order."""


@dataclass(frozen=True)
class BuildReport:
    """What a build did: rows solved now, rows found done, failures among all rows."""

    solved_now: int
    already_done: int
    failed: int
    total: int
    path: Path


def _atomic_write(table: pa.Table, target: Path) -> None:
    write_parquet(table, target)


def _schema(meta: dict[str, Any]) -> pa.Schema:
    """The row schema of the build ``meta`` describes (its method's columns)."""
    build = meta.get("build")
    return schema_for(build.get("method", "ibr") if isinstance(build, dict) else "ibr")


def _with_meta(table: pa.Table, meta: dict[str, Any]) -> pa.Table:
    """The table with its ``racesim`` metadata: the schema name, ``meta`` and the rows' digest."""
    doc = {k: v for k, v in meta.items() if k != DIGEST_KEY}
    doc.update({"schema": SCHEMA_NAME, DIGEST_KEY: table_digest(table)})
    return table.replace_schema_metadata({b"racesim": json.dumps(doc, sort_keys=True).encode()})


def table_digest(table: pa.Table) -> str:
    """sha256 of the rows' values (every column of the table, in row order; a table holds the
    columns of its method's schema, :func:`lapmodel.surrogate.dataset.schema_for`)."""
    return rows_digest(table.to_pydict())


def _read_checked(path: Path) -> tuple[pa.Table, dict[str, Any]]:
    """The table and metadata of a dataset or chunk file, its digest verified.

    Raises:
        ArtifactError: unreadable, another schema, or rows that do not match the digest.
    """
    meta = read_meta(path)
    schema = _schema(meta)
    try:
        raw = pq.read_table(path)
        present = pa.schema([f for f in schema if f.name in raw.schema.names])
        table = raw.select(present.names).cast(present)
    except (OSError, pa.ArrowInvalid, pa.ArrowNotImplementedError) as exc:
        raise ArtifactError(f"{path}: cannot read the dataset's columns ({exc})") from None
    check_digest_value(meta.get(DIGEST_KEY), table_digest(table), str(path))
    for i, field in enumerate(schema):  # read_meta let only optional columns be missing
        if field.name not in present.names:
            table = table.add_column(i, field, pa.nulls(table.num_rows, field.type))
    return table, meta


def read_meta(path: Path) -> dict[str, Any]:
    """The ``racesim`` metadata of a dataset or chunk file.

    Raises:
        ArtifactError: unreadable, not Parquet, or not a racesim lap dataset.
    """
    try:
        schema = pq.read_schema(path)
    except (OSError, pa.ArrowInvalid) as exc:
        raise ArtifactError(f"{path}: cannot read as a Parquet dataset ({exc})") from None
    raw = (schema.metadata or {}).get(b"racesim")
    try:
        meta = json.loads(raw) if raw else {}
    except json.JSONDecodeError:
        meta = {}
    if meta.get("schema") != SCHEMA_NAME:
        raise ArtifactError(f"{path}: schema: expected {SCHEMA_NAME!r}, got {meta.get('schema')!r}")
    missing = [n for n in _schema(meta).names if n not in schema.names and n not in OPTIONAL_COLUMNS]
    if missing:
        raise ArtifactError(f"{path}: columns: missing {', '.join(missing)}")
    return meta


def read_rows(path: str | Path, physics_hash: str | None = None) -> tuple[pa.Table, dict[str, Any]]:
    """A dataset's table and metadata, checked.

    Args:
        path: the Parquet file.
        physics_hash: when given, the dataset must have been made with this physics.

    Raises:
        ArtifactError: missing, unreadable, wrong schema, or other physics.
    """
    p = Path(path)
    if not p.is_file():
        parts = p.with_name(p.name + ".parts")
        if parts.is_dir() and any(parts.glob("*.parquet")):
            raise ArtifactError(f"{p}: dataset not merged yet: its finished solves are in {parts}/; the build's "
                                "command with --max-solves 0 merges them")
        raise ArtifactError(f"{p}: dataset not found")
    table, meta = _read_checked(p)
    if physics_hash is not None and meta.get("physics_hash") != physics_hash:
        raise ArtifactError(f"{p}: physics_hash: made with other physics ({str(meta.get('physics_hash'))[:12]}), "
                            f"expected {physics_hash[:12]}; rebuild it with `racesim lapmodel build-dataset`")
    return table, meta


def _parts_dir(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


def _done(out: Path, meta: dict[str, Any], retry_failed: bool = False,
          redo: Callable[[dict[str, Any]], bool] | None = None) -> tuple[list[pa.Table], set[tuple[int, int]]]:
    """Tables already written (the merged file, then chunk files in order) and the (id, repeat)
    keys that are done (with ``retry_failed``, only the solved ones; with ``redo``, not the rows
    it picks)."""
    tables: list[pa.Table] = []
    files = ([out] if out.is_file() else []) + sorted(_parts_dir(out).glob("chunk_*.parquet"))
    for f in files:
        try:
            table, found = _read_checked(f)
        except (ArtifactError, OSError, pa.ArrowException) as exc:
            if f == out:
                raise ArtifactError(f"{f}: cannot read the dataset ({exc}); move it away to rebuild") from None
            _set_aside(f, exc)  # a chunk is a few solves: redo them rather than stop the build
            continue
        for key in ("physics_hash", "build"):
            if found.get(key) != meta.get(key) and not _extends(found.get(key), meta.get(key)):
                raise ArtifactError(f"{f}: {key}: differs from this build's ({found.get(key)!r} vs "
                                    f"{meta.get(key)!r}); use another --out or the same settings")
        tables.append(table)
    keys = {(int(i), int(r)) for t in tables
            for i, r, s in zip(t["sample_id"].to_pylist(), t["repeat"].to_pylist(), t["status"].to_pylist(),
                               strict=True)
            if not retry_failed or s == "solved"}
    if redo is not None:  # on each key's latest row, as the merge keeps it: a row solved again is done
        latest = {(int(r["sample_id"]), int(r["repeat"])): r for t in tables for r in t.to_pylist()}
        keys -= {k for k, r in latest.items() if redo(r)}
    return tables, keys


def _extends(found: Any, build: Any) -> bool:
    """Whether ``build`` is the build ``found`` with an extension added (its rows stay rows of
    the extended build; an extension, once there, does not change)."""
    return (isinstance(found, dict) and isinstance(build, dict) and "extension" not in found
            and "extension" in build and found == {k: v for k, v in build.items() if k != "extension"})


def _set_aside(chunk: Path, why: Exception) -> Path:
    """Rename an unreadable chunk to ``<name>.corrupt`` (kept for a look) and say so on stderr."""
    target = chunk.with_name(chunk.name + ".corrupt")
    chunk.replace(target)
    print(f"racesim: warning: {chunk}: unreadable chunk ({why}); set aside as {target.name}, "
          "its solves are done again", file=sys.stderr)
    return target


def _next_chunk(parts: Path) -> int:
    """One past the highest chunk number in ``parts`` (a chunk set aside leaves a hole)."""
    numbers = [int(f.stem.split("_")[1]) for f in parts.glob("chunk_*.parquet")
               if f.stem.split("_")[1].isdigit()] if parts.is_dir() else []
    return max(numbers, default=-1) + 1


def pending(out: str | Path, tasks: Sequence[Task], meta: dict[str, Any], retry_failed: bool = False,
            redo: Callable[[dict[str, Any]], bool] | None = None) -> list[Task]:
    """The tasks of a build that ``out`` (and its parts) does not hold yet."""
    _, done = _done(Path(out), meta, retry_failed, redo)
    return [t for t in tasks if (t.sample_id, t.repeat) not in done]


def build_dataset(out: str | Path, tasks: Sequence[Task], solve: SolveFn, map_fn: MapFn, *,
                  meta: dict[str, Any], chunk_size: int = 8,
                  on_row: Callable[[dict[str, Any]], None] | None = None,
                  retry_failed: bool = False, max_solves: int | None = None,
                  redo: Callable[[dict[str, Any]], bool] | None = None) -> BuildReport:
    """Solve every task not yet in ``out``, chunk by chunk, and merge into ``out``.

    Args:
        out: the dataset file (Parquet).
        tasks: every solve of the build (:func:`lapmodel.surrogate.dataset.make_tasks`), in order.
        solve: the solve of one task (picklable for a pool or Ray).
        map_fn: an executor's ``as_completed`` (or ``map``): rows in any order, the merged
            file is sorted by sample and repeat.
        meta: ``physics_hash`` and ``build`` (the design and settings) stored with the rows;
            a resume must match them.
        chunk_size: solves per chunk file (a kill loses at most these, less one, and the solves
            running).
        on_row: called with each finished row (progress bars).
        retry_failed: solve again the tasks whose rows failed (e.g. after a solver fix);
            the new row replaces the old one.
        max_solves: stop after this many solves and merge what is done (0: merge only);
            the rest stays pending for the next run.
        redo: solve again the tasks whose rows it picks (the new row replaces the old one).

    Raises:
        ArtifactError: existing rows were made with other physics or settings.
    """
    target = Path(out)
    tables, done = _done(target, meta, retry_failed, redo)
    todo = [t for t in tasks if (t.sample_id, t.repeat) not in done]
    if max_solves is not None:
        todo = todo[:max(0, max_solves)]
    parts = _parts_dir(target)
    next_chunk = _next_chunk(parts)
    solved = 0
    rows: list[dict[str, Any]] = []

    def write_chunk() -> None:
        nonlocal next_chunk
        table = _with_meta(pa.Table.from_pylist(rows, schema=_schema(meta)), meta)
        _atomic_write(table, parts / f"chunk_{next_chunk:06d}.parquet")
        tables.append(table)
        next_chunk += 1
        rows.clear()

    # one map over every pending task, so each worker always has a solve (a map per chunk
    # would leave workers idle whenever a chunk is smaller than the pool); rows are written
    # as they finish, so a long solve does not hold the finished ones behind it in memory
    for row in map_fn(solve, todo):
        rows.append(row)
        solved += 1
        if on_row is not None:
            on_row(row)
        if len(rows) == chunk_size:
            write_chunk()
    if rows:
        write_chunk()
    merged = _merge(tables, meta)
    _atomic_write(merged, target)
    if parts.is_dir():  # every chunk is in the merged file now (a kill before here only repeats the merge)
        for f in [*parts.glob("chunk_*.parquet"), *parts.glob(".*.tmp")]:  # .tmp: a killed write
            f.unlink()
        if not any(parts.iterdir()):  # chunks set aside as .corrupt stay for a look
            parts.rmdir()
    failed = sum(1 for s in merged["status"].to_pylist() if s != "solved")
    return BuildReport(solved, len(done), failed, merged.num_rows, target)


def replace_rows(out: str | Path, table: pa.Table, meta: dict[str, Any]) -> Path:
    """Write ``table`` as the dataset ``out`` (atomically, with ``meta`` and its digest), e.g.
    the same rows with columns filled in; refused while finished solves wait in its parts."""
    target = Path(out)
    parts = _parts_dir(target)
    if parts.is_dir() and any(parts.glob("chunk_*.parquet")):
        raise ArtifactError(f"{target}: finished solves wait in {parts}/; merge them first (the build's command "
                            "with --max-solves 0)")
    _atomic_write(_with_meta(table, meta), target)
    return target


def _merge(tables: list[pa.Table], meta: dict[str, Any]) -> pa.Table:
    if not tables:
        return _with_meta(_schema(meta).empty_table(), meta)
    table = pa.concat_tables([t.replace_schema_metadata(None) for t in tables])
    rows: dict[tuple[int, int], dict[str, Any]] = {}
    for row in table.to_pylist():  # oldest first: a retried solve replaces its failed row
        rows[(row["sample_id"], row["repeat"])] = row
    ordered = [rows[k] for k in sorted(rows)]
    return _with_meta(pa.Table.from_pylist(ordered, schema=_schema(meta)), meta)


def check_rows_match_build(table: pa.Table, meta: dict[str, Any], where: str) -> None:
    """Refuse a dataset whose rows are not what its metadata says they are.

    The physics hash is recomputed from the build's track, car, ds and method (a hash that
    names other physics or another ds is refused); the rows' inputs must lie in the build's
    design domain; and solved rows carry a Nash gap exactly when the method is a game.

    Raises:
        ArtifactError: naming ``where`` and the field that does not match.
    """
    import numpy as np

    from lapmodel.surrogate.dataset import dataset_physics_hash

    raw_build = meta.get("build")
    build: dict[str, Any] = raw_build if isinstance(raw_build, dict) else {}
    method = build.get("method", "ibr")
    if method not in METHODS:
        raise ArtifactError(f"{where}: build.method: expected one of {', '.join(METHODS)}, got {method!r}")
    try:
        want = dataset_physics_hash(str(build.get("track")), str(build.get("vehicle")), float(build["ds"]), method)
    except (KeyError, TypeError, ValueError) as exc:
        raise ArtifactError(f"{where}: build: cannot tell the physics it was made with ({exc})") from None
    if meta.get("physics_hash") != want:
        raise ArtifactError(f"{where}: physics_hash: not the physics of its build (track, vehicle, ds "
                            f"{build.get('ds')!r}, method {method!r}): {str(meta.get('physics_hash'))[:12]} vs "
                            f"{want[:12]}")
    raw_design = build.get("design")
    design: dict[str, Any] = raw_design if isinstance(raw_design, dict) else {}
    for column, key in (("gap_s", "gap_s"), ("leader_energy", "leader_energy"), ("follower_energy", "follower_energy")):
        values = np.asarray(table[column].to_pylist(), dtype=float)
        try:
            lo, hi = (float(v) for v in design[key])
        except (KeyError, TypeError, ValueError) as exc:
            raise ArtifactError(f"{where}: build.design.{key}: missing or not a range ({exc})") from None
        tol = 1e-9 * max(1.0, abs(hi))
        if values.size and not (np.all(np.isfinite(values)) and values.min() >= lo - tol and values.max() <= hi + tol):
            raise ArtifactError(f"{where}: {column}: rows outside the build's design [{lo:g}, {hi:g}] "
                                f"(found {np.nanmin(values):g} .. {np.nanmax(values):g})")
    solved = np.asarray([s == "solved" for s in table["status"].to_pylist()], dtype=bool)
    nash_gap = np.asarray(table["nash_gap_s"].to_pylist(), dtype=float)[solved]
    if method in ("follower", "stackelberg") and np.any(np.isfinite(nash_gap)):
        raise ArtifactError(f"{where}: build.method: {method!r}, but solved rows carry a Nash gap (Nash rows)")
    if method == "stackelberg":
        regret = np.asarray(table["follower_regret_s"].to_pylist(), dtype=float)[solved]
        if not np.all(np.isfinite(regret)):
            raise ArtifactError(f"{where}: follower_regret_s: solved Stackelberg rows without a certificate")
    elif method != "follower" and not np.all(np.isfinite(nash_gap)):
        raise ArtifactError(f"{where}: build.method: {method!r}, but solved rows carry no Nash gap (follower rows)")
