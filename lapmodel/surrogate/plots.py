"""Predicted-versus-exact plots of the lap surrogate on its dataset's test design (PNG)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from lapmodel.files import write_via
from lapmodel.surrogate.check import predict_rows
from lapmodel.surrogate.model import Surrogate


def write_validation_plots(s: Surrogate, table: pa.Table, out_dir: Path) -> list[Path]:
    """Scatter plots of predicted against exact end gap and lap times (test design, solved).

    Returns:
        The files written (each via a temporary file and a rename).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = table.to_pydict()
    keep = [i for i, (st, sp, r) in enumerate(zip(cols["status"], cols["split"], cols["repeat"], strict=True))
            if st == "solved" and sp == "test" and r == 0]
    test = table.take(pa.array(keep, type=pa.int64()))
    pred = predict_rows(s, test)
    exact = {k: np.asarray(test[k].to_pylist(), float) for k in pred}
    free = (np.asarray(test["gap_s"].to_pylist(), float) + np.asarray(test["free_lap_time_follower_s"].to_pylist(), float)
            - np.asarray(test["free_lap_time_leader_s"].to_pylist(), float))
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.4))
    ax = axes[0]
    ax.scatter(exact["gap_after_s"], pred["gap_after_s"], s=14, label="surrogate")
    ax.scatter(exact["gap_after_s"], free, s=10, marker="x", alpha=0.6, label="free air (no interaction)")
    lim = [min(exact["gap_after_s"].min(), pred["gap_after_s"].min()), max(exact["gap_after_s"].max(), pred["gap_after_s"].max())]
    ax.plot(lim, lim, "k-", lw=0.8)
    ax.set_xlabel("exact gap at the next line (dataset), s")
    ax.set_ylabel("predicted, s")
    ax.set_title(f"end gap, {len(keep)} test samples")
    ax.legend()
    ax = axes[1]
    for k, label in (("lap_time_leader_s", "leader"), ("lap_time_follower_s", "follower")):
        ax.scatter(exact[k], pred[k] - exact[k], s=12, label=label)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("exact lap time, s")
    ax.set_ylabel("predicted - exact, s")
    ax.set_title("lap times")
    ax.legend()
    fig.tight_layout()
    target = Path(out_dir) / "surrogate_vs_exact.png"
    save_png(fig, target)
    return [target]


def write_dataset_map(table: pa.Table, target: Path) -> Path:
    """Where the dataset's solves succeeded and failed: gap against the free-air lap-time
    difference (follower minus leader), one marker per status."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = table.to_pydict()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for status in sorted(set(cols["status"])):
        idx = [i for i, s in enumerate(cols["status"]) if s == status]
        gap = np.asarray(cols["gap_s"], float)[idx]
        el = np.asarray(cols["leader_energy"], float)[idx]
        ef = np.asarray(cols["follower_energy"], float)[idx]
        ax.scatter(gap, (ef - el) * 100, s=28, marker="o" if status == "solved" else "x",
                   label=f"{status} ({len(idx)})")
    ax.set_xlabel("gap at the line, s (follower behind)")
    ax.set_ylabel("follower budget - leader budget, % of capacity")
    ax.set_title(f"lap dataset: {table.num_rows} solves")
    ax.legend(fontsize=8)
    fig.tight_layout()
    target = Path(target)
    save_png(fig, target)
    return target


def save_png(fig: Any, target: Path) -> None:
    """Write ``fig`` to ``target`` atomically (temp file, rename) and close it."""
    import matplotlib.pyplot as plt
    try:
        write_via(target, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    finally:
        plt.close(fig)
