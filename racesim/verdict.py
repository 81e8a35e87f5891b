"""Why a race ended as it did: the finishing margin split into where it was made.

A car's race time is its start offset (the rolling start's gap) plus the sum of its lap
times, and a pit lap's time is its flying lap plus the pit-lane loss, the queue wait and
the charge time. So the margin between two finishers splits exactly into the start, the
time on track, and the time in the pits; the three parts add up to the margin.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class CarTotals:
    """One car's race, added up from its laps (seconds and fractions of capacity)."""

    name: str
    start_s: float
    track_s: float
    pit_s: float
    stops: int
    energy_used: float
    energy_charged: float

    @property
    def race_time_s(self) -> float:
        return self.start_s + self.track_s + self.pit_s


def car_totals(laps: Iterable[Mapping[str, Any]], car: str, pit_loss_s: float) -> CarTotals:
    """Add up ``car``'s rows of a laps table (``RaceLog.lap_dicts()``)."""
    rows = sorted((r for r in laps if r["car"] == car), key=lambda r: r["lap"])
    if not rows:
        return CarTotals(car, 0.0, 0.0, 0.0, 0, 0.0, 0.0)
    pit = sum(r["queue_time_s"] + r["charge_time_s"] + (pit_loss_s if r["pitted"] else 0.0) for r in rows)
    total = sum(r["lap_time_s"] for r in rows)
    return CarTotals(car, rows[0]["start_s"], total - pit, pit, sum(bool(r["pitted"]) for r in rows),
                     sum(r["energy_used"] for r in rows), sum(r["energy_charged"] for r in rows))


def explain(summary: Mapping[str, Any], laps: Iterable[Mapping[str, Any]], pit_loss_s: float) -> list[str]:
    """One line per pair of consecutive finishers: by how much, and where it was made.

    >>> rows = [dict(car=c, lap=1, start_s=s, lap_time_s=100.0 + s, queue_time_s=0.0,
    ...              charge_time_s=0.0, pitted=False, energy_used=0.06, energy_charged=0.0)
    ...         for c, s in (("A", 0.0), ("B", 0.5))]
    >>> summary = {"cars": [{"name": "A", "position": 1, "status": "finished"},
    ...                     {"name": "B", "position": 2, "status": "finished"}]}
    >>> explain(summary, rows, 17.0)[0]
    'A beat B by 1.00 s: 0.50 s from the start, 0.50 s on track, 0.00 s in the pits (0 vs 0 stops).'
    """
    rows = list(laps)
    finished = sorted((c for c in summary["cars"] if c["status"] == "finished"), key=lambda c: c["position"])
    lines = []
    for ahead, behind in zip(finished, finished[1:], strict=False):
        a = car_totals(rows, ahead["name"], pit_loss_s)
        b = car_totals(rows, behind["name"], pit_loss_s)
        line = (f"{a.name} beat {b.name} by {b.race_time_s - a.race_time_s:.2f} s: "
                f"{b.start_s - a.start_s:.2f} s from the start, {b.track_s - a.track_s:.2f} s on track, "
                f"{b.pit_s - a.pit_s:.2f} s in the pits ({a.stops} vs {b.stops} stops)")
        de = b.energy_used - a.energy_used
        if abs(de) >= 5e-4:
            line += f"; {b.name} used {100 * abs(de):.1f} % of a battery {'more' if de > 0 else 'less'}"
        lines.append(line + ".")
    for c in summary["cars"]:
        if c["status"] != "finished":
            lines.append(f"{c['name']} did not finish: {c.get('reason') or c['status']}.")
    return lines
