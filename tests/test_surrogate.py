"""The surrogate: training, numpy inference, artifact checks, the lap model and its inversion.

Trained here on the closed-form stand-in of tests/lap_standin.py (a few seconds), so these
tests check the machinery; the shipped surrogate's figures come from
``racesim lapmodel validate`` (docs/surrogate.md).
"""

from __future__ import annotations

import json
import pickle
from dataclasses import asdict

import numpy as np
import pyarrow as pa
import pytest
from lap_standin import StandinSolve, standin_frontier, standin_lap_time

from lapmodel.digest import arrays_digest, stamp
from lapmodel.errors import ArtifactError
from lapmodel.surrogate.check import (
    grid_inversion,
    inversion_check,
    monotone_violations,
    validation_report,
)
from lapmodel.surrogate.dataset import Design, Task, make_tasks
from lapmodel.surrogate.model import load_surrogate, surrogate_to_files
from lapmodel.surrogate.store import build_dataset, read_rows
from lapmodel.surrogate.train import TrainConfig, train_surrogate
from lapmodel.transition import FreeAirLapModel, LapModel, SurrogateLapModel


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("surrogate")
    out = root / "d.parquet"
    tasks = make_tasks(Design(), standin_lap_time, 160, 100, 6, 0)
    build_dataset(out, tasks, StandinSolve(fail_every=37), map, meta={"physics_hash": "p" * 64, "build": {}})
    table, _ = read_rows(out)
    s, report = train_surrogate(table, asdict(Design()), TrainConfig(epochs=1500, hidden=(24, 24), restarts=1),
                                {"vehicle": "inmotion", "dataset_physics_hash": "p" * 64})
    return s, report, table, root


def test_training_splits_by_id_and_learns(trained):
    s, report, table, _ = trained
    solved_train = sum(1 for st, sp, r in zip(table["status"].to_pylist(), table["split"].to_pylist(),
                                              table["repeat"].to_pylist(), strict=True)
                       if st == "solved" and sp == "train" and r == 0)
    assert report["n_train"] + report["n_val"] == solved_train
    assert report["n_val"] > 0
    v = validation_report(s, table)
    assert v["n_test"] >= 95 and v["n_failed"] > 0
    # the stand-in's interaction is ~0.4 s at the closest gaps: the surrogate must do far
    # better than the free-air answer (which ignores it)
    assert v["heldout_rmse_gap_s"] < 0.2 * v["free_air_rmse_gap_s"]
    assert v["heldout_mae_lap_time_s"] < 0.02
    assert v["overtake_accuracy"] >= 0.95
    assert v["repeat_solve_noise_s"] == pytest.approx(0.001, rel=1e-6)


def test_numpy_forward_matches_batch_and_round_trips(trained, tmp_path):
    s, _, _, _ = trained
    x = np.array([[0.3, 0.05, 0.06], [1.2, 0.08, 0.07], [2.0, 0.03, 0.035]])
    batch = s.residuals(x)
    for row, want in zip(x, batch, strict=True):
        np.testing.assert_allclose(s.residual_one(*row), want, rtol=1e-12, atol=1e-12)
    files = surrogate_to_files(s, tmp_path / "w")
    again = load_surrogate(tmp_path / "w")
    np.testing.assert_array_equal(again.residuals(x), batch)
    assert again.meta["vehicle"] == "inmotion"
    assert [f.suffix for f in files] == [".safetensors", ".json"]


def test_a_pickled_surrogate_computes_what_the_original_does():
    # its batch-1 buffers are views into each other; a pickle must not cut them apart
    s = load_surrogate()
    copy = pickle.loads(pickle.dumps(s))
    rng = np.random.default_rng(4)
    for gap, e_lead, e_follow in rng.uniform(s.x_lo, s.x_hi, (50, 3)):
        assert np.array_equal(copy.residual_one(gap, e_lead, e_follow).copy(),
                              s.residual_one(gap, e_lead, e_follow).copy())
    x = rng.uniform(s.x_lo, s.x_hi, (97, 3))
    assert np.array_equal(copy.residuals(x), s.residuals(x))


def test_torch_and_numpy_agree(trained):
    torch = pytest.importorskip("torch")
    s, _, _, _ = trained
    layers = []
    for i, (w, b) in enumerate(s.weights):
        lin = torch.nn.Linear(w.shape[1], w.shape[0], dtype=torch.float64)
        lin.weight.data, lin.bias.data = torch.tensor(w), torch.tensor(b)
        layers += [lin] + ([torch.nn.Tanh()] if i < len(s.weights) - 1 else [])
    x = np.array([[0.4, 0.06, 0.065]])
    xs = (x - 0.5 * (s.x_hi + s.x_lo)) / (0.5 * (s.x_hi - s.x_lo))
    y = torch.nn.Sequential(*layers)(torch.tensor(xs)).detach().numpy() * s.y_std + s.y_mean
    np.testing.assert_allclose(s.residuals(x), y, rtol=1e-10, atol=1e-12)


@pytest.fixture(scope="module")
def model(trained):
    return SurrogateLapModel(standin_frontier(), trained[0])


def test_a_pickled_lap_model_uses_the_compiled_kernels_it_was_given(model):
    # a pickled numba dispatcher would arrive as a new one, compiling again in every worker
    from lapmodel.surrogate import kernels

    copy = pickle.loads(pickle.dumps(model))
    assert copy._invert is kernels.invert and copy._pair_lap is kernels.pair_lap
    assert copy.lap(0.6, 0.05, 0.052) == model.lap(0.6, 0.05, 0.052)
    assert copy.follower_energy_for(0.6, 0.05, -0.4) == model.follower_energy_for(0.6, 0.05, -0.4)


def _numpy_lap(m: SurrogateLapModel, gap: float, e_l0: float, e_f0: float) -> tuple:
    """The pair's lap as the docstring states it, with numpy's batch-1 residuals."""
    lo, hi, free = m._lo, m._hi, m.free
    g = max(gap, lo[0])
    e_l, e_f = min(max(e_l0, lo[1]), hi[1]), min(max(e_f0, lo[2]), hi[2])
    (t_l, u_l), (t_f, u_f) = free.free_lap(e_l0), free.free_lap(e_f0)
    clamped = g != gap or e_l != e_l0 or e_f != e_f0
    dt = free._lap_time(max(e_f, free._e_min)) - free._lap_time(max(e_l, free._e_min)) if clamped else t_f - t_l
    lo_dt, hi_dt = m.surrogate.dt_free_s
    if not lo_dt <= dt <= hi_dt:
        e_f = free.follower_energy_for(0.0, e_l, lo_dt if dt < lo_dt else hi_dt)[0]
        clamped = True
    r = m.surrogate.residual_one(g, e_l, e_f).tolist()
    return (t_l + r[0], t_f + r[1], min(max(u_l + r[2], 0.0), e_l0), min(max(u_f + r[3], 0.0), e_f0), clamped)


def test_the_compiled_pair_lap_is_the_numpy_lap(model):
    rng = np.random.default_rng(7)
    clamped = 0
    for _ in range(3000):
        gap, e_l, e_f = rng.uniform(-0.3, model._hi[0]), rng.uniform(0.02, 0.1), rng.uniform(0.02, 0.12)
        out = model.lap(gap, e_l, e_f)
        want = _numpy_lap(model, gap, e_l, e_f)
        got = (*out.lap_time, *out.energy_used)
        assert np.allclose(got, want[:4], rtol=0, atol=1e-9) and out.clamped == want[4]
        assert out.gap_after == gap + out.lap_time[1] - out.lap_time[0]
        clamped += want[4]
    assert 0 < clamped < 3000  # both branches were tried


def test_far_apart_is_free_air_exactly(model):
    free = FreeAirLapModel(standin_frontier())
    assert isinstance(model, LapModel)
    out = model.lap(3.0, 0.06, 0.07)
    assert out == free.lap(3.0, 0.06, 0.07) and not out.clamped
    assert model.follower_energy_for(3.0, 0.06, -0.5) == free.follower_energy_for(3.0, 0.06, -0.5)


def test_close_lap_gets_the_slipstream(model):
    out = model.lap(0.3, 0.06, 0.06)
    free = FreeAirLapModel(standin_frontier()).lap(0.3, 0.06, 0.06)
    # stand-in: follower gains 0.4 exp(-0.3/0.6) = 0.243 s, leader loses 0.05 exp(-1) = 0.018 s
    assert out.gap_after - free.gap_after == pytest.approx(-0.261, abs=0.02)
    assert not out.clamped
    assert out.energy_used[0] <= 0.06 and out.energy_used[1] <= 0.06


def test_outside_domain_clamps_and_flags(model):
    assert model.lap(0.05, 0.06, 0.06).clamped           # closer than the design's gaps
    assert model.lap(0.5, 0.10, 0.10).clamped            # leader above 9 %
    assert model.lap(0.5, 0.03, 0.11).clamped            # 38 s faster: beyond the dt band
    out = model.lap(0.5, 0.03, 0.11)
    free = FreeAirLapModel(standin_frontier()).lap(0.5, 0.03, 0.11)
    assert abs(out.gap_after - free.gap_after) < 1.0    # the free-air part stays exact


def test_inversion_hits_its_target_and_is_monotone(model):
    for gap, lead, change in ((0.4, 0.06, -0.3), (1.0, 0.05, 0.5), (0.2, 0.08, -0.1)):
        e, clamped = model.follower_energy_for(gap, lead, change)
        assert not clamped
        out = model.lap(gap, lead, e)
        assert out.gap_after - gap == pytest.approx(change, abs=0.01)
    e, clamped = model.follower_energy_for(0.4, 0.06, -30.0)
    assert clamped and e == pytest.approx(model.surrogate.x_hi[2])
    gaps, leads = np.linspace(0.15, 2.5, 6), np.linspace(0.03, 0.09, 6)
    assert monotone_violations(model.gap_changes, gaps, leads) == 0


def _shipped_model():
    from lapmodel.frontier import load_frontier

    return SurrogateLapModel(load_frontier(track="zandvoort", vehicle="inmotion"), load_surrogate())


def _check_inversion(m, n):
    s = m.surrogate
    return inversion_check(m, np.linspace(s.x_lo[0], s.x_hi[0], n), np.linspace(s.x_lo[1], s.x_hi[1], n))


@pytest.mark.parametrize("which", ["stand-in", "shipped"])
def test_root_find_meets_the_exact_root_of_the_prediction(model, which):
    """Targets made from the prediction at 401 budgets: the root-find lands within its
    tolerance of each budget, and is never worse than the grid where the two differ."""
    out = _check_inversion(model if which == "stand-in" else _shipped_model(), 3)
    assert out["targets"] > 3000
    assert out["max_root_find_vs_root"] <= 2e-6
    assert out["worse_than_grid"] == 0


@pytest.mark.slow
def test_root_find_on_the_validation_grid():
    """The 25 x 25 x 401 grid of docs/surrogate.md, on the shipped surrogate."""
    out = _check_inversion(_shipped_model(), 25)
    assert out["max_root_find_vs_root"] <= 2e-6
    assert out["worse_than_grid"] == 0


@pytest.mark.parametrize("which", ["stand-in", "shipped"])
def test_root_find_is_monotone_and_clamps_like_the_grid(model, which):
    m = model if which == "stand-in" else _shipped_model()
    rng = np.random.default_rng(11)
    hi_gap = float(m.surrogate.x_hi[0])
    for _ in range(40):
        gap, lead = float(rng.uniform(0.0, hi_gap)), float(rng.uniform(0.025, 0.095))
        budgets = [m.follower_energy_for(gap, lead, t)[0] for t in np.linspace(3.0, -3.0, 25)]
        assert all(b2 >= b1 - 2e-6 for b1, b2 in zip(budgets, budgets[1:], strict=False))  # more closing, more energy
    for gap, lead, target in ((0.4, 0.06, -30.0), (0.4, 0.06, 30.0), (1.0, 0.05, 0.0), (0.2, 0.03, 4.0)):
        e, clamped = m.follower_energy_for(gap, lead, target)
        e_grid, clamped_grid = grid_inversion(m.gap_changes, gap, lead, target)
        assert e == pytest.approx(e_grid, abs=1e-3)
        if clamped != clamped_grid:
            # in two parts, a target inside the jump where the follower passes that keeps the
            # order gets the last budget before the pass, flagged (the grid interpolates across)
            assert m.surrogate.two_part and clamped
            assert m.lap(gap, lead, e).gap_after > 0 > m.lap(gap, lead, e + 1e-5).gap_after
            continue
        assert clamped == clamped_grid


def test_training_penalty_makes_the_network_monotone(trained):
    # labels in which the follower's lap gets SLOWER with more energy (600 s per unit against
    # the stand-in frontier's ~444 s per unit of gain at 6 %): fitted as they are, the gap
    # change rises with the budget; with the penalty the network refuses to follow them
    _, _, table, _ = trained
    col = table.column_names.index("lap_time_follower_s")
    bumped = table.set_column(col, "lap_time_follower_s", pa.array(
        np.asarray(table["lap_time_follower_s"].to_numpy(zero_copy_only=False))
        + 600.0 * np.asarray(table["follower_energy"].to_numpy())))
    frontier = standin_frontier()
    gaps, leads = np.linspace(0.15, 2.5, 5), np.linspace(0.03, 0.09, 5)
    counts = {}
    for weight in (0.0, 10.0):
        config = TrainConfig(epochs=800, hidden=(16, 16), restarts=1, monotone_weight=weight)
        s, report = train_surrogate(bumped, asdict(Design()), config, {"vehicle": "inmotion"},
                                    lap_time=standin_lap_time)
        assert report["monotone_weight"] == weight
        counts[weight] = monotone_violations(SurrogateLapModel(frontier, s, candidates=201).gap_changes,
                                             gaps, leads)
    assert counts[0.0] > 50
    assert counts[10.0] == 0


def test_bad_artifacts_are_artifact_errors(trained, tmp_path):
    s, _, _, _ = trained
    surrogate_to_files(s, tmp_path / "w")
    with pytest.raises(ArtifactError, match="sidecar"):
        load_surrogate(tmp_path / "missing")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ArtifactError, match="not JSON"):
        load_surrogate(tmp_path / "bad")
    doc = json.loads((tmp_path / "w.json").read_text())
    (tmp_path / "w.json").write_text(json.dumps({**doc, "schema": "other/1"}))
    with pytest.raises(ArtifactError, match="schema"):
        load_surrogate(tmp_path / "w")
    (tmp_path / "w.json").write_text(json.dumps({**doc, "x_lo": [0.1, 0.2]}))
    with pytest.raises(ArtifactError, match="content_sha256: the content does not match"):
        load_surrogate(tmp_path / "w")
    (tmp_path / "w.json").write_text(json.dumps(stamp({**doc, "x_lo": [0.1, 0.2]})))
    with pytest.raises(ArtifactError, match="x_lo"):
        load_surrogate(tmp_path / "w")
    (tmp_path / "w.json").write_text(json.dumps(doc))
    (tmp_path / "w.safetensors").write_bytes(b"garbage")
    with pytest.raises(ArtifactError, match="weights"):
        load_surrogate(tmp_path / "w")


def test_weights_for_another_input_size_are_refused(trained, tmp_path):
    from safetensors.numpy import save_file

    s, _, _, _ = trained
    surrogate_to_files(s, tmp_path / "w")
    tensors = {f"layer{i}.weight": w for i, (w, _) in enumerate(s.weights)}
    tensors.update({f"layer{i}.bias": b for i, (_, b) in enumerate(s.weights)})
    tensors["layer0.weight"] = np.zeros((s.weights[0][0].shape[0], 5))
    save_file(tensors, str(tmp_path / "w.safetensors"))
    with pytest.raises(ArtifactError, match="weights_sha256"):
        load_surrogate(tmp_path / "w")
    doc = json.loads((tmp_path / "w.json").read_text())
    doc["weights_sha256"] = arrays_digest(tensors)
    (tmp_path / "w.json").write_text(json.dumps(stamp(doc)))
    with pytest.raises(ArtifactError, match="inputs"):
        load_surrogate(tmp_path / "w")


class _CountingSolve:
    """The stand-in solve, counting calls; fails on leader budgets above 8 %."""

    def __init__(self):
        self.calls = 0

    def __call__(self, task):
        from lapmodel.surrogate.dataset import failed_row

        self.calls += 1
        if task.leader_energy > 0.08:
            return failed_row(task, "error: Maximum_Iterations_Exceeded", "stand-in", 3000, 0.0)
        return StandinSolve()(task)


def test_nash_model_caches_on_disk_and_matches_its_solve(tmp_path):
    from lapmodel.transition import NashLapModel

    solve = _CountingSolve()
    m = NashLapModel(standin_frontier(), solve, tmp_path / "cache")
    a = m.lap(0.4, 0.06, 0.062)
    b = m.lap(0.40001, 0.06, 0.062)   # the same rounded inputs: a cache hit
    assert solve.calls == 1 and m.hits == 1 and a.lap_time == pytest.approx(b.lap_time, abs=1e-12)
    fresh = NashLapModel(standin_frontier(), solve, tmp_path / "cache")
    assert fresh.lap(0.4, 0.06, 0.062) == a and solve.calls == 1   # read back from disk
    row = StandinSolve()(Task(-1, 0, "race", 0.4, 0.06, 0.062))
    # the frontier's table stands in for the closed form to 1e-5 s
    assert a.gap_after == pytest.approx(0.4 + row["lap_time_follower_s"] - row["lap_time_leader_s"], abs=1e-4)
    far = m.lap(3.0, 0.06, 0.062)
    assert solve.calls == 1 and far == FreeAirLapModel(standin_frontier()).lap(3.0, 0.06, 0.062)


class _StackelbergWithParts:
    """Stand-in Stackelberg rows with the leader's delay parts: 1 s priced (all force excess,
    0.1 s of excess time), so 0.05 s on the physical estimate."""

    def __init__(self):
        self.calls = 0

    def __call__(self, task):
        from lap_standin import StandinStackelberg

        self.calls += 1
        row = StandinStackelberg()(task)
        plan = row["lap_time_leader_s"]
        return {**row, "lap_time_leader_s": plan + 1.0, "gap_after_s": row["gap_after_s"] - 1.0,
                "leader_plan_time_s": plan, "leader_delay_s": 1.0, "leader_overrun": 0.0,
                "leader_excess_time_s": 0.1, "leader_dtde_s": 300.0, "follower_delay_s": 0.0}


def test_a_stackelberg_lap_races_its_leader_on_the_physical_delay_and_resolves_an_old_cache_entry(tmp_path):
    from lapmodel.transition import NashLapModel

    solve = _StackelbergWithParts()
    m = NashLapModel(standin_frontier(), solve, tmp_path / "cache")
    out = m.lap(0.4, 0.06, 0.062)
    plain = NashLapModel(standin_frontier(), _CountingSolve(), tmp_path / "plain").lap(0.4, 0.06, 0.062)
    assert out.lap_time[0] == pytest.approx(plain.lap_time[0] + 0.05, abs=1e-9)  # not the priced + 1.0
    assert out.gap_after == pytest.approx(plain.gap_after - 0.05, abs=1e-9)
    path = m.cache_path(0.4, 0.06, 0.062)
    row = {k: v for k, v in json.loads(path.read_text()).items() if not k.startswith("leader_") and k != "follower_delay_s"}
    path.write_text(json.dumps(stamp(row)))   # as cached before the parts were kept
    again = NashLapModel(standin_frontier(), solve, tmp_path / "cache")
    assert again.lap(0.4, 0.06, 0.062) == out and solve.calls == 2   # solved again, not raced on the old row


def test_nash_model_failure_raises_or_falls_back(tmp_path, model):
    from lapmodel.errors import SolveError
    from lapmodel.transition import NashLapModel

    strict = NashLapModel(standin_frontier(), _CountingSolve(), tmp_path / "c1")
    with pytest.raises(SolveError, match="did not solve"):
        strict.lap(0.4, 0.085, 0.08)
    lenient = NashLapModel(standin_frontier(), _CountingSolve(), tmp_path / "c2", fallback=model)
    out = lenient.lap(0.4, 0.085, 0.08)
    assert out.clamped and lenient.failures == 1
    assert out.gap_after == model.lap(0.4, 0.085, 0.08).gap_after


VALIDATE_KEYS = {"n_train", "n_test", "n_failed", "repeat_solve_noise_s", "heldout_rmse_gap_s",
                 "heldout_rmse_gap_far_s", "overtake_accuracy", "heldout_mae_lap_time_s",
                 "heldout_mae_energy", "monotone_violations"}


@pytest.fixture(scope="module")
def cli_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    design = {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(Design()).items()}
    out = root / "d.parquet"
    tasks = make_tasks(Design(), standin_lap_time, 64, 30, 3, 1)
    from lapmodel.surrogate.dataset import dataset_physics_hash

    # train-surrogate recomputes the hash from the build: the rows claim the real physics
    build_dataset(out, tasks, StandinSolve(fail_every=29), map,
                  meta={"physics_hash": dataset_physics_hash("zandvoort", "inmotion", 20.0, "ibr"),
                        "build": {"design": design, "track": "zandvoort", "vehicle": "inmotion", "ds": 20.0,
                                  "method": "ibr"}})
    return out


def test_cli_train_and_validate(cli_dataset, tmp_path, capsys):
    from racesim.cli import main

    stem = tmp_path / "w"
    assert main(["lapmodel", "train-surrogate", "--dataset", str(cli_dataset), "--out", str(stem),
                 "--epochs", "300", "--hidden", "16,16", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["n_train"] + report["n_val"] == 64 - 3  # ids 0, 29, 58 failed
    assert main(["lapmodel", "validate", "--dataset", str(cli_dataset), "--weights", str(stem), "--json",
                 "--plots", str(tmp_path / "plots")]) == 0
    v = json.loads(capsys.readouterr().out)
    assert VALIDATE_KEYS <= set(v) and v["n_test"] == 29 and v["n_failed"] == 6  # 3 train, 2 repeats of id 0, 1 test
    assert (tmp_path / "plots" / "surrogate_vs_exact.png").stat().st_size > 10_000
    assert v["targets"]["n_test"] == {"bound": 80.0, "sense": ">=", "met": False}  # 29 test rows
    assert main(["lapmodel", "validate", "--dataset", str(cli_dataset), "--weights", str(stem)]) == 0
    lines = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()}
    assert lines["n_test"].split()[1:] == ["29", ">=", "80:", "NOT", "MET"]


def test_the_targets_of_errors_rise_to_twice_the_spread_of_repeated_solves():
    from lapmodel.surrogate.check import target_checks

    report = {"repeat_solve_noise_s": 0.2, "heldout_mae_lap_time_s": 0.35, "heldout_rmse_gap_given_order_s": 0.5,
              "order_accuracy": 0.96}
    t = target_checks(report)
    assert t["heldout_mae_lap_time_s"]["bound"] == pytest.approx(0.4) and t["heldout_mae_lap_time_s"]["met"]
    assert t["heldout_rmse_gap_given_order_s"]["bound"] == pytest.approx(0.4)
    assert not t["heldout_rmse_gap_given_order_s"]["met"] and t["order_accuracy"]["met"]
    quiet = target_checks({**report, "repeat_solve_noise_s": 0.01})  # the fixed bound where solves agree
    assert quiet["heldout_mae_lap_time_s"]["bound"] == 0.1 and not quiet["heldout_mae_lap_time_s"]["met"]
    assert "n_test" not in t  # only what the report holds


@pytest.mark.parametrize("args,field", [
    (["validate", "--dataset", "{bad}", "--weights", "{stem}"], "bad.parquet"),
    (["validate", "--dataset", "{data}", "--weights", "{tmp}/none"], "none.json"),
    (["train-surrogate", "--dataset", "{bad}", "--out", "{tmp}/x"], "bad.parquet"),
    (["train-surrogate", "--dataset", "{data}", "--out", "{tmp}/x", "--hidden", "a,b"], "--hidden"),
    (["build-dataset", "--samples", "0", "--out", "{tmp}/x.parquet"], "--samples"),
    (["build-dataset", "--samples", "2", "--method", "stackelbreg", "--out", "{tmp}/x.parquet"], "--method"),
    (["build-dataset", "--samples", "2", "--dt-band", "3,-4", "--out", "{tmp}/x.parquet"], "--dt-band"),
    (["build-dataset", "--samples", "2", "--dt-band", "a", "--out", "{tmp}/x.parquet"], "--dt-band"),
    (["build-dataset", "--samples", "2", "--gap-band", "0,2", "--out", "{tmp}/x.parquet"], "--gap-band"),
    (["build-dataset", "--samples", "2", "--gap-power", "nan", "--out", "{tmp}/x.parquet"], "--gap-power"),
    (["build-dataset", "--samples", "2", "--method", "stackelberg", "--proximal", "0.1", "--out",
      "{tmp}/x.parquet"], "--proximal"),
    (["validate", "--dataset", "{other}", "--weights", "{stem}"], "schema"),
    (["validate", "--dataset", "{data}", "--weights", "{wide}"], "inputs"),
])
def test_cli_bad_input_is_one_line_exit_2(cli_dataset, tmp_path, capsys, args, field):
    from racesim.cli import main

    (tmp_path / "bad.parquet").write_text("nope")
    stem = tmp_path / "w"
    import pyarrow as pa
    import pyarrow.parquet as pq
    from safetensors.numpy import load_file, save_file

    pq.write_table(pa.table({"x": [1, 2]}), tmp_path / "other.parquet")
    subs = {"bad": str(tmp_path / "bad.parquet"), "stem": str(stem), "data": str(cli_dataset), "tmp": str(tmp_path),
            "other": str(tmp_path / "other.parquet"), "wide": str(tmp_path / "wide")}
    if "{stem}" in args or "{wide}" in args:
        main(["lapmodel", "train-surrogate", "--dataset", str(cli_dataset), "--out", str(stem), "--epochs", "5"])
        capsys.readouterr()
        tensors = load_file(str(stem.with_suffix(".safetensors")))
        tensors["layer0.weight"] = np.zeros((tensors["layer0.weight"].shape[0], 5))  # 5 inputs, not 3
        save_file(tensors, str(tmp_path / "wide.safetensors"))
        wide = json.loads(stem.with_suffix(".json").read_text())
        wide["weights_sha256"] = arrays_digest(load_file(str(tmp_path / "wide.safetensors")))
        (tmp_path / "wide.json").write_text(json.dumps(stamp(wide)))
    code = main(["lapmodel", *[a.format(**subs) for a in args]])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err and field in err


def test_validate_refuses_weights_of_another_dataset(cli_dataset, tmp_path, capsys, trained):
    from racesim.cli import main

    surrogate_to_files(trained[0], tmp_path / "w")   # trained on physics "p...", not "q..."
    assert main(["lapmodel", "validate", "--dataset", str(cli_dataset), "--weights", str(tmp_path / "w")]) == 2
    assert "physics_hash" in capsys.readouterr().err


def test_race_refuses_a_surrogate_of_another_car_or_physics(trained, monkeypatch):
    import dataclasses

    import lapmodel.surrogate.model as surrogate_module
    from lapmodel.errors import InputError
    from lapmodel.surrogate.dataset import dataset_physics_hash
    from racesim.lap_models import load_checked_surrogate
    from racesim.scenario import scenario_from_dict

    s = trained[0]
    sc = scenario_from_dict({"race": {"track": "zandvoort", "laps": 3, "lap_model": "surrogate"},
                             "cars": [{"name": "A", "strategy": "constant"}, {"name": "B", "strategy": "constant"}]})

    def serve(meta):
        monkeypatch.setattr(surrogate_module, "load_surrogate", lambda stem=None, method=None: dataclasses.replace(s, meta=meta))

    serve({"vehicle": "othercar", "track": "zandvoort", "ds": 20.0, "dataset_physics_hash": "p" * 64})
    with pytest.raises(InputError, match="race.vehicle: the surrogate was trained for 'othercar'"):
        load_checked_surrogate(sc)
    serve({"vehicle": "inmotion", "track": "spa", "ds": 20.0, "dataset_physics_hash": "p" * 64})
    with pytest.raises(InputError, match="race.track"):
        load_checked_surrogate(sc)
    serve({"vehicle": "inmotion", "track": "zandvoort", "ds": 20.0, "dataset_physics_hash": "p" * 64})
    with pytest.raises(ArtifactError, match="other physics"):
        load_checked_surrogate(sc)
    good = dataset_physics_hash("zandvoort", "inmotion", 20.0)
    serve({"vehicle": "inmotion", "track": "zandvoort", "ds": 20.0, "dataset_physics_hash": good})
    assert load_checked_surrogate(sc).meta["dataset_physics_hash"] == good


def test_an_exact_lap_cache_of_other_physics_is_refused(tmp_path):
    from lapmodel.errors import InputError
    from lapmodel.transition import NashLapModel

    m = NashLapModel(standin_frontier(), _CountingSolve(), tmp_path / "c", physics_hash="a" * 64)
    assert json.loads((tmp_path / "c" / "physics.json").read_text()) == {"physics_hash": "a" * 64}
    NashLapModel(standin_frontier(), _CountingSolve(), tmp_path / "c", physics_hash="a" * 64)  # the same: kept
    with pytest.raises(InputError, match="physics.json: physics_hash"):
        NashLapModel(standin_frontier(), _CountingSolve(), tmp_path / "c", physics_hash="b" * 64)
    other = NashLapModel(standin_frontier(), _CountingSolve(), tmp_path / "d", physics_hash="b" * 64)
    with pytest.raises(InputError, match="physics_hash"):
        other.use_cache(tmp_path / "c")
    assert m.cache_path(0.4, 0.06, 0.062).name == "lap_0.400_0.0600_0.0620.json"
    (tmp_path / "c" / "physics.json").write_text("{damaged")
    NashLapModel(standin_frontier(), _CountingSolve(), tmp_path / "c", physics_hash="b" * 64)  # healed
    assert "b" * 64 in (tmp_path / "c" / "physics.json").read_text()
