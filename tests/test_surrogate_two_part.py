"""The surrogate in two parts: the order classifier, a residual branch per order, and the
inversion across the jump where the follower passes.

Trained on the stand-in of tests/lap_standin.py whose outcome jumps at the pass
(``StandinJump``), so these tests check the machinery, not the shipped figures.
"""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
import pytest
from lap_standin import StandinJump, StandinSolve, standin_frontier, standin_lap_time

from lapmodel.errors import ArtifactError
from lapmodel.surrogate.check import monotone_violations, validation_report
from lapmodel.surrogate.dataset import Design, dataset_physics_hash, make_tasks
from lapmodel.surrogate.model import load_surrogate, surrogate_to_files
from lapmodel.surrogate.store import build_dataset, read_rows
from lapmodel.surrogate.train import TrainConfig, train_two_part
from lapmodel.transition import SurrogateLapModel

JUMP_S = 0.5
CONFIG = TrainConfig(epochs=900, hidden=(24, 24), restarts=1)


def _design() -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(Design()).items()}


@pytest.fixture(scope="module")
def jump_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("two_part")
    out = root / "d.parquet"
    tasks = make_tasks(Design(), standin_lap_time, 200, 100, 6, 0)
    meta = {"physics_hash": dataset_physics_hash("zandvoort", "inmotion", 20.0, "stackelberg"),
            "build": {"design": _design(), "track": "zandvoort", "vehicle": "inmotion", "ds": 20.0,
                      "method": "stackelberg"}}
    build_dataset(out, tasks, StandinJump(JUMP_S, fail_every=37), map, meta=meta)
    table, _ = read_rows(out)
    return out, table


@pytest.fixture(scope="module")
def two_part(jump_data):
    _, table = jump_data
    s, report = train_two_part(table, asdict(Design()), CONFIG, {"vehicle": "inmotion", "method": "stackelberg"},
                               lap_time=standin_lap_time)
    return s, report


@pytest.fixture(scope="module")
def model(two_part):
    return SurrogateLapModel(standin_frontier(), two_part[0])


def test_it_learns_the_order_and_each_side(two_part, jump_data):
    s, report = two_part
    assert s.two_part and report["n_train_order_change"] > 20
    v = validation_report(s, jump_data[1])
    assert v["method"] == "stackelberg" and v["n_test"] >= 95
    assert v["order_accuracy"] >= 0.95 and v["order_balanced_accuracy"] >= 0.9
    assert v["n_test_order_change"] >= 20
    # on the exact order's branch the smooth stand-in is fitted closely; the gap's error
    # overall is the classifier's misplaced boundary times the jump
    assert v["heldout_rmse_gap_given_order_s"] < 0.02
    assert v["heldout_rmse_gap_given_order_s"] < v["heldout_rmse_gap_s"]


def test_the_files_round_trip(two_part, tmp_path):
    s, _ = two_part
    surrogate_to_files(s, tmp_path / "w")
    again = load_surrogate(tmp_path / "w")
    x = np.random.default_rng(2).uniform(s.x_lo, s.x_hi, (200, 3))
    assert again.two_part
    np.testing.assert_array_equal(again.residuals(x), s.residuals(x))
    np.testing.assert_array_equal(again.order_logit(x), s.order_logit(x))
    for row in x[:20]:
        np.testing.assert_allclose(again.residual_one(*row), s.residuals(row[None])[0], rtol=1e-12, atol=1e-12)
    sidecar = json.loads((tmp_path / "w.json").read_text())
    assert sidecar["architecture"]["classifier_layers"] == [3, 16, 16, 1]
    assert len(sidecar["y_std"]) == 8


def _compiled_laps_match(model, points) -> np.ndarray:
    """Assert the compiled lap at each point inside the domain is the free-air laps plus the
    numpy residuals of the classifier's branch; whether each checked point passes."""
    s = model.surrogate
    passes = []
    for gap, e_l, e_f in points:
        out = model.lap(gap, e_l, e_f)
        if out.clamped:
            continue
        r = s.residuals(np.array([[gap, e_l, e_f]]))[0]
        (t_l, _), (t_f, _) = model.free.free_lap(e_l), model.free.free_lap(e_f)
        assert out.lap_time == pytest.approx((t_l + r[0], t_f + r[1]), abs=1e-9)
        passes.append(bool(s.passes(np.array([[gap, e_l, e_f]]))[0]))
    return np.asarray(passes, dtype=bool)


def test_the_compiled_lap_takes_the_classifiers_branch(model):
    s = model.surrogate
    points = np.random.default_rng(5).uniform(s.x_lo, s.x_hi, (2000, 3))
    assert _compiled_laps_match(model, points).sum() > 100


def _jump(model, gap, e_l):
    """The budget where the classifier turns to a pass (bisected to 1e-9), and both branches'
    predicted gap change there (budgets inside the design's band)."""
    sur, free = model.surrogate, model.free
    lo, hi = float(sur.x_lo[2]), float(sur.x_hi[2])
    assert not sur.passes(np.array([[gap, e_l, lo]]))[0] and sur.passes(np.array([[gap, e_l, hi]]))[0]
    while hi - lo > 1e-9:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if sur.passes(np.array([[gap, e_l, mid]]))[0] else (mid, hi)
    both = sur.branches(np.array([[gap, e_l, hi]]))[0]
    base = free._lap_time(hi) - free._lap_time(e_l)
    return hi, base + both[1] - both[0], base + both[5] - both[4]


def test_the_inversion_follows_the_jump(model):
    gap, e_l = 0.6, 0.05
    e_star, stay, passed = _jump(model, gap, e_l)
    assert model.lap(gap, e_l, e_star - 1e-8).gap_after > 0 > model.lap(gap, e_l, e_star).gap_after
    assert passed < -gap < stay  # each branch on its side of the line
    # a target in the jump that needs a pass: the least budget that passes
    e, flag = model.follower_energy_for(gap, e_l, 0.5 * (passed - gap))
    assert not flag and e == pytest.approx(e_star, abs=2e-6)
    assert model.lap(gap, e_l, e).gap_after < 0
    # one in the jump that keeps the order: the closest the follower gets behind, flagged
    e, flag = model.follower_energy_for(gap, e_l, 0.5 * (stay - gap))
    assert flag and e == pytest.approx(e_star, abs=2e-6) and model.lap(gap, e_l, e).gap_after > 0
    # targets each branch reaches are met, on its own side
    for target in (stay + 0.3, passed - 0.3):
        e, flag = model.follower_energy_for(gap, e_l, target)
        assert not flag and model.lap(gap, e_l, e).gap_after - gap == pytest.approx(target, abs=1e-3)
        assert (e < e_star) == (target > stay)


def test_the_prediction_never_rises_with_the_budget(model):
    gaps, leads = np.linspace(0.15, 2.5, 8), np.linspace(0.03, 0.09, 8)
    assert monotone_violations(model.gap_changes, gaps, leads) == 0


def test_a_passing_branch_above_the_staying_one_is_held_to_it(model):
    """A passing branch whose follower is 3 s slower than the trained one lies above the staying
    branch over much of the domain: held, no pass changes the gap by more than staying would,
    the compiled lap and the inversion see the same held branch, and the prediction still
    never rises with the budget."""
    import dataclasses

    s = model.surrogate
    (w, b), *rest = s.weights[::-1]
    b = b.copy()
    b[5] += 3.0 / s.y_std[5]   # the follower's lap residual of the passing branch, +3 s
    slow = dataclasses.replace(s, weights=(*rest[::-1], (w, b)))
    held = SurrogateLapModel(model.free.frontier, slow)
    rng = np.random.default_rng(7)
    x = rng.uniform(s.x_lo, s.x_hi, (3000, 3))
    raw, both = s.branches(x), slow.branches(x)
    assert np.mean(raw[:, 1] - raw[:, 0] + 3.0 > raw[:, 5] - raw[:, 4]) > 0.3   # the shift does cross
    assert np.all(both[:, 5] - both[:, 4] <= both[:, 1] - both[:, 0] + 1e-12)
    assert np.allclose(both[:, :5], raw[:, :5]) and np.allclose(both[:, 6:], raw[:, 6:])
    assert len(_compiled_laps_match(held, x[slow.passes(x)][:300])) > 50
    gaps, leads = np.linspace(0.15, 2.5, 8), np.linspace(0.03, 0.09, 8)
    assert monotone_violations(held.gap_changes, gaps, leads) == 0
    e, flag = held.follower_energy_for(0.6, 0.05, -0.3)
    assert flag == 0 and held.lap(0.6, 0.05, e).gap_after - 0.6 == pytest.approx(-0.3, abs=1e-3)


def test_rows_of_one_order_are_refused(tmp_path):
    out = tmp_path / "d.parquet"
    build_dataset(out, make_tasks(Design(), standin_lap_time, 40, 0, 0, 0), StandinSolve(), map,
                  meta={"physics_hash": "p" * 64, "build": {}})
    table, _ = read_rows(out)
    far = table.filter(np.asarray(table["gap_after_s"].to_pylist()) > 0)   # keep the order only
    with pytest.raises(ArtifactError, match="keep the order"):
        train_two_part(far, asdict(Design()), CONFIG)


def test_cli_trains_two_parts_and_refuses_a_dataset_of_another_method(jump_data, tmp_path, capsys):
    from racesim.cli import main

    path, _ = jump_data
    stem = tmp_path / "w"
    assert main(["lapmodel", "train-surrogate", "--dataset", str(path), "--out", str(stem),
                 "--epochs", "200", "--hidden", "16,16", "--json"]) == 0
    capsys.readouterr()
    assert load_surrogate(stem).two_part
    assert main(["lapmodel", "train-surrogate", "--dataset", str(path), "--out", str(tmp_path / "one"),
                 "--epochs", "50", "--hidden", "8,8", "--parts", "1"]) == 0
    capsys.readouterr()
    assert not load_surrogate(tmp_path / "one").two_part
    other = tmp_path / "follower.parquet"
    build_dataset(other, make_tasks(Design(), standin_lap_time, 10, 4, 0, 0), StandinSolve(), map,
                  meta={"physics_hash": dataset_physics_hash("zandvoort", "inmotion", 20.0, "follower"),
                        "build": {"design": _design(), "track": "zandvoort", "vehicle": "inmotion", "ds": 20.0,
                                  "method": "follower"}})
    assert main(["lapmodel", "validate", "--dataset", str(other), "--weights", str(stem)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "build.method" in err and "'follower'" in err
    assert main(["lapmodel", "train-surrogate", "--dataset", str(path), "--out", str(tmp_path / "bad"),
                 "--gp-points", "-1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--gp-points" in err


def test_the_race_names_each_lap_model():
    from lapmodel.frontier import load_frontier
    from lapmodel.transition import NashLapModel
    from racesim.lap_models import make_lap_model
    from racesim.scenario import scenario_from_dict

    frontier = load_frontier(track="zandvoort", vehicle="inmotion")
    models = {}
    for kind in ("surrogate", "follower", "nash", "stackelberg"):
        sc = scenario_from_dict({"race": {"track": "zandvoort", "laps": 3, "lap_model": kind},
                                 "cars": [{"name": "A", "strategy": "constant"},
                                          {"name": "B", "strategy": "constant"}]})
        models[kind] = make_lap_model(sc, frontier)
    assert models["follower"].surrogate.meta["method"] == "follower"
    assert isinstance(models["nash"], NashLapModel) and models["nash"].solve.method == "follower"
    assert isinstance(models["stackelberg"], NashLapModel) and models["stackelberg"].solve.method == "stackelberg"
    assert models["nash"].cache_dir != models["stackelberg"].cache_dir
    assert models["stackelberg"].inverse.surrogate.meta["method"] == models["surrogate"].surrogate.meta["method"]


def test_few_rows_are_joined_by_their_process(jump_data):
    """With a few dozen training rows, each branch following its order's Gaussian process
    between them predicts the test design better than the branch fitted to the rows alone."""
    from dataclasses import replace

    import pyarrow as pa

    _, table = jump_data
    cols = table.to_pydict()
    train = [i for i, sp in enumerate(cols["split"]) if sp == "train"][:40]
    test = [i for i, sp in enumerate(cols["split"]) if sp == "test"]
    few = table.take(pa.array(train + test, type=pa.int64()))
    errors = {}
    for points in (0, 2048):
        s, report = train_two_part(few, asdict(Design()), replace(CONFIG, gp_points=points),
                                   {"vehicle": "inmotion", "method": "stackelberg"}, lap_time=standin_lap_time)
        assert report["gp_points"] == points and report["gp_branches"] == [points > 0] * 2
        errors[points] = validation_report(s, few)["heldout_rmse_gap_given_order_s"]
    assert errors[2048] < 0.8 * errors[0]


def test_a_branch_is_held_to_its_own_side_of_the_leader(jump_data):
    """The side penalty holds the staying branch behind the leader at the line and the passing
    branch ahead of it (beyond the margin) across the domain: the stand-in's smooth follower,
    carried into the other order's part of the domain, crosses the line in about two points
    of five without it. (The shipped weight is gentler: it trades the hold against the
    branches' processes and the monotonicity penalty, docs/surrogate.md.)"""
    from dataclasses import replace

    from lapmodel.surrogate.train import collocation_pairs, free_air_line

    _, table = jump_data
    x, _, _ = collocation_pairs(asdict(Design()), standin_lap_time, 2000, 2e-4, np.random.default_rng(5))
    line = free_air_line(x, standin_lap_time)
    beyond = {}
    for weight in (0.0, 100.0):
        s, _ = train_two_part(table, asdict(Design()), replace(CONFIG, side_weight=weight),
                              {"vehicle": "inmotion", "method": "stackelberg"}, lap_time=standin_lap_time)
        out = s.branches(x)
        stay, passing = line + out[:, 1] - out[:, 0], line + out[:, 5] - out[:, 4]
        beyond[weight] = float(np.mean((stay < -0.1 - CONFIG.side_margin) | (passing > 0.1 + CONFIG.side_margin)))
    assert beyond[0.0] > 0.3
    assert beyond[100.0] < 0.5 * beyond[0.0]
