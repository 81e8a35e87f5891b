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
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from experiments.common import run


def process_alone(path: str) -> dict[str, float | int]:
    """The test rows' RMS error of the gap given the order, per part of the design."""
    from lapmodel.surrogate.dataset import EXTENSION_ID_OFFSET, build_domain, race_rows
    from lapmodel.surrogate.gp import fit_gp
    from lapmodel.surrogate.store import check_rows_match_build, read_rows
    from lapmodel.surrogate.train import order_labels, training_arrays

    table, meta = read_rows(path)
    check_rows_match_build(table, meta, path)
    table, _ = race_rows(table)
    domain = build_domain(meta["build"])
    lo, hi = (np.array([domain[k][j] for k in ("gap_s", "leader_energy", "follower_energy")]) for j in (0, 1))

    def scaled(x: np.ndarray) -> np.ndarray:
        return (x - 0.5 * (hi + lo)) / (0.5 * (hi - lo))

    _, x_tr, y_tr = training_arrays(table, "train")
    ids, x_te, y_te = training_arrays(table, "test")
    p_tr, p_te = order_labels(table, "train"), order_labels(table, "test")
    err = np.zeros(len(ids))
    for passed in (False, True):
        rows, test = p_tr == passed, p_te == passed
        process = fit_gp(scaled(x_tr[rows]), y_tr[rows, 1] - y_tr[rows, 0])
        err[test] = process.mean(scaled(x_te[test])) - (y_te[test, 1] - y_te[test, 0])
    ext = ids >= EXTENSION_ID_OFFSET
    out: dict[str, float | int] = {"n_train": len(x_tr), "n_test": len(ids), "n_test_extension": int(ext.sum())}
    for name, m in (("all", np.ones(len(ids), bool)), ("design", ~ext), ("extension", ext)):
        out[f"rmse_gap_given_order_{name}_s"] = float(np.sqrt(np.mean(err[m] ** 2))) if m.any() else float("nan")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="surrogate_process_alone", description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True, help="a Stackelberg dataset (Parquet)")
    args = ap.parse_args(argv)
    print(json.dumps(process_alone(args.dataset), indent=1))
    return 0


if __name__ == "__main__":
    run("surrogate_process_alone", main)
