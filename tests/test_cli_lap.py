"""`racesim lap solve | frontier`: JSON keys, output files, and one-line errors for bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib import resources

import pyarrow.parquet as pq
import pytest

from racesim.cli import main

SOLVE_KEYS = {"status", "lap_time_s", "energy_used", "energy_used_kwh", "energy_budget", "iterations",
              "solve_time_s", "v_max_mps"}


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--energy", "1.5"], "--energy"),
        (["--energy", "-0.1"], "--energy"),
        (["--energy", "0"], "--energy"),
        (["--energy", "lots"], "--energy"),
        (["--energy", "0.06", "--track", "nowhere"], "nowhere"),
        (["--energy", "0.06", "--ds", "ten"], "--ds"),
        (["--energy", "0.06", "--vehicle", "nowhere"], "nowhere"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, argv, needle):
    code, out, err = _run(capsys, "lap", "solve", *argv)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and needle in err and "Traceback" not in err


def test_malformed_track_and_vehicle_toml(capsys, tmp_path):
    track = tmp_path / "broken.toml"
    track.write_text("[track\nname = ")
    code, _, err = _run(capsys, "lap", "solve", "--energy", "0.06", "--track", str(track))
    assert code == 2 and len(err.strip().splitlines()) == 1 and "broken.toml" in err
    shipped = (resources.files("lapmodel") / "data" / "vehicles" / "inmotion.toml").read_text()
    car = tmp_path / "car.toml"
    car.write_text(shipped.replace("capacity_kwh = 29.2", "capacity_kwh = -29.2"))
    code, _, err = _run(capsys, "lap", "solve", "--energy", "0.06", "--vehicle", str(car))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "car.toml" in err and "battery.capacity_kwh" in err


def test_console_script_exit_status(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "racesim.cli", "lap", "solve", "--energy", "1.5"],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1


def test_solve_json_and_outputs(capsys, tmp_path):
    code, out, err = _run(capsys, "lap", "solve", "--track", "zandvoort", "--energy", "0.06", "--ds", "20",
                          "--json", "--out", str(tmp_path))
    assert code == 0, err
    doc = json.loads(out)
    assert SOLVE_KEYS <= doc.keys()
    assert doc["status"] == "solved" and doc["energy_budget"] == 0.06
    assert doc["energy_used"] == pytest.approx(0.06, rel=1e-5)
    assert doc["energy_used_kwh"] == pytest.approx(0.06 * 29.2, rel=1e-5)
    table = pq.read_table(tmp_path / "profiles.parquet")
    assert {"s", "v", "y", "t", "E_b", "P_motor", "P_brake", "P_batt", "grip_front"} <= set(table.column_names)
    assert table.column("t").to_pylist()[-1] == pytest.approx(doc["lap_time_s"])
    assert (tmp_path / "lap.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lap.png", "profiles.parquet"]


def test_summary_without_json(capsys):
    code, out, _ = _run(capsys, "lap", "solve", "--energy", "1.0", "--ds", "25")
    assert code == 0 and "lap time" in out and "solved" in out


def test_frontier_json(capsys):
    code, out, err = _run(capsys, "lap", "frontier", "--track", "zandvoort", "--ds", "10", "--json")
    assert code == 0, err
    points = json.loads(out)["points"]
    energies = [p["energy"] for p in points]
    times = [p["lap_time_s"] for p in points]
    assert len([e for e in energies if 0.03 <= e <= 0.12]) >= 8
    assert all(a >= b for a, b in zip(times, times[1:], strict=False))
