"""Numbers on the command line with no sane value are refused when read: one line, exit 2."""

from __future__ import annotations

import pytest

from racesim.cli import main


@pytest.mark.parametrize("argv", [
    ["replay", "DIR", "--rate", "nan"],
    ["replay", "DIR", "--rate", "1e9"],
    ["replay", "DIR", "--rate", "0"],
    ["replay", "DIR", "--rate=-inf"],
    ["lapmodel", "build-dataset", "--samples", str(10**11), "--out", "OUT"],
    ["lapmodel", "build-dataset", "--samples", "1e11", "--out", "OUT"],
    ["lapmodel", "build-dataset", "--samples", "2.5", "--out", "OUT"],
    ["lapmodel", "build-dataset", "--samples", "4", "--test-samples", str(10**9), "--out", "OUT"],
    ["lapmodel", "build-dataset", "--samples", "4", "--proximal", "nan", "--out", "OUT"],
    ["lapmodel", "build-dataset", "--samples", "4", "--proximal", "inf", "--out", "OUT"],
    ["lapmodel", "build-dataset", "--samples", "4", "--proximal=-1", "--out", "OUT"],
    ["lapmodel", "build-dataset", "--samples", "4", "--max-iter", str(10**9), "--out", "OUT"],
    ["lapmodel", "build-dataset", "--samples", "4", "--chunk-size", str(10**9), "--out", "OUT"],
    ["lapmodel", "build-dataset", "--samples", "4", "--method", "follower", "--complete-delay-parts", "--out", "OUT"],
])
def test_an_unbounded_number_is_one_line_and_exit_2(argv, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "DIR").mkdir()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("racesim: error: --") and err.count("\n") == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["DIR"]  # nothing made for a refused run


@pytest.mark.parametrize("argv", [
    ["replay", "out", "--rate", "abc"],
    ["run"],
    ["lap", "solve"],
    ["tournament", "scenarios/tournament.toml", "--out", "x", "--races", "many"],
    ["no-such-command"],
])
def test_a_usage_error_is_one_line_and_exit_2(argv, capsys):
    from racesim.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    err = capsys.readouterr().err
    assert exit_info.value.code == 2
    assert len(err.strip().splitlines()) == 1 and "error:" in err and "usage:" not in err
