"""How the surrogate's held-out error falls with the size of the training design.

The training design is a scrambled Sobol sequence whose prefix is the same for any sample
count (``lapmodel/surrogate/dataset.py``), so the first N training samples of a dataset are the design
a build of N samples would have made. For each N of ``--sizes`` this trains the surrogate on
them (the shipped settings of ``racesim lapmodel train-surrogate``: ``TrainConfig()`` with the
monotonicity penalty) and validates it on the dataset's whole independent test design, the
keys of ``racesim lapmodel validate``. The baseline is the free-air model's error on the same
test rows.

    python -m experiments.surrogate_learning_curve --dataset lapmodel/data/datasets/zandvoort_inmotion_follower.parquet \
        --sizes 80 160 320

Prints one JSON line per size and a last line with the slope of log(far RMSE) against
log(N), and the smallest N that reached the 0.05 s target or, if none did, the N at which
that trend would.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

from experiments.common import run

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

TARGET_FAR_S = 0.05
KEYS = ("n_train", "n_test", "heldout_rmse_gap_s", "heldout_rmse_gap_far_s", "overtake_accuracy",
        "heldout_mae_lap_time_s", "free_air_rmse_gap_s")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", default=None, help="dataset Parquet file (default: the shipped one)")
    ap.add_argument("--sizes", type=int, nargs="+", required=True, help="training-design prefixes N")
    ap.add_argument("--restarts", type=int, default=None, help="fits per size (default: TrainConfig's)")
    ap.add_argument("--epochs", type=int, default=None, help="epochs per fit (default: TrainConfig's)")
    args = ap.parse_args(argv)
    if min(args.sizes) < 8 or any(v is not None and v < 1 for v in (args.restarts, args.epochs)):
        print("surrogate_learning_curve: --sizes must be >= 8, --restarts and --epochs >= 1", file=sys.stderr)
        return 2

    import dataclasses

    import numpy as np
    import pyarrow.compute as pc

    from lapmodel.errors import RacesimError
    from lapmodel.frontier import load_frontier
    from lapmodel.surrogate.check import validation_report
    from lapmodel.surrogate.dataset import TEST_ID_OFFSET, build_domain
    from lapmodel.surrogate.store import read_rows
    from lapmodel.surrogate.train import TrainConfig, train_surrogate
    from racesim.commands.lapmodel import dataset_path

    path = dataset_path(args.dataset)
    try:
        table, meta = read_rows(path)
    except RacesimError as exc:
        print(f"surrogate_learning_curve: {exc}", file=sys.stderr)
        return 2
    design = build_domain(meta["build"])
    have = int(pc.max(pc.filter(table["sample_id"], pc.less(table["sample_id"], TEST_ID_OFFSET))).as_py()) + 1
    if max(args.sizes) > have:
        print(f"surrogate_learning_curve: --sizes: {path} holds {have} training samples, asked {max(args.sizes)}",
              file=sys.stderr)
        return 2
    build = meta["build"]
    lap_time = load_frontier(build["track"], build["vehicle"]).lap_times_at
    changes = {k: v for k, v in (("restarts", args.restarts), ("epochs", args.epochs)) if v is not None}
    config = dataclasses.replace(TrainConfig(), **changes)
    points = []
    for n in sorted(args.sizes):
        ids = table["sample_id"]
        keep = pc.or_(pc.less(ids, n), pc.equal(table["split"], "test"))  # the design's first n, every test row
        subset = table.filter(keep)
        t0 = time.perf_counter()
        surrogate, _ = train_surrogate(subset, design, config, {}, lap_time=lap_time)
        report = validation_report(surrogate, subset)
        row = {"design_samples": n, **{k: report[k] for k in KEYS}, "train_s": round(time.perf_counter() - t0, 1)}
        points.append((n, report["heldout_rmse_gap_far_s"]))
        print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()}), flush=True)
    if len(points) >= 2:
        logn = np.log([p[0] for p in points])
        loge = np.log([p[1] for p in points])
        slope = float(np.polyfit(logn, loge, 1)[0])
        reached = [n for n, far in points if far <= TARGET_FAR_S]
        n_target = float("nan")
        if not reached:
            n_target = (math.exp(logn[-1] + (math.log(TARGET_FAR_S) - loge[-1]) / slope)
                        if slope < 0 else float("inf"))
        print(json.dumps({"slope_log_far_rmse_per_log_n": round(slope, 3),
                          "far_rmse_0.05_s_reached_at": reached[0] if reached else None,
                          "n_for_far_rmse_0.05_s_on_this_trend": (float(f"{n_target:.3g}")
                                                                  if math.isfinite(n_target) else None)}))
    return 0


if __name__ == "__main__":
    run("surrogate_learning_curve", main)
