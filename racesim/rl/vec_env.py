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

import time
from collections.abc import Callable, Iterable, Sequence
from copy import deepcopy

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from racesim.batch import answer_all
from racesim.rl.env import PoolRaceEnv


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
