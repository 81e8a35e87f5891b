"""The committed leader's lap time in the Stackelberg rows: its plan's own time, and the delay its
violations in the follower's wake are priced at.

A leader that is passed drives the rest of its committed plan in the follower's wake, with less
downforce; where the plan then asks for more force than the grip gives, or more energy than the
budget, ``lapmodel.nash.plans.arrival_delay`` prices the violation as a delay:
``ENERGY_PRICE |dT/dE| overrun + FORCE_PRICE excess_time`` (2 and 10). Those prices keep the
game's plans off their limits; as seconds of a lap they are penalties. A first-order physical
estimate of the same violations:

* an energy overrun is what the frontier says the missing energy costs: ``|dT/dE| overrun``;
* a relative force excess ``e`` at a node (forces ~ v^2 at a given line: cornering v^2 kappa,
  drag and the braking and driving forces of the same speed profile) is met by driving there
  ``1 / sqrt(1 + e)`` as fast, ``~ e / 2`` more time: ``excess_time / 2``.

This prints both, per order at the line, from the dataset's rows. Rows with the parts in their
columns (``leader_plan_time_s`` ...) are read as they are; older rows whose leader committed to
its single-car lap are split from their own fields (plan time = the free-air lap, overrun =
energy used beyond the budget) and the frontier slope of a single-car solve at the budget, as
the game computes it; older rows with another commitment cannot be split and are counted.

``--relabel STEM`` writes two datasets of the rows that can be split, for the surrogate's own
training and validation on like rows: ``STEM_priced.parquet`` with the labels as built (the
priced lap time given as the plan's, with no delay, so that ``train-surrogate`` and ``validate``,
which read a row as the race takes it, leave it so), and ``STEM_physical.parquet`` with the
leader's lap time (and the gap at the line) on the physical estimate.

    python -m experiments.stackelberg_leader_delay [--dataset experiments/results/stackelberg_dataset.parquet] \\
        [--relabel /tmp/delay] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa

from lapmodel.defaults import DEFAULT_TRACK, DEFAULT_VEHICLE
from lapmodel.files import write_parquet
from lapmodel.nash.plans import ENERGY_PRICE, ENERGY_SLACK

DATASET = Path("experiments/results/stackelberg_dataset.parquet")


def split_rows(rows: list[dict]) -> tuple[list[int], list[dict], int]:
    """Indices and rows (with their delay parts) of the solved rows, A leading, that have the
    parts or whose parts follow from the row, and the count of the others."""
    from lapmodel.surrogate.dataset import single_car_slope, split_single_car_row

    slope, cache = None, {}

    def cached(budget: float) -> float:
        nonlocal slope
        if budget not in cache:
            slope = slope or single_car_slope(DEFAULT_TRACK, DEFAULT_VEHICLE, 20.0)
            cache[budget] = slope(budget)
        return cache[budget]

    keep, split, unknown = [], [], 0
    for i, r in enumerate(rows):
        if r["status"] != "solved" or r["repeat"] != 0 or r["leader"] != "A":
            continue
        full = r if r.get("leader_plan_time_s") is not None else split_single_car_row(r, cached)
        if full is None:
            unknown += 1
            continue
        keep.append(i)
        split.append(full)
    return keep, split, unknown


def priced_energy(row: dict) -> float:
    return ENERGY_PRICE * row["leader_dtde_s"] * max(0.0, row["leader_overrun"] - ENERGY_SLACK)


def physical(row: dict) -> float:
    """The leader's physical delay estimate: its lap as the race takes it, less its plan's."""
    from lapmodel.surrogate.dataset import race_row

    return race_row(row)["lap_time_leader_s"] - row["leader_plan_time_s"]


def summarise(rows: list[dict]) -> dict[str, dict[str, float]]:
    out = {}
    for passed in (False, True):
        sel = [r for r in rows if bool(r["order_change"]) == passed]
        if not sel:
            continue
        delay = np.array([r["leader_delay_s"] for r in sel])
        energy = np.array([priced_energy(r) for r in sel])
        phys = np.array([physical(r) for r in sel])
        gap = np.array([r["gap_after_s"] for r in sel])
        flips = int(np.sum(np.sign(gap + delay - phys) != np.sign(gap)))
        out["order changes" if passed else "order kept"] = {
            "rows": len(sel), "priced_delay_mean_s": float(delay.mean()), "priced_delay_max_s": float(delay.max()),
            "priced_delay_std_s": float(delay.std()), "energy_part_mean_s": float(energy.mean()),
            "force_part_mean_s": float((delay - energy).mean()), "physical_mean_s": float(phys.mean()),
            "physical_max_s": float(phys.max()), "gap_after_std_s": float(gap.std()),
            "order_flips_on_physical": flips}
    return out


def write_relabelled(table: pa.Table, meta: dict, split: list[dict], stem: str) -> list[str]:
    """The split rows as built (``_priced``) and as the race takes them (``_physical``)."""
    from lapmodel.surrogate import store
    from lapmodel.surrogate.dataset import race_row

    # train-surrogate and validate read a row as the race takes it (race_row); the priced file
    # carries its priced lap time as the plan's, with no delay, so that reading leaves it as built
    as_built = [{**r, "leader_plan_time_s": r["lap_time_leader_s"], "leader_delay_s": 0.0, "leader_overrun": 0.0,
                 "leader_excess_time_s": 0.0} for r in split]
    priced = pa.Table.from_pylist(as_built, schema=table.schema)
    raced = pa.Table.from_pylist([race_row(r) for r in split], schema=table.schema)
    paths = []
    for name, t in (("priced", priced), ("physical", raced)):
        path = Path(f"{stem}_{name}.parquet")
        write_parquet(store._with_meta(t, meta), path)
        paths.append(str(path))
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", type=Path, default=DATASET, help="a Stackelberg dataset (default: %(default)s)")
    ap.add_argument("--relabel", metavar="STEM", help="write STEM_priced.parquet and STEM_physical.parquet")
    ap.add_argument("--json", type=Path, help="write the figures here as JSON")
    args = ap.parse_args(argv)
    from lapmodel.errors import RacesimError
    from lapmodel.surrogate.store import read_rows

    try:
        table, meta = read_rows(args.dataset)
    except RacesimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if meta.get("build", {}).get("method") != "stackelberg":
        print(f"error: {args.dataset}: build.method: expected 'stackelberg', got {meta.get('build', {}).get('method')!r}",
              file=sys.stderr)
        return 2
    rows = table.to_pylist()
    keep, split, unknown = split_rows(rows)
    figures = {"dataset": str(args.dataset), "rows_split": len(keep), "rows_not_split": unknown,
               "by_order": summarise(split)}
    if args.relabel:
        figures["relabelled"] = write_relabelled(table, meta, split, args.relabel)
    print(f"{args.dataset}: {len(keep)} solved rows split, {unknown} not (another commitment, built before the parts "
          "were kept)")
    for name, f in figures["by_order"].items():
        print(f"  {name} ({f['rows']} rows): priced delay mean {f['priced_delay_mean_s']:.3f} s, max "
              f"{f['priced_delay_max_s']:.3f} s, std {f['priced_delay_std_s']:.3f} s (energy {f['energy_part_mean_s']:.3f}"
              f" + force {f['force_part_mean_s']:.3f} s); physical estimate mean {f['physical_mean_s']:.3f} s, max "
              f"{f['physical_max_s']:.3f} s; gap at the line std {f['gap_after_std_s']:.3f} s; "
              f"order flips on the estimate: {f['order_flips_on_physical']}")
    for path in figures.get("relabelled", []):
        print(f"  wrote {path}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
