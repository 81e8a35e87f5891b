"""The Gaussian process of each order's rows, evaluated alone: what a two-part regressor could reach.

For a Stackelberg dataset, fits per order at the line one process
(:func:`lapmodel.surrogate.gp.fit_gp`) of the gap's residual ``r_f - r_l`` (the follower's lap
residual minus the leader's: the gap change less the free-air difference) on the solved
training rows, inputs scaled to the build's domain, and prints its RMS error of the gap at the
line on the test rows with the exact order, over all of them, the design's and the
extension's (:func:`lapmodel.surrogate.dataset.extension_design`). The network of
``train-surrogate`` fits such processes' means; this is the figure it would reach if it
followed them exactly.

    python -m experiments.surrogate_process_alone --dataset experiments/results/stackelberg_dataset.parquet

With ``--tow-below S`` the order kept is split in two kinds, each with its own process: the
follower that ends within S seconds of its leader at the line (it kept the tow) and the one
that ends further back; each test row is scored on its own exact kind. That is the most a
regressor with a third branch could gain, before its classifier's mistakes.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from experiments.common import run
from lapmodel.errors import InputError


def process_alone(path: str, tow_below: float | None = None) -> dict[str, float | int]:
    """The test rows' RMS error of the gap given the order (and kind), per part of the design."""
    from lapmodel.surrogate.dataset import EXTENSION_ID_OFFSET, build_domain, race_rows
    from lapmodel.surrogate.gp import fit_gp
    from lapmodel.surrogate.store import check_rows_match_build, read_rows
    from lapmodel.surrogate.train import training_arrays

    table, meta = read_rows(path)
    check_rows_match_build(table, meta, path)
    table, _ = race_rows(table)
    domain = build_domain(meta["build"])
    lo, hi = (np.array([domain[k][j] for k in ("gap_s", "leader_energy", "follower_energy")]) for j in (0, 1))

    def scaled(x: np.ndarray) -> np.ndarray:
        return (x - 0.5 * (hi + lo)) / (0.5 * (hi - lo))

    _, x_tr, y_tr = training_arrays(table, "train")
    ids, x_te, y_te = training_arrays(table, "test")
    k_tr, k_te = kinds(table, "train", tow_below), kinds(table, "test", tow_below)
    err = np.zeros(len(ids))
    for kind in sorted(set(k_tr.tolist())):
        rows, test = k_tr == kind, k_te == kind
        process = fit_gp(scaled(x_tr[rows]), y_tr[rows, 1] - y_tr[rows, 0])
        err[test] = process.mean(scaled(x_te[test])) - (y_te[test, 1] - y_te[test, 0])
    ext = ids >= EXTENSION_ID_OFFSET
    out: dict[str, float | int] = {"n_train": len(x_tr), "n_test": len(ids), "n_test_extension": int(ext.sum())}
    for kind, name in enumerate(("passes", "stays", "stays_in_tow")):
        if np.any(k_tr == kind):
            out[f"n_train_{name}"], out[f"n_test_{name}"] = int(np.sum(k_tr == kind)), int(np.sum(k_te == kind))
            if np.any(k_te == kind):
                out[f"rmse_gap_{name}_s"] = float(np.sqrt(np.mean(err[k_te == kind] ** 2)))
    for name, m in (("all", np.ones(len(ids), bool)), ("design", ~ext), ("extension", ext)):
        out[f"rmse_gap_given_order_{name}_s"] = float(np.sqrt(np.mean(err[m] ** 2))) if m.any() else float("nan")
    return out


def kinds(table: object, split: str, tow_below: float | None) -> np.ndarray:
    """0 where the follower passes, 1 where it stays behind, 2 where it stays within
    ``tow_below`` seconds of its leader at the line (only with ``tow_below``), for the rows of
    :func:`lapmodel.surrogate.train.training_arrays`."""
    from lapmodel.surrogate.train import _kept, order_labels

    kind = np.where(order_labels(table, split), 0, 1)  # type: ignore[arg-type]
    if tow_below is not None:
        cols = table.to_pydict()  # type: ignore[attr-defined]
        gap = np.asarray(cols["gap_after_s"], dtype=float)[_kept(cols, split)]
        kind = np.where((kind == 1) & (gap < tow_below), 2, kind)
    return kind


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="surrogate_process_alone", description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True, help="a Stackelberg dataset (Parquet)")
    ap.add_argument("--tow-below", type=float, default=None,
                    help="split the order kept at this gap at the line (s): kept the tow, or dropped back")
    args = ap.parse_args(argv)
    if args.tow_below is not None and not args.tow_below > 0.0:
        raise InputError(f"--tow-below: must be a positive number of seconds, got {args.tow_below}")
    print(json.dumps(process_alone(args.dataset, args.tow_below), indent=1))
    return 0


if __name__ == "__main__":
    run("surrogate_process_alone", main)
