"""Training: pool sampling, the training file, a tiny real run (improves on random), resume."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from racesim_fixtures import scenario_dict, setup_for

import strategies.registry
from lapmodel.errors import InputError
from racesim.rl.config import load_train_config, train_config_from_dict
from racesim.rl.pool import Member, OpponentPool, evaluate, sampling_probabilities
from racesim.rl.train import train
from strategies.ppo.policy import PolicyStrategy, RandomActionStrategy, load_policy

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------- the pool
def test_sampling_is_proportional_to_win_rate_with_a_floor():
    p = sampling_probabilities([0.8, 0.4, 0.0, 0.05], floor=0.1)
    assert p.sum() == pytest.approx(1.0)
    assert p[0] / p[1] == pytest.approx(2.0)            # proportional above the floor
    assert p[2] == p[3] == pytest.approx(0.1 / 1.4)     # floored, never zero
    assert sampling_probabilities([0.0, 0.0], floor=0.1).tolist() == [0.5, 0.5]
    with pytest.raises(InputError, match="floor"):
        sampling_probabilities([0.5], floor=0.0)


def test_pool_draws_follow_the_probabilities():
    pool = OpponentPool.initial(floor=0.1, names=["zeta", "draft", "constant"])
    assert [m.name for m in pool.members] == ["zeta", "draft", "constant"]
    assert np.allclose(pool.probabilities(), 1 / 3)        # never evaluated: all strong
    pool.win_rates.update({"zeta": 0.9, "draft": 0.3, "constant": 0.0})
    rng = np.random.default_rng(0)
    counts = {"zeta": 0, "draft": 0, "constant": 0}
    for _ in range(6000):
        name, strategy = pool.sample(rng)
        counts[name] += 1
    expected = np.array([0.9, 0.3, 0.1]) / 1.3
    assert np.allclose(np.array(list(counts.values())) / 6000, expected, atol=0.02)
    assert strategy.name == name or name == "constant"


def test_the_initial_pool_is_zeta_and_every_heuristic():
    names = [m.name for m in OpponentPool.initial().members]
    assert {"zeta", "draft", "push-early", "early-pit", "constant"} <= set(names)


# ---------------------------------------------------------------------- the training file
def test_the_shipped_training_file_is_valid():
    cfg = load_train_config(ROOT / "scenarios" / "train.toml")
    assert cfg.scenario_path.is_file()
    assert (cfg.ppo.adam_beta1, cfg.ppo.adam_beta2) == (0.99, 0.99)
    assert 0 < cfg.reward.gamma <= 1


@pytest.mark.parametrize("data, message", [
    ({}, "train: missing section"),
    ({"train": {"scenario": "x", "seed": -1}}, "train.seed: must be >= 0, got -1"),
    ({"train": {"scenario": "x"}, "ppo": {"trunk": "big"}}, "ppo.trunk: must be a list of integers"),
    ({"train": {"scenario": "x"}, "reward": {"gamma": 1.5}}, "reward.gamma: must lie in"),
    ({"train": {"scenario": "x"}, "pool": {"floor": 0}}, "pool.floor"),
    ({"train": {"scenario": "x"}, "pool": {"colour": 1}}, "pool.colour: unknown key"),
    ({"train": {"scenario": "x"}, "ppo": {"n_steps": 64, "batch_size": 128}}, "ppo.batch_size"),
    ({"train": {"scenario": "x"}, "ppo": {"n_steps": 64, "n_envs": 2, "batch_size": 256}}, "ppo.batch_size"),
    ({"train": {"scenario": "x"}, "ppo": {"n_envs": 0}}, "ppo.n_envs"),
    ({"train": {"scenario": "x"}, "observations": {"pace": 1}}, "observations.pace: must be a boolean"),
    ({"train": {"scenario": "x"}, "ppo": {"log_std_init_by_action": [-1.0, -2.0]}},
     "ppo.log_std_init_by_action: must list one value per action"),
    ({"train": {"scenario": "x"}, "ppo": {"log_std_init_by_action": ["wide", 0, 0]}},
     "ppo.log_std_init_by_action: must be a list of numbers"),
])
def test_bad_training_files_name_the_field(data, message):
    with pytest.raises(InputError, match=message.replace("(", r"\(")):
        train_config_from_dict(data, source="t.toml")


def test_log_std_can_be_set_per_action():
    from racesim.rl.env import PoolRaceEnv, RaceParallelEnv
    from racesim.rl.train import make_model
    from strategies.registry import make_strategy

    setup = setup_for(scenario_dict(laps=6))
    cfg = train_config_from_dict({"train": {"scenario": "unused.toml"},
                                  "ppo": {"log_std_init": -2.0, "log_std_init_by_action": [-0.5, -2.0, -1.5]}})
    env = PoolRaceEnv(RaceParallelEnv(setup), lambda rng: ("zeta", make_strategy("zeta")))
    std = make_model(cfg, env).policy.log_std.detach().numpy()
    assert std.tolist() == pytest.approx([-0.5, -2.0, -1.5])


def test_learning_leaves_nothing_in_the_temp_directory(tmp_path, monkeypatch):
    import tempfile

    from racesim.rl.env import PoolRaceEnv, RaceParallelEnv
    from racesim.rl.train import make_model
    from strategies.registry import make_strategy

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    setup = setup_for(scenario_dict(laps=6))
    cfg = train_config_from_dict({"train": {"scenario": "unused.toml"}, "ppo": {"n_steps": 32, "batch_size": 32,
                                                                              "n_epochs": 1}})
    env = PoolRaceEnv(RaceParallelEnv(setup), lambda rng: ("zeta", make_strategy("zeta")))
    make_model(cfg, env).learn(total_timesteps=32)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("SB3-")] == []  # SB3 would leave one


def test_cli_train_refuses_a_negative_seed_in_one_line(tmp_path, capsys):
    from racesim.cli import main

    root = Path(__file__).resolve().parents[1]
    assert main(["train", str(root / "scenarios" / "train.toml"), "--out", str(tmp_path / "o"), "--seed", "-1"]) == 2
    assert capsys.readouterr().err.strip() == "racesim: error: --seed: must be >= 0, got -1"


def test_cli_train_with_a_bad_file_exits_2(tmp_path, capsys):
    from racesim.cli import main

    bad = tmp_path / "t.toml"
    bad.write_text('[train]\nscenario = "x.toml"\ntotal_timesteps = 0\n')
    assert main(["train", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "train.total_timesteps: must be > 0, got 0" in err


# ---------------------------------------------------------------------- a real (tiny) run
def _tiny(total: int, seed: int = 0):
    return train_config_from_dict({
        "train": {"scenario": "unused.toml", "seed": seed, "total_timesteps": total},
        "ppo": {"n_steps": 256, "batch_size": 64, "n_epochs": 5, "learning_rate": 1e-3},
        "pool": {"strategies": ["zeta"], "eval_interval": 1000, "eval_seeds": 3},
    })


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    setup = setup_for(scenario_dict(laps=12, noise=(0.1, 0.05)))
    out = tmp_path_factory.mktemp("train")
    result = train(_tiny(3000), out, setup=setup)
    return setup, out, result


def test_a_tiny_training_completes_and_beats_random_actions_against_zeta(tiny_run):
    setup, out, result = tiny_run
    assert result.stopped == "budget" and result.timesteps >= 3000
    policy = load_policy(out / "policy")
    seeds = list(range(100, 115))
    zeta = Member("zeta", "zeta")
    trained = evaluate(setup, lambda: PolicyStrategy(policy), zeta, seeds)
    random = evaluate(setup, lambda: RandomActionStrategy(policy.codec), zeta, seeds)
    # the finishing gap T_zeta - T_learner over 30 races from both seats
    assert trained.mean_gap_s > random.mean_gap_s + 10.0
    assert trained.learner_wins >= random.learner_wins


def test_a_run_reports_its_time_in_collection_updates_and_evaluation(tiny_run):
    _, _, result = tiny_run
    assert set(result.time_s) == {"collection", "updates", "evaluation"}
    # 12 rollouts of 256 decisions, each followed by 5 epochs of updates, and 3 evaluations
    assert all(v > 0 for v in result.time_s.values())


def test_training_writes_curves_and_code_free_checkpoints(tiny_run):
    _, out, result = tiny_run
    curves = pq.read_table(out / "curves.parquet").to_pylist()
    assert [r["timesteps"] for r in curves][:3] == [1000, 2000, 3000]   # every eval_interval
    assert {r["opponent"] for r in curves} == {"zeta"}
    assert (out / "curves.png").stat().st_size > 1000
    step = out / "checkpoint" / json.loads((out / "checkpoint" / "latest.json").read_text())["step"]
    state = torch.load(step / "optimizer.pt", weights_only=True)   # no code runs on load
    assert state["param_groups"][0]["betas"] == (0.99, 0.99)
    from safetensors.torch import load_file

    assert "log_std" in load_file(str(step / "policy.safetensors"))


def test_training_resumes_from_its_checkpoint(tiny_run):
    setup, out, first = tiny_run
    result = train(_tiny(3500), out, setup=setup)
    assert result.timesteps >= 3500 and result.timesteps - first.timesteps < 1000
    steps = [r["timesteps"] for r in pq.read_table(out / "curves.parquet").to_pylist()]
    assert steps[: len(steps) - 1] == sorted(steps[: len(steps) - 1]) and steps[-1] == result.timesteps


@pytest.mark.parametrize(("section", "option", "obs_dim"), [("observations", "pace", 10), ("actions", "finish_cap", 9)])
def test_a_policy_trained_with_a_codec_option_keeps_it_in_its_file(tmp_path, section, option, obs_dim):
    setup = setup_for(scenario_dict(laps=6))
    cfg = train_config_from_dict({
        "train": {"scenario": "unused.toml", "seed": 1, "total_timesteps": 256},
        "ppo": {"n_steps": 128, "batch_size": 64, "n_epochs": 1},
        section: {option: True},
        "pool": {"strategies": ["zeta"], "eval_interval": 10_000},
    })
    train(cfg, tmp_path, setup=setup)
    policy = load_policy(tmp_path / "policy")
    assert getattr(policy.codec, option) and policy.codec.obs_dim == obs_dim
    evaluate(setup, lambda: PolicyStrategy(policy), Member("zeta", "zeta"), [1])  # it races


class _Retires:
    """Raises at its first lap start: its car retires, so the learner wins every race."""

    name = "test-retires"

    def reset(self, car, race, rng) -> None:
        pass

    def decide(self, obs):
        raise RuntimeError("retire")


def test_beating_every_member_admits_a_frozen_learner_that_races_as_ppo(tmp_path, monkeypatch):
    monkeypatch.setitem(strategies.registry._REGISTRY, "test-retires", _Retires)  # this test only
    setup = setup_for(scenario_dict(laps=6))
    cfg = train_config_from_dict({
        "train": {"scenario": "unused.toml", "seed": 2, "total_timesteps": 600},
        "ppo": {"n_steps": 128, "batch_size": 64, "n_epochs": 1},
        "pool": {"strategies": ["test-retires"], "eval_interval": 256, "eval_seeds": 2}})
    result = train(cfg, tmp_path, setup=setup)
    assert result.pool[:2] == ("test-retires", "pool-1")
    frozen = load_policy(tmp_path / "pool" / "pool-1")
    assert frozen.physics_hash == "synthetic" and frozen.meta["timesteps"] == 256
    rows = pq.read_table(tmp_path / "curves.parquet").to_pylist()
    assert rows[0]["admitted"] and rows[0]["learner_win_rate"] == 1.0
    # the frozen learner is an opponent like any other: sampled, it races (sampling actions)
    member = Member("pool-1", f"ppo:{tmp_path / 'pool' / 'pool-1.safetensors'}?sample")
    assert member.make().sample
    assert evaluate(setup, lambda: PolicyStrategy(frozen), member, [1]).races == 2


def test_same_seed_same_training(tmp_path):
    from safetensors.numpy import load_file

    setup = setup_for(scenario_dict(laps=6, noise=(0.2, 0.1)))
    cfg = train_config_from_dict({
        "train": {"scenario": "unused.toml", "seed": 5, "total_timesteps": 256},
        "ppo": {"n_steps": 128, "batch_size": 64, "n_epochs": 2},
        "pool": {"strategies": ["zeta", "draft"], "eval_interval": 10_000, "eval_seeds": 1}})
    a = load_file(str(train(cfg, tmp_path / "a", setup=setup).files[0]))
    b = load_file(str(train(cfg, tmp_path / "b", setup=setup).files[0]))
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_training_on_several_races_side_by_side(tmp_path):
    """n_envs races in an SB3 VecEnv: SB3's own checks pass on each, the rollout holds
    n_steps * n_envs decisions, and the run is reproducible from its seed."""
    from safetensors.numpy import load_file
    from stable_baselines3.common.env_checker import check_env

    from racesim.rl.train import make_env

    setup = setup_for(scenario_dict(laps=6, noise=(0.2, 0.1)))
    cfg = train_config_from_dict({
        "train": {"scenario": "unused.toml", "seed": 5, "total_timesteps": 256},
        "ppo": {"n_steps": 32, "n_envs": 4, "batch_size": 64, "n_epochs": 2},
        "pool": {"strategies": ["zeta", "draft"], "eval_interval": 10_000, "eval_seeds": 1}})
    from racesim.rl.pool import OpponentPool
    from strategies.ppo.spaces import Codec

    vec = make_env(cfg, setup, Codec.for_race(setup.info), OpponentPool.initial(0.1, ("zeta",)))
    assert vec.num_envs == 4
    for env in vec.envs:
        check_env(env, warn=True)
    a = train(cfg, tmp_path / "a", setup=setup)
    assert a.timesteps == 256
    b = train(cfg, tmp_path / "b", setup=setup)
    fa, fb = load_file(str(a.files[0])), load_file(str(b.files[0]))
    assert all(np.array_equal(fa[k], fb[k]) for k in fa)


def test_an_interrupted_run_resumes_from_its_last_checkpoint(tmp_path):
    setup = setup_for(scenario_dict(laps=6, noise=(0.2, 0.1)))
    cfg = train_config_from_dict({
        "train": {"scenario": "unused.toml", "seed": 4, "total_timesteps": 900},
        "ppo": {"n_steps": 128, "batch_size": 64, "n_epochs": 1},
        "pool": {"strategies": ["zeta"], "eval_interval": 300, "eval_seeds": 1}})

    def interrupt(done: int) -> None:
        if done >= 700:
            raise KeyboardInterrupt  # as Ctrl-C would, between two checkpoints

    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path, on_progress=interrupt, setup=setup)
    assert not (tmp_path / "policy.safetensors").exists()
    latest = json.loads((tmp_path / "checkpoint" / "latest.json").read_text())
    assert latest["step"] == "step-600"
    seen = []
    result = train(cfg, tmp_path, on_progress=seen.append, setup=setup)
    assert seen[0] == 600 and result.timesteps >= 900          # picked up where it stopped
    steps = [r["timesteps"] for r in pq.read_table(tmp_path / "curves.parquet").to_pylist()]
    assert steps == [300, 600, 900, result.timesteps]          # and the final standing


def test_resuming_with_other_physics_is_refused(tiny_run):
    import dataclasses

    from lapmodel.errors import ArtifactError

    setup, out, _ = tiny_run
    frontier = dataclasses.replace(setup.info.frontier, physics_hash="other")
    other = dataclasses.replace(setup, info=dataclasses.replace(setup.info, frontier=frontier))
    with pytest.raises(ArtifactError, match="physics_hash: this run was trained on other physics"):
        train(_tiny(4000), out, setup=other)


def test_a_checkpoint_with_a_changed_file_is_refused(tiny_run, tmp_path):
    import shutil

    from lapmodel.errors import ArtifactError

    setup, out, _ = tiny_run
    copy = tmp_path / "run"
    shutil.copytree(out / "checkpoint", copy / "checkpoint")
    step = copy / "checkpoint" / json.loads((copy / "checkpoint" / "latest.json").read_text())["step"]
    optimizer = step / "optimizer.pt"
    optimizer.write_bytes(optimizer.read_bytes() + b"\0")
    with pytest.raises(ArtifactError, match="optimizer.pt: files_sha256"):
        train(_tiny(4000), copy, setup=setup)
    state = json.loads((step / "state.json").read_text())
    state["timesteps"] = 1
    (step / "state.json").write_text(json.dumps(state))
    with pytest.raises(ArtifactError, match="state.json: content_sha256"):
        train(_tiny(4000), copy, setup=setup)


def test_racesim_train_runs_writes_its_outputs_and_resumes(tmp_path, capsys):
    from racesim.cli import main

    (tmp_path / "race.toml").write_text('[race]\ntrack = "zandvoort"\nlaps = 4\n\n[noise]\n'
                                        'lap_time_sigma_s = 0.1\n\n[[cars]]\nname = "A"\n'
                                        'strategy = "zeta"\n\n[[cars]]\nname = "B"\nstrategy = "zeta"\n'
                                        'start_gap_s = 0.5\n')
    (tmp_path / "train.toml").write_text('[train]\nscenario = "race.toml"\ntotal_timesteps = 200\n\n'
                                         '[ppo]\nn_steps = 64\nbatch_size = 32\nn_epochs = 1\n\n'
                                         '[pool]\nstrategies = ["zeta"]\neval_interval = 100\neval_seeds = 1\n')
    out = tmp_path / "run"
    assert main(["train", str(tmp_path / "train.toml"), "--out", str(out), "--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert first["timesteps"] >= 200 and first["stopped"] == "budget" and first["pool"] == ["zeta"]
    assert all(Path(f).is_file() for f in first["files"])
    assert main(["train", str(tmp_path / "train.toml"), "--out", str(out), "--json", "--timesteps", "300"]) == 0
    second = json.loads(capsys.readouterr().out)
    assert 300 <= second["timesteps"] < first["timesteps"] + 200       # continued, not restarted


def test_the_opponents_policies_answer_in_batches_and_training_sees_the_same_races(tmp_path, monkeypatch):
    """PoolVecEnv against SB3's DummyVecEnv of Monitor-wrapped races: with the same actions,
    the same observations, rewards, ends and episode records, while a sampling policy in the
    pool is asked for several races' decisions in one call."""
    from ppo_fixtures import constant_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from racesim.rl.env import PoolRaceEnv, RaceParallelEnv
    from racesim.rl.vec_env import PoolVecEnv
    from strategies.ppo.spaces import Codec

    setup = setup_for(scenario_dict(laps=6, noise=(0.2, 0.1)))
    codec = Codec.for_race(setup.info)
    path = constant_policy(tmp_path / "frozen", (0.2, 0.0, 0.1), codec, setup.info.frontier.physics_hash, log_std=-1.0)
    pool = OpponentPool([Member("zeta", "zeta"), Member("pool-1", f"ppo:{path}?sample")], 0.1)
    pool.win_rates["zeta"] = 0.2   # mostly the frozen policy
    rows = []
    real = PolicyStrategy.decide_batch_of

    def counted(self, strategies, observations):
        rows.append(len(observations))
        return real(self, strategies, observations)

    monkeypatch.setattr(PolicyStrategy, "decide_batch_of", counted)

    def envs(wrap):
        return [lambda: wrap(PoolRaceEnv(RaceParallelEnv(setup, None, codec), pool.sample)) for _ in range(4)]

    batched, plain = PoolVecEnv(envs(lambda e: e)), DummyVecEnv(envs(Monitor))
    batched.seed(3)
    plain.seed(3)
    assert np.array_equal(batched.reset(), plain.reset())
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(60):
        ended, _ = _step_alike(batched, plain, rng.uniform(-1.0, 1.0, (4, 3)).astype(np.float32))
        episodes += ended
    assert episodes >= 8
    batched_rows = rows[:]
    assert max(batched_rows) > 1   # the frozen policy answered several races at once


def test_races_stepped_in_worker_processes_are_the_races_of_one_process(tmp_path):
    """ProcessVecEnv (two workers) against PoolVecEnv: with the same actions, the same
    observations, rewards, ends and episode records, also after the pool changes (an
    admitted policy, new win rates) between two steps; VecEnv's attribute methods reach
    the workers' races."""
    from ppo_fixtures import constant_policy

    from racesim.rl.env import PoolRaceEnv, RaceParallelEnv
    from racesim.rl.vec_env import PoolVecEnv, ProcessVecEnv
    from strategies.ppo.spaces import Codec

    setup = setup_for(scenario_dict(laps=6, noise=(0.2, 0.1)))
    codec = Codec.for_race(setup.info)
    path = constant_policy(tmp_path / "frozen", (0.2, 0.0, 0.1), codec, setup.info.frontier.physics_hash, log_std=-1.0)
    pool = OpponentPool([Member("zeta", "zeta"), Member("draft", "draft")], 0.1)
    one = PoolVecEnv([lambda: PoolRaceEnv(RaceParallelEnv(setup, None, codec), pool.sample) for _ in range(5)])
    split = ProcessVecEnv(setup, None, codec, pool, 5, workers=2)
    try:
        assert split.get_attr("_ego") == one.get_attr("_ego") and len(split.get_attr("_ego", [1, 4])) == 2
        assert split.env_is_wrapped(PoolRaceEnv) == [False] * 5
        one.seed(3)
        split.seed(3)
        assert np.array_equal(one.reset(), split.reset())
        rng = np.random.default_rng(0)
        episodes = 0
        for k in range(80):
            if k == 30:
                pool.add(Member("pool-1", f"ppo:{path}?sample"))
                pool.win_rates["zeta"] = 0.2
            ended, ib = _step_alike(one, split, rng.uniform(-1.0, 1.0, (5, 3)).astype(np.float32))
            episodes += ended
        assert episodes >= 10
        assert "pool-1" in {info["opponent"] for info in split.reset_infos + ib}  # the admitted policy raced
    finally:
        workers = list(split._procs)
        split.close()
    assert len(workers) == 2 and all(not p.is_alive() for p in workers)


def _step_alike(a, b, actions: np.ndarray) -> tuple[int, list[dict]]:
    """Step two VecEnvs with the same actions and check they answer alike: the same
    observations, rewards, ends, opponents and episode records. Returns the episodes that
    ended, and ``b``'s infos."""
    a.step_async(actions)
    b.step_async(actions)
    (oa, ra, da, ia), (ob, rb, db, ib) = a.step_wait(), b.step_wait()
    assert np.array_equal(oa, ob) and np.array_equal(ra, rb) and np.array_equal(da, db)
    ended = 0
    for x, y in zip(ia, ib, strict=True):
        assert ("episode" in x) == ("episode" in y) and x.get("opponent") == y.get("opponent")
        if "episode" in x:
            ended += 1
            assert (x["episode"]["r"], x["episode"]["l"]) == (y["episode"]["r"], y["episode"]["l"])
            assert np.array_equal(x["terminal_observation"], y["terminal_observation"])
    return ended, ib


def test_training_with_its_races_in_two_processes_gives_the_same_policy(tmp_path):
    """Two workers step the races and race the evaluations: the same policy bytes and the
    same curves as one process, with evaluations (new sampling weights) mid-run."""
    from safetensors.numpy import load_file

    setup = setup_for(scenario_dict(laps=6, noise=(0.2, 0.1)))
    cfg = train_config_from_dict({
        "train": {"scenario": "unused.toml", "seed": 5, "total_timesteps": 512},
        "ppo": {"n_steps": 32, "n_envs": 4, "batch_size": 64, "n_epochs": 2},
        "pool": {"strategies": ["zeta", "draft", "early-pit"], "eval_interval": 128, "eval_seeds": 2}})
    one = train(cfg, tmp_path / "one", setup=setup)
    two = train(cfg, tmp_path / "two", setup=setup, workers=2)
    fa, fb = load_file(str(one.files[0])), load_file(str(two.files[0]))
    assert fa.keys() == fb.keys() and all(np.array_equal(fa[k], fb[k]) for k in fa)
    ca, cb = (pq.read_table(d / "curves.parquet").to_pylist() for d in (tmp_path / "one", tmp_path / "two"))
    assert len(ca) >= 12 and [{k: v for k, v in r.items() if k != "ep_rew_mean" or v == v} for r in ca] == \
        [{k: v for k, v in r.items() if k != "ep_rew_mean" or v == v} for r in cb]
    assert len({r["learner_win_rate"] for r in ca}) > 1 or len({r["opponent"] for r in ca}) == 3


def test_cli_train_refuses_no_workers_in_one_line(tmp_path, capsys):
    from racesim.cli import main

    assert main(["train", "scenarios/train.toml", "--out", str(tmp_path / "o"), "--workers", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--workers: must be an integer >= 1, got 0" in err
    assert not (tmp_path / "o").exists()


_KERNEL_PROBE = """
import hashlib, sys
import torch
if sys.argv[1] == "pin":
    from lapmodel.numerics import pin_cpu_kernels
    pin_cpu_kernels()  # after torch's import, before its first operation: as train() does
torch.manual_seed(0)
h = hashlib.sha256()
for n in (7, 256, 2048):
    a, b = torch.randn(n, 64), torch.randn(64, 64)
    h.update(torch.tanh(a @ b).numpy().tobytes())
print(torch.backends.cpu.get_cpu_capability(), h.hexdigest())
"""


def test_the_pin_of_torchs_cpu_paths_acts_as_the_variables_set_before_the_start():
    # set inside the process once torch has loaded, the pin computes as a process started
    # with the variables does (MKL and ATen read them at their first operation), and ATen
    # runs no wider than AVX2
    clean = {k: v for k, v in os.environ.items() if k not in ("MKL_CBWR", "ATEN_CPU_CAPABILITY")}

    def probe(mode: str, env: dict[str, str]) -> list[str]:
        out = subprocess.run([sys.executable, "-c", _KERNEL_PROBE, mode], env=env, cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout
        return out.split()

    from lapmodel.numerics import PINNED

    pinned = probe("pin", clean)
    assert pinned == probe("none", {**clean, **PINNED})
    assert pinned[0] in ("AVX2", "DEFAULT")
