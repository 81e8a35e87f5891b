"""N pool races side by side for SB3, their opponents' policy decisions answered in batches.

SB3 asks its own policy for every race's decision in one call (a VecEnv); this VecEnv also
asks the opponents' policies in batches. Each race defers the requests of an in-race car
whose strategy decides in batches (:attr:`racesim.rl.env.RaceParallelEnv.defer_opponents`);
when every race waits on its learner, on such a request or has finished, the open requests
of all races are answered together (:func:`racesim.batch.answer_all`: one ``decide_batch``
call per loaded policy), and the races go on. With a policy whose rows do not depend on the
batch (:meth:`strategies.ppo.policy.NumpyActor.mean_rows`) every race is the one it would be
alone, so training is the same as on SB3's DummyVecEnv of Monitor-wrapped races
(tests/test_ppo_train.py).

It is SB3's DummyVecEnv with its ``reset`` and ``step_wait`` run in these phases, and the
episode record of SB3's Monitor (``info["episode"]``: return, length, time) kept here, since
the races are driven through their split steps rather than ``step``.
"""

from __future__ import annotations

import contextlib
import functools
import multiprocessing
import signal
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from copy import deepcopy
from multiprocessing import resource_tracker
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from racesim.batch import answer_all
from racesim.rl.env import PoolRaceEnv, RaceParallelEnv
from racesim.rl.pool import Duel, Member, OpponentPool, race_duels
from strategies.ppo.policy import PolicyFile, PolicyStrategy

if TYPE_CHECKING:
    from racesim.race import RaceSetup
    from racesim.rl.reward import RewardConfig
    from strategies.ppo.spaces import Codec


class PoolVecEnv(DummyVecEnv):
    """``len(env_fns)`` :class:`PoolRaceEnv` races side by side (see the module docstring)."""

    envs: list[PoolRaceEnv]  # type: ignore[assignment]

    def __init__(self, env_fns: Sequence[Callable[[], PoolRaceEnv]]) -> None:
        super().__init__(list(env_fns))
        for env in self.envs:
            env.parallel.defer_opponents = True
        self._returns = np.zeros(self.num_envs)
        self._lengths = np.zeros(self.num_envs, dtype=np.int64)
        self._t0 = time.time()

    def _drain(self, indices: Iterable[int]) -> None:
        """Answer the open opponents' requests of these races in batches until none is open."""
        live = list(indices)
        while True:
            live = [i for i in live if self.envs[i].parallel.opponent_inbox]
            if not live:
                return
            answer_all([r for i in live for r in self.envs[i].parallel.opponent_inbox])
            for i in live:
                self.envs[i].parallel.resume()

    def reset(self) -> VecEnvObs:
        for i, env in enumerate(self.envs):
            env.begin_reset(seed=self._seeds[i], options=self._options[i] or None)
        self._drain(range(self.num_envs))
        for i, env in enumerate(self.envs):
            obs, self.reset_infos[i] = env.end_reset()
            self._save_obs(i, obs)
            self._returns[i], self._lengths[i] = 0.0, 0
        self._reset_seeds()
        self._reset_options()
        return self._obs_from_buf()

    def step_wait(self) -> VecEnvStepReturn:
        for i, env in enumerate(self.envs):
            env.begin_step(self.actions[i])
        self._drain(range(self.num_envs))
        finished = []
        for i, env in enumerate(self.envs):
            obs, reward, terminated, truncated, info = env.end_step()
            self.buf_rews[i] = reward
            self._returns[i] += reward  # as Monitor sums them: the rewards as returned
            self._lengths[i] += 1
            self.buf_dones[i] = terminated or truncated
            info["TimeLimit.truncated"] = truncated and not terminated
            if self.buf_dones[i]:
                info["episode"] = {"r": round(float(self._returns[i]), 6), "l": int(self._lengths[i]),
                                   "t": round(time.time() - self._t0, 6)}
                info["terminal_observation"] = obs
                finished.append(i)
            else:
                self._save_obs(i, obs)
            self.buf_infos[i] = info
        for i in finished:
            self.envs[i].begin_reset()
        self._drain(finished)
        for i in finished:
            obs, self.reset_infos[i] = self.envs[i].end_reset()
            self._save_obs(i, obs)
            self._returns[i], self._lengths[i] = 0.0, 0
        return (self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones), deepcopy(self.buf_infos))


PoolState = tuple[tuple[Member, ...], tuple[tuple[str, float], ...]]
"""The pool as its races see it: the members and their win rates (sampling weights)."""


def pool_state(pool: OpponentPool) -> PoolState:
    """What a worker's copy of ``pool`` needs to draw the same opponents."""
    return tuple(pool.members), tuple(pool.win_rates.items())


class ProcessVecEnv(VecEnv):
    """``n_envs`` pool races in ``workers`` processes, each a :class:`PoolVecEnv` of its share.

    Race ``i`` is the one it would be in one :class:`PoolVecEnv` of all ``n_envs`` races
    (seeded ``seed + i``, drawing from the same pool): each race is the one it would be alone,
    so the observations, rewards and ends are the same bytes, and so is a training on them
    (tests/test_ppo_train.py). The pool lives in this process; a change to it (a win rate,
    an admission) reaches the workers before their next step, where a shared pool would
    have been read. The workers also race the trainer's evaluation duels (:meth:`race_duels`).

    The workers are fresh interpreters (``spawn``): the race setup is sent to them once.
    They ignore Ctrl-C; this process ends them (:meth:`close`).

    Args:
        setup, reward, codec: the races' physics, reward and spaces (as :class:`RaceParallelEnv`'s).
        pool: the opponents, as the trainer updates them.
        n_envs: races side by side.
        workers: processes (at most ``n_envs``); each steps a contiguous share of the races.
    """

    def __init__(self, setup: RaceSetup, reward: RewardConfig | None, codec: Codec,
                 pool: OpponentPool, n_envs: int, workers: int) -> None:
        probe = PoolRaceEnv(RaceParallelEnv(setup, reward, codec), pool.sample)
        self._pool = pool
        self._sent: PoolState | None = pool_state(pool)
        self._shares = [s for s in np.array_split(np.arange(n_envs), min(workers, n_envs)) if s.size]
        ctx = multiprocessing.get_context("spawn")
        self._conns: list[Connection] = []
        self._procs: list[BaseProcess] = []
        try:
            for _ in self._shares:
                parent, child = ctx.Pipe()
                proc = ctx.Process(target=_work, args=(child,), daemon=True, name="racesim-train-races")
                _start_ignoring_ctrl_c(proc)
                child.close()
                self._conns.append(parent)
                self._procs.append(proc)
            # once all have started: start() would wait for a worker to read them
            for conn, share in zip(self._conns, self._shares, strict=True):
                conn.send(("setup", (setup, reward, codec, self._sent, share.size)))
        except BaseException:
            self.close()
            raise
        super().__init__(n_envs, probe.observation_space, probe.action_space)  # asks the workers' races

    def _ask(self, messages: Sequence[tuple[str, Any]]) -> list[Any]:
        """Send one message to each worker, then gather their answers in order."""
        for conn, message in zip(self._conns, messages, strict=True):
            conn.send(message)
        return self._answers()

    def _answers(self) -> list[Any]:
        """Each worker's answer to the message it was sent, in order."""
        answers = []
        for conn, proc in zip(self._conns, self._procs, strict=True):
            # a worker that died before it took its end of the pipe never closes it: look
            while not conn.poll(1.0):
                if not proc.is_alive():
                    raise RuntimeError(f"a race worker ended (exit code {proc.exitcode})")
            try:
                kind, value = conn.recv()
            except EOFError:
                raise RuntimeError(f"a race worker ended (exit code {proc.exitcode})") from None
            if kind == "error":
                raise RuntimeError(f"a race worker failed:\n{value}")
            answers.append(value)
        return answers

    def _changed_pool(self) -> PoolState | None:
        now = pool_state(self._pool)
        if now == self._sent:
            return None
        self._sent = now
        return now

    def reset(self) -> VecEnvObs:
        pool = self._changed_pool()
        answers = self._ask([("reset", ([self._seeds[i] for i in share], [self._options[i] for i in share], pool))
                             for share in self._shares])
        self.reset_infos = [info for _, infos in answers for info in infos]
        self._reset_seeds()
        self._reset_options()
        return np.concatenate([obs for obs, _ in answers])

    def step_async(self, actions: np.ndarray) -> None:
        pool = self._changed_pool()
        for conn, share in zip(self._conns, self._shares, strict=True):
            conn.send(("step", (actions[share[0]:share[-1] + 1], pool)))

    def step_wait(self) -> VecEnvStepReturn:
        obs, rews, dones, infos = zip(*self._answers(), strict=True)
        return (np.concatenate(obs), np.concatenate(rews), np.concatenate(dones),
                [info for part in infos for info in part])

    def race_duels(self, policy: PolicyFile, duels: Sequence[Duel]) -> list[tuple[int, float]]:
        """:func:`racesim.rl.pool.race_duels` of the learner ``policy``, the duels split
        among the workers; the outcomes in order."""
        parts = [list(p) for p in np.array_split(np.arange(len(duels)), len(self._conns))]
        answers = self._ask([("duels", (policy, [duels[i] for i in part])) for part in parts])
        return [outcome for part in answers for outcome in part]

    def close(self) -> None:
        for conn in self._conns:
            with contextlib.suppress(OSError):
                conn.send(("close", None))
        # an idle worker ends at once; one still starting up holds nothing worth waiting for
        deadline = time.monotonic() + 1.0
        for proc in self._procs:
            proc.join(timeout=max(0.0, deadline - time.monotonic()))
        for proc in self._procs:
            if proc.is_alive():
                proc.terminate()
        for proc in self._procs:
            proc.join(timeout=5)
        for conn in self._conns:
            conn.close()
        self._conns, self._procs = [], []

    def _local(self, indices: VecEnvIndices) -> list[tuple[int, list[int]]]:
        """(worker, its local indices) of the races ``indices``, in the workers' order."""
        wanted = set(self._get_indices(indices))
        return [(w, [k for k, i in enumerate(share) if i in wanted]) for w, share in enumerate(self._shares)]

    def _call(self, name: str, indices: VecEnvIndices, *args: Any, **kwargs: Any) -> list[Any]:
        local = self._local(indices)
        answers = self._ask([("call", (name, idx, args, kwargs)) for _, idx in local])
        return [value for part in answers for value in part]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._call("get_attr", indices, attr_name)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._call("set_attr", indices, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        return self._call("env_method", indices, method_name, *method_args, **method_kwargs)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return self._call("env_is_wrapped", indices, wrapper_class)


def _start_ignoring_ctrl_c(proc: BaseProcess) -> None:
    """Start ``proc`` with Ctrl-C ignored from its first instruction.

    An interpreter that inherits SIGINT ignored never installs its KeyboardInterrupt
    handler, so a Ctrl-C while the worker imports is not a traceback of its imports; the
    parent decides what Ctrl-C ends. One pressed meanwhile waits, blocked, for this process.
    """
    resource_tracker.ensure_running()  # its start unblocks Ctrl-C: not inside this window
    before = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        proc.start()
    finally:
        signal.signal(signal.SIGINT, handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


def _work(conn: Connection) -> None:
    """A worker of :class:`ProcessVecEnv`: its share of the races, and evaluation duels."""
    try:
        kind, value = conn.recv()
    except EOFError:  # the parent has gone while this worker started
        return
    if kind != "setup":  # closed before it was set up
        return
    setup, reward, codec, state, n_envs = value
    pool = OpponentPool(list(state[0]))
    pool.win_rates = dict(state[1])
    vec = PoolVecEnv([lambda: PoolRaceEnv(RaceParallelEnv(setup, reward, codec), pool.sample)
                      for _ in range(n_envs)])
    while True:
        try:
            kind, value = conn.recv()
        except EOFError:  # the parent has gone
            return
        if kind == "close":
            return
        try:
            if kind == "step":
                actions, new = value
                _set_pool(pool, new)
                vec.step_async(actions)
                obs, rews, dones, infos = vec.step_wait()
                answer: Any = (obs, rews, dones, infos)
            elif kind == "reset":
                seeds, options, new = value
                _set_pool(pool, new)
                vec._seeds, vec._options = list(seeds), list(options)
                answer = (vec.reset(), list(vec.reset_infos))
            elif kind == "duels":
                policy, duels = value
                answer = race_duels(setup, functools.partial(PolicyStrategy, policy), duels)
            else:  # "call": one of VecEnv's attribute methods on local indices
                name, indices, args, kwargs = value
                answer = getattr(vec, name)(*args, indices=indices, **kwargs) if indices else []
        except Exception:  # the parent raises it; this worker carries on
            reply: tuple[str, Any] = ("error", traceback.format_exc())
        else:
            reply = ("ok", answer)
        try:
            conn.send(reply)
        except (BrokenPipeError, ConnectionResetError):  # the parent has gone
            return


def _set_pool(pool: OpponentPool, state: PoolState | None) -> None:
    if state is not None:
        pool.members = list(state[0])
        pool.win_rates = dict(state[1])
