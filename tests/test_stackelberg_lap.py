"""The lap as a Stackelberg game: the car ahead commits to a plan, the car behind answers."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from lap_tracks import oval_track

from lapmodel.errors import InputError
from lapmodel.nash.lap_stackelberg import LapStackelberg, leader_of, solve_lap_stackelberg
from lapmodel.vehicle import load_vehicle
from racesim.cli import main


@pytest.fixture(scope="module")
def far_apart():
    """On the small oval, B 4 s ahead on the same budget: nobody feels anybody."""
    track, vehicle = oval_track(ds=20.0), load_vehicle("inmotion")
    return solve_lap_stackelberg(track, vehicle, -4.0, 0.012, 0.012)


def test_the_car_ahead_leads() -> None:
    assert leader_of(-0.2) == 1 and leader_of(0.3) == 0 and leader_of(0.0) == 0


def test_far_apart_both_cars_drive_their_single_car_laps(far_apart) -> None:
    s = far_apart.summary()
    assert s["status"] == "solved" and s["leader"] == "B" and s["method"] == "stackelberg"
    assert s["commitment"] == "single-car" and not s["order_change"]
    for lap, free in zip(s["lap_time_s"], s["free_air_lap_time_s"], strict=True):
        assert lap == pytest.approx(free, abs=0.05)
    assert s["gap_end_s"] == pytest.approx(-4.0, abs=0.05)
    assert s["follower_regret_s"] <= 0.01 and s["leader_gain_best_s"] <= 0.01
    assert len(s["certificate"]["fresh_commitments"]) >= 3
    assert s["pool_size"] == len(s["pool"]) and s["rounds"] == len(s["history"])
    assert s["follower_violation"] <= 1e-4
    assert 1 <= s["follower_answers_at_best"] <= s["follower_answers"]
    assert s["leader_value_optimistic_s"] <= s["leader_value_s"]
    for role in ("leader", "follower"):  # each lap time in its parts: the plan's own and the priced delay
        v, car = s["violations"][role], "AB".index(s["violations"][role]["car"])
        assert s["lap_time_s"][car] == pytest.approx(v["plan_lap_time_s"] + v["delay_s"], abs=1e-9)
        assert v["excess_time_s"] >= 0.0 and v["dT_dE_s"] > 0.0


def test_the_summary_prints_the_certificate_and_how_often_the_best_answer_was_reached(far_apart, capsys) -> None:
    from racesim.commands.lap_stackelberg import _print_summary

    s = far_apart.summary() | {"track": "oval"}
    _print_summary(s)
    out = " ".join(capsys.readouterr().out.split())
    assert "certificate: follower regret" in out
    assert f"best answer reached from {s['follower_answers_at_best']} of {s['follower_answers']} starts" in out


def test_the_pairing_reproduces_the_follower_solve(far_apart) -> None:
    s = far_apart.summary()
    follower = 0 if s["leader"] == "B" else 1
    # energy by the pairing's inverse dynamics against the NLP's own split
    assert s["answer_nlp"]["energy_used"] == pytest.approx(s["energy_used"][follower], abs=1e-6)
    # arrivals: the NLP meets its overrun row to IPOPT's constraint tolerance (here 8e-9 of the
    # battery beyond the free slack), which the pairing prices at 2 dT/dE (~2000 s per unit):
    # tens of microseconds, where a mismatch of the two accountings would show in milliseconds
    assert s["answer_nlp"]["lap_time_s"] == pytest.approx(s["lap_time_s"][follower], abs=5e-5)


def test_extra_commitments_join_the_initial_pool_on_the_leaders_clock() -> None:
    track, vehicle = oval_track(ds=20.0), load_vehicle("inmotion")
    other = LapStackelberg(track, vehicle, 0.7, 0.012, 0.011)  # A leads here
    offered = other.single[0]
    game = LapStackelberg(track, vehicle, -0.5, 0.012, 0.011, extra_commitments={"A's lap": offered})
    first, extra = game.initial_commitments()
    assert first.start == "single-car" and first.plan is game.single[1]
    assert extra.start == "A's lap" and extra.success and extra.plan.car == 1  # B leads and commits
    assert extra.plan.t[0] == pytest.approx(game.pm.t0[1]) and (extra.plan.v == offered.v).all()
    assert extra.plan.t - extra.plan.t[0] == pytest.approx(offered.t - offered.t[0])
    with pytest.raises(InputError, match="single-car"):
        LapStackelberg(track, vehicle, -0.5, 0.012, 0.011, extra_commitments={"single-car": offered})


def test_bad_input_is_one_line_and_exit_2(capsys) -> None:
    track, vehicle = oval_track(ds=20.0), load_vehicle("inmotion")
    with pytest.raises(InputError, match="energy_b"):
        solve_lap_stackelberg(track, vehicle, -1.0, 0.05, 1.5)
    with pytest.raises(InputError, match="gap"):
        solve_lap_stackelberg(track, vehicle, float("nan"), 0.05, 0.05)
    assert main(["lap", "nash", "--method", "stackelberg", "--gap", "soon", "--energy-a", "0.05",
                 "--energy-b", "0.05"]) == 2
    assert main(["lap", "nash", "--method", "stackelberg", "--gap", "-0.2", "--energy-a", "0.05",
                 "--energy-b", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 2 and "Traceback" not in err


@pytest.mark.slow
def test_cli_far_apart_on_zandvoort(tmp_path, capsys) -> None:
    """Zandvoort at ds 20, B 5 s ahead on 5 %: both laps are the single-car lap (109.409 s),
    with the JSON, the figures and a recording that Rerun verifies. (3 s apart is not far
    apart: A's answer catches B and passes in its tow, docs/nash.md.)"""
    from racesim.replay.scene import rerun_binary

    rrd = tmp_path / "lap.rrd"
    code = main(["lap", "nash", "--gap", "-5.0", "--energy-a", "0.05", "--energy-b", "0.05", "--ds", "20",
                 "--method", "stackelberg", "--json", "--rrd", str(rrd), "--out", str(tmp_path / "out")])
    doc = json.loads(capsys.readouterr().out)
    assert code == 0 and doc["status"] == "solved" and doc["leader"] == "B" and not doc["order_change"]
    for lap in doc["lap_time_s"]:
        assert lap == pytest.approx(109.409, abs=0.05)
    assert doc["follower_regret_s"] <= 0.01 and doc["leader_gain_best_s"] <= 0.01
    assert doc["versions"]["casadi"]
    for name in ("stackelberg.json", "stackelberg_profiles.png", "stackelberg_lines.png"):
        assert (tmp_path / "out" / name).stat().st_size > 0
    verify = subprocess.run([str(rerun_binary()), "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr
    assert Path(doc["rrd"]) == rrd
