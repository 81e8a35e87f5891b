"""Training: SB3 PPO against the opponent pool, with evaluation, admission and a stopping rule.

:func:`train` builds the race from the training file's scenario, the pool env
(racesim.rl.env), and an SB3 ``PPO`` with :class:`~racesim.rl.networks.HeadsPolicy`
and Adam with β1 = β2 = 0.99 and an explicit eps (Dohare et al., "Overcoming Policy
Collapse in Deep Reinforcement Learning"). A :class:`PoolCallback` evaluates the learner
against every member from both seats every ``eval_interval`` decisions, admits a frozen copy
when it beats all of them in more than ``admit_rate`` of the races, re-weights the
sampling, writes a checkpoint and the curves, and stops the run (``_on_step`` returns
False) once ``patience`` decisions pass without an admission: the learner can no longer
beat the whole pool. ``total_timesteps`` is the hard budget.

Checkpoints hold no pickled objects: the policy's state dict as safetensors, the
optimizer's state dict through ``torch.save`` (loaded with ``weights_only=True``), and
the pool and counters as JSON (racesim.rl.checkpoint). A run resumes from its
directory's checkpoint; it is then deterministic given where it stopped, but not
identical to an uninterrupted run (the rollout buffer and environment state restart).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import VecEnv

from lapmodel.numerics import pin_cpu_kernels
from racesim.race import RaceSetup, prepare
from racesim.rl import checkpoint as ckpt
from racesim.rl.config import TrainConfig
from racesim.rl.env import PoolRaceEnv, RaceParallelEnv
from racesim.rl.networks import HeadsPolicy, architecture, export_actor
from racesim.rl.pool import (
    Duel,
    Matchup,
    Member,
    OpponentPool,
    evaluation_duels,
    matchup,
    race_duels,
)
from racesim.rl.vec_env import PoolVecEnv, ProcessVecEnv
from racesim.scenario import load_scenario
from strategies.ppo.policy import PolicyFile, PolicyStrategy, actor_from_arrays, save_policy
from strategies.ppo.spaces import Codec


@dataclass(frozen=True)
class TrainResult:
    """What a run produced.

    Attributes:
        timesteps: learner decisions trained on (over all resumptions).
        pool: member names at the end.
        stopped: why training ended ("patience", "budget").
        files: the outputs written.
        time_s: wall seconds of this run (not of earlier ones it resumed) spent collecting
            rollouts ("collection"), in PPO's updates ("updates") and in the pool's
            evaluation races and checkpoints ("evaluation").
    """

    timesteps: int
    pool: tuple[str, ...]
    stopped: str
    files: tuple[Path, ...]
    time_s: dict[str, float] = field(default_factory=dict)


def make_env(cfg: TrainConfig, setup: RaceSetup, codec: Codec, pool: OpponentPool,
             workers: int = 1) -> PoolVecEnv | ProcessVecEnv:
    """``n_envs`` pool environments side by side: SB3 asks its policy for every environment's
    decision in one call, and the opponents' policies are asked in batches across the
    environments. Each environment draws its own seats, opponents and seeds (SB3 seeds
    environment ``i`` with ``seed + i``); the episode rewards are recorded as SB3's Monitor
    records them. With ``workers`` above 1 the races are stepped in that many processes
    (:class:`ProcessVecEnv`), and every race is the same as in one."""
    if workers > 1:
        return ProcessVecEnv(setup, cfg.reward, codec, pool, cfg.ppo.n_envs, workers)
    return PoolVecEnv([lambda: PoolRaceEnv(RaceParallelEnv(setup, cfg.reward, codec), pool.sample)
                       for _ in range(cfg.ppo.n_envs)])


def make_model(cfg: TrainConfig, env: PoolRaceEnv | VecEnv) -> PPO:
    """SB3 PPO with the shared-trunk, separate-heads policy and Dohare et al.'s Adam."""
    p = cfg.ppo
    kwargs = {"trunk": p.trunk, "head_hidden": p.head_hidden, "log_std_init": p.log_std_init,
              "optimizer_class": torch.optim.Adam,
              "optimizer_kwargs": {"betas": (p.adam_beta1, p.adam_beta2), "eps": p.adam_eps}}
    model = PPO(HeadsPolicy, env, learning_rate=p.learning_rate, n_steps=p.n_steps,
                batch_size=p.batch_size, n_epochs=p.n_epochs, gamma=cfg.reward.gamma,
                gae_lambda=p.gae_lambda, clip_range=p.clip_range, ent_coef=p.ent_coef,
                policy_kwargs=kwargs, seed=cfg.train.seed, device="cpu", verbose=0)
    # SB3's own logger, with no outputs asked for, still makes an empty SB3-<time> directory
    # in the temp directory at every learn(): a logger of no outputs makes none
    model.set_logger(Logger(None, []))
    if p.log_std_init_by_action:
        with torch.no_grad():
            model.policy.log_std.copy_(torch.tensor(p.log_std_init_by_action, dtype=model.policy.log_std.dtype))
    return model


def learner_policy(model: PPO, codec: Codec, physics_hash: str) -> PolicyFile:
    """The learner as it is now, as a deterministic numpy policy."""
    net = _heads(model)
    actor = actor_from_arrays(export_actor(net), architecture(net), "<learner>", codec.obs_dim)
    return PolicyFile("<learner>", actor, codec, physics_hash, {})


def learner_strategy(model: PPO, codec: Codec, physics_hash: str) -> Callable[[], PolicyStrategy]:
    """Fresh deterministic numpy strategies of the learner as it is now."""
    return functools.partial(PolicyStrategy, learner_policy(model, codec, physics_hash))


def save_learner(model: PPO, codec: Codec, physics_hash: str, path: Path, meta: dict) -> Path:
    """Write the learner as a ``ppo:`` policy (safetensors + JSON sidecar)."""
    net = _heads(model)
    weights, _ = save_policy(path, export_actor(net), architecture(net), codec, physics_hash, meta)
    return weights


def _heads(model: PPO) -> HeadsPolicy:
    if not isinstance(model.policy, HeadsPolicy):
        raise TypeError(f"expected a PPO with a HeadsPolicy, got {type(model.policy).__name__}")
    return model.policy


class PoolCallback(BaseCallback):
    """Evaluate, admit, re-weight, checkpoint; stop when the pool can no longer be beaten.

    Args:
        trainer: the run's state (pool, setup, paths, counters).
    """

    def __init__(self, trainer: _Trainer) -> None:
        super().__init__()
        self.trainer = trainer

    def _on_step(self) -> bool:
        t = self.trainer
        if self.num_timesteps - t.state.last_eval < t.cfg.pool.eval_interval:
            return True
        if not isinstance(self.model, PPO):
            raise TypeError(f"PoolCallback: expected a PPO model, got {type(self.model).__name__}")
        return t.evaluate_and_checkpoint(self.model)


class ProgressCallback(BaseCallback):
    """Report timesteps to a progress function every ``every`` steps (a rich bar)."""

    def __init__(self, on_progress: Callable[[int], None], every: int = 256) -> None:
        super().__init__()
        self.on_progress, self.every = on_progress, every
        self._last = -every

    def _on_step(self) -> bool:
        if self.num_timesteps - self._last >= self.every:  # a step is n_envs decisions
            self._last = self.num_timesteps
            self.on_progress(self.num_timesteps)
        return True


class TimingCallback(BaseCallback):
    """Wall time in rollout collection and in PPO's updates (between one rollout's end and the
    next one's start, and after the last), less the trainer's evaluations during collection."""

    def __init__(self, trainer: _Trainer) -> None:
        super().__init__()
        self.trainer = trainer
        self.collection_s = self.updates_s = 0.0
        self._start: float | None = None
        self._end: float | None = None
        self._evaluation_at_start = 0.0

    def _on_rollout_start(self) -> None:
        now = time.perf_counter()
        if self._end is not None:
            self.updates_s += now - self._end
        self._start, self._end = now, None
        self._evaluation_at_start = self.trainer.evaluation_s

    def _on_rollout_end(self) -> None:
        self._end_collection()
        self._end = time.perf_counter()

    def _end_collection(self) -> None:
        if self._start is not None:
            evaluations = self.trainer.evaluation_s - self._evaluation_at_start
            self.collection_s += time.perf_counter() - self._start - evaluations
            self._start = None

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self._end_collection()  # a rollout the pool's stopping rule cut short
        if self._end is not None:
            self.updates_s += time.perf_counter() - self._end
            self._end = None


class _Trainer:
    """One training directory: the pool, the checkpoint, the curves."""

    def __init__(self, cfg: TrainConfig, out: Path, setup: RaceSetup, codec: Codec) -> None:
        self.cfg, self.out, self.setup, self.codec = cfg, out, setup, codec
        self.race_duels: Callable[[PolicyFile, Sequence[Duel]], list[tuple[int, float]]] = (
            lambda policy, duels: race_duels(setup, functools.partial(PolicyStrategy, policy), duels))
        """Races the learner's evaluation duels (the workers' own, when races run in processes)."""
        self.physics_hash = setup.info.frontier.physics_hash
        names = cfg.pool.strategies or None
        self.pool = OpponentPool.initial(cfg.pool.floor, names)
        self.state = ckpt.RunState()
        self.curves: list[dict] = []
        seq = np.random.SeedSequence([cfg.train.seed, 0xE7A1])
        self.eval_seeds = [int(s) for s in seq.generate_state(cfg.pool.eval_seeds)]
        self.stopped = "budget"
        self.evaluation_s = 0.0
        """Wall seconds in :meth:`evaluate_and_checkpoint` in this process."""

    def restore(self, model: PPO) -> bool:
        """Load the directory's checkpoint into the model and this run; False if none."""
        found = ckpt.load(self.out, model, self.physics_hash)
        if found is None:
            return False
        self.state, members, rates, self.curves = found
        for m in members:
            if m.name not in self.pool.win_rates:
                self.pool.add(m)
        self.pool.win_rates.update(rates)
        model.num_timesteps = self.state.timesteps
        if self.state.timesteps - self.state.last_admit >= self.cfg.pool.patience:
            self.stopped = "patience"  # it had stopped for good before the interruption
        return True

    def evaluate_and_checkpoint(self, model: PPO) -> bool:
        """One evaluation round; returns whether to keep training."""
        start = time.perf_counter()
        try:
            return self._evaluate_and_checkpoint(model)
        finally:
            self.evaluation_s += time.perf_counter() - start

    def _evaluate_and_checkpoint(self, model: PPO) -> bool:
        now = int(model.num_timesteps)
        policy = learner_policy(model, self.codec, self.physics_hash)
        duels = [evaluation_duels(m, self.eval_seeds) for m in self.pool.members]
        outcomes = iter(self.race_duels(policy, [d for part in duels for d in part]))
        results: list[Matchup] = [matchup(m, part, [next(outcomes) for _ in part])
                                  for m, part in zip(self.pool.members, duels, strict=True)]
        for r in results:
            self.pool.win_rates[r.opponent] = r.opponent_rate
        admitted = all(r.learner_rate > self.cfg.pool.admit_rate for r in results)
        ep_rew = _mean_episode_reward(model)
        for r in results:
            self.curves.append({"timesteps": now, "opponent": r.opponent, "races": r.races,
                                "learner_win_rate": r.learner_rate, "opponent_win_rate": r.opponent_rate,
                                "learner_wins_first_seat": r.learner_wins_by_seat[0],
                                "learner_wins_second_seat": r.learner_wins_by_seat[1],
                                "mean_gap_s": r.mean_gap_s, "pool_size": len(self.pool.members),
                                "admitted": admitted, "ep_rew_mean": ep_rew})
        if admitted:
            k = self.state.next_member
            name = f"pool-{k}"
            path = save_learner(model, self.codec, self.physics_hash, self.out / "pool" / name,
                                {"timesteps": now, "frozen_from": "learner"})
            self.pool.add(Member(name, f"ppo:{path}?sample"))
            self.state = ckpt.RunState(now, now, now, k + 1)
        else:
            self.state = ckpt.RunState(now, now, self.state.last_admit, self.state.next_member)
        ckpt.save(self.out, model, self.state, self.pool, self.curves, self.physics_hash)
        if now - self.state.last_admit >= self.cfg.pool.patience:
            self.stopped = "patience"
            return False
        return True


def _mean_episode_reward(model: PPO) -> float:
    buf = model.ep_info_buffer
    return float(np.mean([e["r"] for e in buf])) if buf else float("nan")


def train(cfg: TrainConfig, out: str | Path, on_progress: Callable[[int], None] | None = None,
          setup: RaceSetup | None = None, workers: int = 1) -> TrainResult:
    """Train (or resume) in ``out``; writes policy, pool, checkpoint and curves there.

    Args:
        cfg: the validated training file.
        out: the run's directory (resumed if it holds a checkpoint).
        on_progress: called with the timesteps done, now and then.
        setup: the race's physics (default: prepared from the training file's scenario).
        workers: processes that step the races and race the evaluations (:func:`make_env`);
            the policy is the same for any number.
    """
    pin_cpu_kernels()  # effective unless this process has run a torch operation already
    torch.set_num_threads(1)
    out = Path(out)
    if setup is None:
        setup = prepare(load_scenario(cfg.scenario_path))
    a = cfg.actions
    codec = Codec.for_race(setup.info, gap_change_s=a.gap_change_s,
                           pit_threshold_delta=a.pit_threshold_delta, charge_delta=a.charge_delta,
                           pace=cfg.observations.pace, finish_cap=a.finish_cap)
    trainer = _Trainer(cfg, out, setup, codec)
    env = make_env(cfg, setup, codec, trainer.pool, workers)
    try:
        if isinstance(env, ProcessVecEnv):
            trainer.race_duels = env.race_duels
        model = make_model(cfg, env)
        trainer.restore(model)
        timing = TimingCallback(trainer)
        callbacks: list[BaseCallback] = [timing, PoolCallback(trainer)]
        if on_progress is not None:
            on_progress(int(model.num_timesteps))
            callbacks.append(ProgressCallback(on_progress))
        left = cfg.train.total_timesteps - int(model.num_timesteps)
        if left > 0 and trainer.stopped != "patience":
            model.learn(total_timesteps=left, callback=CallbackList(callbacks), reset_num_timesteps=False)
        if trainer.state.last_eval != model.num_timesteps and trainer.stopped != "patience":
            trainer.evaluate_and_checkpoint(model)  # the final policy's standing, always recorded
    finally:
        env.close()
    files = [save_learner(model, codec, trainer.physics_hash, out / "policy",
                          {"timesteps": int(model.num_timesteps), "scenario": str(cfg.scenario_path),
                           "stopped": trainer.stopped})]
    files += ckpt.write_curves(out, trainer.curves, cfg.pool.admit_rate)
    time_s = {"collection": timing.collection_s, "updates": timing.updates_s, "evaluation": trainer.evaluation_s}
    return TrainResult(int(model.num_timesteps), tuple(m.name for m in trainer.pool.members),
                       trainer.stopped, tuple(files), time_s)
