"""Training files: TOML -> validated, frozen :class:`TrainConfig` (scenarios/train.toml).

Every key is checked: an unknown key, a wrong type or a value out of range is one
InputError naming the file, the field and the value. The race itself is an ordinary
scenario file named by ``train.scenario`` (relative to the training file), so its noise,
chargers and constants apply in training exactly as in ``racesim run``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lapmodel.errors import InputError
from racesim.rl.reward import RewardConfig


@dataclass(frozen=True)
class RunSpec:
    """``[train]``: what to train on and for how long."""

    scenario: str
    seed: int = 0
    total_timesteps: int = 200_000
    """Hard budget of learner decisions (lap starts)."""


@dataclass(frozen=True)
class PPOSpec:
    """``[ppo]``: SB3 PPO and network settings."""

    learning_rate: float = 3e-4
    n_steps: int = 2048
    batch_size: int = 256
    n_epochs: int = 10
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    adam_beta1: float = 0.99
    adam_beta2: float = 0.99
    adam_eps: float = 1e-8
    trunk: tuple[int, ...] = (64, 64)
    head_hidden: int = 32
    log_std_init: float = 0.0
    """Initial log standard deviation of every action (SB3's default 0: std 1 on [-1, 1])."""
    log_std_init_by_action: tuple[float, ...] = ()
    """Per action (budget or gap target, pit threshold, charge), replacing ``log_std_init``
    when given: exploration can then be wide on the budget and narrow on the pit rule."""


@dataclass(frozen=True)
class ActionSpec:
    """``[actions]``: the scaling of the action components (strategies.ppo.spaces)."""

    gap_change_s: float = 2.0
    pit_threshold_delta: float = 0.2
    charge_delta: float = 0.3


@dataclass(frozen=True)
class PoolSpec:
    """``[pool]``: opponents, evaluation and the stopping rule."""

    floor: float = 0.1
    admit_rate: float = 0.7
    eval_interval: int = 10_000
    eval_seeds: int = 10
    patience: int = 100_000
    strategies: tuple[str, ...] = ()
    """Starting members; empty: ζ and every heuristic."""


@dataclass(frozen=True)
class TrainConfig:
    """A whole validated training file."""

    run: RunSpec
    ppo: PPOSpec = field(default_factory=PPOSpec)
    reward: RewardConfig = field(default_factory=RewardConfig)
    actions: ActionSpec = field(default_factory=ActionSpec)
    pool: PoolSpec = field(default_factory=PoolSpec)
    source: str = "<dict>"

    @property
    def scenario_path(self) -> Path:
        """The race scenario, resolved against the training file's directory."""
        p = Path(self.run.scenario)
        return p if p.is_absolute() or self.source == "<dict>" else Path(self.source).parent / p


Check = Callable[[Any], str | None]


def _gt0(v: Any) -> str | None:
    return None if v > 0 else "must be > 0"


def _ge0(v: Any) -> str | None:
    return None if v >= 0 else "must be >= 0"


def _unit(v: Any) -> str | None:
    return None if 0 < v <= 1 else "must lie in (0, 1]"


def _beta(v: Any) -> str | None:
    return None if 0 <= v < 1 else "must lie in [0, 1)"


def _three(v: Any) -> str | None:
    return None if len(v) in (0, 3) else "must list one value per action (3), or none"


def _widths(v: Any) -> str | None:
    return None if v and all(w > 0 for w in v) else "must be a non-empty list of positive widths"


_SECTIONS: dict[str, tuple[str, type, dict[str, Check]]] = {
    "train": ("run", RunSpec, {"seed": _ge0, "total_timesteps": _gt0}),
    "ppo": ("ppo", PPOSpec, {"learning_rate": _gt0, "n_steps": _gt0, "batch_size": _gt0,
                             "n_epochs": _gt0, "gae_lambda": _unit, "clip_range": _gt0,
                             "ent_coef": _ge0, "adam_beta1": _beta, "adam_beta2": _beta,
                             "adam_eps": _gt0, "trunk": _widths, "head_hidden": _gt0,
                             "log_std_init_by_action": _three}),
    "reward": ("reward", RewardConfig, {"w_win": _ge0, "w_gap": _ge0, "w_pred": _ge0,
                                        "gamma": _unit, "gap_clip_s": _gt0}),
    "actions": ("actions", ActionSpec, {"gap_change_s": _gt0, "pit_threshold_delta": _ge0,
                                        "charge_delta": _ge0}),
    "pool": ("pool", PoolSpec, {"floor": _unit, "admit_rate": _beta, "eval_interval": _gt0,
                                "eval_seeds": _gt0, "patience": _gt0}),
}


def load_train_config(path: str | Path) -> TrainConfig:
    """Read and validate a training file.

    Raises:
        InputError: the file is missing, not TOML, or a field is wrong.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"{p}: cannot read training file: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: not valid TOML: {exc}") from None
    return train_config_from_dict(data, source=str(p))


def train_config_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> TrainConfig:
    """Validate a training file given as nested dicts."""
    for key in data:
        if key not in _SECTIONS:
            raise InputError(f"{source}: {key}: unknown section, expected one of {', '.join(_SECTIONS)}")
    if "train" not in data:
        raise InputError(f"{source}: train: missing section (with scenario = \"...\")")
    parts = {}
    for name, (attr, cls, checks) in _SECTIONS.items():
        if name in data:
            table = data[name]
            if not isinstance(table, Mapping):
                raise InputError(f"{source}: {name}: must be a table, got {table!r}")
            parts[attr] = _build(cls, table, checks, name, source)
    if parts.get("ppo") and parts["ppo"].batch_size > parts["ppo"].n_steps:
        raise InputError(f"{source}: ppo.batch_size: must be <= n_steps ({parts['ppo'].n_steps}), "
                         f"got {parts['ppo'].batch_size}")
    return TrainConfig(source=source, **parts)


def _build(cls: type, table: Mapping[str, Any], checks: dict[str, Check], where: str, source: str) -> Any:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values = {}
    for key, raw in table.items():
        if key not in fields:
            raise InputError(f"{source}: {where}.{key}: unknown key, expected one of {', '.join(fields)}")
        value = _coerce(raw, fields[key].type, f"{source}: {where}.{key}")
        problem = checks.get(key, lambda v: None)(value)
        if problem:
            raise InputError(f"{source}: {where}.{key}: {problem}, got {raw!r}")
        values[key] = value
    for name, f in fields.items():
        if name not in values and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise InputError(f"{source}: {where}.{name}: missing")
    return cls(**values)


def _coerce(value: Any, annotation: Any, where: str) -> Any:
    kind = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", str(annotation))
    if kind == "int" and isinstance(value, int) and not isinstance(value, bool):
        return value
    if kind == "float" and isinstance(value, int | float) and not isinstance(value, bool):
        if not math.isfinite(value):
            raise InputError(f"{where}: must be finite, got {value!r}")
        return float(value)
    if kind == "str" and isinstance(value, str):
        return value
    if kind == "tuple[int, ...]" and isinstance(value, list) and all(
            isinstance(v, int) and not isinstance(v, bool) for v in value):
        return tuple(value)
    if kind == "tuple[str, ...]" and isinstance(value, list) and all(isinstance(v, str) for v in value):
        return tuple(value)
    if kind == "tuple[float, ...]" and isinstance(value, list) and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value):
        return tuple(float(v) for v in value)
    words = {"int": "an integer", "float": "a number", "str": "a string",
             "tuple[int, ...]": "a list of integers", "tuple[str, ...]": "a list of strings",
             "tuple[float, ...]": "a list of numbers"}
    raise InputError(f"{where}: must be {words.get(kind, kind)}, got {value!r}")
