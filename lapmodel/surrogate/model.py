"""The neural surrogate of the two-car lap: numpy inference of small MLPs, and its artifact.

The network maps the scaled inputs ``(gap, leader budget, follower budget)`` to the scaled
*residuals* of the lap against two free-air laps: ``lap_time - T_free(budget)`` and
``energy_used - E_free(budget)`` for leader and follower. The gap at the next line follows
as ``gap + t_follower - t_leader``, so far apart (residuals zero) the free-air answer is
exact, and the race adds the residuals to its own frontier.

A surrogate is in one part or in two. One part: a single network of the residuals (the
follower's response, whose outcome is smooth). Two parts, for a lap whose outcome jumps
where the follower's answer switches from staying behind to passing (the Stackelberg lap):
a classifier of the order at the line (one logit, > 0: the follower ends ahead) and a
regressor of the residuals for each order (:data:`OUTPUTS` if the order is kept, then
:data:`OUTPUTS` if the follower passes), each smooth; the classifier picks the branch, so the
prediction jumps exactly where it says the order changes.

Inference needs no torch: batches of rows in numpy, one row (the race's laps) compiled with
numba (:mod:`lapmodel.surrogate.kernels`). The
artifact is a safetensors file of the weights (loads without executing code) beside a JSON
sidecar with the architecture, the scalers, the input domain and the physics hash of the
dataset that trained it. Training is in :mod:`lapmodel.surrogate.train` (torch).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from lapmodel.digest import DIGEST_KEY, arrays_digest, load_stamped_arrays, stamp
from lapmodel.digest import check as check_digest
from lapmodel.errors import ArtifactError
from lapmodel.files import write_bytes, write_text

SCHEMA_NAME = "racesim.surrogate/2"
"""Version 2 adds the digests of the weights and of the sidecar (:mod:`lapmodel.digest`)."""
INPUTS = ("gap_s", "leader_energy", "follower_energy")
OUTPUTS = ("lap_time_leader_res_s", "lap_time_follower_res_s", "energy_used_leader_res",
           "energy_used_follower_res")
N_BRANCHES = 2
"""A two-part regressor's branches: the order kept (outputs 0-3), the follower passes (4-7)."""
SHIPPED_METHOD = "stackelberg"
"""The method of the surrogate the race uses with ``lap_model = "surrogate"``."""
SHIPPED_STEM = "zandvoort_inmotion_{method}"
"""Stem of a shipped surrogate's weights and sidecar in ``lapmodel/data/surrogate/``, by the
method of its dataset (``lapmodel.surrogate.dataset.METHODS``)."""


@dataclass(frozen=True, eq=False)
class Surrogate:
    """A trained surrogate with its scalers and domain (what the sidecar describes).

    Attributes:
        weights: the regressor, per layer (W of shape (out, in), b of shape (out,)); tanh
            between layers. Its outputs are :data:`OUTPUTS`, or with a classifier those of
            each order in turn (:data:`N_BRANCHES` × 4).
        x_lo, x_hi: the input domain per input (also the scaler to [-1, 1], of both networks).
        y_mean, y_std: output scaler (residuals = y_mean + y_std * net), one per output.
        dt_free_s: (lo, hi) free-air lap-time difference follower minus leader covered by
            the training design, s (the domain is not a box in the budgets).
        meta: the rest of the sidecar (track, vehicle, ds, method, physics hash, figures).
        classifier: the order classifier's layers (one logit output, > 0: the follower is
            ahead at the line), or empty for a surrogate in one part.
    """

    weights: tuple[tuple[np.ndarray, np.ndarray], ...]
    x_lo: np.ndarray
    x_hi: np.ndarray
    y_mean: np.ndarray
    y_std: np.ndarray
    dt_free_s: tuple[float, float]
    meta: dict[str, Any]
    classifier: tuple[tuple[np.ndarray, np.ndarray], ...] = ()
    # Derived in __post_init__: the folded layers, the one-row output buffer.
    _aug: tuple[np.ndarray, ...] = field(init=False, repr=False)
    _clf_aug: tuple[np.ndarray, ...] = field(init=False, repr=False)
    _out: np.ndarray = field(init=False, repr=False)
    _row: tuple | None = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n_in = self.weights[0][0].shape[1]
        n_out = self.weights[-1][0].shape[0]
        want = len(OUTPUTS) * (N_BRANCHES if self.classifier else 1)
        if n_in != len(INPUTS) or n_out != want:
            raise ArtifactError(f"surrogate: expected {len(INPUTS)} inputs and {want} outputs, "
                                f"got {n_in} and {n_out}")
        _check_chain(self.weights)
        if self.classifier:
            _check_chain(self.classifier)
            c_in, c_out = self.classifier[0][0].shape[1], self.classifier[-1][0].shape[0]
            if c_in != len(INPUTS) or c_out != 1:
                raise ArtifactError(f"surrogate: the classifier needs {len(INPUTS)} inputs and 1 output, "
                                    f"got {c_in} and {c_out}")
        aug = _fold(self.weights, self.x_lo, self.x_hi, self.y_mean, self.y_std)
        clf = _fold(self.classifier, self.x_lo, self.x_hi, np.zeros(1), np.ones(1)) if self.classifier else ()
        object.__setattr__(self, "_aug", aug)
        object.__setattr__(self, "_clf_aug", clf)
        object.__setattr__(self, "_out", np.empty(len(OUTPUTS)))
        object.__setattr__(self, "_row", None)  # the compiled row and its packed layers, at first use

    @property
    def two_part(self) -> bool:
        """Whether the surrogate has an order classifier (a regressor branch per order)."""
        return bool(self.classifier)

    def __getstate__(self) -> dict[str, Any]:
        """The fields alone: the folded layers are derived again on arrival, and the compiled
        row is looked up by name at its first use (a pickled numba dispatcher would compile
        again in every process)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.init}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.__post_init__()

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """Residuals (n, 4) at inputs ``x`` (n, 3), assumed inside the domain; of the order the
        classifier predicts, for a surrogate in two parts."""
        out = self.branches(x)
        if not self.classifier:
            return out
        k = len(OUTPUTS)
        return np.where(self.passes(x)[:, None], out[:, k:], out[:, :k])

    def branches(self, x: np.ndarray) -> np.ndarray:
        """The regressor's outputs (n, 4 or 8) at inputs ``x``: for a surrogate in two parts,
        both orders' residuals whatever the classifier says, the passing one held to a gap
        change no larger than the staying one's (:func:`hold_pass`)."""
        out = _run(self._aug, x)
        if self.classifier:
            hold_pass(out)
        return out

    def order_logit(self, x: np.ndarray) -> np.ndarray:
        """The classifier's logit (n,) at inputs ``x``: > 0, the follower ends ahead. A surrogate
        in one part has none (ValueError)."""
        if not self.classifier:
            raise ValueError("surrogate: in one part, it has no order classifier")
        return _run(self._clf_aug, x)[:, 0]

    def passes(self, x: np.ndarray) -> np.ndarray:
        """Whether the classifier predicts that the order changes (n,), a surrogate in two parts."""
        return self.order_logit(x) > 0.0

    def residual_one(self, gap: float, e_lead: float, e_follow: float) -> np.ndarray:
        """Residuals (4,) of one lap: the race's one-row path, compiled
        (:func:`lapmodel.surrogate.kernels.residual_row`, the row the race's laps use).

        Writes into a preallocated buffer, so the returned array is overwritten by the next
        call: read it at once. Not for concurrent threads.
        """
        compiled = self._row
        if compiled is None:
            from lapmodel.surrogate import kernels

            flat, shapes = kernels.pack_layers(self._aug)
            clf, clf_shapes = kernels.pack_layers(self._clf_aug)
            compiled = (kernels.residual_row, flat, shapes, clf, clf_shapes, kernels.scratch_for(shapes, clf_shapes))
            object.__setattr__(self, "_row", compiled)
        row, flat, shapes, clf, clf_shapes, scratch = compiled
        out = self._out
        row(gap, e_lead, e_follow, flat, shapes, clf, clf_shapes, scratch, out)
        return out


def hold_pass(out: np.ndarray) -> None:
    """Hold the passing branch (outputs 4-7 of rows ``out`` (n, 8), in place) to a gap change at
    most the staying branch's: where its follower residual minus its leader's exceeds the
    staying branch's, the follower's lap residual comes down by the excess.

    A follower that passes ends ahead (gap at the line below zero), one that stays ends behind,
    so at the same inputs a pass always changes the gap by less; held so, the prediction can
    only jump down where the classifier turns to a pass, and is as monotone in the follower's
    budget as each branch is (the least of two falling curves falls).
    """
    excess = (out[:, 5] - out[:, 4]) - (out[:, 1] - out[:, 0])
    out[:, 5] -= np.maximum(excess, 0.0)


def _check_chain(weights: tuple[tuple[np.ndarray, np.ndarray], ...]) -> None:
    for w, b in weights:
        if w.shape[0] != b.shape[0]:
            raise ArtifactError(f"surrogate: layer shapes do not chain: {w.shape}, {b.shape}")
    for (w, _), (w_next, _) in zip(weights, weights[1:], strict=False):
        if w_next.shape[1] != w.shape[0]:
            raise ArtifactError(f"surrogate: layer shapes do not chain: {w.shape}, {w_next.shape}")


def _fold(weights: tuple[tuple[np.ndarray, np.ndarray], ...], x_lo: np.ndarray, x_hi: np.ndarray,
          y_mean: np.ndarray, y_std: np.ndarray) -> tuple[np.ndarray, ...]:
    """The layers with the input scaler folded into the first and the output scaler into the
    last, each as one (inputs + 1, outputs) matrix whose last row is the bias (the inputs
    carry a trailing 1)."""
    inv = 2.0 / (x_hi - x_lo)
    mid = 0.5 * (x_hi + x_lo)
    mats = [np.asarray(w, float).T.copy() for w, _ in weights]   # (in, out)
    biases = [np.asarray(b, float).copy() for _, b in weights]
    biases[0] = biases[0] - (mid * inv) @ mats[0]
    mats[0] = mats[0] * inv[:, None]
    mats[-1] = mats[-1] * y_std[None, :]
    biases[-1] = biases[-1] * y_std + y_mean
    return tuple(np.ascontiguousarray(np.vstack([m, b[None, :]])) for m, b in zip(mats, biases, strict=True))


def _run(aug: tuple[np.ndarray, ...], x: np.ndarray) -> np.ndarray:
    h = np.asarray(x, dtype=float)
    for m in aug[:-1]:
        h = np.tanh(h @ m[:-1] + m[-1])
    m = aug[-1]
    return h @ m[:-1] + m[-1]


def surrogate_to_files(s: Surrogate, stem: str | Path) -> tuple[Path, Path]:
    """Write ``<stem>.safetensors`` and ``<stem>.json`` (each atomically)."""
    from safetensors.numpy import save

    base = Path(stem)
    tensors = {}
    for i, (w, b) in enumerate(s.weights):
        tensors[f"layer{i}.weight"] = np.ascontiguousarray(w, dtype=np.float64)
        tensors[f"layer{i}.bias"] = np.ascontiguousarray(b, dtype=np.float64)
    architecture: dict[str, Any] = {"layers": _widths(s.weights), "activation": "tanh"}
    if s.classifier:
        for i, (w, b) in enumerate(s.classifier):
            tensors[f"classifier{i}.weight"] = np.ascontiguousarray(w, dtype=np.float64)
            tensors[f"classifier{i}.bias"] = np.ascontiguousarray(b, dtype=np.float64)
        architecture["classifier_layers"] = _widths(s.classifier)
    sidecar = {"schema": SCHEMA_NAME, "inputs": list(INPUTS), "outputs": list(OUTPUTS),
               "architecture": architecture,
               "x_lo": s.x_lo.tolist(), "x_hi": s.x_hi.tolist(), "y_mean": s.y_mean.tolist(),
               "y_std": s.y_std.tolist(), "dt_free_s": list(s.dt_free_s), **s.meta,
               "weights_sha256": arrays_digest(tensors)}
    weights_path, json_path = base.with_suffix(".safetensors"), base.with_suffix(".json")
    write_bytes(save(tensors), weights_path)
    write_text(json.dumps(stamp(sidecar), indent=1, sort_keys=True) + "\n", json_path)
    return weights_path, json_path




def _widths(weights: tuple[tuple[np.ndarray, np.ndarray], ...]) -> list[int]:
    return [int(weights[0][0].shape[1])] + [int(w.shape[0]) for w, _ in weights]


def load_surrogate(stem: str | Path | None = None, method: str = SHIPPED_METHOD) -> Surrogate:
    """Read weights and sidecar: ``stem``'s, or the shipped pair of ``method``.

    Raises:
        ArtifactError: a file is missing or unreadable, of another schema, a digest does not
            match (the sidecar's or the weights' content changed after training), the
            weights do not fit the sidecar (another input size, missing layers), or a
            scaler is not finite and ordered.
    """
    name = SHIPPED_STEM.format(method=method)
    if stem is None:
        root = resources.files("lapmodel") / "data" / "surrogate"
        base = Path(str(root)) / name
    else:
        base = Path(stem)
        if base.suffix in (".json", ".safetensors"):
            base = base.with_suffix("")
    json_path, weights_path = base.with_suffix(".json"), base.with_suffix(".safetensors")
    if stem is None and not json_path.is_file():
        raise ArtifactError(f"lapmodel/data/surrogate/{name}.json: no {method} surrogate is shipped for this "
                            f"track and car; build one (docs/surrogate.md) or use lap_model = \"free\"")
    try:
        meta = json.loads(json_path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ArtifactError(f"{json_path}: cannot read the surrogate sidecar ({exc.strerror or exc})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ArtifactError(f"{json_path}: not JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("schema") != SCHEMA_NAME:
        got = meta.get("schema") if isinstance(meta, dict) else meta
        raise ArtifactError(f"{json_path}: schema: expected {SCHEMA_NAME!r}, got {got!r}")
    check_digest(meta, str(json_path))
    tensors = load_stamped_arrays(weights_path, meta, json_path.name,
                                  unreadable="cannot read the surrogate weights ({exc})",
                                  remedy="restore the pair or retrain")
    try:
        n_layers = len(meta["architecture"]["layers"]) - 1
        weights = tuple((tensors[f"layer{i}.weight"].astype(float), tensors[f"layer{i}.bias"].astype(float))
                        for i in range(n_layers))
        n_clf = len(meta["architecture"].get("classifier_layers", [])) - 1
        classifier = tuple((tensors[f"classifier{i}.weight"].astype(float),
                            tensors[f"classifier{i}.bias"].astype(float)) for i in range(max(n_clf, 0)))
        fields = {k: np.asarray(meta[k], dtype=float) for k in ("x_lo", "x_hi", "y_mean", "y_std")}
        dt = (float(meta["dt_free_s"][0]), float(meta["dt_free_s"][1]))
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise ArtifactError(f"{json_path}: sidecar and weights do not fit ({exc!r})") from None
    n_y = len(OUTPUTS) * (N_BRANCHES if classifier else 1)
    for name, arr in fields.items():
        if arr.shape != ((len(INPUTS),) if name.startswith("x") else (n_y,)):
            raise ArtifactError(f"{json_path}: {name}: expected {len(INPUTS) if name.startswith('x') else n_y} "
                                f"entries, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ArtifactError(f"{json_path}: {name}: must be finite, got {arr.tolist()}")
    if not (np.all(fields["x_lo"] < fields["x_hi"]) and np.all(fields["y_std"] > 0) and dt[0] < dt[1]):
        raise ArtifactError(f"{json_path}: x_lo/x_hi, y_std, dt_free_s: need lo < hi and y_std > 0")
    if not all(np.all(np.isfinite(w)) and np.all(np.isfinite(b)) for w, b in weights + classifier):
        raise ArtifactError(f"{weights_path}: weights: must be finite")
    rest = {k: v for k, v in meta.items() if k not in ("x_lo", "x_hi", "y_mean", "y_std", "dt_free_s",
                                                       "schema", "inputs", "outputs", "architecture",
                                                       "weights_sha256", DIGEST_KEY)}
    return Surrogate(weights, fields["x_lo"], fields["x_hi"], fields["y_mean"], fields["y_std"], dt, rest,
                     classifier)
