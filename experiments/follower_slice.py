"""The follower's answer along a line of budgets: why the surrogate's error stays near 1 s.

The surrogate is asked for 0.05 s away from the overtake boundary. This script looks at
the function it learns. At one gap and one leader budget it solves, for each follower budget
of a line, (a) the dataset's own label (``lapmodel.surrogate.dataset.NashSolve`` with the shipped
build's settings: one start, ``--method follower``, max_iter 300) and (b) the best of the
five starts of ``lapmodel.nash.follower.solve_response`` (a better answer to the same leader lap),
and prints the end gap of each beside the free-air prediction and the shipped surrogate's.

If the answer were a smooth function of the budget away from gap 0, the labels along the line
would change about as fast as the free-air line does. Where they jump between neighbours
(the follower switches from sitting in the tow and passing at the line to passing early and
pulling away), no smooth model can be within 0.05 s near the jump, and each such jump spreads
error over the samples around it.

    python -m experiments.follower_slice --gap 0.5 --leader-energy 0.05 --points 12 --workers 2 \
        --plot docs/images/follower-slice.png

Prints one JSON line per budget and a summary: the largest jump of the label between
neighbouring budgets, how often the best answer's objective rises with more budget (it
cannot at a global optimum), and the RMS error of the surrogate along the line. With
``--continuation`` a second, sequential pass sweeps the budgets upwards and adds the answer
at the previous budget to the five starts (a continuation), and reports the same for it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

from experiments.common import run

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

MAX_ITER = 300
"""The shipped build's IPOPT limit (its build record: ``nash_overrides = {max_iter: 300}``)."""


def _solve_point(item: tuple[float, float, float]) -> dict:
    """Label and best-of-five answer at one (gap, leader budget, follower budget)."""
    from lapmodel.errors import RacesimError
    from lapmodel.nash.follower import solve_response
    from lapmodel.surrogate.dataset import NashSolve, Task, built_game

    gap, e_l, e_f = item
    label = NashSolve(method="follower", nash_overrides=(("max_iter", MAX_ITER),))(
        Task(0, 0, "slice", gap, e_l, e_f))
    out = {"follower_energy": e_f, "label_status": label["status"],
           "label_gap_after_s": label["gap_after_s"], "free_gap_after_s": gap
           + label["free_lap_time_follower_s"] - label["free_lap_time_leader_s"],
           "label_time_s": label["solve_time_s"]}
    track, vehicle, built = built_game("zandvoort", "inmotion", 20.0)
    t0 = time.perf_counter()
    try:
        sol, found = solve_response(track, vehicle, gap, e_l, e_f, 0, built=built,
                                    options=built.params.nash_options(max_iter=MAX_ITER))
        out.update(best_gap_after_s=sol.gap_end_s, best_objective_s=found["best"],
                   free_gap_after_s=sol.free_air_gap_end_s)
    except RacesimError as exc:
        out.update(best_gap_after_s=float("nan"), best_error=str(exc)[:200])
    out["best_time_s"] = time.perf_counter() - t0
    return out


def _continuation(gap: float, e_l: float, budgets) -> list[dict]:
    """The best of five starts plus the answer at the previous (smaller) budget, swept upwards.

    The previous answer is feasible at the next budget (more energy, same leader), so a warm
    start from it (primal point and multipliers) should keep or improve the objective: this
    pass asks whether labels made that way are monotone along the follower's budget.
    """
    from lapmodel.errors import RacesimError
    from lapmodel.nash.follower import solve_response
    from lapmodel.surrogate.dataset import built_game

    track, vehicle, built = built_game("zandvoort", "inmotion", 20.0)
    options = built.params.nash_options(max_iter=MAX_ITER)
    out, previous = [], None
    for e_f in budgets:
        extra = {} if previous is None else {"previous_budget": previous}
        try:
            sol, found = solve_response(track, vehicle, gap, e_l, float(e_f), 0, built=built, options=options,
                                        extra_starts=extra)
        except RacesimError as exc:
            out.append({"cont_gap_after_s": float("nan"), "cont_error": str(exc)[:200]})
            continue
        previous = sol.nash.points[1]   # with its multipliers: a warm start
        tried = {k: v for k, v in found.items() if k != "best" and v is not None}
        out.append({"cont_gap_after_s": sol.gap_end_s, "cont_objective_s": found["best"],
                    "cont_from": min(tried, key=tried.get) if tried else None})
    return out


def _rises(values) -> int:
    """Steps along the line where a lap-time-equivalent objective rises by more than 1 ms."""
    import numpy as np

    v = np.asarray(values, dtype=float)
    return int(np.sum(np.diff(v) > 1e-3))


def _check(args: argparse.Namespace) -> str | None:
    """The first bad argument, as the message to print (None when all are good)."""
    from lapmodel.surrogate.dataset import Design

    (g_lo, g_hi), (e_lo, e_hi) = Design().gap_s, Design().leader_energy
    if not (math.isfinite(args.gap) and g_lo <= args.gap <= g_hi):
        return f"--gap: the follower's gap must be in the design's {g_lo}..{g_hi} s, got {args.gap}"
    if not (math.isfinite(args.leader_energy) and e_lo <= args.leader_energy <= e_hi):
        return f"--leader-energy: must be in the design's {e_lo}..{e_hi}, got {args.leader_energy}"
    if not (math.isfinite(args.dt_lo) and math.isfinite(args.dt_hi) and args.dt_lo < args.dt_hi):
        return f"--dt: need lo < hi, got {args.dt_lo} {args.dt_hi}"
    if args.points < 2:
        return f"--points: must be >= 2, got {args.points}"
    if args.workers < 1:
        return f"--workers: must be >= 1, got {args.workers}"
    return None


def _rounded(row: dict) -> dict:
    """``row`` with its floats to 4 decimals, for printing."""
    return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gap", type=float, default=0.5, help="follower's gap behind the leader at the line, s")
    ap.add_argument("--leader-energy", type=float, default=0.05, help="leader's budget, fraction")
    ap.add_argument("--dt", type=float, nargs=2, default=(-4.0, 3.0), metavar=("LO", "HI"), dest="dt_range",
                    help="free-air lap-time difference follower minus leader covered by the line, s "
                         "(the design's band by default)")
    ap.add_argument("--points", type=int, default=12, help="follower budgets on the line")
    ap.add_argument("--workers", type=int, default=2, help="parallel solves")
    ap.add_argument("--continuation", action="store_true",
                    help="also sweep the budgets upwards, each answer started from the previous one "
                         "too (sequential, one core)")
    ap.add_argument("--plot", default=None, help="PNG of the end gap along the line")
    args = ap.parse_args(argv)
    args.dt_lo, args.dt_hi = args.dt_range
    problem = _check(args)
    if problem:
        print(f"follower_slice: {problem}", file=sys.stderr)
        return 2

    import numpy as np

    from lapmodel.frontier import load_frontier
    from lapmodel.surrogate.dataset import Design, budget_for_dt
    from lapmodel.surrogate.model import load_surrogate
    from lapmodel.track.circuit import load_track
    from lapmodel.vehicle import load_vehicle
    from racesim.parallel import make_executor

    frontier = load_frontier(load_track("zandvoort", 20.0), load_vehicle("inmotion"), 20.0)
    dts = np.linspace(args.dt_hi, args.dt_lo, args.points)   # budgets rising
    e_l = np.full(args.points, args.leader_energy)
    budgets = budget_for_dt(frontier.lap_times_at, e_l, dts, *Design().follower_energy)
    rows = []
    with make_executor(args.workers) as ex:
        for row in ex.map(_solve_point, [(args.gap, args.leader_energy, float(e)) for e in budgets]):
            rows.append(row)
            print(json.dumps(_rounded(row)), flush=True)

    if args.continuation:
        for row, cont in zip(rows, _continuation(args.gap, args.leader_energy, budgets), strict=True):
            row.update(cont)
            print(json.dumps(_rounded({"follower_energy": row["follower_energy"], **cont})), flush=True)

    s = load_surrogate()
    x = np.column_stack([np.full(len(rows), args.gap), e_l, [r["follower_energy"] for r in rows]])
    r = s.residuals(np.clip(x, s.x_lo, s.x_hi))
    free = np.array([r_["free_gap_after_s"] for r_ in rows])
    pred = free + r[:, 1] - r[:, 0]
    label = np.array([row["label_gap_after_s"] for row in rows])
    best = np.array([row["best_gap_after_s"] for row in rows])
    ok = np.isfinite(label)
    steps = np.abs(np.diff(label))
    free_steps = np.abs(np.diff(free))
    summary = {
        "gap_s": args.gap, "leader_energy": args.leader_energy, "points": args.points,
        "labels_solved": int(ok.sum()),
        "largest_label_jump_s": float(np.nanmax(steps)) if np.isfinite(steps).any() else float("nan"),
        "free_air_step_s": float(np.median(free_steps)),
        "label_vs_best_max_s": float(np.nanmax(np.abs(label - best))),
        "surrogate_rmse_vs_label_s": float(np.sqrt(np.nanmean((pred - label) ** 2))),
        "surrogate_rmse_vs_best_s": float(np.sqrt(np.nanmean((pred - best) ** 2))),
        "best_objective_rises": _rises([row.get("best_objective_s", np.nan) for row in rows]),
    }
    cont = np.array([row.get("cont_gap_after_s", np.nan) for row in rows]) if args.continuation else None
    if cont is not None:
        summary.update({
            "continuation_objective_rises": _rises([row.get("cont_objective_s", np.nan) for row in rows]),
            "continuation_largest_jump_s": float(np.nanmax(np.abs(np.diff(cont)))),
            "continuation_gap_rises_s": float(np.nansum(np.maximum(np.diff(cont), 0.0))),
            "surrogate_rmse_vs_continuation_s": float(np.sqrt(np.nanmean((pred - cont) ** 2))),
        })
    print(json.dumps(_rounded(summary)))
    if args.plot:
        _plot(args, budgets, label, best, cont, s, frontier)
    return 0


def _plot(args, budgets, label, best, cont, s, frontier) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from lapmodel.surrogate.plots import save_png

    fine = np.linspace(budgets[0], budgets[-1], 200)
    x = np.column_stack([np.full(fine.size, args.gap), np.full(fine.size, args.leader_energy), fine])
    r = s.residuals(np.clip(x, s.x_lo, s.x_hi))
    t_l = frontier.lap_time(args.leader_energy)
    free_fine = args.gap + frontier.lap_times_at(fine) - t_l
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.plot(100 * fine, free_fine, color="0.6", ls="--", label="free air (no interaction)")
    ax.plot(100 * fine, free_fine + r[:, 1] - r[:, 0], color="C0", label="shipped surrogate")
    ax.plot(100 * budgets, label, "o", color="C3", label="dataset label (one start)")
    ax.plot(100 * budgets, best, "x", color="k", ms=8, label="best of five starts")
    if cont is not None:
        ax.plot(100 * budgets, cont, "s", mfc="none", color="C2", ms=9,
                label="best of five and the previous budget's answer")
    ax.axhline(0.0, color="0.3", lw=0.6)
    ax.set_xlabel("follower's budget (% of battery)")
    ax.set_ylabel("follower's gap at the next line (s)")
    ax.set_title(f"follower {args.gap:g} s behind a leader at {100 * args.leader_energy:g} %")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, Path(args.plot))


if __name__ == "__main__":
    run("follower_slice", main)
