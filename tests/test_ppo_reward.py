"""The reward: sparse terminal term, potential, and the shaping identity on real episodes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from racesim_fixtures import scenario_dict, setup_for

from racesim.rl.env import PoolRaceEnv, RaceParallelEnv
from racesim.rl.reward import RewardConfig, finishing_gap, potential, shaping, sparse
from strategies.registry import make_strategy

CFG = RewardConfig(w_win=1.0, w_gap=0.01, w_pred=0.3, gamma=0.97, gap_clip_s=600.0)


def test_sparse_reward_is_from_the_ego_point_of_view():
    assert sparse(CFG, 10.0) == pytest.approx(1.1)          # won by 10 s
    assert sparse(CFG, -10.0) == pytest.approx(-1.1)        # lost by 10 s
    assert sparse(CFG, 0.0) == 0.0
    assert sparse(CFG, 1e6) == pytest.approx(1.0 + 0.01 * 600.0)   # clipped
    assert finishing_gap(CFG, 100.0, 103.0) == 3.0          # T_rival - T_ego
    assert finishing_gap(CFG, None, 103.0) == -600.0        # a retirement loses
    assert finishing_gap(CFG, 100.0, None) == 600.0
    assert finishing_gap(CFG, None, None) == 0.0


def test_potential_is_a_leaky_saturation_of_the_predicted_gap():
    assert potential(CFG, 0.0) == 0.0
    assert potential(CFG, 5.0) == pytest.approx(0.3 * math.log(6.0))
    assert potential(CFG, -5.0) == -potential(CFG, 5.0)
    assert potential(CFG, math.inf) == pytest.approx(0.3 * math.log(601.0))
    assert shaping(CFG, 0.5, 0.0) == -0.5                  # the terminal step: Φ(terminal) = 0


def _setup():
    return setup_for(scenario_dict(laps=12, noise=(0.3, 0.1)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_shaped_minus_sparse_discounted_return_is_minus_phi_s0(seed):
    """For a random policy against ζ: Σ γ^t r_t - γ^(N-1) r_sparse = -Φ(s0)."""
    env = PoolRaceEnv(RaceParallelEnv(_setup(), reward=CFG), lambda rng: ("zeta", make_strategy("zeta")))
    obs, info = env.reset(seed=seed)
    phi0 = info["potential"]
    assert phi0 != 0.0
    rng = np.random.default_rng(seed)
    shaped, t, done = 0.0, 0, False
    while not done:
        obs, r, done, _, info = env.step(rng.uniform(-1, 1, 3))
        shaped += CFG.gamma ** t * r
        t += 1
    assert t == 12
    unshaped = CFG.gamma ** (t - 1) * info["reward_sparse"]
    assert shaped - unshaped == pytest.approx(-phi0, abs=1e-12)


def test_the_identity_holds_for_both_agents_of_the_parallel_env():
    par = RaceParallelEnv(_setup(), reward=CFG)
    obs, infos = par.reset(seed=7)
    rng = np.random.default_rng(7)
    phi0 = {a: None for a in par.agents}
    shaped = dict.fromkeys(par.agents, 0.0)
    decisions = dict.fromkeys(par.agents, 0)
    while par.agents:
        acting = next(a for a, i in infos.items() if i["acting"])
        if phi0[acting] is None:
            phi0[acting] = infos[acting]["potential"]
        decisions[acting] += 1
        agents = list(par.agents)
        obs, rew, _, _, infos = par.step({a: rng.uniform(-1, 1, 3) for a in agents})
        for a in agents:
            # an agent's reward for its k-th decision arrives with its next one (or the end)
            if rew[a] != 0.0:
                shaped[a] += CFG.gamma ** (decisions[a] - 1) * rew[a]
    for a, info in infos.items():
        unshaped = CFG.gamma ** (decisions[a] - 1) * info["reward_sparse"]
        assert shaped[a] - unshaped == pytest.approx(-phi0[a], abs=1e-12)
    gaps = [infos[a]["gap"] for a in infos]
    assert gaps[0] == pytest.approx(-gaps[1])               # zero-sum finishing gap


def test_the_last_step_pays_the_finish_minus_the_last_potential():
    env = PoolRaceEnv(RaceParallelEnv(_setup(), reward=CFG), lambda rng: ("zeta", make_strategy("zeta")))
    obs, info = env.reset(seed=5)
    done = False
    while not done:
        last_phi = info["potential"]
        obs, r, done, _, info = env.step(np.zeros(3))
    assert r == pytest.approx(info["reward_sparse"] - last_phi, abs=1e-12)
    assert info["potential"] == 0.0
