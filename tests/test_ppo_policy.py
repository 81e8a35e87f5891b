"""The ppo:<path> strategy: numpy forward = torch forward, clear errors, physics check, sampling."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from ppo_fixtures import constant_policy, random_policy
from racesim_fixtures import scenario_dict, setup_for

from lapmodel.digest import stamp
from lapmodel.errors import ArtifactError
from racesim.race import Race
from racesim.rl.env import PoolRaceEnv, RaceParallelEnv
from racesim.rl.networks import HeadsPolicy, SeparateHeads, architecture, export_actor
from strategies.ppo.policy import actor_from_arrays, load_policy, load_policy_strategy
from strategies.ppo.spaces import OBS_DIM, Codec
from strategies.registry import make_strategy


@pytest.fixture(scope="module")
def setup():
    return setup_for(scenario_dict(laps=6, noise=(0.2, 0.0)))


def _policy(setup, **kw) -> HeadsPolicy:
    env = PoolRaceEnv(RaceParallelEnv(setup), lambda rng: ("zeta", make_strategy("zeta")))
    return HeadsPolicy(env.observation_space, env.action_space, lambda _: 3e-4,
                       trunk=(16, 8), head_hidden=5, **kw)


def test_heads_are_separate_networks_on_a_shared_trunk(setup):
    torch.manual_seed(0)
    pol = _policy(setup, optimizer_class=torch.optim.Adam,
                  optimizer_kwargs={"betas": (0.99, 0.99), "eps": 1e-8})
    assert isinstance(pol.action_net, SeparateHeads) and len(pol.action_net.heads) == 3
    assert pol.pi_features_extractor is pol.vf_features_extractor      # one trunk, actor and critic
    group = pol.optimizer.param_groups[0]
    assert group["betas"] == (0.99, 0.99) and group["eps"] == 1e-8
    optimised = {id(p) for g in pol.optimizer.param_groups for p in g["params"]}
    assert all(id(p) in optimised for p in pol.action_net.parameters())
    # a gradient through head 0 touches no other head
    pol.zero_grad()
    pol.action_net(torch.randn(4, 8))[:, 0].sum().backward()
    assert pol.action_net.heads[1][0].weight.grad is None or not pol.action_net.heads[1][0].weight.grad.any()


def test_numpy_actor_matches_the_torch_policy(setup):
    torch.manual_seed(1)
    pol = _policy(setup)
    with torch.no_grad():  # make the heads non-trivial (SB3 initialises outputs near zero)
        for p in pol.action_net.parameters():
            p.add_(0.3 * torch.randn_like(p))
    actor = actor_from_arrays(export_actor(pol), architecture(pol), "test", OBS_DIM)
    x = np.random.default_rng(0).uniform(-1, 1, (32, 9)).astype(np.float32)
    with torch.no_grad():
        want = pol.get_distribution(torch.as_tensor(x)).distribution.mean.numpy()
    assert np.allclose(actor.mean(x), want, atol=1e-5)


def test_a_policy_races_deterministically_and_samples_with_the_strategy_rng(tmp_path, setup):
    codec = Codec.for_race(setup.info)
    path = constant_policy(tmp_path / "p", (0.1, 0.0, 0.0), codec, "synthetic", log_std=-0.5)
    strategies = lambda: [load_policy_strategy(str(path)), make_strategy("zeta")]  # noqa: E731
    a = Race(setup, strategies(), seed=3).run().lap_table()
    b = Race(setup, strategies(), seed=3).run().lap_table()
    assert a.equals(b)
    budgets = [r["budget"] for r in a.to_pylist() if r["car"] == "C0"]
    assert len(set(np.round(budgets, 12))) == 1                       # the mean: the same each lap
    sampled = lambda: [load_policy_strategy(f"{path}?sample"), make_strategy("zeta")]  # noqa: E731
    s1 = Race(setup, sampled(), seed=3).run().lap_table()
    s2 = Race(setup, sampled(), seed=3).run().lap_table()
    assert s1.equals(s2)                                               # the race's rng: reproducible
    assert len({round(r["budget"], 9) for r in s1.to_pylist() if r["car"] == "C0"}) > 1


@pytest.mark.parametrize("content", [b"not a policy at all", b"\x00" * 64])
def test_a_file_that_is_not_a_policy_is_refused_by_name(tmp_path, content):
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(content)
    with pytest.raises(ArtifactError, match="bad.json.*missing"):
        load_policy(bad)
    (tmp_path / "bad.json").write_text(json.dumps({"hello": 1}))
    with pytest.raises(ArtifactError, match="schema"):
        load_policy(bad)


def test_damaged_weights_and_missing_arrays_are_refused(tmp_path, setup):
    codec = Codec.for_race(setup.info)
    good = constant_policy(tmp_path / "p", (0, 0, 0), codec, "synthetic")
    sidecar = good.with_suffix(".json")
    (tmp_path / "q.json").write_text(sidecar.read_text())
    (tmp_path / "q.safetensors").write_bytes(b"garbage" * 10)
    with pytest.raises(ArtifactError, match="q.safetensors: not a safetensors file"):
        load_policy(tmp_path / "q")
    doc = json.loads(sidecar.read_text())
    doc["architecture"]["trunk"] = [9]
    (tmp_path / "r.json").write_text(json.dumps(doc))
    (tmp_path / "r.safetensors").write_bytes(good.read_bytes())
    with pytest.raises(ArtifactError, match="content_sha256: the content does not match"):
        load_policy(tmp_path / "r")
    (tmp_path / "r.json").write_text(json.dumps(stamp(doc)))
    with pytest.raises(ArtifactError, match=r"trunk.0.weight: expected finite array of shape \(9, 9\)"):
        load_policy(tmp_path / "r")
    with pytest.raises(ArtifactError, match="unknown option"):
        load_policy_strategy(f"{good}?fast")


def test_a_policy_that_observes_the_pace_races_batched_and_alone_alike(tmp_path, setup):
    from racesim.batch import run_races

    codec = Codec.for_race(setup.info, pace=True)
    rng = np.random.default_rng(5)
    policy = random_policy(tmp_path / "pace", codec, "synthetic", rng)
    strategies = lambda: [load_policy_strategy(str(policy)), make_strategy("zeta")]  # noqa: E731
    alone = [Race(setup, strategies(), seed=s).run().lap_table() for s in (1, 2, 3)]
    batched = [log.lap_table() for log in run_races([(setup, strategies(), s) for s in (1, 2, 3)])]
    assert all(a.equals(b) for a, b in zip(alone, batched, strict=True))
    doc = json.loads(policy.with_suffix(".json").read_text())
    assert doc["codec"]["pace"] is True and doc["architecture"]["obs_dim"] == OBS_DIM + 1
    doc["codec"]["pace"] = False  # a sidecar whose codec observes fewer components than the weights take
    policy.with_suffix(".json").write_text(json.dumps(stamp(doc)))
    with pytest.raises(ArtifactError, match=f"expected obs_dim {OBS_DIM}, 3 actions, tanh; got {OBS_DIM + 1}"):
        load_policy(policy)


def test_a_policy_made_with_other_physics_is_refused_at_the_start(tmp_path, setup):
    codec = Codec.for_race(setup.info)
    path = constant_policy(tmp_path / "other", (0, 0, 0), codec, "f" * 64)
    with pytest.raises(ArtifactError, match="physics_hash: the policy was trained on other physics"):
        Race(setup, [load_policy_strategy(str(path)), make_strategy("zeta")])


def test_a_policy_for_another_race_length_is_refused(tmp_path, setup):
    other = setup_for(scenario_dict(laps=9))
    path = constant_policy(tmp_path / "nine", (0, 0, 0), Codec.for_race(other.info), "synthetic")
    with pytest.raises(ArtifactError, match="laps 9 != race's 6"):
        Race(setup, [load_policy_strategy(str(path)), make_strategy("zeta")])


def test_the_cli_prints_one_line_and_exits_2_for_a_bad_policy(tmp_path, capsys):
    from racesim.cli import main

    (tmp_path / "x.safetensors").write_bytes(b"nope")
    scenario = tmp_path / "s.toml"
    scenario.write_text(f'[race]\ntrack = "zandvoort"\nlaps = 5\n\n[[cars]]\nname = "A"\n'
                        f'strategy = "ppo:{tmp_path / "x.safetensors"}"\n\n[[cars]]\nname = "B"\n'
                        f'strategy = "zeta"\nstart_gap_s = 0.5\n')
    assert main(["run", str(scenario), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "x.json" in err[0] and "not a policy" in err[0]


def test_paper_eval_names_the_shipped_policy_which_is_a_valid_policy_file():
    from pathlib import Path

    from racesim.scenario import load_scenario

    root = Path(__file__).resolve().parents[1]
    scenario = load_scenario(root / "scenarios" / "paper-eval.toml")
    specs = [s for s in scenario.tournament.strategies if s.startswith("ppo:")]
    assert len(specs) == 1 and {"zeta", "draft", "push-early", "early-pit", "constant"} <= set(
        scenario.tournament.strategies)
    policy = load_policy(root / specs[0][len("ppo:"):])
    assert policy.codec.laps == scenario.race.laps == 45
    assert len(policy.physics_hash) == 64


def test_racing_a_policy_never_imports_torch(tmp_path, setup):
    import subprocess
    import sys

    path = constant_policy(tmp_path / "p", (0.2, 0.0, 0.0), Codec.for_race(setup.info), "synthetic")
    code = ("import sys\nfrom strategies.base import Observation\nfrom strategies.registry import make_strategy\n"
            f"s = make_strategy('ppo:{path}')\n"
            "o = Observation(lap=0, laps_remaining=6, energy=1.0, rel_position=-1.0, gap_ahead=None,"
            " gap_behind=0.5, ref_pit_threshold=0.1, ref_charge=0.5, ref_energy=0.06,"
            " ref_time_remaining=600.0, pit_stops_delta=0, rival_energy_estimate=1.0)\n"
            "d = s.decide(o)\nassert d.energy is not None\nprint('torch' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_a_shipped_policy_named_from_the_repository_root_loads_from_any_directory(tmp_path, monkeypatch):
    from strategies.ppo.policy import load_policy

    monkeypatch.chdir(tmp_path)  # scenarios name shipped policies as ppo:strategies/ppo/data/NAME
    policy = load_policy("strategies/ppo/data/surrogate-zandvoort.safetensors")
    assert policy.physics_hash


def _random_observations(n: int, seed: int):
    from strategies.base import Observation

    rng = np.random.default_rng(seed)
    for _ in range(n):
        gaps = [None if rng.random() < 0.3 else float(rng.exponential(3.0)) for _ in range(2)]
        yield Observation(int(rng.integers(0, 6)), int(rng.integers(1, 7)), float(rng.random()),
                          float(rng.uniform(-1.0, 1.0)), gaps[0], gaps[1], float(rng.random()),
                          float(rng.random()), float(rng.uniform(0.03, 0.09)), 600.0,
                          int(rng.integers(-3, 4)), float(rng.random()) if rng.random() < 0.8 else float("nan"))


@pytest.mark.parametrize("which", ["small", "shipped"])
def test_the_race_path_of_a_policy_is_the_plain_pass_to_rounding(setup, which):
    """decide() runs the padded pass (mean_rows) on floats; its answers are those of the array
    path (mean_rows, clip, codec.decision) exactly, and of the plain pass (mean) to 1e-12."""
    if which == "small":  # head width 5: no multiple of a SIMD width
        torch.manual_seed(2)
        pol = _policy(setup)
        with torch.no_grad():
            for p in pol.action_net.parameters():
                p.add_(0.3 * torch.randn_like(p))
        actor = actor_from_arrays(export_actor(pol), architecture(pol), "test", OBS_DIM)
        x = np.random.default_rng(3).uniform(-1, 1, (2000, 9)).astype(np.float32)
        np.testing.assert_allclose(actor.mean_rows(x), actor.mean(x), rtol=0, atol=1e-12)
        return
    strategy = make_strategy("ppo:strategies/ppo/data/surrogate-zandvoort")
    x = np.random.default_rng(4).uniform(-1, 1, (2000, 9)).astype(np.float32)
    actor = strategy.policy.actor
    np.testing.assert_allclose(actor.mean_rows(x), actor.mean(x), rtol=0, atol=1e-12)
    codec = strategy.policy.codec
    for obs in _random_observations(2000, 5):
        assert strategy.decide(obs) == codec.decision(strategy.action(obs), obs)


def test_a_policy_is_read_once_and_again_when_its_file_changes(tmp_path, setup):
    codec = Codec.for_race(setup.info)
    path = constant_policy(tmp_path / "p", (0.1, 0.0, 0.0), codec, "synthetic")
    first = load_policy(path)
    assert load_policy(path) is first and load_policy(str(path)) is load_policy(str(path))
    constant_policy(tmp_path / "p", (-0.4, 0.0, 0.0), codec, "synthetic")  # rewritten in place
    again = load_policy(path)
    assert again is not first
    assert float(again.actor.heads[0][1][1][0]) == pytest.approx(-0.4)
