"""Writing files so that an interrupted run never leaves one half-written.

Every artifact and output of racesim (frontier cache, dataset parts, surrogate weights,
policies, race logs, plots, recordings) is written by one of these: into a temporary file
beside the target, which is renamed over the target only once it is complete. The rename is
atomic on one file system, so a reader sees the old file or the new one, never a part.

>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> write_text("hello\\n", d / "a.txt").read_text()
'hello\\n'
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lapmodel.errors import InputError

if TYPE_CHECKING:
    import pyarrow as pa


def _file_mode() -> int:
    """The mode a plain ``open()`` would give: mkstemp makes files private (0600)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def write_via(target: str | Path, write: Callable[[str], object]) -> Path:
    """Call ``write(tmp)`` on a temporary path beside ``target``, then rename it over ``target``.

    The parent directory is created if needed. On any failure, an interrupt included, the
    temporary file is removed and the target is left as it was.

    Raises:
        InputError: the directory cannot be created or written.
    """
    p = Path(target)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    except OSError as exc:
        raise InputError(f"{p.parent}: cannot write output there: {exc.strerror or exc}") from None
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, _file_mode())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p


def write_bytes(data: bytes, target: str | Path) -> Path:
    """Write ``data`` to ``target`` atomically."""
    return write_via(target, lambda tmp: Path(tmp).write_bytes(data))


def write_text(text: str, target: str | Path) -> Path:
    """Write ``text`` (UTF-8) to ``target`` atomically."""
    return write_via(target, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def write_parquet(table: pa.Table, target: str | Path, **options: Any) -> Path:
    """Write a pyarrow table to ``target`` atomically; ``options`` go to ``pq.write_table``."""
    import pyarrow.parquet as pq  # noqa: PLC0415 (pyarrow is slow to import)

    return write_via(target, lambda tmp: pq.write_table(table, tmp, **options))


def jsonable(x: Any) -> Any:
    """NaN and infinity are not JSON: write them as null (recursively through dicts and lists).

    >>> jsonable({"a": float("nan"), "b": [1.0, float("inf")]})
    {'a': None, 'b': [1.0, None]}
    """
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    return x


def ensure_dir(d: str | Path) -> Path:
    """Create an output directory up front, so a bad ``--out`` fails before any work.

    Raises:
        InputError: it cannot be created (e.g. a file is in the way).
    """
    p = Path(d)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{p}: cannot write output there: {exc.strerror or exc}") from None
    return p
