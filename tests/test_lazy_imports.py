"""Start-up stays light: the CLI and a shipped frontier do not import the heavy packages.

CasADi, torch, Rerun and scipy.signal are imported only by the functions that need them
(a solve, training, a replay); benchmarks/cli_startup.py measures what that saves. Each
check runs in a fresh interpreter, since this test process has imported them already.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def loaded(code: str, modules: tuple[str, ...]) -> dict[str, bool]:
    """Which of ``modules`` are in sys.modules after running ``code`` in a new Python."""
    probe = f"{code}\nimport sys\nprint(*[m in sys.modules for m in {modules!r}])"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=120, check=True)
    return dict(zip(modules, (w == "True" for w in done.stdout.split()), strict=True))


def test_importing_the_cli_imports_neither_casadi_nor_torch() -> None:
    assert loaded("import racesim.cli", ("casadi", "torch")) == {"casadi": False, "torch": False}


def test_building_the_parser_stays_light() -> None:
    # `racesim --help` registers every command group.
    heavy = ("casadi", "torch", "rerun", "scipy.signal", "matplotlib")
    found = loaded("import racesim.cli\nracesim.cli.build_parser()", heavy)
    assert not any(found.values()), found


def test_loading_the_shipped_frontier_needs_no_casadi() -> None:
    code = ("from lapmodel.frontier import load_frontier\n"
            "import tempfile\n"
            "from pathlib import Path\n"
            "with tempfile.TemporaryDirectory() as tmp:  # the shipped file, not a user cache\n"
            "    f = load_frontier('zandvoort', 'inmotion', 10.0, cache=Path(tmp))\n"
            "assert f.flat_out_lap_time > 0")
    found = loaded(code, ("casadi", "lapmodel.ocp", "scipy.signal", "torch"))
    assert not any(found.values()), found


def test_advice_does_not_import_pandas() -> None:
    # pyarrow's conversion of Python lists imports pandas (a third of a second); advice reads
    # its laps as rows and writes no Parquet, so it never needs it
    code = ("import contextlib, io\n"
            "from racesim.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    assert main(['advise', 'scenarios/state-example.toml', '--car', 'B', '--rollouts', '8',\n"
            "                 '--workers', '1', '--json']) == 0")
    assert loaded(code, ("pandas",)) == {"pandas": False}


def test_racing_commands_that_write_parquet_do_not_import_pandas(tmp_path) -> None:
    # their tables go through lapmodel.arrow_columns: pyarrow's own conversions import pandas
    # (so does Rerun's, for a recording); pyarrow.compute only sorts a log out of time order
    out = tmp_path / "t"
    code = ("import contextlib, io\n"
            "from racesim.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            f"    assert main(['run', 'scenarios/zandvoort-45.toml', '--out', {str(out / 'run')!r}, '--json']) == 0\n"
            f"    assert main(['tournament', 'scenarios/tournament.toml', '--races', '2', '--workers', '1',\n"
            f"                 '--out', {str(out)!r}, '--json']) == 0")
    assert loaded(code, ("pandas", "pyarrow.compute")) == {"pandas": False, "pyarrow.compute": False}
    assert (out / "run" / "race.png").is_file() and (out / "heatmap.png").is_file()


def test_commands_on_a_kept_setup_do_not_import_scipy_interpolate(tmp_path, monkeypatch) -> None:
    # scipy.interpolate (half a second) builds the track's spline and the frontier's
    # interpolant; a kept prepared race (racesim/setup_cache.py) carries every table made from
    # them. SciPy's root package alone (numba loads it, 30 ms) is not that cost.
    monkeypatch.setenv("RACESIM_CACHE_DIR", str(tmp_path))
    out = tmp_path / "t"
    code = ("import contextlib, io\n"
            "from racesim.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    assert main(['advise', 'scenarios/state-example.toml', '--car', 'B', '--rollouts', '4',\n"
            "                 '--workers', '1', '--json']) == 0\n"
            f"    assert main(['tournament', 'scenarios/tournament.toml', '--races', '2', '--workers', '1',\n"
            f"                 '--out', {str(out)!r}, '--json']) == 0\n"
            f"    assert main(['run', 'scenarios/zandvoort-45.toml', '--out', {str(out / 'run')!r}, '--json']) == 0")
    assert loaded(code, ("scipy.interpolate",)) == {"scipy.interpolate": True}  # the first run prepares them
    assert loaded(code, ("scipy.interpolate",)) == {"scipy.interpolate": False}


def test_the_race_plot_draws_without_pyarrow_compute() -> None:
    # racesim run's copy draws it: pyarrow.compute (a tenth of a second) would be on its way
    code = ("from racesim.scenario import load_scenario\n"
            "from racesim.race import prepare, run_race\n"
            "from racesim.replay.plots import render_race_plot\n"
            "sc = load_scenario('scenarios/zandvoort-45.toml')\n"
            "assert render_race_plot(run_race(prepare(sc)), sc)['race.png'][:4] == b'\\x89PNG'")
    assert loaded(code, ("pyarrow.compute", "pandas")) == {"pyarrow.compute": False, "pandas": False}


def test_races_that_write_no_file_do_not_import_pyarrow(tmp_path, monkeypatch) -> None:
    # pyarrow (a tenth of a second) writes the Parquet files; advice and a tournament's
    # workers write none, so on a kept setup they never load it
    monkeypatch.setenv("RACESIM_CACHE_DIR", str(tmp_path))
    code = ("import contextlib, io\n"
            "from racesim.cli import main\n"
            "from racesim.scenario import load_scenario\n"
            "from racesim.tournament import plan, play, prepare_here\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    assert main(['advise', 'scenarios/state-example.toml', '--car', 'B', '--rollouts', '4',\n"
            "                 '--workers', '1', '--json']) == 0\n"
            "sc = load_scenario('scenarios/tournament.toml')\n"
            "prepare_here(sc)\n"
            "assert play(plan(sc, 2)[0])\n")
    loaded(code, ())  # the first run prepares and keeps the setups
    assert loaded(code, ("pyarrow",)) == {"pyarrow": False}
