"""A small, made-up race written in the race log's schema, for replay and plot tests.

It follows racesim.log's lap_schema() / event_schema(), so a change of the real schema shows up
here as a failing test instead of a silently stale fixture.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from racesim.log import event_schema, lap_schema


def synthetic_tables(n_laps: int = 6, cars: tuple[str, ...] = ("B", "A"),
                     pit_lap: int = 3) -> tuple[pa.Table, pa.Table]:
    """Laps and events of a race where every car pits once, on ``pit_lap``.

    Cars start 0.5 s apart in the given order; each lap takes 100 s (plus 40 s on the pit
    lap) and uses 5 % of the battery; the pit stop charges 10 %.
    """
    laps: dict[str, list] = {name: [] for name in lap_schema().names}
    events: dict[str, list] = {name: [] for name in event_schema().names}
    for i, car in enumerate(cars):
        t, soc = 0.5 * i, 1.0
        for lap in range(1, n_laps + 1):
            pitted = lap == pit_lap
            lap_time = 100.0 + 0.1 * i + (40.0 if pitted else 0.0)
            used, charged = 0.05, (0.10 if pitted else 0.0)
            row = {"car": car, "lap": lap, "start_s": t, "end_s": t + lap_time,
                   "lap_time_s": lap_time, "position": i + 1,
                   "gap_ahead_s": None if i == 0 else 0.5 + 0.1 * i * lap,
                   "soc_start": soc, "energy_used": used, "energy_charged": charged,
                   "soc_end": soc - used + charged, "budget": used, "pitted": pitted,
                   "queue_time_s": 2.0 * i if pitted else 0.0,
                   "charge_time_s": 20.0 if pitted else 0.0}
            for name in lap_schema().names:
                laps[name].append(row.get(name))
            if pitted:
                for dt, kind, charger in ((5.0, "pit_entry", None), (20.0, "charger_start", i),
                                          (40.0, "charger_end", i), (50.0, "pit_exit", None)):
                    _event(events, t + dt, car, kind, lap, charger)
            t += lap_time
            soc = soc - used + charged
    _event(events, 150.0, cars[-1], "overtake", 2, other=cars[0])
    return (pa.Table.from_pydict(laps, schema=lap_schema()),
            pa.Table.from_pydict(events, schema=event_schema()))


def _event(events: dict[str, list], time: float, car: str, kind: str, lap: int,
           charger: int | None = None, other: str | None = None) -> None:
    row = {"time_s": time, "car": car, "kind": kind, "lap": lap, "charger_id": charger,
           "other_car": other, "detail": ""}
    for name in event_schema().names:
        events[name].append(row.get(name))


def write_synthetic_run(out_dir: Path, **kwargs: object) -> Path:
    """Write laps.parquet and events.parquet of :func:`synthetic_tables` into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    laps, events = synthetic_tables(**kwargs)
    pq.write_table(laps, out_dir / "laps.parquet")
    pq.write_table(events, out_dir / "events.parquet")
    return out_dir
