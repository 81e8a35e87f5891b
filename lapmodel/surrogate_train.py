"""Training the lap surrogate with torch (never imported on the race path).

Rows come from a lap dataset (:mod:`lapmodel.dataset_store`): only "solved" rows of the
training design, first solves (repeat 0), are used; they are split into training and
validation by sample id (a seeded permutation of the ids), and the test design stays out of
training entirely. Targets are the residuals against the dataset's own free-air laps
(:mod:`lapmodel.surrogate`), standardised; inputs are scaled to [-1, 1] over the design's
domain. Full-batch Adam with a cosine learning rate; the weights of the epoch with the
lowest validation loss are kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from lapmodel.errors import ArtifactError
from lapmodel.surrogate import Surrogate


@dataclass(frozen=True)
class TrainConfig:
    """Settings of one training run.

    Attributes:
        hidden: widths of the hidden layers.
        epochs: full-batch steps.
        lr: peak learning rate of Adam.
        weight_decay: L2 weight (AdamW), keeps a small dataset's fit smooth.
        val_fraction: share of training sample ids held out for validation.
        seed: seed of the split and of the initial weights.
    """

    hidden: tuple[int, ...] = (32, 32)
    epochs: int = 4000
    lr: float = 3e-3
    weight_decay: float = 1e-5
    val_fraction: float = 0.15
    seed: int = 0


def training_arrays(table: pa.Table, split: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sample ids, inputs (n, 3), residual targets (n, 4)) of the solved first solves of ``split``."""
    cols = table.to_pydict()
    keep = [i for i, (s, r, sp) in enumerate(zip(cols["status"], cols["repeat"], cols["split"], strict=True))
            if s == "solved" and r == 0 and sp == split]

    def col(name: str) -> np.ndarray:
        return np.asarray(cols[name], dtype=float)[keep]

    ids = np.asarray(cols["sample_id"], dtype=np.int64)[keep]
    x = np.column_stack([col("gap_s"), col("leader_energy"), col("follower_energy")])
    y = np.column_stack([col("lap_time_leader_s") - col("free_lap_time_leader_s"),
                         col("lap_time_follower_s") - col("free_lap_time_follower_s"),
                         col("energy_used_leader") - col("free_energy_used_leader"),
                         col("energy_used_follower") - col("free_energy_used_follower")])
    return ids, x, y


def train_surrogate(table: pa.Table, domain: dict, config: TrainConfig = TrainConfig(),
                    meta: dict | None = None) -> tuple[Surrogate, dict]:
    """Fit the MLP to the dataset's training rows.

    Args:
        table: the dataset rows.
        domain: ``gap_s``, ``leader_energy``, ``follower_energy``, ``dt_free_s`` as (lo, hi).
        config: the training settings.
        meta: provenance to store in the sidecar (track, vehicle, ds, physics hash).

    Returns:
        The surrogate and a report (sample counts, losses).

    Raises:
        ArtifactError: too few solved training rows to split and fit.
    """
    import torch

    torch.set_num_threads(1)
    ids, x, y = training_arrays(table, "train")
    if len(ids) < 8:
        raise ArtifactError(f"dataset: only {len(ids)} solved training rows; need at least 8 to train")
    order = np.random.default_rng(config.seed).permutation(np.unique(ids))
    n_val = max(1, int(round(config.val_fraction * len(order))))
    val_ids = set(order[:n_val].tolist())
    is_val = np.array([i in val_ids for i in ids])
    x_lo = np.array([domain["gap_s"][0], domain["leader_energy"][0], domain["follower_energy"][0]], float)
    x_hi = np.array([domain["gap_s"][1], domain["leader_energy"][1], domain["follower_energy"][1]], float)
    y_mean = y[~is_val].mean(axis=0)
    y_std = np.maximum(y[~is_val].std(axis=0), 1e-9)
    xs = (x - 0.5 * (x_hi + x_lo)) / (0.5 * (x_hi - x_lo))
    ys = (y - y_mean) / y_std
    torch.manual_seed(config.seed)
    sizes = (3, *config.hidden, 4)
    layers: list[torch.nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(torch.nn.Linear(sizes[i], sizes[i + 1], dtype=torch.float64))
        if i < len(sizes) - 2:
            layers.append(torch.nn.Tanh())
    net = torch.nn.Sequential(*layers)
    xt, yt = torch.tensor(xs[~is_val]), torch.tensor(ys[~is_val])
    xv, yv = torch.tensor(xs[is_val]), torch.tensor(ys[is_val])
    opt = torch.optim.AdamW(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=config.epochs)
    best, best_state, history = float("inf"), None, []
    for epoch in range(config.epochs):
        opt.zero_grad()
        loss = torch.mean((net(xt) - yt) ** 2)
        loss.backward()
        opt.step()
        sched.step()
        if epoch % 20 == 0 or epoch == config.epochs - 1:
            with torch.no_grad():
                val = float(torch.mean((net(xv) - yv) ** 2))
            history.append((epoch, float(loss.detach()), val))
            if val < best:
                best, best_state = val, {k: v.clone() for k, v in net.state_dict().items()}
    net.load_state_dict(best_state)
    linear = [m for m in net if isinstance(m, torch.nn.Linear)]
    weights = tuple((m.weight.detach().numpy().copy(), m.bias.detach().numpy().copy()) for m in linear)
    report = {"n_train": int((~is_val).sum()), "n_val": int(is_val.sum()), "best_val_mse_scaled": best,
              "final_train_mse_scaled": history[-1][1], "epochs": config.epochs, "hidden": list(config.hidden),
              "seed": config.seed}
    sidecar = {**(meta or {}), "training": report}
    dt = (float(domain["dt_free_s"][0]), float(domain["dt_free_s"][1]))
    return Surrogate(weights, x_lo, x_hi, y_mean, y_std, dt, sidecar), report
