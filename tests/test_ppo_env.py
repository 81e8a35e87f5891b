"""The RL environments: spaces, the PettingZoo/Gymnasium contracts, one race loop, observability."""

from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test
from ppo_fixtures import constant_policy
from racesim_fixtures import Constant, scenario_dict, setup_for

from lapmodel.errors import ArtifactError
from racesim.cli import main
from racesim.race import prepare
from racesim.rl.env import PoolRaceEnv, RaceParallelEnv
from racesim.scenario import load_scenario
from strategies.base import Decision, Observation
from strategies.ppo.spaces import ACT_DIM, COLUMN_ROWS, OBS_DIM, Codec
from strategies.registry import make_strategy


def _zeta_pool(rng):
    return "zeta", make_strategy("zeta")


@pytest.fixture(scope="module")
def setup():
    return setup_for(scenario_dict(laps=10, noise=(0.2, 0.1)))


def _obs(**kw) -> Observation:
    base = dict(lap=3, laps_remaining=7, energy=0.6, rel_position=1.0, gap_ahead=0.4, gap_behind=None,
                ref_pit_threshold=0.2, ref_charge=0.3, ref_energy=0.06, ref_time_remaining=700.0,
                pit_stops_delta=0, rival_energy_estimate=0.55)
    base.update(kw)
    return Observation(**base)


# ---------------------------------------------------------------------- spaces
def test_spaces_are_scaled_boxes(setup):
    par = RaceParallelEnv(setup)
    for a in par.possible_agents:
        assert par.observation_space(a) is par.observation_space(a)
        assert par.observation_space(a).shape == (OBS_DIM,)
        assert par.action_space(a).shape == (ACT_DIM,)
        assert (par.action_space(a).low == -1).all() and (par.action_space(a).high == 1).all()
    obs, _ = par.reset(seed=3)
    for v in obs.values():
        assert par.observation_space(par.agents[0]).contains(v)


def test_observation_vector_is_the_papers_list_scaled(setup):
    codec = Codec.for_race(setup.info)
    v = codec.observe(_obs())
    assert v[0] == pytest.approx(0.2)                # 2 * 0.6 - 1
    assert v[1] == 1.0                               # Δp, behind
    assert 0 < v[2] < 1                              # behind by 0.4 s: positive, log-scaled
    assert v[5] == pytest.approx(2 * 7 / 10 - 1)
    assert v[7] == pytest.approx(0.1)                # 2 * 0.55 - 1
    assert v[8] == 1.0                               # within the horizon: a follower
    ahead = codec.observe(_obs(gap_ahead=None, gap_behind=3.0, rel_position=-1.0,
                               rival_energy_estimate=math.nan, pit_stops_delta=-9))
    assert ahead[2] < 0 and ahead[7] == 0.0 and ahead[6] == -1.0 and ahead[8] == -1.0
    assert np.all(np.abs(ahead) <= 1)


def test_the_affordable_pace_is_the_budget_each_lap_left_could_spend_without_charging(setup):
    paper, codec = Codec.for_race(setup.info), Codec.for_race(setup.info, pace=True)
    assert (paper.obs_dim, codec.obs_dim) == (OBS_DIM, OBS_DIM + 1) and codec.obs_names[-1] == "affordable_pace"
    lo, hi = codec.energy_bounds
    v = codec.observe(_obs(energy=0.6, laps_remaining=7))
    assert v.shape == (codec.obs_dim,) and np.array_equal(v[:OBS_DIM], paper.observe(_obs(energy=0.6, laps_remaining=7)))
    pace = (0.6 - codec.reserve) / 7
    assert v[OBS_DIM] == pytest.approx(2 * (pace - lo) / (hi - lo) - 1, abs=1e-6)
    assert codec.observe(_obs(energy=0.3, laps_remaining=30))[OBS_DIM] == -1.0   # must charge again
    assert codec.observe(_obs(energy=0.9, laps_remaining=1))[OBS_DIM] == 1.0     # flat out and more
    assert Codec.from_dict(codec.to_dict(), "t") == codec and Codec.from_dict(paper.to_dict(), "t") == paper
    old = paper.to_dict()
    del old["pace"]  # a policy's sidecar from before the pace: the paper's nine components
    assert Codec.from_dict(old, "t") == paper
    with pytest.raises(ArtifactError, match="pace: must be true or false"):
        Codec.from_dict({**old, "pace": "yes"}, "t")


def test_in_the_last_stint_the_rule_calls_no_stop_and_caps_a_leaders_budget_at_the_pace(setup):
    plain, codec = Codec.for_race(setup.info), Codec.for_race(setup.info, finish_cap=True)
    lo = codec.energy_bounds[0]
    # 0.35 for 5 laps: 6 % a lap to the finish, and ζ's budget (0.058) is that pace: no stop ahead
    last = _obs(energy=0.35, laps_remaining=5, gap_ahead=None, gap_behind=2.0, rel_position=-1.0,
                ref_pit_threshold=0.2, ref_energy=0.058)
    pace = (0.35 - codec.reserve) / 5
    push_and_stop = np.array([1.0, 1.0, 0.0])  # flat out, and a threshold above the SoC
    assert 0.35 < 0.2 + plain.decision(push_and_stop, last).pit_threshold_delta  # without: a stop
    d = codec.decision(push_and_stop, last)
    assert not 0.35 < 0.2 + d.pit_threshold_delta and d.energy == pytest.approx(pace, abs=1e-8)
    assert codec.decision(np.array([-1.0, 0.0, 0.0]), last).energy == pytest.approx(lo)  # below the pace: as chosen
    follower = codec.decision(push_and_stop, dataclasses.replace(last, gap_ahead=0.4, rel_position=1.0))
    assert follower.gap_target == codec.gap_change_s and not 0.35 < 0.2 + follower.pit_threshold_delta
    # a stop still ahead (ζ's budget well above the pace), or the pace below the smallest lap: as without
    for early in (dataclasses.replace(last, ref_energy=0.075), dataclasses.replace(last, energy=0.15, ref_energy=0.02)):
        assert codec.decision(push_and_stop, early) == plain.decision(push_and_stop, early)
    assert Codec.from_dict(codec.to_dict(), "t") == codec
    old = plain.to_dict()
    del old["finish_cap"]  # a policy's sidecar from before the rule: without it
    assert Codec.from_dict(old, "t") == plain
    with pytest.raises(ArtifactError, match="finish_cap: must be true or false"):
        Codec.from_dict({**old, "finish_cap": 1}, "t")


def test_actions_map_to_bounded_decisions(setup):
    codec = Codec.for_race(setup.info)
    lo, hi = setup.info.energy_bounds
    leader = _obs(gap_ahead=None, gap_behind=1.0, rel_position=-1.0)
    assert codec.decision(np.array([-1, 0, 0]), leader).energy == pytest.approx(lo)
    assert codec.decision(np.array([1, 0, 0]), leader).energy == pytest.approx(hi)
    assert codec.decision(np.array([5, 0, 0]), leader).energy == pytest.approx(hi)  # clipped
    d = codec.decision(np.array([-0.5, 0.0, 0.0]), _obs())
    assert d == Decision(gap_target=-0.5 * codec.gap_change_s, pit_threshold_delta=0.0, charge_delta=0.0)
    d = codec.decision(np.array([0.0, 1.0, -1.0]), _obs())
    assert d.pit_threshold_delta == pytest.approx(codec.pit_threshold_delta)
    assert d.charge_delta == pytest.approx(-codec.charge_delta)


def test_safety_layer_never_plans_below_the_reserve(setup):
    codec = Codec.for_race(setup.info)
    lo = setup.info.energy_bounds[0]
    # nearly empty and told not to pit: the stop is forced, and the charge covers a lap
    low = _obs(energy=codec.reserve + 0.01, ref_pit_threshold=0.0, ref_charge=0.0, gap_ahead=None)
    d = codec.decision(np.array([1.0, -1.0, -1.0]), low)
    assert low.energy < low.ref_pit_threshold + d.pit_threshold_delta
    charge = low.ref_charge + d.charge_delta
    assert low.energy + charge - d.energy >= codec.reserve
    assert d.energy >= lo - 1e-12


# ---------------------------------------------------------------------- contracts
def test_parallel_env_passes_the_pettingzoo_api_test(setup):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(RaceParallelEnv(setup), num_cycles=100)
    assert not [w for w in caught if "agent" in str(w.message).lower()]


def test_pool_env_passes_the_gymnasium_checker(setup):
    check_env(PoolRaceEnv(RaceParallelEnv(setup), _zeta_pool), skip_render_check=True)


def test_exactly_one_agent_acts_per_step_and_all_terminate_at_the_finish(setup):
    par = RaceParallelEnv(setup)
    obs, infos = par.reset(seed=1)
    steps = 0
    while par.agents:
        assert sum(i["acting"] for i in infos.values()) == 1
        actions = {a: par.action_space(a).sample() for a in par.agents}
        obs, rew, term, trunc, infos = par.step(actions)
        steps += 1
    assert steps == 2 * 10                     # one decision per car and lap
    assert all(term.values()) and all("won" in i for i in infos.values())
    assert sum(i["won"] for i in infos.values()) <= 1


def test_same_seed_same_episode(setup):
    def episode(seed):
        env = PoolRaceEnv(RaceParallelEnv(setup), _zeta_pool)
        obs, _ = env.reset(seed=seed)
        out, done = [obs], False
        rng = np.random.default_rng(0)
        while not done:
            obs, r, done, _, info = env.step(rng.uniform(-1, 1, 3))
            out.append(np.append(obs, r))
        return np.concatenate(out), info["gap"]

    a, b, c = episode(4), episode(4), episode(5)
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]
    assert a[1] != c[1]


# ---------------------------------------------------------------------- one race loop
RACE = """
[race]
track = "zandvoort"
laps = 45
seed = 2024

[noise]
lap_time_sigma_s = 0.15
start_gap_jitter_s = 0.1

[chargers]
count = 1
"""


def _write_scenario(tmp: Path, strategies: list[str]) -> Path:
    """The paper's race with noise (as scenarios/tournament.toml) with the given seats."""
    cars = "".join(f'\n[[cars]]\nname = "{n}"\nstrategy = "{s}"\nstart_gap_s = {g}\n'
                   for n, s, g in zip("AB", strategies, (0.0, 0.5), strict=True))
    path = tmp / "race.toml"
    path.write_text(RACE + cars, encoding="utf-8")
    return path


@pytest.mark.parametrize("agents", [("A",), ("A", "B")])
def test_env_episode_with_fixed_actions_reproduces_racesim_run(tmp_path, agents):
    actions = {"A": (0.3, 0.1, -0.2), "B": (-0.4, -0.1, 0.25)}
    probe = prepare(load_scenario(_write_scenario(tmp_path, ["zeta", "zeta"])))
    codec = Codec.for_race(probe.info)
    specs = {}
    for name, act in actions.items():
        f = constant_policy(tmp_path / f"const-{name}", act, codec, probe.info.frontier.physics_hash)
        specs[name] = f"ppo:{f}" if name in agents else "zeta"
    path = _write_scenario(tmp_path, [specs["A"], specs["B"]])
    assert main(["run", str(path), "--out", str(tmp_path / "run"), "--json"]) == 0
    expected = pq.read_table(tmp_path / "run" / "laps.parquet")

    scenario = load_scenario(path)
    par = RaceParallelEnv(prepare(scenario), codec=codec)
    fixed = {n: make_strategy("zeta") for n in "AB" if n not in agents}
    obs, infos = par.reset(options={"strategies": fixed, "race_seed": scenario.race.seed})
    while par.agents:
        # exactly the policy's action: float32 means, as the numpy actor computes them
        step = {a: np.float32(actions[a]) for a in par.agents}
        obs, _, _, _, infos = par.step(step)
    got = par.race.log.lap_table()
    assert got.num_rows == 2 * 45
    assert got.equals(expected)


# ---------------------------------------------------------------------- observability
def test_rivals_true_energy_does_not_reach_the_observations():
    setup = setup_for(scenario_dict(laps=8, noise=(0.1, 0.0)))

    def episode(tamper: bool) -> list[np.ndarray]:
        par = RaceParallelEnv(setup)
        rival = Constant(0.05)   # its laps do not depend on its battery: nothing observable changes
        obs, _ = par.reset(options={"strategies": {"C1": rival}, "race_seed": 3})
        seen = [obs["C0"]]
        for k in range(8):
            if tamper and k == 3:
                car = par.race.cars[1]
                car.soc += 0.3      # the rival's true battery, never shown on the timing screen
            obs, *_ = par.step({"C0": np.array([0.2, 0.0, 0.0])})
            if par.agents:
                seen.append(obs["C0"])
        return seen

    plain, tampered = episode(False), episode(True)
    assert len(plain) == 8
    for a, b in zip(plain, tampered, strict=True):
        assert np.array_equal(a, b)


def _random_observations(rng: np.random.Generator, n: int, laps: int) -> list[Observation]:
    """Lap starts of every kind: leading, following within and beyond the horizon, last, a
    rival estimate or none, empty and full batteries, the edges of the clipping."""
    out = []
    for _ in range(n):
        kind = rng.integers(4)
        ga = None if kind == 0 else float(rng.choice([rng.uniform(0, 3), rng.uniform(0, 400), 0.0]))
        gb = None if kind == 1 else float(rng.uniform(0, 400))
        remaining = int(rng.integers(0, laps + 1))
        out.append(Observation(
            lap=laps - remaining, laps_remaining=remaining, energy=float(rng.choice([rng.uniform(0, 1), 0.05, 1.0])),
            rel_position=float(rng.uniform(-1, 1)), gap_ahead=ga, gap_behind=gb,
            ref_pit_threshold=float(rng.uniform(0, 0.4)), ref_charge=float(rng.uniform(0, 0.9)),
            ref_energy=float(rng.uniform(0.02, 0.1)), ref_time_remaining=float(rng.uniform(0, 5000)),
            pit_stops_delta=int(rng.integers(-5, 6)),
            rival_energy_estimate=float(math.nan if rng.random() < 0.3 else rng.uniform(-0.2, 1.2))))
    return out


@pytest.mark.parametrize("pace,finish_cap", [(False, False), (True, False), (False, True), (True, True)])
def test_a_batch_of_lap_starts_is_observed_and_decided_as_each_one_alone(setup, pace, finish_cap):
    codec = Codec.for_race(setup.info, pace=pace, finish_cap=finish_cap)
    rng = np.random.default_rng(5)
    observations = _random_observations(rng, 400, codec.laps)
    rows = codec.observe_rows(observations)
    alone = np.array([codec.observe(o) for o in observations]).astype(np.float64)
    assert rows.dtype == np.float64 and rows.shape == (400, codec.obs_dim)
    assert rows.tobytes() == alone.tobytes()  # bit for bit, signed zeros included
    actions = np.concatenate([rng.uniform(-1.3, 1.3, (390, 3)), rng.choice([-1.0, 0.0, 1.0, -0.0], (10, 3))])
    batch = codec.decisions_of(actions, observations)
    each = [codec.decision(a, o) for a, o in zip(actions, observations, strict=True)]
    assert [dataclasses.astuple(d) for d in batch] == [dataclasses.astuple(d) for d in each]
    assert [[math.copysign(1.0, x) for x in dataclasses.astuple(d) if x is not None] for d in batch] == \
        [[math.copysign(1.0, x) for x in dataclasses.astuple(d) if x is not None] for d in each]
    assert codec.decisions_of(np.zeros((0, 3)), []) == [] and codec.observe_rows([]).shape == (0, codec.obs_dim)
    few = COLUMN_ROWS - 1  # the rows one by one: the same again
    assert codec.observe_rows(observations[:few]).tobytes() == rows[:few].tobytes()
    assert codec.decisions_of(actions[:few], observations[:few]) == batch[:few]
