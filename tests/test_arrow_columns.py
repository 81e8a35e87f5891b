"""lapmodel.arrow_columns builds and reads the tables pyarrow would, value for value."""

from __future__ import annotations

import math

import numpy as np
import pyarrow as pa
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lapmodel.arrow_columns import arrow_schema, arrow_table, flags, numbers
from racesim.log import event_schema, lap_schema
from racesim.tournament import CELL_COLUMNS, RACE_COLUMNS

_VALUES = {
    "string": st.text(max_size=6),
    "bool": st.booleans(),
    "double": st.floats(allow_nan=True, allow_infinity=True),
    "int8": st.integers(-128, 127),
    "int16": st.integers(-(2**15), 2**15 - 1),
    "int32": st.integers(-(2**31), 2**31 - 1),
    "int64": st.integers(-(2**63), 2**63 - 1),
}


def _same(a: pa.Table, b: pa.Table) -> bool:
    """Equal tables, NaN equal to NaN (Table.equals says NaN != NaN)."""
    if a.schema != b.schema or a.num_rows != b.num_rows:
        return False
    for x, y in zip(a.to_pylist(), b.to_pylist(), strict=True):
        for k in x:
            u, v = x[k], y[k]
            if not (u == v or (isinstance(u, float) and isinstance(v, float) and math.isnan(u) and math.isnan(v))):
                return False
    return True


@pytest.mark.parametrize("schema", [lap_schema(), event_schema(), arrow_schema(CELL_COLUMNS),
                                    arrow_schema(RACE_COLUMNS)],
                         ids=["laps", "events", "cells", "races"])
@settings(max_examples=25, deadline=None)
@given(data=st.data(), n=st.integers(0, 12))
def test_a_table_is_the_one_pyarrow_builds_from_the_same_lists(schema: pa.Schema, data, n: int) -> None:
    columns = {f.name: data.draw(st.lists(st.none() | _VALUES[str(f.type)], min_size=n, max_size=n))
               for f in schema}
    ours = arrow_table(columns, schema)
    ours.validate(full=True)
    assert _same(ours, pa.Table.from_pydict(columns, schema=schema))


def test_an_unsupported_type_is_refused() -> None:
    with pytest.raises(TypeError, match="column 'd'"):
        arrow_table({"d": [1]}, pa.schema([("d", pa.date32())]))


@pytest.mark.parametrize("values, type_", [
    ([1, None, 3, -4], pa.int16()), ([0.5, None, float("nan"), 2.0], pa.float64()),
    ([1.5, None, 2.0, 3.0], pa.float32()), ([True, None, False, True], pa.bool_()),
    ([None, None, None, None], pa.null()), ([7, 8, 9, 10], pa.uint8()),
])
def test_numbers_and_flags_read_what_pyarrow_reads(values: list, type_: pa.DataType) -> None:
    whole = pa.array(values, type_)
    column = pa.chunked_array([whole.slice(0, 1), whole.slice(1)], type=type_)  # the second at an offset
    np.testing.assert_array_equal(numbers(column), np.asarray(whole.to_numpy(zero_copy_only=False), dtype=float))
    assert numbers(column).dtype == np.float64
    np.testing.assert_array_equal(flags(column), [v is not None and bool(v) for v in values])


def test_an_empty_column_is_an_empty_array() -> None:
    assert numbers(pa.chunked_array([], type=pa.float64())).shape == (0,)
    assert flags(pa.chunked_array([], type=pa.bool_())).shape == (0,)


def test_events_logged_out_of_time_order_are_sorted_stably() -> None:
    from racesim.log import RaceLog

    log = RaceLog(["A", "B"], [30.0, 30.0])
    log.event(2.0, 0, "pit_entry", 1)
    log.event(1.0, 1, "pit_entry", 1)
    log.event(1.0, 0, "pit_exit", 1)
    rows = log.event_table().to_pylist()
    assert [(r["time_s"], r["car"], r["kind"]) for r in rows] == [
        (1.0, "B", "pit_entry"), (1.0, "A", "pit_exit"), (2.0, "A", "pit_entry")]


def test_a_schema_is_built_from_the_names_of_its_types() -> None:
    assert arrow_schema([("t", "float64"), ("ok", "bool"), ("car", "string"), ("lap", "int32")]).equals(
        pa.schema([("t", pa.float64()), ("ok", pa.bool_()), ("car", pa.string()), ("lap", pa.int32())]))
