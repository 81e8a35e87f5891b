"""The two-part surrogate trained on a Stackelberg dataset under changed training settings.

Trains :func:`lapmodel.surrogate.train.train_two_part` with the defaults of
:class:`lapmodel.surrogate.train.TrainConfig` except the settings given (``--set
name=value``, repeatable; e.g. ``restarts=1 side_weight=0``), and prints the held-out figures
of ``racesim lapmodel validate`` on the same file: over all test rows, and over the
extension's (:func:`lapmodel.surrogate.dataset.extension_design`). One line of JSON a run.

    python -m experiments.surrogate_settings --dataset experiments/results/stackelberg_dataset.parquet \\
        --set restarts=1 --set side_weight=0
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

from experiments.common import run
from lapmodel.errors import InputError

FIGURES = ("heldout_rmse_gap_given_order_s", "heldout_mae_lap_time_s", "order_accuracy", "order_balanced_accuracy")


def settings(pairs: list[str]) -> dict[str, float | int | tuple[int, ...]]:
    """``name=value`` pairs as TrainConfig fields of their declared type."""
    from lapmodel.surrogate.train import TrainConfig

    known = {f.name: f for f in dataclasses.fields(TrainConfig)}
    out: dict[str, float | int | tuple[int, ...]] = {}
    for pair in pairs:
        name, _, value = pair.partition("=")
        if name not in known or not value:
            raise InputError(f"--set {pair}: expected NAME=VALUE with NAME one of {sorted(known)}")
        default = getattr(TrainConfig(), name)
        try:
            out[name] = (tuple(int(v) for v in value.split(",")) if isinstance(default, tuple)
                         else type(default)(value))
        except ValueError:
            raise InputError(f"--set {pair}: {name} takes a {type(default).__name__}") from None
    return out


def trained_figures(path: str, given: dict) -> dict:
    """Train under ``given`` settings on the dataset at ``path``; its validation figures."""
    from lapmodel.frontier import load_frontier
    from lapmodel.surrogate.check import validation_report
    from lapmodel.surrogate.dataset import build_domain, extension_rows, race_rows
    from lapmodel.surrogate.store import check_rows_match_build, read_rows
    from lapmodel.surrogate.train import TrainConfig, train_two_part

    table, meta = read_rows(path)
    check_rows_match_build(table, meta, path)
    table, _ = race_rows(table)
    build = meta["build"]
    frontier = load_frontier(build["track"], build["vehicle"])   # as train-surrogate takes it
    start = time.process_time()
    s, _ = train_two_part(table, build_domain(build), TrainConfig(**given), {"method": build["method"]},
                          lap_time=frontier.lap_times_at)
    out = {"settings": {k: list(v) if isinstance(v, tuple) else v for k, v in given.items()},
           "cpu_s": round(time.process_time() - start, 1)}
    whole = validation_report(s, table)
    out.update({k: round(float(whole[k]), 4) for k in FIGURES})
    added = validation_report(s, extension_rows(table))
    if added.get("n_test"):
        out["extension"] = {k: round(float(added[k]), 4) for k in FIGURES[:2]}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="surrogate_settings", description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True, help="a Stackelberg dataset (Parquet)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a TrainConfig setting (repeatable), e.g. restarts=1")
    args = ap.parse_args(argv)
    print(json.dumps(trained_figures(args.dataset, settings(args.set))))
    return 0


if __name__ == "__main__":
    run("surrogate_settings", main)
