"""Validation of the lap surrogate against the exact solves it never saw.

Every figure compares like with like: the surrogate's residuals are added to the
*dataset's* free-air laps (the same grid as the exact solves), so the error is the
surrogate's alone. The keys are those of ``racesim lapmodel validate --json``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa

from lapmodel.surrogate.model import Surrogate

if TYPE_CHECKING:
    from lapmodel.transition import SurrogateLapModel

FAR_FROM_PASS_S = 0.3
"""A test sample is "far" from the overtake boundary when its exact gap at the next line is
at least this far from zero (two t_min of the collision ellipse): the pass-or-not step sits
at 0 and a smooth model cannot be sharp there."""


def predict_rows(s: Surrogate, table: pa.Table, order: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Predicted outcomes of each row, on the rows' own free-air laps (clamped like the race).

    With ``order`` (bool per row, the follower passes), a surrogate in two parts answers on
    that order's branch instead of the one its classifier picks.
    """
    cols = table.to_pydict()
    x = np.column_stack([np.asarray(cols[k], float) for k in ("gap_s", "leader_energy", "follower_energy")])
    xc = np.clip(x, s.x_lo, s.x_hi)
    if order is not None and s.two_part:
        both = s.branches(xc)
        r = np.where(np.asarray(order)[:, None], both[:, 4:], both[:, :4])
    else:
        r = s.residuals(xc)
    t_l = np.asarray(cols["free_lap_time_leader_s"], float) + r[:, 0]
    t_f = np.asarray(cols["free_lap_time_follower_s"], float) + r[:, 1]
    return {"lap_time_leader_s": t_l, "lap_time_follower_s": t_f,
            "energy_used_leader": np.asarray(cols["free_energy_used_leader"], float) + r[:, 2],
            "energy_used_follower": np.asarray(cols["free_energy_used_follower"], float) + r[:, 3],
            "gap_after_s": x[:, 0] + t_f - t_l}


def repeat_noise(table: pa.Table) -> tuple[float, int]:
    """RMS over repeated samples of the spread (std, ddof 1) of the exact end gap, and the count.

    Only samples whose every solve is "solved" count; NaN when there are none.
    """
    cols = table.to_pydict()
    by_id: dict[int, list[float]] = {}
    bad: set[int] = set()
    for sid, status, gap in zip(cols["sample_id"], cols["status"], cols["gap_after_s"], strict=True):
        if status != "solved":
            bad.add(sid)
        by_id.setdefault(sid, []).append(gap)
    spreads = [np.std(v, ddof=1) for sid, v in by_id.items() if len(v) > 1 and sid not in bad]
    if not spreads:
        return float("nan"), 0
    return float(np.sqrt(np.mean(np.square(spreads)))), len(spreads)


def monotone_violations(gap_changes: Callable[[float, float], tuple[np.ndarray, np.ndarray]], gaps: np.ndarray, leader_energies: np.ndarray, tol: float = 1e-9) -> int:
    """Grid points where the raw predicted gap change rises with the follower's budget.

    Args:
        gap_changes: ``(gap, leader_energy) -> (budgets, gap change)``, e.g.
            :meth:`lapmodel.transition.SurrogateLapModel.gap_changes` (before enforcement).
        gaps, leader_energies: the grid.
        tol: rise (s) that counts as a violation.
    """
    count = 0
    for g in gaps:
        for e in leader_energies:
            _, change = gap_changes(float(g), float(e))
            count += int(np.sum(np.diff(change) > tol))
    return count


def grid_inversion(gap_changes: Callable[[float, float], tuple[np.ndarray, np.ndarray]], gap: float,
                   leader_energy: float, gap_change: float) -> tuple[float, bool]:
    """The follower's budget for ``gap_change`` by the candidate grid: the reference of the
    root-find in :meth:`lapmodel.transition.SurrogateLapModel.follower_energy_for`.

    The predicted change at every candidate budget, forced to fall (a running minimum), then
    interpolated; targets beyond the ends clamp to them and are flagged.
    """
    cand, change = gap_changes(gap, leader_energy)
    change = np.minimum.accumulate(change)
    if gap_change >= change[0]:
        return float(cand[0]), gap_change > change[0]
    if gap_change <= change[-1]:
        return float(cand[-1]), gap_change < change[-1]
    return float(np.interp(-gap_change, -change, cand)), False


def inversion_check(model: SurrogateLapModel, gaps: np.ndarray, leader_energies: np.ndarray,
                    budgets: int = 401) -> dict[str, float | int]:
    """The root-find against the grid inversion and the exact root of the prediction.

    At each (gap, leader budget) the targets are the predicted changes at ``budgets``
    follower budgets across the domain, so where the prediction falls strictly the budget
    itself is the exact root. Returns the largest differences (battery fraction) of the
    root-find and of the grid (97 candidates) from those roots, the largest difference
    between the two, and ``worse_than_grid``: targets where the root-find is more than 1e-4
    from the grid and further than it from the root (0 when the root-find is as good).
    """
    from lapmodel.transition import SurrogateLapModel

    sweep = SurrogateLapModel(model.free.frontier, model.surrogate, candidates=budgets)
    grid = SurrogateLapModel(model.free.frontier, model.surrogate)
    out = {"targets": 0, "max_root_find_vs_root": 0.0, "max_grid_vs_root": 0.0, "max_root_find_vs_grid": 0.0,
           "worse_than_grid": 0, "non_monotone_skipped": 0}
    for g in gaps:
        for e_l in leader_energies:
            roots, change = sweep.gap_changes(float(g), float(e_l))
            strict = np.concatenate([[True], np.diff(change) < 0.0]) & np.concatenate([np.diff(change) < 0.0, [True]])
            for root, target, ok in zip(roots, change, strict, strict=True):
                if not ok:  # a flat or rising stretch: the root is not unique
                    out["non_monotone_skipped"] += 1
                    continue
                e, _ = model.follower_energy_for(float(g), float(e_l), float(target))
                e_grid, _ = grid_inversion(grid.gap_changes, float(g), float(e_l), float(target))
                d_new, d_grid, d = abs(e - root), abs(e_grid - root), abs(e - e_grid)
                out["targets"] += 1
                out["max_root_find_vs_root"] = max(out["max_root_find_vs_root"], float(d_new))
                out["max_grid_vs_root"] = max(out["max_grid_vs_root"], float(d_grid))
                out["max_root_find_vs_grid"] = max(out["max_root_find_vs_grid"], float(d))
                out["worse_than_grid"] += int(d > 1e-4 and d_new > d_grid)
    return out


def exact_order(table: pa.Table) -> np.ndarray:
    """Whether each row's order at the line changed: ``order_change``, or the gap's sign."""
    if "order_change" in table.column_names:
        return np.asarray(table["order_change"].to_pylist(), dtype=bool)
    return np.asarray(table["gap_after_s"].to_pylist(), dtype=float) < 0.0


def order_figures(s: Surrogate, test: pa.Table, pred_gap: np.ndarray) -> dict[str, float | int]:
    """How well the order at the line is predicted on the test rows: accuracy, balanced
    accuracy (the mean of each order's recall, over the orders the rows hold), the count of
    rows whose order changes, and the gap's error with the regressor on the exact order's
    branch (the regression alone, apart from the classifier's mistakes)."""
    exact = exact_order(test)
    if s.two_part:
        x = np.column_stack([np.asarray(test[k].to_pylist(), float) for k in ("gap_s", "leader_energy", "follower_energy")])
        pred = s.passes(np.clip(x, s.x_lo, s.x_hi))
    else:
        pred = pred_gap < 0.0
    recalls = [float(np.mean(pred[exact == k] == k)) for k in (False, True) if np.any(exact == k)]
    given = predict_rows(s, test, order=exact)["gap_after_s"] - np.asarray(test["gap_after_s"].to_pylist(), float)
    return {"order_accuracy": float(np.mean(pred == exact)),
            "order_balanced_accuracy": float(np.mean(recalls)),
            "n_test_order_change": int(exact.sum()),
            "heldout_rmse_gap_given_order_s": float(np.sqrt(np.mean(given**2)))}


def validation_report(s: Surrogate, table: pa.Table) -> dict[str, float | int | str]:
    """The held-out figures on the test design, and the dataset's counts."""
    cols = table.to_pydict()
    status, split, rep = cols["status"], cols["split"], cols["repeat"]
    test_idx = [i for i in range(table.num_rows) if status[i] == "solved" and split[i] == "test" and rep[i] == 0]
    train_n = sum(1 for i in range(table.num_rows) if status[i] == "solved" and split[i] == "train" and rep[i] == 0)
    test = table.take(pa.array(test_idx, type=pa.int64()))
    noise, n_rep = repeat_noise(table)
    out: dict[str, float | int | str] = {
        "method": str(s.meta.get("method", "ibr")), "two_part": s.two_part, "n_train": train_n, "n_test": len(test_idx),
        "n_failed": sum(1 for v in status if v != "solved"), "n_rows": table.num_rows,
        "repeat_solve_noise_s": noise, "n_repeated": n_rep,
    }
    if not test_idx:
        return out
    pred = predict_rows(s, test)
    exact = {k: np.asarray(test[k].to_pylist(), float) for k in pred}
    err_gap = pred["gap_after_s"] - exact["gap_after_s"]
    far = np.abs(exact["gap_after_s"]) >= FAR_FROM_PASS_S
    out.update({
        "heldout_rmse_gap_s": float(np.sqrt(np.mean(err_gap**2))),
        "heldout_rmse_gap_far_s": float(np.sqrt(np.mean(err_gap[far] ** 2))) if far.any() else float("nan"),
        "n_test_far": int(far.sum()),
        "overtake_accuracy": float(np.mean((pred["gap_after_s"] < 0) == (exact["gap_after_s"] < 0))),
        "heldout_mae_lap_time_s": float(np.mean(np.abs(np.concatenate(
            [pred[k] - exact[k] for k in ("lap_time_leader_s", "lap_time_follower_s")])))),
        "heldout_mae_energy": float(np.mean(np.abs(np.concatenate(
            [pred[k] - exact[k] for k in ("energy_used_leader", "energy_used_follower")])))),
        "free_air_rmse_gap_s": float(np.sqrt(np.mean(
            (np.asarray(test["free_lap_time_follower_s"].to_pylist()) - np.asarray(test["free_lap_time_leader_s"].to_pylist())
             + np.asarray(test["gap_s"].to_pylist()) - exact["gap_after_s"]) ** 2))),
        **order_figures(s, test, pred["gap_after_s"]),
    })
    return out


# (key, ">=" or "<=", the bound, whether the bound is raised to twice the re-solves' spread)
ACCURACY_TARGETS: tuple[tuple[str, str, float, bool], ...] = (
    ("n_test", ">=", 80, False),
    ("order_accuracy", ">=", 0.95, False),
    ("order_balanced_accuracy", ">=", 0.9, False),
    ("n_test_order_change", ">=", 20, False),
    ("heldout_rmse_gap_given_order_s", "<=", 0.15, True),
    ("heldout_mae_lap_time_s", "<=", 0.1, True),
    ("monotone_violations", "<=", 0, False),
)
"""The accuracy a surrogate of the lap is held to (docs/surrogate.md, "Status here"). An error
cannot be asked to fall below what the exact solves themselves spread by: a bound so marked is
max(bound, 2 x ``repeat_solve_noise_s``)."""


def target_checks(report: dict) -> dict[str, dict[str, float | str | bool]]:
    """Each target of :data:`ACCURACY_TARGETS` the report holds: its bound and whether it is met."""
    noise = report.get("repeat_solve_noise_s", float("nan"))
    out: dict[str, dict[str, float | str | bool]] = {}
    for key, sense, bound, by_noise in ACCURACY_TARGETS:
        value = report.get(key)
        if not isinstance(value, int | float):
            continue
        if by_noise and noise == noise:  # NaN: nothing was solved twice, the bound stands
            bound = max(bound, 2.0 * noise)
        met = value >= bound if sense == ">=" else value <= bound
        out[key] = {"bound": float(bound), "sense": sense, "met": bool(met)}
    return out
