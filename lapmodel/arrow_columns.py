"""Arrow columns to and from Python values and numpy, without importing pandas.

pyarrow imports pandas, when it is installed, the first time it converts Python objects or
numpy arrays in either direction (to recognise pandas' own types): a third to half a
second, more than the rest of a two-car ``racesim run`` on a kept setup. The race log,
the tournament's tables and the race plot convert through these instead, which build the
arrays from numpy buffers and read them back the same way. They take the types racesim
logs: floats, integers, booleans and strings.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pyarrow as pa


def arrow_schema(columns: Sequence[tuple[str, str]]) -> pa.Schema:
    """The schema of ``(name, type)`` pairs, each type by its Arrow name ("float64", "bool", ...).

    >>> arrow_schema([("x", "float64"), ("ok", "bool")]).types
    [DataType(double), DataType(bool)]
    """
    return pa.schema([(name, pa.type_for_alias(kind)) for name, kind in columns])


def arrow_table(columns: Mapping[str, Sequence[Any]], schema: pa.Schema) -> pa.Table:
    """A table of Python values by column (``None`` is null), typed by ``schema``.

    The same table as ``pa.Table.from_pydict(columns, schema=schema)``.

    >>> arrow_table({"x": [1.5, None], "s": ["a", None]},
    ...             pa.schema([("x", pa.float64()), ("s", pa.string())])).to_pylist()
    [{'x': 1.5, 's': 'a'}, {'x': None, 's': None}]
    """
    return pa.Table.from_arrays([_array(columns[f.name], f) for f in schema], schema=schema)


def _array(values: Sequence[Any], field: pa.Field) -> pa.Array:
    n = len(values)
    valid = np.fromiter((v is not None for v in values), bool, n)
    nulls = n - int(np.count_nonzero(valid))
    bitmap = pa.py_buffer(np.packbits(valid, bitorder="little")) if nulls else None
    t = field.type
    if pa.types.is_string(t):
        encoded = [b"" if v is None else v.encode() for v in values]
        offsets = np.zeros(n + 1, np.int32)
        np.cumsum(np.fromiter(map(len, encoded), np.int64, n), out=offsets[1:], dtype=np.int32)
        buffers = [bitmap, pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))]
    elif pa.types.is_boolean(t):
        bits = np.fromiter((v is not None and bool(v) for v in values), bool, n)
        buffers = [bitmap, pa.py_buffer(np.packbits(bits, bitorder="little"))]
    elif pa.types.is_floating(t) or pa.types.is_integer(t):
        data = np.fromiter((0 if v is None else v for v in values), t.to_pandas_dtype(), n)
        buffers = [bitmap, pa.py_buffer(data)]
    else:
        raise TypeError(f"arrow_table: column {field.name!r} of type {t} is not supported")
    return pa.Array.from_buffers(t, n, buffers, null_count=nulls)


def numbers(column: pa.ChunkedArray | pa.Array) -> np.ndarray:
    """A column of integers, floats or nulls as float64, null as NaN
    (``column.to_numpy(zero_copy_only=False)`` as floats)."""
    return _values(column, np.nan)


def flags(column: pa.ChunkedArray | pa.Array) -> np.ndarray:
    """A column of booleans or integers as bool, null as False."""
    return _values(column, False).astype(bool)


def _values(column: pa.ChunkedArray | pa.Array, null: float) -> np.ndarray:
    chunks = column.chunks if isinstance(column, pa.ChunkedArray) else [column]
    parts = [np.zeros(0)]
    for a in chunks:
        n, offset, t = len(a), a.offset, a.type
        if n == 0:
            continue
        if pa.types.is_null(t):
            parts.append(np.full(n, null, dtype=float))
            continue
        valid_buf, data_buf = a.buffers()[:2]
        if pa.types.is_boolean(t):
            values = _bits(data_buf, offset, n).astype(float)
        elif pa.types.is_integer(t) or pa.types.is_floating(t):
            dtype = np.dtype(t.to_pandas_dtype())
            values = np.frombuffer(data_buf, dtype, count=n, offset=offset * dtype.itemsize).astype(float)
        else:
            raise TypeError(f"expected numbers or booleans, got {t}")
        if a.null_count:
            values[~_bits(valid_buf, offset, n)] = null
        parts.append(values)
    return np.concatenate(parts)


def _bits(buf: pa.Buffer, offset: int, n: int) -> np.ndarray:
    """Bits ``offset .. offset + n`` of an Arrow bitmap (least significant bit first)."""
    return np.unpackbits(np.frombuffer(buf, np.uint8), count=offset + n, bitorder="little")[offset:].astype(bool)
