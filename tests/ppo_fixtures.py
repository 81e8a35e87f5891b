"""Helpers of the PPO tests: policy files with known outputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from strategies.ppo.policy import save_policy
from strategies.ppo.spaces import ACT_DIM, OBS_DIM, Codec

ARCH = {"trunk": [8], "head_hidden": 4, "activation": "tanh", "n_actions": ACT_DIM, "obs_dim": OBS_DIM}


def constant_policy(path: Path, action, codec: Codec, physics_hash: str, log_std: float = -1.0) -> Path:
    """A policy file whose mean action is ``action`` everywhere (zero output weights, bias = action)."""
    return _policy(path, codec, physics_hash, np.random.default_rng(0), log_std, action)


def random_policy(path: Path, codec: Codec, physics_hash: str, rng: np.random.Generator) -> Path:
    """A policy file with random weights everywhere: its actions depend on every observation component."""
    return _policy(path, codec, physics_hash, rng, -1.0, None)


def _policy(path: Path, codec: Codec, physics_hash: str, rng: np.random.Generator, log_std: float, action) -> Path:
    arrays = {"trunk.0.weight": rng.normal(size=(8, codec.obs_dim)).astype(np.float32),
              "trunk.0.bias": np.zeros(8, np.float32),
              "log_std": np.full(ACT_DIM, log_std, np.float32)}
    for j in range(ACT_DIM):
        arrays[f"head.{j}.0.weight"] = rng.normal(size=(4, 8)).astype(np.float32)
        arrays[f"head.{j}.0.bias"] = np.zeros(4, np.float32)
        if action is None:
            arrays[f"head.{j}.1.weight"] = rng.normal(size=(1, 4)).astype(np.float32)
            arrays[f"head.{j}.1.bias"] = np.zeros(1, np.float32)
        else:
            arrays[f"head.{j}.1.weight"] = np.zeros((1, 4), np.float32)
            arrays[f"head.{j}.1.bias"] = np.array([action[j]], np.float32)
    weights, _ = save_policy(path, arrays, {**ARCH, "obs_dim": codec.obs_dim}, codec, physics_hash, {"test": True})
    return weights
