"""The race-level check of a lap model: every interacting lap of a few races, solved exactly.

Runs ``--races`` races of ``--scenario`` (seeds from the scenario's on) on the scenario's lap
model, takes every interacting car-lap's inputs (the gap at the line, the leader's and the
follower's budgets), and solves each exactly as the leader-follower lap (``lap_model =
"stackelberg"``: :class:`lapmodel.transition.NashLapModel`, cached on disk, the solves in
parallel). At those inputs it compares the lap model's prediction with the exact lap: the
order at the line, and the one-lap gap change.

    python -m experiments.stackelberg_race_check --races 5 --workers 2 --out experiments/results/race_check_constant

The default race (scenarios/stackelberg-check-constant-10.toml) keeps its two cars within the
interaction horizon on every lap; scenarios/stackelberg-check-10.toml is the same race with
the follower on gap targets (the lap model's inversion), where the cars part.

Resumable: solved laps stay in the cache (``--cache``, default the "stackelberg" lap model's
own), so a run picks up where one stopped; ``--max-solves`` bounds the solves of one run (the
laps still unsolved are counted as pending). Prints one JSON object; with ``--out``, writes it
with every lap's row (``race_check.json``) and a plot of predicted against exact and of both
against the gap, the exact laps by the kind of the leader's commitment (``race_check.png``).
``solve_wall_s`` is this run's solving; ``exact_solve_cpu_s`` the CPU time of all the exact laps
compared, from their cached rows. A lap whose exact solve fails is counted, never compared.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import time
from pathlib import Path
from typing import Any

from experiments.common import run
from lapmodel.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "stackelberg-check-constant-10.toml"
MAX_RACES = 1000


def interacting_laps(log: Any) -> list[tuple[float, float, float]]:
    """(gap at the line, leader's budget, follower's budget) of each interacting car-lap of a race log."""
    rows = log.lap_dicts()
    by_car_lap = {(r["car"], r["lap"]): r for r in rows}
    out = []
    for r in rows:
        if not r["interacting"] or r["leader"] is None:
            continue
        lead = by_car_lap[(r["leader"], r["lap"])]
        out.append((r["start_s"] - lead["start_s"], lead["budget"], r["budget"]))
    return out


@functools.cache
def _exact(scenario_path: str, cache: str | None) -> Any:
    """The exact Stackelberg lap model of the scenario (one per worker process)."""
    from lapmodel.frontier import load_frontier
    from racesim.lap_models import make_lap_model
    from racesim.scenario import load_scenario

    sc = load_scenario(scenario_path)
    sc = dataclasses.replace(sc, race=dataclasses.replace(sc.race, lap_model="stackelberg"))
    model = make_lap_model(sc, load_frontier(sc.race.track, sc.race.vehicle))
    if cache is not None:
        model.use_cache(cache)
    return model


def _solve(item: tuple[str, str | None, float, float, float]) -> tuple[float, float, float, str]:
    """Solve one lap into the cache; its inputs and "solved" or the failure."""
    from lapmodel.errors import SolveError

    path, cache, gap, e_l, e_f = item
    try:
        _exact(path, cache).lap(gap, e_l, e_f)
    except SolveError as exc:
        return gap, e_l, e_f, f"failed: {exc.status}"
    return gap, e_l, e_f, "solved"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="stackelberg_race_check", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--scenario", default=str(SCENARIO), help="the race (default scenarios/stackelberg-check-constant-10.toml)")
    p.add_argument("--races", type=int, default=5, help=f"races, seeds from the scenario's on (1..{MAX_RACES})")
    p.add_argument("--workers", type=int, default=1, help="parallel exact solves")
    p.add_argument("--cache", default=None, help="cache directory of the exact laps (default: the lap model's own)")
    p.add_argument("--max-solves", type=int, default=None, help="stop after this many exact solves")
    p.add_argument("--out", default=None, help="directory for race_check.json and race_check.png")
    args = p.parse_args(argv)
    if not 1 <= args.races <= MAX_RACES:
        raise InputError(f"--races: must be 1..{MAX_RACES}, got {args.races}")
    if args.workers < 1:
        raise InputError(f"--workers: must be >= 1, got {args.workers}")
    if args.max_solves is not None and args.max_solves < 0:
        raise InputError(f"--max-solves: must be >= 0, got {args.max_solves}")
    from lapmodel.files import check_out_dir
    from racesim.parallel import make_executor
    from racesim.race import Race, make_strategies, prepare
    from racesim.scenario import load_scenario

    out_dir = check_out_dir(args.out, "--out") if args.out is not None else None
    sc = load_scenario(args.scenario)
    if sc.race.lap_model in ("free", "stackelberg"):
        raise InputError(f"{args.scenario}: race.lap_model: {sc.race.lap_model!r} has nothing to check against "
                         "the exact lap; use a learnt lap model")
    exact = _exact(str(args.scenario), args.cache)  # refuses a cache of other physics
    setup = prepare(sc)
    model = setup.info.lap_model
    laps = [lap for i in range(args.races)
            for lap in interacting_laps(Race(setup, make_strategies(sc), seed=sc.race.seed + i).run())]
    d = exact.decimals
    keys = sorted({(round(max(g, exact.gap_min), d[0]), round(e_l, d[1]), round(e_f, d[2]))
                   for g, e_l, e_f in laps if g <= exact.gap_max})
    pending = [k for k in keys if not exact.cache_path(*k).is_file()]
    todo = pending if args.max_solves is None else pending[:args.max_solves]
    t0 = time.perf_counter()
    with make_executor(args.workers) as ex:
        for n, (g, e_l, e_f, status) in enumerate(
                ex.as_completed(_solve, [(str(args.scenario), args.cache, *k) for k in todo]), 1):
            print(f"[{n}/{len(todo)}] gap {g:.3f} budgets {e_l:.4f} / {e_f:.4f}: {status}, "
                  f"{time.perf_counter() - t0:.0f} s", flush=True)
    wall = time.perf_counter() - t0
    rows = [_compare(model, exact, *lap) for lap in laps]
    report = _summary(rows, args, len(keys), len(pending) - len(todo), wall)
    print(json.dumps(report, indent=1))
    if out_dir is not None:
        from lapmodel.files import write_text

        write_text(json.dumps({**report, "laps": rows}, indent=1) + "\n", out_dir / "race_check.json")
        _plot(rows, out_dir / "race_check.png")
    return 0


def _compare(model: Any, exact: Any, gap: float, e_l: float, e_f: float) -> dict[str, Any]:
    """One lap: the lap model's prediction and, where solved, the exact lap."""
    from lapmodel.errors import SolveError

    pred = model.lap(gap, e_l, e_f)
    row: dict[str, Any] = {"gap_s": gap, "leader_energy": e_l, "follower_energy": e_f,
                           "predicted_gap_change_s": pred.gap_after - gap, "predicted_pass": pred.gap_after < 0,
                           "clamped": pred.clamped, "status": "pending"}
    d = exact.decimals
    key = (round(max(gap, exact.gap_min), d[0]), round(e_l, d[1]), round(e_f, d[2]))
    if gap > exact.gap_max or exact.cache_path(*key).is_file():
        try:
            out = exact.lap(gap, e_l, e_f)
        except SolveError as exc:
            row["status"] = f"failed: {exc.status}"
        else:
            row.update({"status": "solved", "exact_gap_change_s": out.gap_after - gap,
                        "exact_pass": out.gap_after < 0, **_cached(exact, key)})
    return row


def _cached(exact: Any, key: tuple[float, float, float]) -> dict[str, Any]:
    """From the exact lap's cached row: the kind of the leader's commitment ("single-car", or
    the robust commitment's origin) and the solve's CPU time; nothing beyond the interaction
    horizon (no solve)."""
    path = exact.cache_path(*key)
    if not path.is_file():
        return {}
    row = json.loads(path.read_text())
    return {"exact_input": list(key), "exact_commitment": row.get("commitment"),
            "exact_solve_cpu_s": row.get("solve_cpu_s")}


def _summary(rows: list[dict[str, Any]], args: argparse.Namespace, unique: int, pending: int,
             wall: float) -> dict[str, Any]:
    import numpy as np

    done = [r for r in rows if r["status"] == "solved"]
    err = np.array([r["predicted_gap_change_s"] - r["exact_gap_change_s"] for r in done])
    agree = [r["predicted_pass"] == r["exact_pass"] for r in done]
    return {"scenario": str(args.scenario), "races": args.races, "interacting_laps": len(rows),
            "unique_inputs": unique, "compared": len(done), "pending_inputs": pending,
            "failed_laps": sum(r["status"].startswith("failed") for r in rows),
            "clamped_laps": sum(bool(r["clamped"]) for r in rows),
            "exact_passes": sum(bool(r["exact_pass"]) for r in done),
            "order_agreement": float(np.mean(agree)) if done else None,
            "mean_abs_gap_change_error_s": float(np.mean(np.abs(err))) if done else None,
            "mean_gap_change_error_s": float(np.mean(err)) if done else None,
            "solve_wall_s": wall,
            # over the distinct inputs compared, from the cache: what the exact laps cost, whichever run solved them
            "exact_solve_cpu_s": sum({tuple(r["exact_input"]): r["exact_solve_cpu_s"] or 0.0
                                      for r in done if "exact_input" in r}.values())}


def _plot(rows: list[dict[str, Any]], path: Path) -> None:
    """Predicted against exact (left); both against the gap at the line, the exact laps by the
    kind of the leader's commitment (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lapmodel.files import write_via

    done = [r for r in rows if r["status"] == "solved"]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11.5, 4.8), constrained_layout=True)
    for agree, colour, label in ((True, "tab:blue", "order agrees"), (False, "tab:red", "order differs")):
        pts = [r for r in done if (r["predicted_pass"] == r["exact_pass"]) == agree]
        ax.scatter([r["exact_gap_change_s"] for r in pts], [r["predicted_gap_change_s"] for r in pts],
                   s=22, c=colour, label=f"{label} ({len(pts)})", alpha=0.8)
    values = [v for r in done for v in (r["exact_gap_change_s"], r["predicted_gap_change_s"])] or [-1.0, 1.0]
    lo, hi = min(values) - 0.1, max(values) + 0.1
    ax.plot([lo, hi], [lo, hi], color="0.5", lw=1, ls="--", label="predicted = exact")
    ax.set(xlabel="exact one-lap gap change (s)", ylabel="predicted one-lap gap change (s)",
           title=f"Interacting laps of the race, solved exactly ({len(done)} of {len(rows)})")
    ax.legend(loc="upper left", frameon=False)
    ax.grid(alpha=0.3)
    by_gap = sorted(rows, key=lambda r: r["gap_s"])
    bx.plot([r["gap_s"] for r in by_gap], [r["predicted_gap_change_s"] for r in by_gap], color="0.3", lw=1.5,
            marker=".", label="surrogate")
    single = [r for r in done if r.get("exact_commitment") == "single-car"]
    robust = [r for r in done if r.get("exact_commitment") not in (None, "single-car")]
    for pts, colour, label in ((single, "tab:orange", "exact: the leader commits to its single-car lap"),
                               (robust, "tab:green", "exact: a robust commitment")):
        bx.scatter([r["gap_s"] for r in pts], [r["exact_gap_change_s"] for r in pts], s=26, c=colour,
                   label=f"{label} ({len(pts)})", alpha=0.85, zorder=3)
    bx.set(xlabel="gap at the line at the lap's start (s)", ylabel="one-lap gap change (s)",
           title="Against the gap at the line, by the leader's commitment")
    bx.legend(loc="lower left", frameon=False, fontsize=8.5)
    bx.grid(alpha=0.3)
    write_via(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))
    plt.close(fig)


if __name__ == "__main__":
    run("stackelberg_race_check", main)
