"""Tournaments: seats and seeds, win matrix, Wilson intervals, executors agree."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from racesim.cli import main
from racesim.parallel import InProcessExecutor, make_executor
from racesim.scenario import scenario_from_dict
from racesim.tournament import RaceOutcome, plan, run_tournament, summarise, wilson


def _scenario(strategies=("zeta", "constant"), seed=5):
    return scenario_from_dict({
        "race": {"track": "zandvoort", "laps": 8, "seed": seed},
        "noise": {"lap_time_sigma_s": 0.2, "start_gap_jitter_s": 0.1},
        "tournament": {"strategies": list(strategies), "races": 4},
        "cars": [{"name": "A", "strategy": "zeta"}, {"name": "B", "strategy": "zeta", "start_gap_s": 0.5}],
    }, source="t.toml")


def test_wilson_interval():
    assert wilson(0, 10)[0] == 0.0 and wilson(10, 10)[1] == pytest.approx(1.0)
    lo, hi = wilson(7, 10)
    assert lo == pytest.approx(0.3968, abs=1e-3) and hi == pytest.approx(0.8922, abs=1e-3)
    assert all(math.isnan(x) for x in wilson(0, 0))


def test_plan_plays_every_seed_from_both_seats():
    jobs = plan(_scenario(), races=6)
    by_seats = {}
    for j in jobs:
        by_seats.setdefault(j.seats, []).extend(j.seeds)
    assert set(by_seats) == {("zeta", "zeta"), ("zeta", "constant"), ("constant", "zeta"),
                             ("constant", "constant")}
    assert by_seats[("zeta", "constant")] == by_seats[("constant", "zeta")]
    assert len(by_seats[("zeta", "constant")]) == 3 and len(by_seats[("zeta", "zeta")]) == 6


def test_summary_counts_row_beats_column_and_second_starters():
    out = [RaceOutcome(("a", "b"), 1, 0, 3.0), RaceOutcome(("b", "a"), 1, 1, -2.0),
           RaceOutcome(("b", "a"), 2, 0, 1.0), RaceOutcome(("a", "a"), 1, 1, -0.5),
           RaceOutcome(("a", "a"), 2, 0, 0.5), RaceOutcome(("b", "b"), 1, -1, math.nan)]
    s = summarise(("a", "b"), out)
    assert s["wins"] == [[0, 2], [1, 0]] and s["races"][0][1] == 3
    assert s["win_rate"][0][1] == pytest.approx(2 / 3) and s["win_rate"][1][0] == pytest.approx(1 / 3)
    assert math.isnan(s["win_rate"][0][0])
    assert s["second_starter_win_rate"] == {"a": 0.5, "b": 0.0}
    assert s["unfinished_races"] == 1


def test_pool_returns_results_in_submission_order():
    with make_executor(2) as ex:
        assert list(ex.map(abs, range(-20, 0))) == list(range(20, 0, -1))


@pytest.mark.slow  # spawning workers that import the lap model takes ~10 s here
def test_in_process_and_pool_give_the_same_tournament():
    sc = _scenario()
    a = run_tournament(sc, 4, InProcessExecutor())
    assert a["total_races"] == 12
    with make_executor(2) as ex:
        b = run_tournament(sc, 4, ex)
    assert a["outcomes"] == b["outcomes"]


class _Recording(InProcessExecutor):
    """Runs the jobs here and notes when they are handed out and when each result is read."""

    def __init__(self, log: list[str]) -> None:
        self.log = log

    def map(self, fn, items):
        self.log.append("handed out")
        return (self.log.append("result read") or r for r in super().map(fn, items))


def test_the_parents_own_work_comes_after_handing_out_the_races_and_before_reading_them():
    log: list[str] = []
    result = run_tournament(_scenario(), 2, _Recording(log), meanwhile=lambda: log.append("meanwhile"))
    assert log[:3] == ["handed out", "meanwhile", "result read"] and set(log[3:]) == {"result read"}
    assert result["outcomes"] == run_tournament(_scenario(), 2, InProcessExecutor())["outcomes"]


def test_zeta_against_zeta_keeps_the_starting_order_with_noise():
    result = run_tournament(_scenario(("zeta",)), 6, InProcessExecutor())
    assert result["total_races"] == 6
    assert result["second_starter_win_rate"]["zeta"] == 0.0


def test_cli_tournament_writes_json_parquet_and_heatmap(tmp_path, capsys):
    path = tmp_path / "t.toml"
    path.write_text(
        '[race]\ntrack = "zandvoort"\nlaps = 6\nseed = 3\n[noise]\nlap_time_sigma_s = 0.1\n'
        '[tournament]\nstrategies = ["zeta", "constant"]\n'
        '[[cars]]\nname = "A"\nstrategy = "zeta"\n[[cars]]\nname = "B"\nstrategy = "zeta"\nstart_gap_s = 0.5\n')
    assert main(["tournament", str(path), "--races", "2", "--workers", "1", "--out", str(tmp_path / "o"),
                 "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    for key in ("strategies", "win_rate", "ci95", "races", "second_starter_win_rate"):
        assert key in result
    for name in ("tournament.parquet", "races.parquet", "heatmap.png"):
        assert (tmp_path / "o" / name).stat().st_size > 0
    assert main(["tournament", str(path), "--races", "2", "--workers", "0", "--out", str(tmp_path)]) == 2


def test_the_matrix_names_a_policy_by_its_file_stem(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")
    paper = str(Path(__file__).resolve().parents[1] / "scenarios" / "paper-eval.toml")
    assert main(["tournament", paper, "--races", "2", "--workers", "1", "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "ppo:surrogate-zandvoort" in out and "safetensors" not in out
    assert main(["tournament", paper, "--races", "2", "--workers", "1", "--out", str(tmp_path / "o"),
                 "--json"]) == 0
    # the data keep the full name
    assert json.loads(capsys.readouterr().out)["strategies"][0] == "ppo:strategies/ppo/data/surrogate-zandvoort.safetensors"


def test_short_names_keep_two_policies_of_one_stem_apart():
    from strategies.registry import short_names

    assert short_names(["ppo:a/policy.safetensors", "ppo:b/p.v2?sample", "draft"]) == \
        ["ppo:policy", "ppo:p.v2?sample", "draft"]
    assert short_names(["ppo:a/policy", "ppo:b/policy.json"]) == ["ppo:a/policy", "ppo:b/policy.json"]


def test_bad_seed_and_unwritable_output_are_one_line(tmp_path, capsys):
    path = tmp_path / "t.toml"
    path.write_text('[race]\ntrack = "zandvoort"\nlaps = 3\n[tournament]\nstrategies = ["zeta"]\n'
                    '[[cars]]\nname = "A"\nstrategy = "zeta"\n[[cars]]\nname = "B"\nstrategy = "zeta"\n')
    assert main(["tournament", str(path), "--races", "1", "--seed", "-1", "--out", str(tmp_path)]) == 2
    assert "--seed: must be >= 0" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert main(["tournament", str(path), "--races", "1", "--out", str(blocker / "o")]) == 2
    err = capsys.readouterr().err
    assert "cannot write output there" in err and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "t.toml"]
