"""ζ's plan for the paper's race, and what the table costs to build and to query.

Prints ζ's minimum-time plan from a full battery (stops, charges, budgets per stint, total
time), the seconds to build the 45-lap table, and the microseconds of one ``reference()``
call against a baseline measured in the same run: one Bellman step of the DP evaluated at
the query SoC (what each call would cost without tabulated decisions).

    .venv/bin/python benchmarks/zeta_plan.py               # the shipped Zandvoort frontier
    .venv/bin/python benchmarks/zeta_plan.py --synthetic   # 100 s at 12 % .. 130 s at 3 %
    .venv/bin/python benchmarks/zeta_plan.py --check 60    # and 60 random races replayed
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from lapmodel.charger import ChargeCurve
from lapmodel.frontier import Frontier
from strategies.zeta import ZetaTable


def synthetic_frontier() -> Frontier:
    """The steep convex test frontier of tests/test_zeta.py (pit loss 17 s)."""
    e = np.linspace(0.03, 0.12, 10)
    return Frontier(e, 100.0 + 30.0 * ((0.12 - e) / 0.09) ** 2, 0.12, 100.0, 17.0, "synthetic")


def _bellman_step_us(table: ZetaTable, soc: float, n: int, calls: int) -> float:
    """Microseconds per direct min_e [T(e) + V(soc - e, n-1)] at one SoC (the baseline)."""
    grid = np.arange(table.value.shape[1]) * table.soc_step
    times = table.frontier.lap_times_at(table.budgets)
    prev = table.value[n - 1]
    t0 = time.perf_counter()
    for _ in range(calls):
        float(np.min(times + np.interp(soc - table.budgets, grid, prev)))
    return (time.perf_counter() - t0) / calls * 1e6


def random_check(races: int, seed: int = 1) -> None:
    """Print how closely ζ's prediction matches an exact replay over random races."""
    rng = np.random.default_rng(seed)
    errors, non_threshold = [], 0
    curve = ChargeCurve()
    for _ in range(races):
        slow, flat_out = rng.uniform(104, 150), rng.uniform(0.08, 0.2)
        pit_loss, reserve, laps = rng.uniform(0, 60), rng.uniform(0, 0.1), int(rng.integers(1, 46))
        e = np.linspace(0.03, flat_out, 8)
        f = Frontier(e, 100 + (slow - 100) * ((flat_out - e) / (flat_out - 0.03)) ** 2, flat_out,
                     100.0, pit_loss, "random")
        table = ZetaTable.build(f, curve, pit_loss, laps, (0.03, 0.09), reserve)
        non_threshold += int(np.any(table.regret > 0))
        soc = reserve + 0.01 + rng.uniform() * (0.99 - reserve)  # off the grid
        predicted, total = table.reference(soc, laps).time_remaining, 0.0
        for n in range(laps, 0, -1):
            ref = table.reference(soc, n)
            if soc < ref.pit_threshold:
                after = min(1.0, soc + ref.charge)
                total += pit_loss + curve.time_to_charge(soc, after)
                soc = after
            total += f.lap_time(ref.energy)
            soc -= f.energy_used(ref.energy)
        errors.append(total - predicted)
    print(f"{races} random races (seed {seed}): |replay - prediction| max {np.max(np.abs(errors)):.4f} s; "
          f"tables whose pit choice is not a threshold: {non_threshold}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--synthetic", action="store_true", help="use the synthetic test frontier")
    parser.add_argument("--laps", type=int, default=45)
    parser.add_argument("--soc", type=float, default=1.0)
    parser.add_argument("--reserve", type=float, default=0.05)
    parser.add_argument("--bounds", type=float, nargs=2, default=(0.03, 0.09))
    parser.add_argument("--pit-loss", type=float, default=None, help="default: the frontier's")
    parser.add_argument("--check", type=int, default=0, metavar="N",
                        help="also replay N random races against ζ's predictions")
    args = parser.parse_args()
    if args.check:
        random_check(args.check)

    if args.synthetic:
        frontier = synthetic_frontier()
    else:
        from lapmodel.frontier import load_frontier

        frontier = load_frontier()
    curve = ChargeCurve()
    pit_loss = frontier.pit_loss_s if args.pit_loss is None else args.pit_loss
    print(f"frontier {frontier.physics_hash[:12]}: {frontier.min_energy:.4f}..{frontier.flat_out_energy:.4f} "
          f"per lap, {frontier.lap_time(frontier.min_energy):.2f}..{frontier.flat_out_lap_time:.2f} s; "
          f"pit loss {pit_loss:.1f} s; bounds {tuple(args.bounds)}; reserve {args.reserve}")

    t0 = time.perf_counter()
    table = ZetaTable.build(frontier, curve, pit_loss, args.laps, tuple(args.bounds), args.reserve)
    build_s = time.perf_counter() - t0

    plan = table.plan(args.soc, args.laps)
    kwh = curve.capacity_kwh
    print(f"\n{args.laps} laps from SoC {args.soc:.3f}: {len(plan.pit_laps)} stop(s), "
          f"total {plan.total_time:.2f} s (ζ predicts {plan.predicted_time:.2f} s), "
          f"final SoC {plan.final_soc:.4f}")
    soc, stint_start = args.soc, 0
    stops = dict(zip(plan.pit_laps, plan.charges, strict=True))
    for k, e in enumerate(plan.budgets):
        if k in stops:
            c = stops[k]
            print(f"  stop at the start of lap {k + 1}: {soc:.4f} -> {soc + c:.4f} "
                  f"(+{c:.4f} = {c * kwh:.2f} kWh, {curve.time_to_charge(soc, soc + c):.1f} s at the charger)")
            soc += c
        soc -= e
        if k + 1 == args.laps or k + 1 in stops:
            b = np.array(plan.budgets[stint_start:k + 1])
            print(f"  laps {stint_start + 1}-{k + 1}: budget {b.min():.4f}..{b.max():.4f} "
                  f"(mean {b.mean():.4f} = {b.mean() * kwh:.2f} kWh/lap)")
            stint_start = k + 1
    print(f"  thresholds θ_n for n = 1..10: {np.round(table.threshold[1:11], 4).tolist()}")
    print(f"  threshold rule exact at every n: {bool(np.all(table.regret == 0.0))}")

    calls = 20000
    t0 = time.perf_counter()
    for i in range(calls):
        table.reference(0.3 + 0.5 * (i % 97) / 97, 1 + i % args.laps)
    ref_us = (time.perf_counter() - t0) / calls * 1e6
    base_us = _bellman_step_us(table, 0.5123, args.laps, calls // 10)
    print(f"\nbuild {build_s:.3f} s; reference() {ref_us:.2f} µs/call; one Bellman step at the "
          f"query {base_us:.2f} µs; ratio {base_us / ref_us:.1f}x")


if __name__ == "__main__":
    main()
