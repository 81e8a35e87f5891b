"""Training the lap surrogate with torch (never imported on the race path).

Rows come from a lap dataset (:mod:`lapmodel.surrogate.store`): only "solved" rows of the
training design, first solves (repeat 0), are used; they are split into training and
validation by sample id (a seeded permutation of the ids), and the test design stays out of
training entirely. Targets are the residuals against the dataset's own free-air laps
(:mod:`lapmodel.surrogate.model`), standardised; inputs are scaled to [-1, 1] over the design's
domain. Full-batch Adam with a cosine learning rate; the weights of the epoch with the
lowest validation loss are kept.

Monotonicity: more energy never costs the follower time, so the predicted gap
change ``T_free(e_f) + r_f - T_free(e_l) - r_l`` must fall with the follower's budget. Given
the free-air lap-time curve, training adds a hinge penalty on collocation pairs
``(e_f, e_f + h)`` drawn over the whole domain (not only where there are rows): a pair whose
predicted gap change does not fall by at least ``monotone_margin`` s per unit of budget costs
the square of the shortfall. The race still enforces the property at inversion (a
cumulative minimum); the penalty makes the network itself satisfy it, which
``racesim lapmodel validate`` counts on a dense grid.

A Stackelberg dataset trains a surrogate in two parts (:func:`train_two_part`): a classifier
of ``order_change`` (balanced logistic loss, so the rarer order counts as much, and a penalty
on a logit that falls with the follower's budget: more energy never stops a pass) and a
regressor whose two branches each fit the rows of their own order, each with the gap-change
penalty above over the whole domain (either branch must invert wherever the classifier may
place the boundary), and a penalty on a passing branch above the staying one at the same
inputs (so the prediction jumps down where the classifier turns, wherever that is). Between
its order's few rows each branch also follows a Gaussian process fitted to all of them, the
validation rows included (:mod:`lapmodel.surrogate.gp`): the process's mean at points spread over the domain is a
second set of targets, so the branch is as smooth between the rows as their likelihood says.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from lapmodel.errors import ArtifactError
from lapmodel.numerics import pin_cpu_kernels
from lapmodel.surrogate.model import Surrogate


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
        monotone_weight: weight of the monotonicity penalty (0: off, or when no free-air
            lap-time curve is given).
        monotone_points: collocation pairs, redrawn every ``monotone_redraw`` epochs.
        monotone_step: budget step h of a pair, fraction of capacity.
        monotone_margin: required fall of the gap change, s per unit of budget (the free-air
            curve alone falls by ~700 s per unit here).
        restarts: fits from different initial weights (same split); the one with the lowest
            validation loss (plus penalty) is kept.
        classifier_hidden: hidden widths of a two-part surrogate's order classifier.
        classifier_monotone_weight: weight of its penalty on a logit that falls with the
            follower's budget (squared fall, logit units).
        branch_order_weight: weight of the two-part regressor's penalty on a passing branch
            whose gap change lies above the staying branch's at the same inputs (squared
            excess, s): where the classifier turns to a pass, the prediction may only jump down.
        side_weight: weight of the two-part regressor's penalty on a branch that ends on the
            other order's side of the leader at the line (squared distance, s): behind if it
            stays, ahead if it passes, beyond ``side_margin`` (s).
        gp_points: points over the domain at which a two-part regressor's branches also fit
            the Gaussian process of their order's rows (0, or no free-air lap-time curve to
            draw them inside the design's band: rows only).
        gp_weight: weight of those points' mean squared error against the rows'.
        gp_min_rows: a branch with fewer training rows than this fits its rows only.
    """

    hidden: tuple[int, ...] = (32, 32)
    epochs: int = 4000
    lr: float = 3e-3
    weight_decay: float = 1e-5
    val_fraction: float = 0.15
    seed: int = 0
    monotone_weight: float = 100.0
    monotone_points: int = 4096
    monotone_redraw: int = 100
    monotone_step: float = 2e-4
    monotone_margin: float = 40.0
    restarts: int = 5
    classifier_hidden: tuple[int, ...] = (16, 16)
    classifier_monotone_weight: float = 10.0
    branch_order_weight: float = 100.0
    side_weight: float = 1.0
    side_margin: float = 0.3
    gp_points: int = 2048
    gp_weight: float = 10.0
    gp_min_rows: int = 6


def training_arrays(table: pa.Table, split: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sample ids, inputs (n, 3), residual targets (n, 4)) of the solved first solves of ``split``."""
    cols = table.to_pydict()
    keep = _kept(cols, split)

    def col(name: str) -> np.ndarray:
        return np.asarray(cols[name], dtype=float)[keep]

    ids = np.asarray(cols["sample_id"], dtype=np.int64)[keep]
    x = np.column_stack([col("gap_s"), col("leader_energy"), col("follower_energy")])
    y = np.column_stack([col("lap_time_leader_s") - col("free_lap_time_leader_s"),
                         col("lap_time_follower_s") - col("free_lap_time_follower_s"),
                         col("energy_used_leader") - col("free_energy_used_leader"),
                         col("energy_used_follower") - col("free_energy_used_follower")])
    return ids, x, y


def _kept(cols: dict, split: str) -> list[int]:
    return [i for i, (s, r, sp) in enumerate(zip(cols["status"], cols["repeat"], cols["split"], strict=True))
            if s == "solved" and r == 0 and sp == split]


def order_labels(table: pa.Table, split: str) -> np.ndarray:
    """Whether the order at the line changed (bool, n) for the rows of :func:`training_arrays`:
    the ``order_change`` column, or without one (a dataset of another method) the sign of the
    gap at the line."""
    cols = table.to_pydict()
    keep = _kept(cols, split)
    if "order_change" in cols:
        return np.asarray([bool(cols["order_change"][i]) for i in keep])
    return np.asarray(cols["gap_after_s"], dtype=float)[keep] < 0.0


LapTimeFn = Callable[[np.ndarray], np.ndarray]


def collocation_pairs(domain: dict, lap_time: LapTimeFn, n: int, step: float,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` pairs of inputs (n, 3) that differ by ``step`` in the follower's budget, both
    inside the domain and its free-air band, and the free-air lap-time change T(e+h) - T(e)."""
    g_lo, g_hi = domain["gap_s"]
    l_lo, l_hi = domain["leader_energy"]
    f_lo, f_hi = domain["follower_energy"]
    d_lo, d_hi = domain["dt_free_s"]
    out: list[np.ndarray] = []
    have = 0
    while have < n:
        m = 4 * (n - have) + 64
        g = rng.uniform(g_lo, g_hi, m)
        e_l = rng.uniform(l_lo, l_hi, m)
        e_f = rng.uniform(f_lo, f_hi - step, m)
        dt = lap_time(e_f) - lap_time(e_l)
        dt2 = lap_time(e_f + step) - lap_time(e_l)
        ok = (dt <= d_hi) & (dt2 >= d_lo)
        out.append(np.column_stack([g, e_l, e_f])[ok])
        have += int(ok.sum())
    x1 = np.vstack(out)[:n]
    x2 = x1.copy()
    x2[:, 2] += step
    return x1, x2, lap_time(x2[:, 2]) - lap_time(x1[:, 2])


def free_air_line(x: np.ndarray, lap_time: LapTimeFn) -> np.ndarray:
    """The gap at the next line in free air (gap + T_f - T_l) at inputs ``x`` (n, 3):
    a branch's residuals move it to its own side of zero."""
    return x[:, 0] + lap_time(x[:, 2]) - lap_time(x[:, 1])


def train_surrogate(table: pa.Table, domain: dict, config: TrainConfig = TrainConfig(),
                    meta: dict | None = None, lap_time: LapTimeFn | None = None) -> tuple[Surrogate, dict]:
    """Fit the MLP to the dataset's training rows.

    Args:
        table: the dataset rows.
        domain: ``gap_s``, ``leader_energy``, ``follower_energy``, ``dt_free_s`` as (lo, hi).
        config: the training settings.
        meta: provenance to store in the sidecar (track, vehicle, ds, physics hash).
        lap_time: the race's free-air lap time of a budget (vectorised), for the
            monotonicity penalty; without it the penalty is off.

    Returns:
        The surrogate and a report (sample counts, losses).

    Raises:
        ArtifactError: too few solved training rows to split and fit.
    """
    pin_cpu_kernels()  # effective unless this process has run a torch operation already
    import torch

    torch.set_num_threads(1)
    ids, x, y = training_arrays(table, "train")
    if len(ids) < 8:
        raise ArtifactError(f"dataset: only {len(ids)} solved training rows; need at least 8 to train")
    is_val, x_lo, x_hi = _split_and_box(ids, domain, config)
    y_mean = y[~is_val].mean(axis=0)
    y_std = np.maximum(y[~is_val].std(axis=0), 1e-9)
    xs = (x - 0.5 * (x_hi + x_lo)) / (0.5 * (x_hi - x_lo))
    ys = (y - y_mean) / y_std
    mono = config.monotone_weight > 0 and lap_time is not None
    xt, yt = torch.tensor(xs[~is_val]), torch.tensor(ys[~is_val])
    xv, yv = torch.tensor(xs[is_val]), torch.tensor(ys[is_val])
    mid_t, half_t = torch.tensor(0.5 * (x_hi + x_lo)), torch.tensor(0.5 * (x_hi - x_lo))
    # gap change = T_f + r_f - T_l - r_l; only r_f - r_l depends on the net: its scale per unit
    std_fl = torch.tensor(y_std[1]), torch.tensor(y_std[0])
    need = -config.monotone_margin * config.monotone_step

    def draw(rng: np.random.Generator) -> tuple[torch.Tensor, ...]:
        assert lap_time is not None
        c1, c2, dtf = collocation_pairs(domain, lap_time, config.monotone_points, config.monotone_step, rng)
        return (torch.tensor(c1) - mid_t) / half_t, (torch.tensor(c2) - mid_t) / half_t, torch.tensor(dtf)

    def penalty(net: torch.nn.Module, c: tuple[torch.Tensor, ...]) -> torch.Tensor:
        o1, o2 = net(c[0]), net(c[1])
        rise = c[2] + std_fl[0] * (o2[:, 1] - o1[:, 1]) - std_fl[1] * (o2[:, 0] - o1[:, 0])
        short = torch.relu(rise - need) / config.monotone_step   # s per unit of budget
        return config.monotone_weight * torch.mean((short / 100.0) ** 2)

    def mse(net: torch.nn.Module, xb: torch.Tensor, yb: torch.Tensor) -> torch.Tensor:
        return torch.mean((net(xb) - yb) ** 2)

    def fit(init_seed: int) -> tuple[torch.nn.Sequential, float, list[tuple[int, float, float]]]:
        return _fit(_mlp((3, *config.hidden, 4), init_seed), config, init_seed, mse, penalty if mono else None,
                    draw, (xt, yt), (xv, yv))

    # restarts differ only in the initial weights (the split is config.seed's), so their
    # validation losses compare like with like; the lowest is kept
    fits = [fit(config.seed + 1000 * k) for k in range(config.restarts)]
    net, best, history = min(fits, key=lambda f: f[1])
    weights = _numpy_layers(net)
    report = {"n_train": int((~is_val).sum()), "n_val": int(is_val.sum()), "best_val_mse_scaled": best,
              "final_train_mse_scaled": history[-1][1], "epochs": config.epochs, "hidden": list(config.hidden),
              "seed": config.seed, "restarts": config.restarts,
              "validation_by_restart": [f[1] for f in fits], "monotone_weight": config.monotone_weight if mono else 0.0}
    sidecar = {**(meta or {}), "training": report}
    dt = (float(domain["dt_free_s"][0]), float(domain["dt_free_s"][1]))
    return Surrogate(weights, x_lo, x_hi, y_mean, y_std, dt, sidecar), report


def _split_and_box(ids: np.ndarray, domain: dict, config: TrainConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(validation mask by sample id, seeded; the input box's lo and hi) of the training rows."""
    order = np.random.default_rng(config.seed).permutation(np.unique(ids))
    n_val = max(1, int(round(config.val_fraction * len(order))))
    val_ids = set(order[:n_val].tolist())
    is_val = np.array([i in val_ids for i in ids])
    x_lo = np.array([domain["gap_s"][0], domain["leader_energy"][0], domain["follower_energy"][0]], float)
    x_hi = np.array([domain["gap_s"][1], domain["leader_energy"][1], domain["follower_energy"][1]], float)
    return is_val, x_lo, x_hi


def _mlp(sizes: tuple[int, ...], seed: int):  # noqa: ANN202 - torch is imported lazily
    import torch

    torch.manual_seed(seed)
    layers: list[torch.nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(torch.nn.Linear(sizes[i], sizes[i + 1], dtype=torch.float64))
        if i < len(sizes) - 2:
            layers.append(torch.nn.Tanh())
    return torch.nn.Sequential(*layers)


def _fit(net, config: TrainConfig, seed: int, data_loss, penalty, draw, train: tuple, val: tuple):  # noqa: ANN001, ANN202
    """Full-batch AdamW with a cosine schedule from ``net``'s initial weights: (the net at the
    epoch of lowest validation loss plus penalty, that loss, the history (epoch, training
    loss, validation loss) every 20 epochs). ``penalty(net, c)`` (None: off) is on collocation
    points ``c = draw(rng)``, drawn again every ``config.monotone_redraw`` epochs."""
    import torch

    opt = torch.optim.AdamW(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=config.epochs)
    best = float("inf")
    best_state: dict[str, torch.Tensor] | None = None
    history: list[tuple[int, float, float]] = []
    rng = np.random.default_rng(seed + 1)
    c = None
    pen = torch.tensor(0.0)
    for epoch in range(config.epochs):
        opt.zero_grad()
        loss = data_loss(net, *train)
        if penalty is not None:
            if epoch % config.monotone_redraw == 0:
                c = draw(rng)
            pen = penalty(net, c)
            loss = loss + pen
        loss.backward()
        opt.step()
        sched.step()
        if epoch % 20 == 0 or epoch == config.epochs - 1:
            with torch.no_grad():
                v = float(data_loss(net, *val))
            history.append((epoch, float(loss.detach()), v))
            v += float(pen.detach())   # keep an epoch that fits AND meets its penalties
            if v < best:
                best, best_state = v, {k: t.clone() for k, t in net.state_dict().items()}
    if best_state is None:
        raise ArtifactError(f"training: no finite validation loss in {config.epochs} epochs (initial seed {seed})")
    net.load_state_dict(best_state)
    return net, best, history


def _numpy_layers(net) -> tuple[tuple[np.ndarray, np.ndarray], ...]:  # noqa: ANN001
    import torch

    linear = [m for m in net if isinstance(m, torch.nn.Linear)]
    return tuple((m.weight.detach().numpy().copy(), m.bias.detach().numpy().copy()) for m in linear)


def train_two_part(table: pa.Table, domain: dict, config: TrainConfig = TrainConfig(),
                   meta: dict | None = None, lap_time: LapTimeFn | None = None) -> tuple[Surrogate, dict]:
    """Fit a surrogate in two parts (:mod:`lapmodel.surrogate.model`): the order classifier and
    the regressor with a branch per order, on the dataset's training rows.

    The split by sample id, the scalers, the epochs, the learning-rate schedule and the
    restarts are those of :func:`train_surrogate`; each branch's outputs are standardised
    over its own order's rows. The classifier and the regressor are fitted apart, each keeping
    its epoch of lowest validation loss (plus penalty).

    Raises:
        ArtifactError: too few solved training rows, or rows of one order only.
    """
    pin_cpu_kernels()  # effective unless this process has run a torch operation already
    import torch

    torch.set_num_threads(1)
    ids, x, y = training_arrays(table, "train")
    passed = order_labels(table, "train")
    if len(ids) < 8:
        raise ArtifactError(f"dataset: only {len(ids)} solved training rows; need at least 8 to train")
    if passed.all() or not passed.any():
        raise ArtifactError(f"dataset: all {len(ids)} solved training rows {'change' if passed.all() else 'keep'} "
                            "the order; a surrogate in two parts needs rows of both")
    is_val, x_lo, x_hi = _split_and_box(ids, domain, config)
    y_mean, y_std = np.zeros(8), np.ones(8)
    for k, rows in enumerate((~passed & ~is_val, passed & ~is_val)):
        use = rows if rows.sum() >= 2 else ~is_val   # a branch with almost no rows borrows the scale
        y_mean[4 * k:4 * k + 4] = y[use].mean(axis=0)
        y_std[4 * k:4 * k + 4] = np.maximum(y[use].std(axis=0), 1e-9)
    xs = (x - 0.5 * (x_hi + x_lo)) / (0.5 * (x_hi - x_lo))
    ys = np.where(passed[:, None], (y - y_mean[4:]) / y_std[4:], (y - y_mean[:4]) / y_std[:4])
    mono = lap_time is not None
    t = torch.tensor
    xt, yt, pt = t(xs[~is_val]), t(ys[~is_val]), t(passed[~is_val])
    xv, yv, pv = t(xs[is_val]), t(ys[is_val]), t(passed[is_val])
    mid_t, half_t = t(0.5 * (x_hi + x_lo)), t(0.5 * (x_hi - x_lo))
    need = -config.monotone_margin * config.monotone_step
    # the process on every training row: it picks its own smoothness by their likelihood, and
    # the validation rows (which pick the network's epoch) are too many of too few to leave out
    smooth = _process_targets(xs, ys, passed, (y_mean, y_std), domain, x_lo, x_hi, config, lap_time)
    x_gp, y_gp, m_gp = (t(a) for a in smooth[:3])
    gp_map, gp_shift = (t(a) for a in smooth[3])

    def pick(out: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
        return torch.where(p[:, None], out[:, 4:], out[:, :4])

    def pairs(rng: np.random.Generator) -> tuple[torch.Tensor, ...]:
        assert lap_time is not None
        c1, c2, dtf = collocation_pairs(domain, lap_time, config.monotone_points, config.monotone_step, rng)
        return (t(c1) - mid_t) / half_t, (t(c2) - mid_t) / half_t, t(dtf), t(free_air_line(c1, lap_time))

    def regressor_penalty(net: torch.nn.Module, c: tuple[torch.Tensor, ...]) -> torch.Tensor:
        o1, o2 = net(c[0]), net(c[1])
        total = torch.tensor(0.0, dtype=torch.float64)
        for k in (0, 4):   # each branch's gap change falls with the follower's budget
            rise = (c[2] + y_std[k + 1] * (o2[:, k + 1] - o1[:, k + 1])
                    - y_std[k] * (o2[:, k] - o1[:, k]))
            short = torch.relu(rise - need) / config.monotone_step
            total = total + config.monotone_weight * torch.mean((short / 100.0) ** 2)
        # passing never gives a larger gap change than staying behind at the same inputs, so
        # the jump where the classifier turns is downwards wherever it places it
        change = [y_mean[k + 1] + y_std[k + 1] * o1[:, k + 1] - y_mean[k] - y_std[k] * o1[:, k] for k in (0, 4)]
        total = total + config.branch_order_weight * torch.mean(torch.relu(change[1] - change[0]) ** 2)
        # and each branch ends on its own side of the leader: behind if it stays, ahead if it
        # passes. Without it, a branch carried into the other order's part of the domain by its
        # process drags the other one with it through the term above.
        stay_at_line, pass_at_line = c[3] + change[0], c[3] + change[1]
        m = config.side_margin   # smooth branches may round a follower that ends right in the tow
        return total + config.side_weight * torch.mean(torch.relu(-stay_at_line - m) ** 2
                                                       + torch.relu(pass_at_line - m) ** 2)

    def classifier_penalty(net: torch.nn.Module, c: tuple[torch.Tensor, ...]) -> torch.Tensor:
        fall = torch.relu(net(c[0])[:, 0] - net(c[1])[:, 0])
        return config.classifier_monotone_weight * torch.mean(fall ** 2)

    n_pass = float(passed[~is_val].sum())
    pos_weight = t((len(pt) - n_pass) / max(n_pass, 1.0))
    bce = torch.nn.BCEWithLogitsLoss(pos_weight=pos_weight)

    def regression_loss(net, xb, yb, pb, training):  # noqa: ANN001, ANN202
        loss = torch.mean((pick(net(xb), pb) - yb) ** 2)
        if training and m_gp.any():   # the process's points count in training, not in validation
            view = net(x_gp) @ gp_map + gp_shift
            loss = loss + config.gp_weight * torch.sum(m_gp * (view - y_gp) ** 2) / m_gp.sum()
        return loss

    def classification_loss(net, xb, yb, pb, training):  # noqa: ANN001, ANN202
        return bce(net(xb)[:, 0], pb.to(torch.float64))

    def fit(sizes: tuple[int, ...], seed: int, data_loss, penalty):  # noqa: ANN001, ANN202
        return _fit(_mlp(sizes, seed), config, seed, data_loss, penalty if mono else None, pairs,
                    (xt, yt, pt, True), (xv, yv, pv, False))

    regs = [fit((3, *config.hidden, 8), config.seed + 1000 * k, regression_loss, regressor_penalty)
            for k in range(config.restarts)]
    clfs = [fit((3, *config.classifier_hidden, 1), config.seed + 1000 * k + 500, classification_loss,
                classifier_penalty) for k in range(config.restarts)]
    reg, reg_best, _ = min(regs, key=lambda f: f[1])
    clf, clf_best, _ = min(clfs, key=lambda f: f[1])
    with torch.no_grad():
        train_accuracy = float(((clf(xt)[:, 0] > 0) == pt).double().mean())
    report = {"n_train": int((~is_val).sum()), "n_val": int(is_val.sum()),
              "n_train_order_change": int(passed[~is_val].sum()),
              "best_val_mse_scaled": reg_best, "best_val_bce": clf_best,
              "train_order_accuracy": train_accuracy, "epochs": config.epochs, "hidden": list(config.hidden),
              "classifier_hidden": list(config.classifier_hidden), "seed": config.seed,
              "restarts": config.restarts, "monotone_weight": config.monotone_weight if mono else 0.0,
              "gp_points": int(len(smooth[0])) if smooth[2].any() else 0,
              "gp_branches": [bool(smooth[2][:, 4 * k].any()) if len(smooth[0]) else False for k in (0, 1)]}
    sidecar = {**(meta or {}), "training": report}
    dt = (float(domain["dt_free_s"][0]), float(domain["dt_free_s"][1]))
    return (Surrogate(_numpy_layers(reg), x_lo, x_hi, y_mean, y_std, dt, sidecar, _numpy_layers(clf)), report)


def _process_targets(xs: np.ndarray, ys: np.ndarray, passed: np.ndarray, scale: tuple[np.ndarray, np.ndarray],
                     domain: dict, x_lo: np.ndarray, x_hi: np.ndarray, config: TrainConfig,
                     lap_time: LapTimeFn | None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """(points (m, 3) scaled, the Gaussian processes' means there (m, 8), a mask (m, 8) of the
    targets that have a process, and the affine map (A (8, 8), b (8,)) that takes the
    regressor's outputs to the targets' form) for :func:`train_two_part`.

    Each branch with at least ``gp_min_rows`` rows of its order gets a process per target at
    ``gp_points`` points of the domain (drawn with the config's seed, inside the design's band
    of free-air differences); ``scale`` is the branches' (mean, std) of their outputs. The
    targets are the branch's outputs (scaled as the branch's), except the follower's lap
    residual, whose place takes the gap's residual ``r_f - r_l`` (standardised over the
    branch's rows): a passed leader's residual is rough (it jumps with where the pass
    happens), and a difference of two processes would carry that into the gap. A branch's
    targets are masked where its gap process ends on the other order's side of the leader
    (beyond ``side_margin``)."""
    from lapmodel.surrogate.gp import fit_gp

    y_mean, y_std = scale
    n = config.gp_points
    a, b = np.eye(8), np.zeros(8)
    empty = (np.zeros((0, 3)), np.zeros((0, 8)), np.zeros((0, 8), dtype=bool), (a, b))
    if n == 0 or lap_time is None:
        return empty
    # a stream of its own, so the points do not move the penalty's collocation draws
    points, _, _ = collocation_pairs(domain, lap_time, n, config.monotone_step, np.random.default_rng(config.seed + 7))
    px = (points - 0.5 * (x_hi + x_lo)) / (0.5 * (x_hi - x_lo))
    line = free_air_line(points, lap_time)
    targets, mask = np.zeros((n, 8)), np.zeros((n, 8), dtype=bool)
    for k, rows in enumerate((~passed, passed)):
        if rows.sum() < config.gp_min_rows:
            continue
        # the branch's outputs are standardised residuals z = (r - mean) / std; the gap's
        # residual of the rows, standardised too, is then affine in z_f and z_l
        mean, std = y_mean[4 * k:4 * k + 4], y_std[4 * k:4 * k + 4]
        gap = (mean[1] + std[1] * ys[rows, 1]) - (mean[0] + std[0] * ys[rows, 0])
        g_mean, g_std = float(gap.mean()), float(max(gap.std(), 1e-9))
        a[4 * k + 1, 4 * k + 1], a[4 * k, 4 * k + 1] = std[1] / g_std, -std[0] / g_std
        b[4 * k + 1] = (mean[1] - mean[0] - g_mean) / g_std
        for j in range(4):
            target = (gap - g_mean) / g_std if j == 1 else ys[rows, j]
            targets[:, 4 * k + j] = fit_gp(xs[rows], target).mean(px)
        # where the process, carried away from its rows, ends on the other order's side of the
        # leader, the branch is not asked to follow it: the side penalty holds it there
        at_line = line + g_mean + g_std * targets[:, 4 * k + 1]
        own = at_line >= -config.side_margin if k == 0 else at_line <= config.side_margin
        mask[:, 4 * k:4 * k + 4] = own[:, None]
    if not mask.any():
        return empty
    return px, targets, mask, (a, b)
