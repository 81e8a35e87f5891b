"""A trained PPO policy as a race strategy: ``ppo:<path>``, run in numpy (no torch per lap).

A policy is two files side by side: ``NAME.safetensors`` (the actor's arrays, named as in
racesim.rl.networks.export_actor) and ``NAME.json`` (schema, architecture, the
observation/action scaling of strategies.ppo.spaces.Codec, and the hash of the physics it
was trained on). Loading executes no code (safetensors and JSON only). The hash is
checked against the race's frontier when the race starts: a policy trained on other
physics is refused with an ArtifactError instead of racing silently wrong.

``ppo:<path>`` acts deterministically (the mean action, as the paper evaluates);
``ppo:<path>?sample`` samples from the policy's Gaussian with the strategy's own rng.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lapmodel.digest import arrays_digest, load_stamped_arrays, stamp
from lapmodel.digest import check as check_digest
from lapmodel.errors import ArtifactError
from lapmodel.files import jsonable, write_text, write_via
from strategies.base import CarInfo, Decision, Observation, RaceInfo
from strategies.ppo.spaces import ACT_DIM, Codec

PAD_ROWS = 4
"""Every forward pass a race asks of a policy has a multiple of this many rows (a batch is
padded with zero rows): BLAS computes a product of one row, or a partial block of rows, with
other kernels that add in another order, so a row's bits would depend on the batch it came
in. With whole blocks (OpenBLAS's double kernels take 4 rows at a time) they do not:
tests/test_batch.py checks batches of 1-300 row by row."""

SCHEMA = "racesim-ppo-policy/2"
"""Version 2 adds the digests of the arrays and of the sidecar (:mod:`lapmodel.digest`)."""


@dataclass(frozen=True)
class NumpyActor:
    """The actor network: trunk, one head per action, state-independent log std.

    Attributes:
        trunk: (weight, bias) per trunk layer, weight shaped (out, in).
        heads: per action, ((w0, b0), (w1, b1)).
        log_std: per action.
    """

    trunk: tuple[tuple[np.ndarray, np.ndarray], ...]
    heads: tuple[tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]], ...]
    log_std: np.ndarray

    def __post_init__(self) -> None:
        # Taken once. The weights stay transposed views of the (out, in) arrays (the same BLAS
        # calls as ``h @ w.T``); the heads' first layers are stacked into one product, and
        # for mean_rows their last layers into one block-diagonal product.
        w0 = np.ascontiguousarray(np.vstack([w0 for (w0, _), _ in self.heads]))
        b0 = np.concatenate([b0 for (_, b0), _ in self.heads])
        last, start = [], 0
        for (w, _), (w1, b1) in self.heads:
            stop = start + w.shape[0]
            last.append((slice(start, stop), np.ascontiguousarray(w1[0]), float(b1[0])))
            start = stop
        trunk_t = tuple((w.T, b) for w, b in self.trunk)
        object.__setattr__(self, "_trunk_t", trunk_t)
        object.__setattr__(self, "_first", (w0.T, b0))
        object.__setattr__(self, "_last", tuple(last))
        w_last = np.zeros((b0.shape[0], len(last)))
        for j, (part, w1, _) in enumerate(last):
            w_last[part, j] = w1
        object.__setattr__(self, "_last_block", (w_last, np.array([b1 for _, _, b1 in last])))

    def mean(self, x: np.ndarray) -> np.ndarray:
        """Mean action of one observation vector (or a batch, rows)."""
        h = np.asarray(x, dtype=np.float64)
        for wt, b in self._trunk_t:  # type: ignore[attr-defined]
            h = np.tanh(h @ wt + b)
        w0t, b0 = self._first  # type: ignore[attr-defined]
        g = np.tanh(h @ w0t + b0)
        return np.stack([g[..., part] @ w1 + b1 for part, w1, b1 in self._last], axis=-1)  # type: ignore[attr-defined]

    def mean_rows(self, x: np.ndarray) -> np.ndarray:
        """Mean actions (n, n_actions) of observation rows ``x`` (n, obs_dim): the race's path.

        One product per layer over the rows padded to a multiple of :data:`PAD_ROWS`, so each
        row's result is the same whatever batch it is in (alone included); ``tanh`` and the
        biases only on the live rows (elementwise: the padding cannot change them).
        """
        n = x.shape[0]
        h = np.zeros((-(-n // PAD_ROWS) * PAD_ROWS, x.shape[1]))
        h[:n] = x
        for wt, b in self._trunk_t:  # type: ignore[attr-defined]
            z = h @ wt
            live = z[:n]
            np.add(live, b, out=live)
            np.tanh(live, out=live)
            z[n:] = 0.0
            h = z
        w0t, b0 = self._first  # type: ignore[attr-defined]
        g = h @ w0t
        live = g[:n]
        np.add(live, b0, out=live)
        np.tanh(live, out=live)
        w_last, b_last = self._last_block  # type: ignore[attr-defined]
        out = (g @ w_last)[:n]
        np.add(out, b_last, out=out)
        return out


@dataclass(frozen=True)
class PolicyFile:
    """A loaded policy: its actor, scaling and provenance."""

    path: str
    actor: NumpyActor
    codec: Codec
    physics_hash: str
    meta: dict[str, Any]


def policy_name(path: str, sample: bool = False) -> str:
    """A policy strategy's name: ``ppo:`` and its file's stem (``NAME``, ``NAME.safetensors``
    and ``NAME.json`` name one policy), ``?sample`` when it samples its actions."""
    p = Path(path)
    return f"ppo:{p.stem if p.suffix in ('.safetensors', '.json') else p.name}" + ("?sample" if sample else "")



class PolicyStrategy:
    """Races a trained policy.

    Args:
        policy: the loaded policy file.
        sample: sample actions (with the rng the race gives) instead of the mean.
    """

    def __init__(self, policy: PolicyFile, sample: bool = False) -> None:
        self.policy, self.sample = policy, bool(sample)
        self.name = policy_name(policy.path, sample)
        self._std = np.exp(policy.actor.log_std.astype(np.float64))
        self._rng: np.random.Generator | None = None  # the race's, from reset()

    def reset(self, car: CarInfo, race: RaceInfo, rng: np.random.Generator) -> None:
        """Refuse a race of other physics or other limits; keep the rng for sampling.

        Raises:
            ArtifactError: the physics hash or the race's laps, bounds or reserve differ.
        """
        p = self.policy
        want = race.frontier.physics_hash
        if p.physics_hash != want:
            raise ArtifactError(f"{p.path}: physics_hash: the policy was trained on other physics "
                                f"({p.physics_hash[:16]}…), this race's frontier has {want[:16]}…")
        problem = p.codec.matches(race)
        if problem:
            raise ArtifactError(f"{p.path}: codec: trained for another race: {problem}")
        self._rng = rng

    def action(self, obs: Observation) -> np.ndarray:
        """The action vector at this lap start (mean, or a sample)."""
        mean = self.policy.actor.mean_rows(self.policy.codec.observe(obs)[None, :])[0]
        if self.sample:
            if self._rng is None:  # sampled before any race: a fixed stream
                self._rng = np.random.default_rng(0)
            mean = mean + self._std * self._rng.standard_normal(mean.shape)
        return np.clip(mean, -1.0, 1.0)

    def decide(self, obs: Observation) -> Decision:
        """The policy's decision, through the same codec as in training."""
        if self.sample:
            return self.policy.codec.decision(self.action(obs), obs)
        return self.decide_batch([obs])[0]

    def batch_key(self) -> tuple[str, int, bool]:
        """Strategies of one loaded policy and mode are decided together: the deterministic
        ones alike (:meth:`decide_batch`), the sampling ones each with its own car's rng
        (:meth:`decide_batch_of`)."""
        return ("ppo", id(self.policy), self.sample)

    def decide_batch_of(self, strategies: Sequence[PolicyStrategy],
                        observations: Sequence[Observation]) -> list[Decision]:
        """The decisions of ``strategies`` (all of this one's key) at their observations: one
        padded forward pass for the means; a sampling strategy then draws its row's noise from
        its own rng, as :meth:`action` does."""
        if not self.sample:
            return self.decide_batch(observations)
        codec = self.policy.codec
        means = self.policy.actor.mean_rows(codec.observe_rows(observations))
        out = []
        for s, mean, obs in zip(strategies, means, observations, strict=True):
            if s._rng is None:  # sampled before any race: a fixed stream
                s._rng = np.random.default_rng(0)
            out.append(codec.decision(np.clip(mean + s._std * s._rng.standard_normal(mean.shape), -1.0, 1.0), obs))
        return out

    def decide_batch(self, observations: Sequence[Observation]) -> list[Decision]:
        """The decisions of many cars' lap starts at once (deterministic policies only): one
        padded forward pass (:meth:`NumpyActor.mean_rows`), each row as :meth:`decide`'s."""
        if self.sample:
            return [self.decide(obs) for obs in observations]
        codec = self.policy.codec
        # each row as observe() gives it (float32, widened for the forward pass), and each
        # decision as decision() gives it
        return codec.decisions_of(self.policy.actor.mean_rows(codec.observe_rows(observations)), observations)


class RandomActionStrategy:
    """Uniform random actions through a codec: the baseline a trained policy must beat.

    Args:
        codec: the observation/action scaling (a trained policy's, to compare like with like).
    """

    name = "random-actions"

    def __init__(self, codec: Codec) -> None:
        self.codec = codec
        self._rng = np.random.default_rng(0)

    def reset(self, car: CarInfo, race: RaceInfo, rng: np.random.Generator) -> None:
        """Draw from the rng the race gives (a race stays reproducible from its seed)."""
        self._rng = rng

    def decide(self, obs: Observation) -> Decision:
        """A uniform action in [-1, 1]^3, decoded."""
        return self.codec.decision(self._rng.uniform(-1.0, 1.0, ACT_DIM), obs)


def load_policy_strategy(spec: str) -> PolicyStrategy:
    """The strategy of ``ppo:<spec>``; ``<path>?sample`` samples actions.

    Raises:
        ArtifactError: the file is missing or is not a policy.
    """
    path, _, option = spec.partition("?")
    if option not in ("", "sample"):
        raise ArtifactError(f"ppo:{spec}: unknown option {option!r}; use ppo:<path> or ppo:<path>?sample")
    return PolicyStrategy(load_policy(path), sample=option == "sample")


def policy_files(path: str | Path) -> tuple[Path, Path]:
    """The weights and the sidecar that ``path`` names (``NAME``, ``NAME.safetensors`` or
    ``NAME.json``); a shipped policy named from the repository root is found in the package."""
    p = Path(path)
    stem = p.with_suffix("") if p.suffix in (".safetensors", ".json") else p
    if not p.is_absolute() and p.parts[:1] == ("strategies",) and not stem.with_suffix(".json").is_file():
        # A shipped policy named from the repository root (ppo:strategies/ppo/data/NAME) is
        # package data: found wherever the run starts and however racesim was installed.
        packaged = Path(__file__).resolve().parents[2] / stem
        if packaged.with_suffix(".json").is_file():
            stem = packaged
    return stem.with_suffix(".safetensors"), stem.with_suffix(".json")


_LOADED: dict[tuple, PolicyFile] = {}
"""Policies read in this process, by their files' identities, sizes and modification times: a
policy is read once however many races make a strategy of it (a file rewritten in place
is read again)."""
_LOADED_MAX = 16
_PAIRS: dict[tuple[str, str], tuple[Path, Path]] = {}
"""The two files a policy path names, by the path as given and the working directory."""


def load_policy(path: str | Path) -> PolicyFile:
    """Read ``NAME.safetensors`` and ``NAME.json`` (either path, or NAME, may be given).

    Loaded policies are kept for the process (they are never changed), keyed by the two
    files' device and inode numbers, sizes and modification times.

    Raises:
        ArtifactError: a file is missing, unreadable, of another schema, or its arrays do
            not fit the architecture it declares.
    """
    where = (str(path), os.getcwd())
    pair = _PAIRS.get(where)
    if pair is None:
        if len(_PAIRS) >= 4 * _LOADED_MAX:
            _PAIRS.clear()
        pair = _PAIRS[where] = policy_files(path)
    weights, sidecar = pair
    try:  # the files themselves (device, inode), as they are now (size, modification time)
        stats = [(st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns) for st in map(os.stat, pair)]
    except OSError:
        stats = None  # missing or unreadable: _read says which
    if stats is not None:
        key = (*where, *stats)
        policy = _LOADED.get(key)
        if policy is None:
            policy = _read(path, weights, sidecar)
            if len(_LOADED) >= _LOADED_MAX:
                _LOADED.pop(next(iter(_LOADED)))
            _LOADED[key] = policy
        return policy
    return _read(path, weights, sidecar)


def _read(path: str | Path, weights: Path, sidecar: Path) -> PolicyFile:
    for f in (weights, sidecar):
        if not f.is_file():
            raise ArtifactError(f"{f}: not a policy: file missing (a policy is NAME.safetensors + NAME.json)")
    try:
        doc = json.loads(sidecar.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ArtifactError(f"{sidecar}: not a policy sidecar: {exc}") from None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        got = doc.get("schema") if isinstance(doc, dict) else type(doc).__name__
        raise ArtifactError(f"{sidecar}: schema: expected {SCHEMA!r}, got {got!r}")
    check_digest(doc, str(sidecar))
    arrays = load_stamped_arrays(weights, doc, sidecar.name, unreadable="not a safetensors file: {exc}",
                                 remedy="restore the pair or train again")
    codec = Codec.from_dict(doc.get("codec") or {}, str(sidecar))
    actor = actor_from_arrays(arrays, doc.get("architecture"), str(weights), codec.obs_dim)
    physics = doc.get("physics_hash")
    if not isinstance(physics, str) or not physics:
        raise ArtifactError(f"{sidecar}: physics_hash: missing, got {physics!r}")
    return PolicyFile(str(weights), actor, codec, physics, dict(doc.get("meta") or {}))


def actor_from_arrays(arrays: dict[str, np.ndarray], arch: Any, source: str, want_obs_dim: int) -> NumpyActor:
    """Check the arrays against the declared architecture (and the codec's ``want_obs_dim``
    components) and assemble the actor."""
    if not isinstance(arch, dict):
        raise ArtifactError(f"{source}: architecture: missing in the sidecar")
    try:
        widths = [int(w) for w in arch["trunk"]]
        hidden, n_act, obs_dim = int(arch["head_hidden"]), int(arch["n_actions"]), int(arch["obs_dim"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ArtifactError(f"{source}: architecture: unusable ({type(exc).__name__}: {exc})") from None
    if (obs_dim, n_act, arch.get("activation")) != (want_obs_dim, ACT_DIM, "tanh"):
        raise ArtifactError(f"{source}: architecture: expected obs_dim {want_obs_dim}, {ACT_DIM} actions, tanh; "
                            f"got {obs_dim}, {n_act}, {arch.get('activation')!r}")

    def take(name: str, shape: tuple[int, ...]) -> np.ndarray:
        a = arrays.get(name)
        if a is None or tuple(a.shape) != shape or not np.all(np.isfinite(a)):
            got = None if a is None else tuple(a.shape)
            raise ArtifactError(f"{source}: {name}: expected finite array of shape {shape}, got {got}")
        return a.astype(np.float64)

    trunk, d = [], obs_dim
    for i, w in enumerate(widths):
        trunk.append((take(f"trunk.{i}.weight", (w, d)), take(f"trunk.{i}.bias", (w,))))
        d = w
    heads = tuple(((take(f"head.{j}.0.weight", (hidden, d)), take(f"head.{j}.0.bias", (hidden,))),
                   (take(f"head.{j}.1.weight", (1, hidden)), take(f"head.{j}.1.bias", (1,))))
                  for j in range(n_act))
    return NumpyActor(tuple(trunk), heads, take("log_std", (n_act,)))


def save_policy(path: str | Path, arrays: dict[str, np.ndarray], architecture: dict[str, Any],
                codec: Codec, physics_hash: str, meta: dict[str, Any] | None = None) -> tuple[Path, Path]:
    """Write ``NAME.safetensors`` and ``NAME.json`` atomically (temporary file, then rename)."""
    from safetensors.numpy import save_file

    weights, sidecar = policy_files(path)
    arrays = {k: np.ascontiguousarray(v) for k, v in arrays.items()}
    write_via(weights, lambda tmp: save_file(arrays, tmp))
    doc = {"schema": SCHEMA, "architecture": architecture, "codec": codec.to_dict(),
           "physics_hash": physics_hash, "meta": jsonable(meta or {}), "weights_sha256": arrays_digest(arrays)}
    write_text(json.dumps(stamp(doc), indent=2) + "\n", sidecar)
    return weights, sidecar


