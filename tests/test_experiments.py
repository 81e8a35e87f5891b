"""The research scripts of experiments/ answer bad input with one line and exit status 2."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_script(name: str, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    module = "experiments." + name.removesuffix(".py")
    return subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


def assert_one_line_error(done: subprocess.CompletedProcess, field: str) -> None:
    """Bad input: exit 2 and one line on stderr that names ``field``, no traceback."""
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and "Traceback" not in done.stderr


@pytest.mark.parametrize(("args", "field"), [
    (("--gap", "5"), "--gap"),
    (("--leader-energy", "0.2"), "--leader-energy"),
    (("--dt", "1", "0"), "--dt"),
    (("--points", "1"), "--points"),
])
def test_follower_slice_bad_input(args, field):
    done = run_script("follower_slice.py", *args)
    assert_one_line_error(done, field)


@pytest.mark.parametrize(("args", "field"), [
    (("--sizes", "4"), "--sizes"),
    (("--sizes", "100000"), "--sizes"),
    (("--sizes", "80", "--dataset", "no/such.parquet"), "no/such.parquet"),
])
def test_learning_curve_bad_input(args, field):
    done = run_script("surrogate_learning_curve.py", *args)
    assert_one_line_error(done, field)


def test_learning_curve_falls_on_a_smooth_function(tmp_path):
    """On the closed-form stand-in (smooth, no jumps) more design samples must mean less error."""
    import json
    from dataclasses import asdict

    from lap_standin import StandinSolve, standin_lap_time

    from lapmodel.surrogate.dataset import Design, make_tasks
    from lapmodel.surrogate.store import build_dataset

    design = {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(Design()).items()}
    out = tmp_path / "d.parquet"
    build_dataset(out, make_tasks(Design(), standin_lap_time, 128, 60, 0, 0), StandinSolve(), map,
                  meta={"physics_hash": "s" * 64, "build": {"design": design, "track": "zandvoort",
                                                            "vehicle": "inmotion", "ds": 20.0}})
    done = run_script("surrogate_learning_curve.py", "--dataset", str(out), "--sizes", "16", "128",
                      "--restarts", "1", "--epochs", "600", timeout=900)  # torch training: slow on a loaded machine
    assert done.returncode == 0, done.stderr
    lines = [json.loads(line) for line in done.stdout.splitlines()]
    small, large, trend = lines
    assert (small["design_samples"], large["design_samples"]) == (16, 128) and large["n_test"] == 60
    assert large["heldout_rmse_gap_s"] < 0.7 * small["heldout_rmse_gap_s"]
    assert trend["slope_log_far_rmse_per_log_n"] < 0 and trend["far_rmse_0.05_s_reached_at"] == 16


@pytest.mark.parametrize(("script", "args", "field"), [
    ("nash_sweep.py", ("--gap", "-0.2", "--energy-a", "0.05", "--energy-b", "0.05", "--game", "nokey"), "--game"),
    ("nash_sweep.py", ("--gap", "-0.2", "--energy-a", "0.05", "--energy-b", "0.05", "--aero", "k_drag=x"), "k_drag"),
    ("nash_deviation.py", ("--gap", "-0.2", "--energy-a", "0.05", "--energy-b", "0.05", "--game", "bogus=1"), "bogus"),
])
def test_case_arguments_bad_input(script, args, field):
    """The lap-case arguments the scripts share reject a bad constant before any solve."""
    done = run_script(script, *args)
    assert_one_line_error(done, field)


def test_oracle_trace_draws_the_regret_of_a_trace_file(tmp_path, capsys):
    from experiments import oracle_trace

    trace = Path(__file__).resolve().parents[1] / "experiments" / "results" / "oracle_trace_paper_ds20_8plans.json"
    png = tmp_path / "regret.png"
    assert oracle_trace.main(["--summary", str(trace), "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert f"plot: {png}" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        oracle_trace.main(["--plot", str(png)])
    assert exc.value.code == 2


@pytest.mark.parametrize(("args", "field"), [
    (("42",), "samples"),
    (("1000001", "--tol", "2"), "--tol"),
])
def test_stackelberg_solve_counts_bad_input(args, field):
    done = run_script("stackelberg_solve_counts.py", *args)
    assert_one_line_error(done, field)


def test_stackelberg_race_check_bad_input(tmp_path):
    (tmp_path / "physics.json").write_text('{"physics_hash": "' + "0" * 64 + '"}\n')
    for args, field in ((("--races", "0"), "--races"), (("--cache", str(tmp_path), "--max-solves", "0"), "physics_hash")):
        done = run_script("stackelberg_race_check.py", *args)
        assert_one_line_error(done, field)


def test_stackelberg_race_check_compares_every_lap_from_the_kept_cache(tmp_path):
    done = run_script("stackelberg_race_check.py", "--races", "5", "--cache",
                      "experiments/results/race_check_constant/laps", "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "race_check.json").read_text())
    assert report["pending_inputs"] == 0 and report["compared"] == report["interacting_laps"] > 0
    solved = [r for r in report["laps"] if r["status"] == "solved"]
    kinds = {r["exact_commitment"] for r in solved}
    assert "single-car" in kinds and len(kinds) > 1  # the race's laps hold both kinds of commitment
    per_input = {tuple(r["exact_input"]): r["exact_solve_cpu_s"] for r in solved}
    assert report["exact_solve_cpu_s"] == pytest.approx(sum(per_input.values())) and len(per_input) < len(solved)
    assert (tmp_path / "race_check.png").stat().st_size > 0


def test_neighbour_commitment_bad_input():
    done = run_script("neighbour_commitment.py", "--gap", "-0.5")
    assert_one_line_error(done, "--gap")


@pytest.mark.parametrize(("args", "field"), [
    (("--gaps", "-1"), "--gaps"),
    (("--gaps", "2,x"), "--gaps"),
    (("--fresh", "-1"), "--fresh"),
    (("--table", "no/such/file.jsonl"), "--table"),
    (("--races-of", "scenarios/zandvoort-45.toml"), "[tournament]"),
    (("--races-of", "scenarios/paper-eval.toml", "--seeds", "0"), "--seeds"),
])
def test_tow_reach_bad_input(args, field):
    done = run_script("tow_reach.py", *args)
    assert_one_line_error(done, field)


def test_tow_reach_names_a_broken_row_of_its_results_file(tmp_path):
    broken = tmp_path / "reach.jsonl"
    broken.write_text('{"gap_s": 2.0, "energy_le')
    for args in (("--table", str(broken)), ("--gaps", "2", "--out", str(broken))):
        done = run_script("tow_reach.py", *args)
        assert_one_line_error(done, "line 1")


def test_tow_reach_table_of_the_kept_rows():
    done = run_script("tow_reach.py", "--table", "experiments/results/tow_reach.jsonl")
    assert done.returncode == 0, done.stderr
    rows = [line for line in done.stdout.splitlines() if line.startswith("| 3.50 | 0.050 / 0.050")]
    assert len(rows) == 1 and "| yes |" in rows[0]
    found, answers = rows[0].split("|")[12].split(" of ")  # how many answers reach the best
    assert 1 <= int(found) <= int(answers)


@pytest.mark.slow
def test_tow_reach_the_follower_closes_three_seconds_at_five_percent_but_not_four(tmp_path):
    out = tmp_path / "reach.jsonl"
    done = run_script("tow_reach.py", "--gaps", "3,4", "--out", str(out), timeout=900)
    assert done.returncode == 0, done.stderr
    rows = {r["gap_s"]: r for r in map(json.loads, out.read_text().splitlines())}
    assert rows[3.0]["status"] == rows[4.0]["status"] == "solved"
    assert rows[3.0]["gain_s"] > 1.0 and rows[3.0]["passes"] and rows[3.0]["in_tow_from_m"] is not None
    assert abs(rows[4.0]["gain_s"]) < 0.01 and not rows[4.0]["passes"]
    assert all(1 <= r["found_by"] <= r["answers"] for r in rows.values())
    again = run_script("tow_reach.py", "--gaps", "3,4", "--out", str(out), timeout=900)
    assert again.returncode == 0 and "nothing to solve" in again.stdout  # resumes: nothing solved twice


def test_pairing_check_tables_the_stackelberg_runs_and_refuses_a_folder_without_them(tmp_path):
    done = run_script("pairing_check.py", "experiments/results")
    assert done.returncode == 0, done.stderr
    rows = [line for line in done.stdout.splitlines() if line.startswith("| stackelberg_")]
    assert len(rows) >= 5 and any("paper_ds20" in r for r in rows)
    for row in rows:  # the energies agree to well inside 1e-6 of the battery
        assert abs(float(row.split("|")[3])) < 1e-7
    empty = run_script("pairing_check.py", str(tmp_path))
    assert_one_line_error(empty, "")


_SHIPPED_POLICY = "strategies/ppo/data/surrogate-zandvoort.safetensors"


@pytest.mark.parametrize(("script", "args", "field"), [
    (script, args, field)
    for script in ("endgame.splash", "endgame.cap")
    for args, field in [(("--policy", _SHIPPED_POLICY, "--seeds", "0"), "--seeds"),
                        (("--policy", "no-such-policy.safetensors"), "no-such-policy.safetensors: not a policy")]
] + [("endgame.splash", ("--policy", _SHIPPED_POLICY, "--splash", "1.5"), "--splash")])
def test_endgame_scripts_bad_input(script, args, field):
    done = run_script(script, *args)
    assert_one_line_error(done, field)


def test_endgame_splash_races_the_policy_against_zeta_and_counts_the_stops():
    done = run_script("endgame.splash", "--policy", _SHIPPED_POLICY,
                      "--seeds", "2", "--rival", "zeta", "--json")
    assert done.returncode == 0, done.stderr
    races = json.loads(done.stdout[:done.stdout.rindex("]") + 1])
    assert [r["seed"] for r in races] == [races[0]["seed"], races[0]["seed"] + 1]
    for r in races:
        assert set(r["finish_s"]) == {"A", "B"} and {s["car"] for s in r["stops"]} <= {"A", "B"}
        assert r["splashes"] == [s for s in r["stops"] if s["charged"] < 0.2]


@pytest.mark.parametrize(("dataset", "field"), [
    ("lapmodel/data/datasets/zandvoort_inmotion_follower.parquet", "build.method"),
    ("no-such-dataset.parquet", "no-such-dataset.parquet: dataset not found"),
])
def test_stackelberg_leader_delay_bad_input(dataset, field):
    done = run_script("stackelberg_leader_delay.py", "--dataset", dataset)
    assert_one_line_error(done, field)


def _extended_standin(tmp_path: Path) -> Path:
    """A Stackelberg stand-in dataset with an extension: 48 training rows, 24 + 6 test rows."""
    from lap_standin import StandinJump, standin_lap_time

    from lapmodel.surrogate.dataset import (
        EXTENSION_ID_OFFSET,
        Design,
        dataset_physics_hash,
        make_tasks,
    )
    from lapmodel.surrogate.store import build_dataset

    design = {k: list(v) if isinstance(v, tuple) else v for k, v in Design().__dict__.items()}
    ext = dict(design, dt_free_s=[3.0, 5.0], focus_dt_free_s=[3.0, 5.0])
    tasks = (make_tasks(Design(), standin_lap_time, 48, 24, 0, 0)
             + make_tasks(Design(dt_free_s=(3.0, 5.0), focus_dt_free_s=(3.0, 5.0)), standin_lap_time, 0, 6, 0,
                          [0, 1], id_offset=EXTENSION_ID_OFFSET))
    out = tmp_path / "d.parquet"
    build_dataset(out, tasks, StandinJump(), map,
                  meta={"physics_hash": dataset_physics_hash("zandvoort", "inmotion", 20.0, "stackelberg"),
                        "build": {"design": design, "track": "zandvoort", "vehicle": "inmotion", "ds": 20.0,
                                  "method": "stackelberg", "extension": {"design": ext}}})
    return out


def test_surrogate_process_alone_reports_each_part_and_refuses_a_missing_file(tmp_path):
    out = _extended_standin(tmp_path)
    done = run_script("surrogate_process_alone.py", "--dataset", str(out))
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["n_train"] == 48 and report["n_test"] == 30 and report["n_test_extension"] == 6
    assert 0.0 < report["rmse_gap_given_order_all_s"] < 1.0
    assert report["n_test_passes"] + report["n_test_stays"] == 30 and "n_test_stays_in_tow" not in report
    split = run_script("surrogate_process_alone.py", "--dataset", str(out), "--tow-below", "0.5")
    assert split.returncode == 0, split.stderr
    kinds = json.loads(split.stdout)
    assert kinds["n_test_stays"] + kinds["n_test_stays_in_tow"] == report["n_test_stays"]
    assert kinds["n_train_stays_in_tow"] > 0
    bad = run_script("surrogate_process_alone.py", "--dataset", str(out), "--tow-below", "-1")
    assert bad.returncode == 2 and "--tow-below" in bad.stderr
    missing = run_script("surrogate_process_alone.py", "--dataset", str(tmp_path / "none.parquet"))
    assert missing.returncode == 2 and missing.stderr.count("\n") == 1 and "none.parquet" in missing.stderr


def test_surrogate_settings_trains_under_the_given_settings_and_refuses_an_unknown_one(tmp_path):
    out = _extended_standin(tmp_path)
    done = run_script("surrogate_settings.py", "--dataset", str(out), "--set", "restarts=1", "--set", "epochs=60",
                      "--set", "hidden=8,8", "--set", "side_weight=0")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["settings"] == {"restarts": 1, "epochs": 60, "hidden": [8, 8], "side_weight": 0.0}
    assert 0.0 < report["heldout_rmse_gap_given_order_s"] and "extension" in report
    for bad in ("colour=1", "epochs=many"):
        refused = run_script("surrogate_settings.py", "--dataset", str(out), "--set", bad)
        assert refused.returncode == 2 and refused.stderr.count("\n") == 1 and bad in refused.stderr


def test_exploitability_trains_a_best_response_on_the_shipped_training_file_settings(tmp_path):
    """The probe takes the training file (here the shipped one's race with a short rollout
    over races side by side) and races its best response one race at a time."""
    train = tmp_path / "train.toml"
    train.write_text(f'[train]\nscenario = "{ROOT / "scenarios" / "tournament.toml"}"\nseed = 1\n\n'
                     '[ppo]\nn_steps = 32\nn_envs = 2\nbatch_size = 64\nn_epochs = 1\n', encoding="utf-8")
    done = run_script("exploitability.py", "--policy", _SHIPPED_POLICY, "--train", str(train),
                      "--timesteps", "64", "--races", "2", timeout=300)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["races"] == 2 and 0.0 <= report["best_response_win_rate"] <= 1.0


@pytest.mark.parametrize("setting", ["bogus=1", "tol=abc", "tol"])
def test_stackelberg_region_refuses_an_unknown_or_non_numeric_setting(tmp_path, setting):
    done = run_script("stackelberg_region.py", "--samples", "1", "--set", setting, "--out", str(tmp_path / "a.jsonl"))
    assert_one_line_error(done, "--set")


def test_stackelberg_region_solves_every_sample_under_the_given_settings(tmp_path, monkeypatch):
    from experiments import stackelberg_region
    from lapmodel.nash import lap_stackelberg
    from lapmodel.nash.stackelberg import StackelbergError

    seen = []

    def fake(track, vehicle, gap, e_l, e_f, config=None):
        seen.append(config)
        raise StackelbergError("stand-in", "no_answer", 0)

    monkeypatch.setattr(lap_stackelberg, "solve_lap_stackelberg", fake)
    out = tmp_path / "b.jsonl"
    assert stackelberg_region.main(["--samples", "2", "--set", "tol=1e-6", "--set", "max_iter=50",
                                    "--out", str(out)]) == 0
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["status"] for r in rows] == ["failed", "failed"]
    assert all(r["ocp_settings"] == {"tol": 1e-6, "max_iter": 50} for r in rows)
    assert [(c.tol, c.max_iter) for c in seen] == [(1e-6, 50), (1e-6, 50)]


def test_a_gate_takes_the_follower_design_and_refuses_rows_of_other_inputs(tmp_path):
    from experiments.oracle_region import _items

    rows = [json.loads(line) for line in (ROOT / "experiments/results/stackelberg_region.jsonl").read_text().splitlines()]
    design = {s: [g, e_l, e_f] for s, g, e_l, e_f in _items(None, len(rows))}
    assert all(design[r["sample_id"]] == [r["gap_s"], r["leader_energy"], r["follower_energy"]] for r in rows)
    moved = dict(rows[0], gap_s=rows[0]["gap_s"] + 0.1)
    out = tmp_path / "moved.jsonl"
    out.write_text(json.dumps(moved) + "\n")
    done = run_script("stackelberg_region.py", "--samples", "2", "--out", str(out), "--table")
    assert_one_line_error(done, "sample_id 1000000")


def test_a_gate_names_a_broken_row_of_its_results_file(tmp_path):
    broken = tmp_path / "gate.jsonl"
    broken.write_text('{"sample_id": 1000000, "gap_s"')
    assert_one_line_error(run_script("stackelberg_region.py", "--samples", "2", "--out", str(broken), "--table"),
                          "line 1")


def test_a_gate_refuses_to_resume_a_file_of_another_setting(tmp_path):
    rows = [json.loads(line) for line in (ROOT / "experiments/results/stackelberg_region.jsonl").read_text().splitlines()]
    out = tmp_path / "default.jsonl"
    out.write_text(json.dumps(rows[0]) + "\n")
    done = run_script("stackelberg_region.py", "--samples", "2", "--set", "tol=1e-6", "--out", str(out), "--table")
    assert_one_line_error(done, "ocp_settings")
    assert run_script("stackelberg_region.py", "--samples", "2", "--out", str(out), "--table").returncode == 0
