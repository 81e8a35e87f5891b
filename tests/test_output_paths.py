"""Every command checks where it will write before any work: one line, exit 2; and a new run
into an old run's directory leaves no output of the old run behind."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from lapmodel.errors import InputError
from lapmodel.files import check_out_dir, check_out_file, write_text
from racesim.cli import main

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = str(ROOT / "scenarios" / "zandvoort-45.toml")
TOURNAMENT = str(ROOT / "scenarios" / "tournament.toml")


def _bad_outputs(tmp_path: Path) -> dict[str, str]:
    (tmp_path / "a-file").write_text("x")
    (tmp_path / "a-dir.rrd").mkdir()
    (tmp_path / "a-dir").mkdir()
    (tmp_path / "weights.json").mkdir()
    (tmp_path / "d.parquet.parts").write_text("x")
    return {"empty": "", "file": str(tmp_path / "a-file"), "under-a-file": str(tmp_path / "a-file" / "x"),
            "dir": str(tmp_path / "a-dir"), "dir-rrd": str(tmp_path / "a-dir.rrd")}


def _commands(bad: dict[str, str], tmp_path: Path) -> list[list[str]]:
    ok = str(tmp_path / "ok")
    return [
        ["run", SCENARIO, "--out", bad["empty"]],
        ["run", SCENARIO, "--out", bad["file"]],
        ["run", SCENARIO, "--out", bad["under-a-file"]],
        ["run", SCENARIO, "--out", ok, "--rrd", bad["dir-rrd"]],
        ["run", SCENARIO, "--out", ok, "--rrd", bad["empty"]],
        ["tournament", TOURNAMENT, "--out", bad["file"]],
        ["tournament", TOURNAMENT, "--out", bad["empty"]],
        ["replay", ok, "--save", bad["dir-rrd"]],
        ["replay", ok, "--save", bad["empty"]],
        ["lap", "solve", "--energy", "0.06", "--out", bad["file"]],
        ["lap", "solve", "--energy", "0.06", "--out", bad["empty"]],
        ["lap", "nash", "--gap", "-3", "--energy-a", "0.05", "--energy-b", "0.05", "--out", bad["file"]],
        ["lap", "nash", "--gap", "-3", "--energy-a", "0.05", "--energy-b", "0.05", "--rrd", bad["dir-rrd"]],
        ["lapmodel", "build-dataset", "--samples", "2", "--out", bad["dir"]],
        ["lapmodel", "build-dataset", "--samples", "2", "--out", bad["empty"]],
        ["lapmodel", "build-dataset", "--samples", "2", "--out", bad["under-a-file"]],
        ["lapmodel", "build-dataset", "--samples", "2", "--out", str(tmp_path / "d.parquet")],
        ["lapmodel", "train-surrogate", "--out", bad["empty"]],
        ["lapmodel", "train-surrogate", "--out", str(tmp_path / "weights")],
        ["lapmodel", "train-surrogate", "--out", bad["under-a-file"]],
        ["lapmodel", "validate", "--plots", bad["file"]],
        ["lapmodel", "show-dataset", "--plot", bad["dir"]],
        ["train", str(ROOT / "scenarios" / "train.toml"), "--out", bad["file"]],
        ["train", str(ROOT / "scenarios" / "train.toml"), "--out", bad["empty"]],
    ]


def test_every_command_refuses_a_bad_output_path_in_one_line(tmp_path, capsys):
    bad = _bad_outputs(tmp_path)
    for argv in _commands(bad, tmp_path):
        rc = main(argv)
        err = capsys.readouterr().err
        assert rc == 2, (argv, err)
        assert err.count("\n") == 1 and err.startswith("racesim: error: "), (argv, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-dir", "a-dir.rrd", "a-file", "d.parquet.parts", "ok",
                                                          "weights.json"]
    assert not list((tmp_path / "a-dir").iterdir())


@pytest.mark.skipif(os.geteuid() == 0 and not Path("/proc/mounts").exists(), reason="needs a read-only place")
def test_an_unwritable_place_is_refused(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK) and os.geteuid() == 0:
            target = Path("/proc/racesim-out")  # root writes anywhere on disk, not into /proc
        else:
            target = locked / "out"
        with pytest.raises(InputError, match="cannot"):
            check_out_dir(target)
        with pytest.raises(InputError, match="cannot"):
            check_out_file(target / "x.parquet")
    finally:
        locked.chmod(0o700)


def test_a_new_run_into_an_old_runs_directory_removes_its_stale_outputs(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    stale = write_text("an old recording", out / "race.rrd")
    mine = write_text("not a racesim output", out / "notes.txt")
    argv = ["run", str(ROOT / "scenarios" / "four-cars.toml"), "--out", str(out), "--json"]
    assert main(argv) == 0
    capsys.readouterr()
    assert not stale.exists() and mine.exists()
    assert {"laps.parquet", "events.parquet", "summary.json", "scenario.toml"} <= {p.name for p in out.iterdir()}


def test_outputs_get_the_umask_mode(tmp_path):
    old = os.umask(0o027)
    try:
        f = write_text("x", tmp_path / "a.txt")
    finally:
        os.umask(old)
    assert f.stat().st_mode & 0o777 == 0o640
