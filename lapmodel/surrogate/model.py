"""The neural surrogate of the Nash lap: numpy inference of a small MLP, and its artifact.

The network maps the scaled inputs ``(gap, leader budget, follower budget)`` to the scaled
*residuals* of the Nash lap against two free-air laps: ``lap_time - T_free(budget)`` and
``energy_used - E_free(budget)`` for leader and follower. The gap at the next line follows
as ``gap + t_follower - t_leader``, so far apart (residuals zero) the free-air answer is
exact, and the race adds the residuals to its own frontier.

Inference is plain numpy (``tanh`` layers, preallocated): no torch on the race path. The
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
SHIPPED_NAME = "zandvoort_inmotion"
"""Stem of the shipped weights and sidecar in ``lapmodel/data/surrogate/``."""


@dataclass(frozen=True, eq=False)
class Surrogate:
    """A trained MLP with its scalers and domain (what the sidecar describes).

    Attributes:
        weights: per layer (W of shape (out, in), b of shape (out,)); tanh between layers.
        x_lo, x_hi: the input domain per input (also the scaler to [-1, 1]).
        y_mean, y_std: output scaler (residuals = y_mean + y_std * net).
        dt_free_s: (lo, hi) free-air lap-time difference follower minus leader covered by
            the training design, s (the domain is not a box in the budgets).
        meta: the rest of the sidecar (track, vehicle, ds, physics hash, figures).
    """

    weights: tuple[tuple[np.ndarray, np.ndarray], ...]
    x_lo: np.ndarray
    x_hi: np.ndarray
    y_mean: np.ndarray
    y_std: np.ndarray
    dt_free_s: tuple[float, float]
    meta: dict[str, Any]
    # Derived in __post_init__: the folded layers and the batch-1 buffers.
    _aug: tuple[np.ndarray, ...] = field(init=False, repr=False)
    _bufs: tuple[np.ndarray, ...] = field(init=False, repr=False)
    _views: tuple[np.ndarray, ...] = field(init=False, repr=False)
    _out: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n_in = self.weights[0][0].shape[1]
        n_out = self.weights[-1][0].shape[0]
        if n_in != len(INPUTS) or n_out != len(OUTPUTS):
            raise ArtifactError(f"surrogate: expected {len(INPUTS)} inputs and {len(OUTPUTS)} outputs, "
                                f"got {n_in} and {n_out}")
        for (w, b), (w_next, _) in zip(self.weights, self.weights[1:], strict=False):
            if w.shape[0] != b.shape[0] or w_next.shape[1] != w.shape[0]:
                raise ArtifactError(f"surrogate: layer shapes do not chain: {w.shape}, {b.shape}, {w_next.shape}")
        # Fold the input scaler into the first layer and the output scaler into the last, and
        # append each bias as a last row (inputs carry a trailing 1): the batch-1 path is then
        # two numpy calls per layer in preallocated buffers.
        inv = 2.0 / (self.x_hi - self.x_lo)
        mid = 0.5 * (self.x_hi + self.x_lo)
        mats = [np.asarray(w, float).T.copy() for w, _ in self.weights]   # (in, out)
        biases = [np.asarray(b, float).copy() for _, b in self.weights]
        biases[0] = biases[0] - (mid * inv) @ mats[0]
        mats[0] = mats[0] * inv[:, None]
        mats[-1] = mats[-1] * self.y_std[None, :]
        biases[-1] = biases[-1] * self.y_std + self.y_mean
        aug = tuple(np.ascontiguousarray(np.vstack([m, b[None, :]])) for m, b in zip(mats, biases, strict=True))
        bufs = [np.ones(len(INPUTS) + 1)] + [np.ones(m.shape[1] + 1) for m in mats[:-1]]
        object.__setattr__(self, "_aug", aug)
        object.__setattr__(self, "_bufs", tuple(bufs))
        object.__setattr__(self, "_views", tuple(b[:-1] for b in bufs[1:]))
        object.__setattr__(self, "_out", np.empty(len(OUTPUTS)))

    def __getstate__(self) -> dict[str, Any]:
        """The fields alone: the buffers' views into each other do not survive a pickle
        (each view would arrive as an array of its own), so they are derived again."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.init}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.__post_init__()

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """Residuals (n, 4) at inputs ``x`` (n, 3), assumed inside the domain."""
        h = np.asarray(x, dtype=float)
        for m in self._aug[:-1]:
            h = np.tanh(h @ m[:-1] + m[-1])
        m = self._aug[-1]
        return h @ m[:-1] + m[-1]

    def residual_one(self, gap: float, e_lead: float, e_follow: float) -> np.ndarray:
        """Residuals (4,) of one lap: the batch-1 path of the race.

        Works in preallocated buffers (numpy's ``out=``), so the returned array is
        overwritten by the next call: read it at once. Not for concurrent threads.
        """
        x = self._bufs[0]
        x[0], x[1], x[2] = gap, e_lead, e_follow
        dot, tanh = np.dot, np.tanh
        h = x
        for m, view, full in zip(self._aug[:-1], self._views, self._bufs[1:], strict=True):
            dot(h, m, out=view)
            tanh(view, out=view)
            h = full
        out = self._out
        dot(h, self._aug[-1], out=out)
        return out


def surrogate_to_files(s: Surrogate, stem: str | Path) -> tuple[Path, Path]:
    """Write ``<stem>.safetensors`` and ``<stem>.json`` (each atomically)."""
    from safetensors.numpy import save

    base = Path(stem)
    tensors = {}
    for i, (w, b) in enumerate(s.weights):
        tensors[f"layer{i}.weight"] = np.ascontiguousarray(w, dtype=np.float64)
        tensors[f"layer{i}.bias"] = np.ascontiguousarray(b, dtype=np.float64)
    sidecar = {"schema": SCHEMA_NAME, "inputs": list(INPUTS), "outputs": list(OUTPUTS),
               "architecture": {"layers": [int(s.weights[0][0].shape[1])] + [int(w.shape[0]) for w, _ in s.weights],
                                "activation": "tanh"},
               "x_lo": s.x_lo.tolist(), "x_hi": s.x_hi.tolist(), "y_mean": s.y_mean.tolist(),
               "y_std": s.y_std.tolist(), "dt_free_s": list(s.dt_free_s), **s.meta,
               "weights_sha256": arrays_digest(tensors)}
    weights_path, json_path = base.with_suffix(".safetensors"), base.with_suffix(".json")
    write_bytes(save(tensors), weights_path)
    write_text(json.dumps(stamp(sidecar), indent=1, sort_keys=True) + "\n", json_path)
    return weights_path, json_path




def load_surrogate(stem: str | Path | None = None) -> Surrogate:
    """Read weights and sidecar (the shipped pair unless ``stem`` is given).

    Raises:
        ArtifactError: a file is missing or unreadable, of another schema, a digest does not
            match (the sidecar's or the weights' content changed after training), the
            weights do not fit the sidecar (another input size, missing layers), or a
            scaler is not finite and ordered.
    """
    if stem is None:
        root = resources.files("lapmodel") / "data" / "surrogate"
        base = Path(str(root)) / SHIPPED_NAME
    else:
        base = Path(stem)
        if base.suffix in (".json", ".safetensors"):
            base = base.with_suffix("")
    json_path, weights_path = base.with_suffix(".json"), base.with_suffix(".safetensors")
    if stem is None and not json_path.is_file():
        raise ArtifactError(f"lapmodel/data/surrogate/{SHIPPED_NAME}.json: no surrogate is shipped for this "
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
        fields = {k: np.asarray(meta[k], dtype=float) for k in ("x_lo", "x_hi", "y_mean", "y_std")}
        dt = (float(meta["dt_free_s"][0]), float(meta["dt_free_s"][1]))
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise ArtifactError(f"{json_path}: sidecar and weights do not fit ({exc!r})") from None
    for name, arr in fields.items():
        if arr.shape != ((len(INPUTS),) if name.startswith("x") else (len(OUTPUTS),)):
            raise ArtifactError(f"{json_path}: {name}: expected {len(INPUTS) if name.startswith('x') else len(OUTPUTS)} "
                                f"entries, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ArtifactError(f"{json_path}: {name}: must be finite, got {arr.tolist()}")
    if not (np.all(fields["x_lo"] < fields["x_hi"]) and np.all(fields["y_std"] > 0) and dt[0] < dt[1]):
        raise ArtifactError(f"{json_path}: x_lo/x_hi, y_std, dt_free_s: need lo < hi and y_std > 0")
    if not all(np.all(np.isfinite(w)) and np.all(np.isfinite(b)) for w, b in weights):
        raise ArtifactError(f"{weights_path}: weights: must be finite")
    rest = {k: v for k, v in meta.items() if k not in ("x_lo", "x_hi", "y_mean", "y_std", "dt_free_s",
                                                       "schema", "inputs", "outputs", "architecture",
                                                       "weights_sha256", DIGEST_KEY)}
    return Surrogate(weights, fields["x_lo"], fields["x_hi"], fields["y_mean"], fields["y_std"], dt, rest)
