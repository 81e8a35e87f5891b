"""Training files: TOML -> validated, frozen :class:`TrainConfig` (scenarios/train.toml).

Every key is checked: an unknown key, a wrong type or a value out of range is one
InputError naming the file, the field and the value. The race itself is an ordinary
scenario file named by ``train.scenario`` (relative to the training file), so its noise,
chargers and constants apply in training exactly as in ``racesim run``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from lapmodel.config import (
    Checked,
    FieldError,
    at_most,
    build,
    interval,
    non_negative,
    open_fraction,
    positive,
    read_toml,
)
from racesim.rl.reward import RewardConfig

MAX_TIMESTEPS = 10**9
"""A billion lap starts is about 20 million races: far beyond any run this code can finish."""

_beta = interval(0.0, 1.0, hi_open=True)


def _one_per_action(v: Any) -> str | None:
    return None if len(v) in (0, 3) else "must list one value per action (3), or none"


def _widths(v: Any) -> str | None:
    return None if v and all(w > 0 for w in v) else "must be a non-empty list of positive widths"


@dataclass(frozen=True)
class RunSpec(Checked):
    """``[train]``: what to train on and for how long."""

    scenario: str
    seed: Annotated[int, non_negative] = 0
    total_timesteps: Annotated[int, positive, at_most(MAX_TIMESTEPS)] = 200_000
    """Hard budget of learner decisions (lap starts)."""


@dataclass(frozen=True)
class PPOSpec(Checked):
    """``[ppo]``: SB3 PPO and network settings."""

    learning_rate: Annotated[float, positive] = 3e-4
    n_steps: Annotated[int, positive] = 2048
    """Decisions per environment per rollout: a rollout is ``n_steps * n_envs`` decisions."""
    n_envs: Annotated[int, positive, at_most(256)] = 1
    """Races stepped side by side (an SB3 VecEnv): SB3 asks its policy for all of them at once."""
    batch_size: Annotated[int, positive] = 256
    n_epochs: Annotated[int, positive] = 10
    gae_lambda: Annotated[float, open_fraction] = 0.95
    clip_range: Annotated[float, positive] = 0.2
    ent_coef: Annotated[float, non_negative] = 0.0
    adam_beta1: Annotated[float, _beta] = 0.99
    adam_beta2: Annotated[float, _beta] = 0.99
    adam_eps: Annotated[float, positive] = 1e-8
    trunk: Annotated[tuple[int, ...], _widths] = (64, 64)
    head_hidden: Annotated[int, positive] = 32
    log_std_init: float = 0.0
    """Initial log standard deviation of every action (SB3's default 0: std 1 on [-1, 1])."""
    log_std_init_by_action: Annotated[tuple[float, ...], _one_per_action] = ()
    """Per action (budget or gap target, pit threshold, charge), replacing ``log_std_init``
    when given: exploration can then be wide on the budget and narrow on the pit rule."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.batch_size > self.n_steps * self.n_envs:
            raise FieldError("batch_size", f"must be <= n_steps * n_envs ({self.n_steps * self.n_envs})",
                             self.batch_size)


@dataclass(frozen=True)
class ActionSpec(Checked):
    """``[actions]``: the scaling of the action components (strategies.ppo.spaces)."""

    gap_change_s: Annotated[float, positive] = 2.0
    pit_threshold_delta: Annotated[float, non_negative] = 0.2
    charge_delta: Annotated[float, non_negative] = 0.3
    finish_cap: bool = False
    """The last-stint rule (strategies.ppo.spaces): no stop and no budget beyond the pace
    that reaches the finish, once ζ would not stop again."""


@dataclass(frozen=True)
class ObservationSpec(Checked):
    """``[observations]``: what the policy sees beyond the paper's observation (strategies.ppo.spaces)."""

    pace: bool = False
    """The affordable pace: the budget each lap left could spend without charging again."""


@dataclass(frozen=True)
class PoolSpec(Checked):
    """``[pool]``: opponents, evaluation and the stopping rule."""

    floor: Annotated[float, open_fraction] = 0.1
    admit_rate: Annotated[float, _beta] = 0.7
    eval_interval: Annotated[int, positive] = 10_000
    eval_seeds: Annotated[int, positive] = 10
    patience: Annotated[int, positive] = 100_000
    strategies: tuple[str, ...] = ()
    """Starting members; empty: ζ and every heuristic."""


@dataclass(frozen=True)
class TrainConfig(Checked):
    """A whole validated training file; its sections are named as in the file."""

    train: RunSpec
    ppo: PPOSpec = field(default_factory=PPOSpec)
    reward: RewardConfig = field(default_factory=RewardConfig)
    actions: ActionSpec = field(default_factory=ActionSpec)
    observations: ObservationSpec = field(default_factory=ObservationSpec)
    pool: PoolSpec = field(default_factory=PoolSpec)
    source: str = "<dict>"

    @property
    def scenario_path(self) -> Path:
        """The race scenario, resolved against the training file's directory."""
        p = Path(self.train.scenario)
        return p if p.is_absolute() or self.source == "<dict>" else Path(self.source).parent / p


def load_train_config(path: str | Path) -> TrainConfig:
    """Read and validate a training file.

    Raises:
        InputError: the file is missing, not TOML, or a field is wrong.
    """
    p = Path(path)
    return train_config_from_dict(read_toml(p, str(p), "training file"), source=str(p))


def train_config_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> TrainConfig:
    """Validate a training file given as nested dicts.

    Raises:
        InputError: naming ``source`` and the field, e.g. ``t.toml: ppo.n_steps: ...``.
    """
    return build(TrainConfig, data, source, given={"source": source})
