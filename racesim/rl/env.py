"""The two-car race as RL environments: a PettingZoo ParallelEnv and a Gymnasium pool env.

Both run the race of ``racesim run`` (:class:`racesim.race.Race`) — there is no second race
loop. A car driven by an agent has an :class:`OutsideStrategy`: at its lap start its
``decide`` returns an untriggered SimPy event (the race's one stepping hook,
:class:`racesim.batch.DecisionRequest`) and the car waits. The environment steps the
simulation one event at a time until such a request is open, hands the agent the observation, and answers with the Decision its action means
(:class:`~strategies.ppo.spaces.Codec`). The answer is scheduled ahead of everything else
at that instant, so the race goes on exactly as if ``decide`` had returned at once: an
episode with fixed actions reproduces the laps.parquet of ``racesim run`` with a strategy
that maps observations to the same decisions (tests/test_ppo_env.py).

Agents act asynchronously, at their own lap starts, in the order the race reaches them.
A :class:`RaceParallelEnv` step is one lap start: ``infos[agent]["acting"]`` names the agent
whose decision is open (its observation is fresh; the others' are their latest), and only
that agent's action is used. An agent's reward for a decision (the shaping ``γΦ(s') - Φ(s)``)
is paid at its next decision, its last one's (``r_sparse - Φ(s_{N-1})``) when the race ends;
every agent terminates then. :class:`PoolRaceEnv` is the single-agent view: the learner in
a seat drawn per episode, the other car driven in-race by an opponent from a pool.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import simpy
from gymnasium.utils import env_checker
from pettingzoo import ParallelEnv

from lapmodel.errors import InputError
from racesim.batch import DecisionRequest, QueuedStrategy, answer_all, batch_key
from racesim.race import CarStanding, Race, RaceSetup
from racesim.rl.reward import RewardConfig, finishing_gap, potential, shaping, sparse
from strategies.base import CarInfo, Observation, RaceInfo, Strategy
from strategies.ppo.spaces import ACT_DIM, Codec


class AgentRequest(DecisionRequest):
    """An open lap start of an agent's car (``agent`` names it)."""

    def __init__(self, env: simpy.Environment, agent: str, obs: Observation) -> None:
        super().__init__(env, agent, obs)
        self.agent = agent


class OutsideStrategy:
    """The strategy of a car whose decisions come from outside the race (an RL agent)."""

    name = "agent"

    def __init__(self, agent: str, inbox: list[AgentRequest]) -> None:
        self.agent, self._inbox = agent, inbox
        self.env: simpy.Environment | None = None

    def reset(self, car: CarInfo, race: RaceInfo, rng: np.random.Generator) -> None:
        """Nothing to prepare; the environment attaches the simulation afterwards."""

    def decide(self, obs: Observation) -> AgentRequest:
        """Open a request; the race waits for its answer."""
        if self.env is None:
            raise RuntimeError(f"{self.agent}: decide() before the environment attached its race")
        request = AgentRequest(self.env, self.agent, obs)
        self._inbox.append(request)
        return request


class RaceParallelEnv(ParallelEnv):
    """A two-car race in which the cars not given a strategy are driven by agents.

    Args:
        setup: the race's prepared physics (racesim.race.prepare); its scenario's noise applies.
        reward: reward weights and the discount.
        codec: observation and action scaling (default: the race's, with default scales).

        render_mode: None, or ``"ansi"``: :meth:`render` returns a line per car.

    Reset options: ``"strategies"``: {car name: Strategy} for cars driven in-race (not by an
    agent); ``"race_seed"``: the race's seed (default: drawn from the env's generator).

    With :attr:`defer_opponents` set (by :class:`racesim.rl.vec_env.PoolVecEnv`), an in-race
    car whose strategy decides in batches (:func:`racesim.batch.batch_key`) opens requests in
    :attr:`opponent_inbox` instead, and the split steps (``begin_*``) return with them open for
    the caller to answer, together with other races' (then :meth:`resume`). Otherwise such a
    request is answered at once, row by row, and a race is the same either way.
    """

    # render_fps: a lap a frame; declared so Gymnasium's checks know the render rate
    metadata = {"name": "racesim_race_v0", "render_modes": ["ansi"], "render_fps": 1}

    def __init__(self, setup: RaceSetup, reward: RewardConfig | None = None,
                 codec: Codec | None = None, render_mode: str | None = None) -> None:
        cars = setup.scenario.cars
        if len(cars) != 2:
            raise InputError(f"{setup.scenario.source}: cars: the RL environment races two cars, "
                             f"got {len(cars)}")
        self.render_mode = _render_mode(render_mode, self.metadata)
        self.setup = setup
        self.reward_config = reward or RewardConfig()
        self.codec = codec or Codec.for_race(setup.info)
        self.possible_agents = [c.name for c in cars]
        self.agents: list[str] = []
        self.race: Race | None = None
        self._obs_space = gym.spaces.Box(-1.0, 1.0, (self.codec.obs_dim,), np.float32)
        self._act_space = gym.spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32)
        self._rng = np.random.default_rng()
        self._inbox: list[AgentRequest] = []
        self.defer_opponents = False
        self.opponent_inbox: list[DecisionRequest] = []
        """Open requests of in-race strategies that decide in batches (deferred mode)."""

    def observation_space(self, agent: str) -> gym.spaces.Box:
        """The scaled observation (strategies.ppo.spaces); the same object every call."""
        return self._obs_space

    def action_space(self, agent: str) -> gym.spaces.Box:
        """Budget-or-gap-change, pit-threshold and charge deviations, each in [-1, 1]."""
        return self._act_space

    # ------------------------------------------------------------------ episodes
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        """Start a race; returns observations and infos of every agent."""
        self.begin_reset(seed, options)
        self._answer_opponents()
        return self.end_reset()

    def begin_reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> None:
        """:meth:`reset` up to the first open request (an agent's, or in deferred mode an opponent's)."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        options = options or {}
        fixed: dict[str, Strategy] = dict(options.get("strategies", {}))
        unknown = set(fixed) - set(self.possible_agents)
        if unknown:
            raise ValueError(f"options['strategies']: unknown cars {sorted(unknown)}")
        race_seed = options.get("race_seed")
        if race_seed is None:
            race_seed = int(self._rng.integers(2**31 - 1))
        self._inbox = []
        self.opponent_inbox = []
        outside = {a: OutsideStrategy(a, self._inbox) for a in self.possible_agents if a not in fixed}
        seats: list[Any] = []
        for a in self.possible_agents:
            if a in outside:
                seats.append(outside[a])
                continue
            key = batch_key(fixed[a]) if self.defer_opponents else None
            seats.append(fixed[a] if key is None else QueuedStrategy(fixed[a], key, self.opponent_inbox))
        self.race = Race(self.setup, seats, int(race_seed))
        for seat in seats:
            if isinstance(seat, OutsideStrategy | QueuedStrategy):
                seat.env = self.race.env
        self.agents = list(outside)
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._phi: dict[str, float | None] = dict.fromkeys(self.agents)  # None: not yet acted
        self._obs = {a: np.zeros(self.codec.obs_dim, np.float32) for a in self.agents}
        self._done = False
        self._advance()

    def end_reset(self) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        """:meth:`reset`'s observations and infos, once no opponent's request is open."""
        self._settle()
        return dict(self._obs), self._infos()

    def step(self, actions: dict[str, np.ndarray]
             ) -> tuple[dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict]]:
        """Answer the open request with its agent's action; run to the next one (or the end)."""
        self.begin_step(actions)
        self._answer_opponents()
        return self.end_step()

    def begin_step(self, actions: dict[str, np.ndarray]) -> None:
        """:meth:`step` up to the next open request (an agent's, or in deferred mode an opponent's)."""
        if self.race is None or self._done:
            raise RuntimeError("step() called before reset() or after the race ended")
        request = self._inbox[0]
        if request.agent not in actions:
            raise ValueError(f"actions: {request.agent!r} decides now (infos[...]['acting']), "
                             f"got actions for {sorted(actions)}")
        self._inbox.pop(0)
        request.answer(self.codec.decision(actions[request.agent], request.obs))
        self._advance()

    def end_step(self) -> tuple[dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool],
                                dict[str, dict]]:
        """:meth:`step`'s results, once no opponent's request is open."""
        rewards = self._settle()
        terminated: dict[str, bool] = dict.fromkeys(self.agents, self._done)
        truncated: dict[str, bool] = dict.fromkeys(self.agents, False)
        infos = self._infos()
        obs = dict(self._obs)
        if self._done:
            self.agents = []
        return obs, rewards, terminated, truncated, infos

    def resume(self) -> None:
        """Go on after the open opponents' requests were answered (deferred mode)."""
        self.opponent_inbox.clear()
        self._advance()

    def _answer_opponents(self) -> None:
        """Answer open opponents' requests here, a batch of this race's own (deferred mode alone)."""
        while self.opponent_inbox:
            answer_all(self.opponent_inbox)
            self.resume()

    def render(self) -> str | None:
        """The race now, one line per car (``"ansi"``); None without a render mode."""
        if self.render_mode is None or self.race is None:
            return None
        return standings_text(self.race)

    # ------------------------------------------------------------------ the race
    def _advance(self) -> None:
        """Step the simulation until a request is open or nothing is left to happen."""
        race = self._running()
        env = race.env
        inbox, others = self._inbox, self.opponent_inbox
        while not inbox and not others and env.peek() != float("inf"):
            env.step()
        if not inbox and not others:
            race.run()  # the queue is empty: this only classifies the finish
            self._done = True

    def _running(self) -> Race:
        if self.race is None:
            raise RuntimeError("no race: call reset() first")
        return self.race

    def _settle(self) -> dict[str, float]:
        """Rewards paid now: the acting agent's shaping, or everyone's terminal reward."""
        cfg = self.reward_config
        rewards = dict.fromkeys(self.agents, 0.0)
        if self._done:
            self._finish = {}
            for a in self.agents:
                gap = self._finishing_gap(a)
                r_sparse = sparse(cfg, gap)
                phi = self._phi[a]
                rewards[a] = r_sparse + (0.0 if phi is None else shaping(cfg, phi, 0.0))
                self._finish[a] = {"gap": gap, "won": gap > 0, "reward_sparse": r_sparse}
            return rewards
        request = self._inbox[0]
        a = request.agent
        phi_next = potential(cfg, self.predicted_gap(a))
        phi = self._phi[a]
        if phi is not None:  # an agent's first lap start pays nothing
            rewards[a] = shaping(cfg, phi, phi_next)
        self._phi[a] = phi_next
        self._obs[a] = self.codec.observe(request.obs)
        return rewards

    def _infos(self) -> dict[str, dict]:
        acting = None if self._done else self._inbox[0].agent
        infos = {}
        for a in self.agents:
            info: dict[str, Any] = {"acting": a == acting, "potential": self._phi[a]}
            if a == acting:
                info["observation"] = self._inbox[0].obs
            if self._done:
                info.update(self._finish[a])
                info["potential"] = 0.0
            infos[a] = info
        return infos

    def predicted_gap(self, agent: str) -> float:
        """The predicted finishing gap T_rival - T_ego, from ζ's remaining-time estimates.

        Each car's latest line crossing plus ζ's time to finish from its state there
        (the paper's t_gap + t̂_rem,rival - t̂_rem,ego). Uses the true states: a potential
        may be any function of the state.
        """
        race, cfg = self._running(), self.reward_config
        me = self._index[agent]
        ego, rival = race.standing(me), race.standing(1 - me)
        if rival.out:
            return cfg.gap_clip_s
        return self._finish_estimate(rival) - self._finish_estimate(ego)

    def _finish_estimate(self, car: CarStanding) -> float:
        if car.status == "finished":
            return car.finish_time
        t_line = car.line_time
        if t_line is None:  # not across the start yet: where the grid puts it (jitter unseen)
            t_line = sum(c.start_gap_s for c in self.setup.scenario.cars[1:car.index + 1])
        return t_line + self.setup.reference(car.soc, self._running().laps - car.laps).time_remaining

    def _finishing_gap(self, agent: str) -> float:
        me = self._index[agent]
        race = self._running()
        ego, rival = race.standing(me), race.standing(1 - me)
        t = [c.finish_time if c.status == "finished" else None for c in (ego, rival)]
        return finishing_gap(self.reward_config, t[0], t[1])


OpponentSampler = Callable[[np.random.Generator], tuple[str, Strategy]]
"""Draws an opponent for an episode: (its name, a fresh strategy)."""


class PoolRaceEnv(gym.Env):
    """The single-agent view: the learner in one seat, an opponent from a pool in the other.

    Args:
        parallel: the two-car race environment.
        opponents: draws (name, strategy) for each episode (racesim.rl.pool.OpponentPool).

        render_mode: None, or ``"ansi"`` (as the parallel environment's).

    Reset options: ``"seat"`` (0 or 1; default drawn), ``"opponent"`` (a (name, Strategy)
    pair; default drawn), ``"race_seed"``.
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 1}

    def __init__(self, parallel: RaceParallelEnv, opponents: OpponentSampler,
                 render_mode: str | None = None) -> None:
        self.render_mode = _render_mode(render_mode, self.metadata)
        self.parallel = parallel
        self.opponents = opponents
        self.observation_space = parallel.observation_space(parallel.possible_agents[0])
        self.action_space = parallel.action_space(parallel.possible_agents[0])
        self._ego = parallel.possible_agents[0]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict]:
        """Draw seat, opponent and race seed; run to the learner's first lap start."""
        self.begin_reset(seed=seed, options=options)
        self.parallel._answer_opponents()
        return self.end_reset()

    def begin_reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> None:
        """:meth:`reset` up to the first open request (:meth:`RaceParallelEnv.begin_reset`)."""
        super().reset(seed=seed)
        options = options or {}
        rng = self.np_random
        seat = int(options["seat"]) if "seat" in options else int(rng.integers(2))
        name, strategy = options["opponent"] if "opponent" in options else self.opponents(rng)
        agents = self.parallel.possible_agents
        self._ego = agents[seat]
        race_seed = options.get("race_seed", int(rng.integers(2**31 - 1)))
        self.parallel.begin_reset(options={"strategies": {agents[1 - seat]: strategy}, "race_seed": race_seed})
        self._meta = {"seat": seat, "opponent": name, "race_seed": race_seed}

    def end_reset(self) -> tuple[np.ndarray, dict]:
        """:meth:`reset`'s observation and info, once no opponent's request is open."""
        obs, infos = self.parallel.end_reset()
        return obs[self._ego], {**infos[self._ego], **self._meta}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """One lap start of the learner."""
        self.begin_step(action)
        self.parallel._answer_opponents()
        return self.end_step()

    def begin_step(self, action: np.ndarray) -> None:
        """:meth:`step` up to the next open request (:meth:`RaceParallelEnv.begin_step`)."""
        self.parallel.begin_step({self._ego: action})

    def end_step(self) -> tuple[np.ndarray, float, bool, bool, dict]:
        """:meth:`step`'s results, once no opponent's request is open."""
        obs, rew, term, trunc, infos = self.parallel.end_step()
        return (obs[self._ego], float(rew[self._ego]), bool(term[self._ego]), bool(trunc[self._ego]),
                {**infos[self._ego], **self._meta})

    def render(self) -> str | None:
        """The race now, one line per car (``"ansi"``); None without a render mode."""
        if self.render_mode is None or self.parallel.race is None:
            return None
        return standings_text(self.parallel.race)


def standings_text(race: Race) -> str:
    """One line per car: laps done, state of charge, status."""
    lines = []
    for i in range(len(race.setup.scenario.cars)):
        c = race.standing(i)
        lines.append(f"{c.name}: {c.laps}/{race.laps} laps, SoC {100 * c.soc:.1f} %, {c.status}")
    return "\n".join(lines)


def _render_mode(mode: str | None, metadata: dict[str, Any]) -> str | None:
    if mode is not None and mode not in metadata["render_modes"]:
        raise ValueError(f"render_mode: must be None or one of {metadata['render_modes']}, got {mode!r}")
    return mode


def check_conventions(single: PoolRaceEnv, parallel: RaceParallelEnv) -> None:
    """Run the ecosystem's checkers: Gymnasium's and Stable-Baselines3's on ``single``,
    PettingZoo's parallel API test on ``parallel``; each raises on a violation."""
    from pettingzoo.test import parallel_api_test
    from stable_baselines3.common.env_checker import check_env as sb3_check_env  # torch

    env_checker.check_env(single, skip_render_check=single.render_mode is None)
    sb3_check_env(single, warn=True)
    parallel_api_test(parallel, num_cycles=100)
